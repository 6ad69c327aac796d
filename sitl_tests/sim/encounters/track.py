"""An intruder's trajectory from a model sample: its dynamics, the model's limits, the recording.

``fly`` integrates a ``Sequence`` (model.py) as the model's MATLAB does with DEGAS's point-mass
dynamics (``run_dynamics_fast.c``, in em-core and em-pairing-uncor-importancesampling: 0.1 s
steps; per second a commanded acceleration, vertical rate and turn rate): airspeed integrates
the acceleration (at least 1.7 ft/s); the vertical rate follows its command at most at airspeed
x 3 deg/s (the pitch-rate limit), the turn rate at most at g x 0.524 rad/s / airspeed (the
roll-rate limit of a coordinated turn), and never beyond a 75 deg bank. DEGAS steers the pitch
and bank angles; here the two rates move straight to their commands at those limits (closed
form per second, so the whole flight is a few numpy operations).

``sample_intruder`` draws until a sample passes the MATLAB's ``UncorEncounterModel.track``
checks: the initial airspeed above the vertical rate; airspeed within the model's 1st-99th
percentile speed bins for the sample's G, A and L (rotorcraft at most 304 ft/s, fixed-wing at
least 30 ft/s); the vertical rate within its 1st-99th percentile bins for G, A, L and the speed
bins flown; the altitude within the model's layers (50-5000 ft AGL). The MATLAB takes the
layers the flown altitude spans; here the initial layer (a pairing moves the altitude).

Frames and units: ENU metres from the start point (up = height above ground, from the sampled
altitude), m/s, seconds from the start; course clockwise from north, starting north.
"""

from __future__ import annotations

import gzip
import json
import math
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import pymap3d

from sitl_tests.sim.encounters.model import (
    FPM_MPS,
    FT_M,
    KT_MPS,
    Boost,
    EncounterModel,
    Sequence,
    sample_sequence,
)
from sitl_tests.sim.recording import COLUMNS

G_MPS2 = 9.80665
STEP_S = 0.1  # DEGAS's integration step
_PITCH_RATE_MAX = math.radians(3.0)
_ROLL_RATE_MAX = 0.524  # rad/s
_BANK_MAX = math.radians(75.0)
_SPEED_MIN_MPS = 1.7 * FT_M


@dataclass(frozen=True)
class Track:
    """A trajectory: increasing times (s; every 0.1 s from ``fly``), ENU positions (m) and
    velocities (m/s). Up is height above ground when the ground is the ENU origin's."""

    t_s: np.ndarray
    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    def since(self, t0_s: float) -> Track:
        """The part from ``t0_s`` on (its first sample interpolated at t0_s if within)."""
        if t0_s <= self.t_s[0]:
            return self
        if t0_s > self.t_s[-1]:
            raise ValueError(f"track: nothing after {t0_s} s (it ends at {self.t_s[-1]} s)")
        keep = self.t_s > t0_s
        pos, vel = self.at(t0_s)
        return Track(np.concatenate([[t0_s], self.t_s[keep]]),
                     np.vstack([pos, self.pos_enu_m[keep]]),
                     np.vstack([vel, self.vel_enu_mps[keep]]))  # fmt: skip

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity interpolated at ``t_s`` (held at the ends)."""
        pos = np.array([np.interp(t_s, self.t_s, self.pos_enu_m[:, i]) for i in range(3)])
        vel = np.array([np.interp(t_s, self.t_s, self.vel_enu_mps[:, i]) for i in range(3)])
        return pos, vel


def _tracked(x0: float, cmd: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Per second k, the value at its start when it moves toward cmd[k-1] at most limit[k-1]
    per second (the rate-limited follower; one value per second boundary)."""
    out = np.empty(len(cmd) + 1)
    out[0] = x = x0
    for k in range(len(cmd)):
        gap = cmd[k] - x
        x = cmd[k] if abs(gap) <= limit[k] else x + math.copysign(limit[k], gap)
        out[k + 1] = x
    return out


def fly(seq: Sequence, step_s: float = STEP_S) -> Track:
    """The trajectory of a model sample over its ``len(seq.values)`` seconds of controls (module
    docstring), sampled every ``step_s`` from t = 0 to the end, starting at the origin's
    horizontal position, at the sampled altitude, flying north."""
    n_s = len(seq.values)
    if n_s < 1 or not 0 < step_s <= 1.0 or abs(1.0 / step_s - round(1.0 / step_s)) > 1e-9:
        raise ValueError("fly: need at least 1 s of controls and a step dividing 1 s")
    accel = seq.values[:, 0] * KT_MPS
    vrate_cmd = seq.values[:, 1] * FPM_MPS
    turn_cmd = np.radians(seq.values[:, 2])
    v0 = seq.initial_values["v"] * KT_MPS
    speed_k = np.maximum(v0 + np.concatenate([[0.0], np.cumsum(accel)]), _SPEED_MIN_MPS)
    v = np.maximum(speed_k[:-1], 1.0)
    vrate_cmd = np.clip(vrate_cmd, -v, v)
    turn_cmd = np.clip(turn_cmd, -G_MPS2 * math.tan(_BANK_MAX) / v,
                       G_MPS2 * math.tan(_BANK_MAX) / v)  # fmt: skip
    vrate_k = _tracked(vrate_cmd[0], vrate_cmd, v * _PITCH_RATE_MAX)
    turn_k = _tracked(turn_cmd[0], turn_cmd, G_MPS2 * _ROLL_RATE_MAX / v)

    per_s = round(1.0 / step_s)
    t = np.arange(n_s * per_s + 1) * step_s
    k = np.minimum(np.arange(len(t)) // per_s, n_s - 1)
    tau = t - k

    def follow(x_k: np.ndarray, cmd: np.ndarray, limit: np.ndarray) -> np.ndarray:
        gap = cmd[k] - x_k[k]
        return x_k[k] + np.sign(gap) * np.minimum(limit[k] * tau, np.abs(gap))

    speed = np.maximum(speed_k[k] + accel[k] * tau, _SPEED_MIN_MPS)
    vrate = np.clip(follow(vrate_k, vrate_cmd, v * _PITCH_RATE_MAX), -speed, speed)
    turn = follow(turn_k, turn_cmd, G_MPS2 * _ROLL_RATE_MAX / v)
    course = np.concatenate([[0.0], np.cumsum(0.5 * (turn[1:] + turn[:-1]) * step_s)])
    ground = np.sqrt(np.maximum(speed**2 - vrate**2, 0.0))
    vel = np.column_stack([ground * np.sin(course), ground * np.cos(course), vrate])
    pos = np.zeros_like(vel)
    pos[1:] = np.cumsum(0.5 * (vel[1:] + vel[:-1]) * step_s, axis=0)
    pos[:, 2] += seq.initial_values["L"] * FT_M
    return Track(t, pos, vel)


@cache
def _limits(model: EncounterModel, g: int, a: int, layer: int) -> tuple[float, float]:
    """Airspeed bounds (m/s) for 1-based G, A, L, as the MATLAB's getDynamicLimits."""
    net = model.initial
    iv = net.names.index("v")
    counts = net.counts[iv].reshape(net.bins[iv], *(net.bins[p] for p in net.parents[iv]),
                                    order="F")  # fmt: skip
    probs = counts[:, g - 1, a - 1, layer - 1]
    lo, hi = _percentile_bins(probs)
    edges = model.edges[iv] * KT_MPS
    v_min, v_max = edges[lo + 1], edges[hi + 1]
    if "rotorcraft" in model.path.name:  # as the MATLAB tells them
        v_max = min(v_max, 304 * FT_M)
    else:
        v_min = max(v_min, 30 * FT_M)
    return float(v_min), float(v_max)


@cache
def _vrate_limit(model: EncounterModel, g: int, a: int, layer: int, v_lo: int, v_hi: int
                 ) -> float:  # fmt: skip
    """Largest vertical rate (m/s) for 1-based G, A, L and speed bins v_lo..v_hi."""
    net = model.initial
    ih = net.names.index("hdot")
    if [net.names[p] for p in net.parents[ih]] != ["G", "A", "L", "v", "vdot"]:
        raise ValueError(f"{model.name}: hdot's parents are not G, A, L, v, vdot")
    counts = net.counts[ih].reshape(net.bins[ih], *(net.bins[p] for p in net.parents[ih]),
                                    order="F")  # fmt: skip
    probs = counts[:, g - 1, a - 1, layer - 1, v_lo - 1 : v_hi, :].sum(axis=(1, 2))
    lo, hi = _percentile_bins(probs)
    edges = model.edges[ih] * FPM_MPS
    return float(max(abs(edges[lo + 1]), abs(edges[hi + 1])))


def _percentile_bins(counts: np.ndarray) -> tuple[int, int]:
    """0-based bins where the cumulative share first reaches 1 % and 99 %."""
    total = counts.sum()
    if total <= 0:
        return 0, len(counts) - 1
    cum = np.cumsum(counts) / total
    return int(np.argmax(cum >= 0.01)), int(np.argmax(cum >= 0.99))


@dataclass(frozen=True)
class SampledIntruder:
    """A model sample that passed the checks, its trajectory, and how many draws it took."""

    seq: Sequence
    track: Track
    draws: int


def passes_limits(model: EncounterModel, seq: Sequence, track: Track) -> bool:
    """The speed and vertical-rate checks (module docstring); not the altitude."""
    b = seq.initial_bins
    speed = np.linalg.norm(track.vel_enu_mps, axis=1)
    v_min, v_max = _limits(model, b["G"], b["A"], b["L"])
    if speed.min() < v_min or speed.max() > v_max:
        return False
    edges = model.edges[model.initial.names.index("v")] * KT_MPS
    v_bins = np.clip(np.searchsorted(edges, [speed.min(), speed.max()], side="right"), 1,
                     len(edges) - 1)  # fmt: skip
    limit = _vrate_limit(model, b["G"], b["A"], b["L"], int(v_bins[0]), int(v_bins[1]))
    return float(np.abs(track.vel_enu_mps[:, 2]).max()) <= limit + 1e-9


def altitude_ok(model: EncounterModel, up_m: np.ndarray) -> bool:
    """Whether heights (m above ground) stay within the model's layers (ft AGL)."""
    edges = model.edges[model.initial.names.index("L")] * FT_M
    return bool(up_m.min() >= edges[0] and up_m.max() <= edges[-1])


def sample_intruder(model: EncounterModel, rng: np.random.Generator, duration_s: int,
                    preset: dict[str, int] | None = None, check_altitude: bool = True,
                    boost: Boost | None = None,
                    max_draws: int = 10_000) -> SampledIntruder:  # fmt: skip
    """Draw samples and fly them until one passes the checks (module docstring); ``preset``
    and ``boost`` as ``sample_sequence``'s."""
    for draw in range(1, max_draws + 1):
        seq = sample_sequence(model, rng, duration_s, preset, boost)
        v = seq.initial_values
        if not v["v"] * KT_MPS > abs(v["hdot"]) * FPM_MPS:
            continue
        track = fly(seq)
        if not passes_limits(model, seq, track):
            continue
        if check_altitude and not altitude_ok(model, track.pos_enu_m[:, 2]):
            continue
        return SampledIntruder(seq, track, draw)
    raise RuntimeError(f"{model.name}: no sample passed the checks in {max_draws} draws")


def recording_doc(track: Track, home_lla: tuple[float, float, float], icao24: str,
                  kind: str, emitter_type: int, callsign: str = "", from_s: float = 0.0,
                  period_s: float = 1.0) -> tuple[dict, dict]:  # fmt: skip
    """A recording (sitl_tests/sim/recording.py's format) of ``track`` from ``from_s`` on, one
    row every ``period_s`` (ENU up taken as metres above home's AMSL altitude), and the traffic
    file's ``replay`` entry that plays it where and when it was: ``(recording, entry)``; the
    entry's ``recording`` path is left for the caller to set."""
    t = np.arange(max(from_s, float(track.t_s[0])), float(track.t_s[-1]) + 1e-9, period_s)
    if len(t) < 2:
        raise ValueError(f"recording: the track has less than two reports after {from_s} s")
    pos = np.column_stack([np.interp(t, track.t_s, track.pos_enu_m[:, i]) for i in range(3)])
    vel = np.column_stack([np.interp(t, track.t_s, track.vel_enu_mps[:, i]) for i in range(3)])
    lat, lon, alt = pymap3d.enu2geodetic(pos[:, 0], pos[:, 1], pos[:, 2], *home_lla)
    gs = np.hypot(vel[:, 0], vel[:, 1])
    trk = np.degrees(np.arctan2(vel[:, 0], vel[:, 1])) % 360.0
    rows = np.column_stack([t - t[0], lat, lon, alt, gs, trk, vel[:, 2]])
    doc = {"icao24": icao24, "callsign": callsign, "kind": kind, "emitter_type": emitter_type,
           "altitude": "geometric", "columns": COLUMNS,
           "rows": [[round(float(x), 7) for x in row] for row in rows]}  # fmt: skip
    entry = {"kind": "replay", "recording": None, "start_enu_m": [float(x) for x in pos[0]],
             "start_s": float(t[0]), "icao": icao24, "emitter_type": emitter_type}  # fmt: skip
    return doc, entry


def write_recording(path: str | Path, doc: dict) -> Path:
    """Write a recording document, gzipped when the name ends in .gz."""
    path = Path(path)
    text = json.dumps(doc, separators=(",", ":"))
    if path.suffix == ".gz":
        path.write_bytes(gzip.compress(text.encode(), mtime=0))
    else:
        path.write_text(text)
    return path
