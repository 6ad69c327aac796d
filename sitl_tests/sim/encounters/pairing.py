"""Encounters: an intruder from an encounter model placed against the ownship's mission.

The ownship's unequipped flight is an input, ``ownship(t_s) -> (N, 3)`` ENU metres from home
(``StraightMission`` is the campaign's: take off, climb to 30 m, 800 m north at 10 m/s). An
encounter is drawn as MIT LL's em-pairing-uncor-importancesampling pairs two tracks, with the
ownship's mission in place of the second model track. The proposal (``PairingSpec``):

1. the time of closest approach ``t_cpa`` uniform in a window of the mission (default its
   cruise leg);
2. an intruder from the model (track.py's ``sample_intruder``) flying from ``lead_s`` before
   the CPA to ``trail_s`` after, its altitude layer L drawn with probability ``layer_mix`` as
   the ownship's layer (half of those) or a neighbouring one, from the model otherwise;
3. the vertical miss distance (intruder above ownship at ``t_cpa``) from the spec's piecewise
   uniform VMD, given that the nominal can have it with this intruder: its start within its
   layer, its whole flight within the model's 50-5000 ft AGL (an intruder with none of the
   VMDs is drawn again; ``attempts`` counts the draws); the trajectory is moved up or down by
   the constant that gives the VMD;
4. the intruder's course relative to the ownship's at the CPA with density proportional to the
   relative speed there (by rejection, as MIT LL's);
5. |HMD| from the spec's piecewise uniform HMD, either side with probability 1/2; the intruder
   is turned to that course and moved so that at ``t_cpa`` it is |HMD| from the ownship across
   their relative velocity (so ``t_cpa`` is when they are closest, flying straight through it).

The nominal, which weighted estimates stand for, differs in: L from the model; the intruder's
height where the model puts it (uniform within its layer at the start of its window, flights
leaving 50-5000 ft AGL excluded, as the MATLAB's ``track`` excludes them); |HMD| uniform over
[0, the HMD's last edge]; each encounter counted in proportion to the pair's mean relative
speed (MIT LL's weight: faster pairs meet more often). It is restricted to the proposal's VMD
range and HMD range. ``weight`` is the product of ``weights``:

- ``hmd``: (1 / the HMD's last edge) / the proposal's density at |HMD|;
- ``altitude``: (1 / the layer's height) / (the VMD proposal's density given the feasible VMDs),
  the nominal's density of the intruder's start height over the proposal's;
- ``layer``: the model's probability of L given G and A over the proposal's;
- ``rate``: the mean relative speed (m/s) at the CPA over the relative course.

Weights are relative (each set's normalisation drops out): use them in ratios such as a risk
ratio or a weighted proportion, never as probabilities on their own.

The realised CPA (least horizontal distance over the intruder's window from the ownship's
take-off at t = 0 on, the vertical distance then, as getCPAMetrics.m) is measured on the placed
tracks and reported with the target. The intruder manoeuvres and the mission turns, so they can
differ: never a larger HMD (the target distance is reached at ``t_cpa``), a smaller one at
another time when the paths come closer elsewhere (an intruder circling, mostly). The weights
are those of the placement's parameters, so they hold either way; estimates use the realised
values of the flown tracks.

Seeded: ``sample_encounter(encounter_id, model)`` draws from one numpy Generator seeded with the
id and the model's name, so an id gives the same encounter on every call (numpy's PCG64 stream;
floats the same up to the platform's last-digit rounding of sin/cos).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.special import ellipe

from sitl_tests.sim.encounters.model import FT_M, MODELS, EncounterModel, load_model
from sitl_tests.sim.encounters.track import (
    STEP_S,
    Track,
    recording_doc,
    sample_intruder,
)

Ownship = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class StraightMission:
    """Take off at home at t = 0, climb straight up to ``alt_m`` in ``climb_s``, fly
    ``north_m`` north at ``speed_mps``, then hover there (ENU metres from home, seconds)."""

    alt_m: float = 30.0
    north_m: float = 800.0
    speed_mps: float = 10.0
    climb_s: float = 8.0  # bench/campaign.py's measured climb-out to 30 m

    def __post_init__(self) -> None:
        if min(self.alt_m, self.north_m) < 0 or min(self.speed_mps, self.climb_s) <= 0:
            raise ValueError(f"straight mission: bad {self}")

    @property
    def cruise_s(self) -> tuple[float, float]:
        """Start and end of the cruise leg (s)."""
        return self.climb_s, self.climb_s + self.north_m / self.speed_mps

    def __call__(self, t_s: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        up = self.alt_m * np.clip(t / self.climb_s, 0.0, 1.0)
        north = np.clip((t - self.climb_s) * self.speed_mps, 0.0, self.north_m)
        return np.column_stack([np.zeros_like(t), north, up])


@dataclass(frozen=True)
class PiecewiseUniform:
    """A density uniform within each bin: ``edges`` (m, increasing), ``mass`` per bin."""

    edges: tuple[float, ...]
    mass: tuple[float, ...]

    def __post_init__(self) -> None:
        e, m = np.asarray(self.edges, float), np.asarray(self.mass, float)
        if len(e) < 2 or np.any(np.diff(e) <= 0) or len(m) != len(e) - 1 or np.any(m <= 0):
            raise ValueError(f"piecewise uniform: edges {self.edges} must increase and each "
                             f"of their bins have a positive mass, got {self.mass}")  # fmt: skip

    def _masses(self, lo: float, hi: float) -> np.ndarray:
        """Each bin's probability within [lo, hi]."""
        e = np.asarray(self.edges)
        width = np.clip(np.minimum(e[1:], hi) - np.maximum(e[:-1], lo), 0.0, None)
        return np.asarray(self.mass) / sum(self.mass) * width / np.diff(e)

    def probability(self, lo: float = -math.inf, hi: float = math.inf) -> float:
        """P(lo <= x <= hi)."""
        return float(self._masses(lo, hi).sum())

    def sample(self, rng: np.random.Generator, lo: float = -math.inf,
               hi: float = math.inf) -> float:  # fmt: skip
        """A draw, given that it is within [lo, hi] (which must have a positive probability)."""
        m = self._masses(lo, hi)
        b = min(int(np.searchsorted(np.cumsum(m), rng.random() * m.sum(), side="right")),
                len(m) - 1)  # fmt: skip
        a, z = max(self.edges[b], lo), min(self.edges[b + 1], hi)
        return float(a + (z - a) * rng.random())

    def density(self, x: float) -> float:
        b = int(np.searchsorted(self.edges, x, side="right")) - 1
        if not 0 <= b < len(self.mass) and x != self.edges[-1]:
            return 0.0
        b = min(b, len(self.mass) - 1)
        return self.mass[b] / sum(self.mass) / (self.edges[b + 1] - self.edges[b])


@dataclass(frozen=True)
class PairingSpec:
    """The proposal an encounter set is drawn from (module docstring), metres and seconds.

    Default: |HMD| uniform in [0, 2000 ft], VMD uniform in [-250 ft, 250 ft], t_cpa uniform over
    the mission's cruise leg, the intruder from 60 s before the CPA to 30 s after, half of the
    intruders' layers drawn as the ownship's layer or a neighbouring one, half from the model."""

    hmd: PiecewiseUniform = field(default_factory=lambda: PiecewiseUniform((0.0, 2000 * FT_M),
                                                                           (1.0,)))  # fmt: skip
    vmd: PiecewiseUniform = field(default_factory=lambda: PiecewiseUniform(
        (-250 * FT_M, 250 * FT_M), (1.0,)))  # fmt: skip
    t_cpa_s: tuple[float, float] | None = None  # None: the mission's ``cruise_s``
    lead_s: int = 60
    trail_s: int = 30
    layer_mix: float = 0.5
    max_attempts: int = 10_000

    def __post_init__(self) -> None:
        if self.hmd.edges[0] < 0:
            raise ValueError("pairing: |HMD|'s edges must be >= 0")
        if self.lead_s < 1 or self.trail_s < 0:
            raise ValueError("pairing: lead_s must be >= 1 and trail_s >= 0 (whole seconds)")
        if not 0.0 <= self.layer_mix < 1.0:
            raise ValueError("pairing: layer_mix must be in [0, 1)")
        if self.t_cpa_s is not None and not 0.0 <= self.t_cpa_s[0] <= self.t_cpa_s[1]:
            raise ValueError(f"pairing: t_cpa_s {self.t_cpa_s} must be (earliest, latest), "
                             "from the take-off at 0 on")  # fmt: skip


@dataclass(frozen=True)
class Cpa:
    """A closest approach: time (s), horizontal miss distance (m, >= 0), vertical (m, intruder
    above ownship)."""

    t_s: float
    hmd_m: float
    vmd_m: float


@dataclass(frozen=True)
class Encounter:
    """One encounter: the placed intruder (mission seconds, ENU m from home), the model's
    initial sample for the record, the target and realised CPA, the weight."""

    encounter_id: int
    model: str
    kind: str
    emitter_type: int
    intruder: Track
    initial_bins: dict[str, int]  # 1-based: G, A, L, v, vdot, hdot, psidot
    initial_values: dict[str, float]  # L ft AGL, v kt, vdot kt/s, hdot ft/min, psidot deg/s
    target: Cpa
    realised: Cpa
    course_rel_deg: float  # intruder's course minus the ownship's at t_cpa
    weight: float
    weights: dict[str, float]  # hmd, altitude, layer, rate (m/s): weight is their product
    attempts: int  # pairings drawn (the ones before had weight 0)
    draws: int  # model samples drawn (those failing track.py's checks included)

    def recording(self, home_lla: tuple[float, float, float], icao24: str | None = None,
                  period_s: float = 1.0) -> tuple[dict, dict]:  # fmt: skip
        """The intruder as a recording from mission time 0 and its replay entry (track.py's
        ``recording_doc``): ICAO address E0xxxx from the id unless given, callsign ENC<id>."""
        icao = icao24 or f"{0xE00000 + self.encounter_id % 0x100000:06X}"
        return recording_doc(self.intruder, home_lla, icao, self.kind, self.emitter_type,
                             f"ENC{self.encounter_id}"[:8], 0.0, period_s)  # fmt: skip


def mean_relative_speed(s0: float, s1: float, dh0: float, dh1: float) -> float:
    """The relative speed (m/s) of two aircraft of horizontal speeds s0, s1 and vertical rates
    dh0, dh1, averaged over their relative course: (1/2pi) int sqrt(s0^2 + s1^2 - 2 s0 s1
    cos(psi) + (dh1 - dh0)^2) dpsi = (2/pi) sqrt(a + b) E(2b / (a + b)), E the complete elliptic
    integral of the second kind of parameter m (scipy's ellipe; MIT LL's pairing passes the
    modulus sqrt(m) to MATLAB's ellipticE(m), which gives a smaller mean)."""
    a = s0 * s0 + s1 * s1 + (dh1 - dh0) ** 2
    b = 2.0 * s0 * s1
    if a + b <= 0.0:
        return 0.0
    return float(2.0 / math.pi * math.sqrt(a + b) * ellipe(2.0 * b / (a + b)))


def closest_approach(t_s: np.ndarray, intruder_m: np.ndarray, ownship_m: np.ndarray) -> Cpa:
    """The least horizontal distance between two tracks sampled at the same times, each
    straight between samples (exact per segment), and the vertical distance then."""
    rel = intruder_m - ownship_m
    r0, dr = rel[:-1, :2], np.diff(rel[:, :2], axis=0)
    dd = np.einsum("ij,ij->i", dr, dr)
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = np.where(dd > 0, np.clip(-np.einsum("ij,ij->i", r0, dr) / dd, 0.0, 1.0), 0.0)
    d2 = np.einsum("ij,ij->i", r0 + tau[:, None] * dr, r0 + tau[:, None] * dr)
    k = int(np.argmin(d2))
    return Cpa(float(t_s[k] + tau[k] * (t_s[k + 1] - t_s[k])), float(math.sqrt(d2[k])),
               float(rel[k, 2] + tau[k] * (rel[k + 1, 2] - rel[k, 2])))  # fmt: skip


def _velocity(ownship: Ownship, t_s: float, h: float = 0.05) -> np.ndarray:
    return (ownship(np.array([t_s + h]))[0] - ownship(np.array([t_s - h]))[0]) / (2 * h)


def _relative_course(rng: np.random.Generator, s0: float, s1: float, ddh: float) -> float:
    """A relative course (rad) with density proportional to the relative speed."""
    top = math.sqrt((s0 + s1) ** 2 + ddh * ddh)
    while True:
        psi = (rng.random() - 0.5) * 2.0 * math.pi
        vrel = math.sqrt(s0 * s0 + s1 * s1 - 2 * s0 * s1 * math.cos(psi) + ddh * ddh)
        if top == 0.0 or rng.random() * top <= vrel:
            return psi


def _near_layers(edges_m: np.ndarray, up_m: float) -> dict[int, float]:
    """The layer of height ``up_m`` (1-based) with share 1/2, its neighbours the other half."""
    n = len(edges_m) - 1
    own = int(np.clip(np.searchsorted(edges_m, up_m, side="right"), 1, n))
    near = [b for b in (own - 1, own + 1) if 1 <= b <= n]
    return {own: 0.5, **{b: 0.5 / len(near) for b in near}} if near else {own: 1.0}


def pair(model: EncounterModel, rng: np.random.Generator, ownship: Ownship,
         spec: PairingSpec, t_cpa_s: tuple[float, float], encounter_id: int = 0,
         preset: dict[str, int] | None = None) -> Encounter:  # fmt: skip
    """Draw one encounter (module docstring) of an intruder from ``model`` with ``ownship``."""
    layer_edges = model.edges[model.initial.names.index("L")] * FT_M
    lead_i = round(spec.lead_s / STEP_S)
    draws = 0
    for attempt in range(1, spec.max_attempts + 1):
        t_cpa = float(rng.uniform(*t_cpa_s))
        own = ownship(np.array([t_cpa]))[0]
        own_vel = _velocity(ownship, t_cpa)
        boost = {"L": (_near_layers(layer_edges, own[2]), spec.layer_mix)}
        intruder = sample_intruder(model, rng, spec.lead_s + spec.trail_s, preset,
                                   check_altitude=False, boost=boost)  # fmt: skip
        draws += intruder.draws
        tr = intruder.track
        # Its heights level with the ownship at t_cpa, and the VMDs the nominal can add to
        # them: the start within the intruder's layer, the flight within the model's heights.
        up = tr.pos_enu_m[:, 2] - tr.pos_enu_m[lead_i, 2] + own[2]
        layer = intruder.seq.initial_bins["L"]
        lo, hi = layer_edges[layer - 1], layer_edges[layer]
        vmd_lo = max(lo - up[0], layer_edges[0] - up.min())
        vmd_hi = min(hi - up[0], layer_edges[-1] - up.max())
        feasible = spec.vmd.probability(vmd_lo, vmd_hi) if vmd_lo < vmd_hi else 0.0
        if feasible <= 0.0:
            continue  # weight 0 for any VMD of the proposal
        vmd = spec.vmd.sample(rng, vmd_lo, vmd_hi)
        vel_c = tr.vel_enu_mps[lead_i]
        s0, s1 = float(np.hypot(own_vel[0], own_vel[1])), float(np.hypot(vel_c[0], vel_c[1]))
        rel_course = _relative_course(rng, s0, s1, float(vel_c[2] - own_vel[2]))
        side = 1.0 if rng.random() < 0.5 else -1.0
        hmd = spec.hmd.sample(rng)

        own_course = math.atan2(own_vel[0], own_vel[1]) if s0 > 0 else 0.0
        turn = own_course + rel_course - math.atan2(vel_c[0], vel_c[1])
        c, s = math.cos(turn), math.sin(turn)
        rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # course turned by `turn`
        pos = (tr.pos_enu_m - tr.pos_enu_m[lead_i]) @ rot.T
        vel = tr.vel_enu_mps @ rot.T
        v_rel = vel[lead_i, :2] - own_vel[:2]
        n = np.hypot(*v_rel)
        normal = np.array([v_rel[1], -v_rel[0]]) / n if n > 1e-9 else np.array([1.0, 0.0])
        pos[:, :2] += own[:2] + side * hmd * normal
        pos[:, 2] = up + vmd
        weights = {
            "hmd": (1.0 / spec.hmd.edges[-1]) / spec.hmd.density(hmd),
            "altitude": feasible / (hi - lo) / spec.vmd.density(vmd),
            "layer": intruder.seq.weight,
            "rate": mean_relative_speed(s0, s1, float(own_vel[2]), float(vel_c[2])),
        }
        placed = Track(tr.t_s + t_cpa - spec.lead_s, pos, vel)
        flown = placed.since(0.0)  # the ownship flies from t = 0
        info = MODELS.get(model.name)
        return Encounter(
            encounter_id, model.name, info.kind if info else "unknown",
            info.emitter_type if info else 0, placed, intruder.seq.initial_bins,
            intruder.seq.initial_values, Cpa(t_cpa, hmd, vmd),
            closest_approach(flown.t_s, flown.pos_enu_m, ownship(flown.t_s)),
            math.degrees(rel_course),
            float(np.prod(list(weights.values()))), weights, attempts=attempt, draws=draws,
        )  # fmt: skip
    raise RuntimeError(f"{model.name}: no encounter in {spec.max_attempts} attempts: the VMD "
                       "or the window puts every intruder where the model has none")  # fmt: skip


def encounter_rng(encounter_id: int, model: str) -> np.random.Generator:
    """The Generator of encounter ``encounter_id`` with ``model`` (the same on every machine)."""
    if encounter_id < 0:
        raise ValueError(f"encounter id must be >= 0, got {encounter_id}")
    return np.random.Generator(np.random.PCG64(
        np.random.SeedSequence([encounter_id, zlib.crc32(model.encode())])))  # fmt: skip


def sample_encounter(encounter_id: int, model: str = "rotorcraft",
                     ownship: Ownship | None = None, spec: PairingSpec | None = None,
                     preset: dict[str, int] | None = None) -> Encounter:  # fmt: skip
    """Encounter ``encounter_id`` of a shipped ``model`` (model.py's ``MODELS``) with
    ``ownship`` (default ``StraightMission()``) under ``spec`` (default ``PairingSpec()``);
    ``preset`` fixes initial variables (``{"G": 1, "A": 4}``: mainland US, class E/G)."""
    ownship = ownship or StraightMission()
    spec = spec or PairingSpec()
    window = spec.t_cpa_s or getattr(ownship, "cruise_s", None)
    if window is None:
        raise ValueError("sample_encounter: give spec.t_cpa_s for an ownship without cruise_s")
    return pair(load_model(model), encounter_rng(encounter_id, model), ownship, spec, window,
                encounter_id, preset)  # fmt: skip
