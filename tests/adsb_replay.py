"""Replay recorded ADS-B (tests/data/adsb/) through the intake and tracker, and score predictions.

Real recordings have no ground truth, so each prediction is scored against a later report: the
normalized innovation squared NIS = e^T (Sigma_pred + R)^-1 e, with e the horizontal difference
between the report and the prediction made at an earlier report, Sigma_pred the prediction's
position covariance and R the report's (the intake's noise for the emitter). For a consistent
model NIS is chi-square with 2 degrees of freedom: mean 2, 1 % beyond 9.21.

Horizons: "next" (the next report, 1-10 s on), ``h`` seconds (the report nearest to t + h,
within half the recording's median report interval, or 0.6 s), and "tc": the committed horizon
(15 s) after the next report, how far a route checked just before that report is predicted.
The predictions are the planner's: the confirmed track's obstacle from
``TrackManager.obstacles`` (the white-noise q of predictions plus the manoeuvre model),
uncapped. A recording is cut at gaps longer than the
tracker's ``delete_after_s`` (the track would have been deleted), and each piece gets a fresh
tracker and an ENU frame at its first report.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.config import IntakeConfig, TrackingConfig
from companion.mavlink.clock import VehicleClock
from companion.traffic.intake import TrafficIntake
from companion.traffic.track_manager import TrackManager
from companion.traffic.tracking import speed_bound_mps
from planner.obstacles import manoeuvre_variance
from sitl_tests.sim.recording import Recording, load_recording
from sitl_tests.sim.traffic import replay_reports
from tests.traffic_messages import adsb, global_position

DATA = Path(__file__).resolve().parent / "data" / "adsb"
CHI2_2_99 = 9.2103
_NOT_OUTCOMES = ("restart", "velocity_distrusted")  # counted beside the intake's outcomes
SAMPLE_FIELDS = ("dt", "err", "base", "r", "speed", "accel", "ground")
COMMITTED_S = 15.0  # planning.committed_horizon_s


@dataclass
class Samples:
    """Prediction errors at one horizon: what NIS needs for any prediction model.

    ``dt`` (n,) s from the track's state to the report; ``err`` (n, 2) report minus predicted
    mean (ENU m); ``base`` (n, 2, 2) the propagated estimate covariance (F P F^T, no process
    noise); ``r`` (n, 2, 2) the report's covariance; ``speed`` (n,) the track's speed bound
    when it predicted (m/s, ``tracking.speed_bound_mps``); ``accel`` (n,) how fast its
    estimated velocity had been changing: |v(t) - v(t - d)| / d over the last 5-20 s (m/s^2,
    NaN without an estimate that long before); ``ground`` (n,) the aircraft was on the ground
    when it predicted (its recorded altitude 0: ADS-B surface reports), which the airborne
    models are not fitted on."""

    dt: np.ndarray
    err: np.ndarray
    base: np.ndarray
    r: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    ground: np.ndarray

    def nis(
        self,
        accel_psd: float,
        sigma_mps: float,
        tau_s: float,
        hover_sigma_mps: float | None = None,
        full_speed_mps: float = 0.0,
        steady_sigma_mps: float | None = None,
        steady_accel_mps2: float = 0.5,
    ) -> np.ndarray:
        """NIS of each sample for a prediction model (white q and OU manoeuvre, per axis; the
        manoeuvre std depends on the speed with ``hover_sigma_mps`` and on the track's recent
        acceleration with ``steady_sigma_mps``: ``config.Manoeuvre``)."""
        sigma = self.allowance(sigma_mps, hover_sigma_mps, full_speed_mps, steady_sigma_mps,
                               steady_accel_mps2)  # fmt: skip
        unit = manoeuvre_variance(self.dt, 1.0, tau_s)  # zeros for tau_s = 0
        if hover_sigma_mps is not None:  # the white q scales with speed too (Track.predict_psd)
            accel_psd = accel_psd * np.minimum(self.speed / full_speed_mps, 1.0)
        extra = accel_psd * self.dt**3 / 3.0 + sigma**2 * unit
        cov = self.base + self.r + extra[:, None, None] * np.eye(2)
        return np.einsum("ni,ni->n", self.err, np.linalg.solve(cov, self.err[..., None])[..., 0])

    def steady(self, steady_accel_mps2: float) -> np.ndarray:
        """Which samples a track flying steadily made (``Track.recent_accel_mps2``)."""
        return np.nan_to_num(self.accel, nan=np.inf) <= steady_accel_mps2

    def allowance(
        self, sigma_mps: float, hover_sigma_mps: float | None = None, full_speed_mps: float = 0.0,
        steady_sigma_mps: float | None = None, steady_accel_mps2: float = 0.5,
    ) -> np.ndarray:  # fmt: skip
        """The manoeuvre std of each sample's prediction (m/s), as ``Track.manoeuvre_sigma``."""
        sigma = np.full(len(self.dt), float(sigma_mps))
        if steady_sigma_mps is not None:
            sigma[self.steady(steady_accel_mps2)] = steady_sigma_mps
        if hover_sigma_mps is None:
            return sigma
        return hover_sigma_mps + (sigma - hover_sigma_mps) * np.minimum(
            self.speed / full_speed_mps, 1.0
        )

    def subset(self, mask: np.ndarray) -> Samples:
        return Samples(*(getattr(self, f)[mask] for f in SAMPLE_FIELDS))


@dataclass
class Replay:
    """One replay's samples per horizon label, and the intake's outcome counts."""

    samples: dict[str, Samples]
    outcomes: dict[str, int] = field(default_factory=dict)

    @staticmethod
    def merge(replays: list[Replay]) -> Replay:
        out: dict[str, list[Samples]] = defaultdict(list)
        outcomes: dict[str, int] = defaultdict(int)
        for rep in replays:
            for label, smp in rep.samples.items():
                out[label].append(smp)
            for k, v in rep.outcomes.items():
                outcomes[k] += v
        return Replay(
            {label: Samples(*(np.concatenate([getattr(x, f) for x in parts])
                              for f in SAMPLE_FIELDS))
             for label, parts in out.items()},
            dict(outcomes),
        )  # fmt: skip

    def airborne(self) -> Replay:
        """The same replay with only the predictions made in the air (``Samples.ground``)."""
        return Replay({h: s.subset(~s.ground) for h, s in self.samples.items()}, self.outcomes)

    @property
    def reports(self) -> int:
        return sum(v for k, v in self.outcomes.items() if k not in _NOT_OUTCOMES)

    @property
    def gated_fraction(self) -> float:
        """Share of the real reports outside their track's gate: rejected ("gate") or taken
        only because the track's own reports explained them ("restart": the model's
        prediction did not hold them, which is what this figure scores)."""
        n = self.reports
        return (self.outcomes.get("gate", 0) + self.outcomes.get("restart", 0)) / n if n else 0.0

    @property
    def rejected_fraction(self) -> float:
        """Share of the real reports that updated no track of their address ("gate")."""
        n = self.reports
        return self.outcomes.get("gate", 0) / n if n else 0.0


def summary(nis: np.ndarray) -> tuple[int, float, float]:
    """(n, mean NIS, fraction beyond the chi-square(2) 99 % point)."""
    if nis.size == 0:
        return 0, float("nan"), float("nan")
    return nis.size, float(nis.mean()), float(np.mean(nis > CHI2_2_99))


def recordings() -> list[Recording]:
    return [load_recording(p) for p in sorted(DATA.glob("*.json.gz"))]


def replay(
    rec: Recording,
    tracking: TrackingConfig,
    intake: IntakeConfig | None = None,
    horizons_s: tuple[float, ...] = (10.0, 15.0, 30.0),
    emitter: int | None = None,
) -> Replay:
    """Replay one recording (see the module docstring); ``emitter``: report it with this
    emitter type instead of the recording's (0: no category)."""
    tracking = dataclasses.replace(tracking, set_aside_prob=0.0)
    if emitter is not None:
        rec = dataclasses.replace(rec, emitter_type=emitter)
    parts = [
        _replay_segment(seg, tracking, intake or IntakeConfig(), horizons_s)
        for seg in rec.segments(tracking.delete_after_s)
        if len(seg) >= 4
    ]
    return Replay.merge(parts)


def intake_for(
    seg: Recording, tracking: TrackingConfig, intake_cfg: IntakeConfig | None = None
) -> TrafficIntake:
    """An intake and tracker with the ENU frame at the segment's first report, and an ownship
    10 km north of it at its altitude (never an echo)."""
    ref = (float(seg.lat_deg[0]), float(seg.lon_deg[0]), float(_altitudes(seg)[0]))
    cfg = dataclasses.replace(intake_cfg or IntakeConfig(), reference=",".join(map(str, ref)))
    intake = TrafficIntake(cfg, TrackManager(tracking), VehicleClock(), ownship_sysid=1)
    intake.handle(global_position(1, 0, ref[0] + 0.09, ref[1], ref[2]), 0.0)
    return intake


def report(seg: Recording, k: int, east_offset_m: float = 0.0, velocity=None, emitter=None,
           alt_offset_m: float | None = None):  # fmt: skip
    """Report ``k`` as the ADSB_VEHICLE message a receiver gives, optionally moved east, with
    another velocity (``velocity``: (ground speed m/s, track deg, vertical rate m/s), or
    ``()`` for none), emitter type or a pressure altitude ``alt_offset_m`` above the
    recorded one."""
    gs, trk, vr = seg.gs_mps[k], seg.track_deg[k], seg.vrate_mps[k]
    if velocity is not None:
        gs, trk, vr = velocity if velocity else (np.nan, np.nan, np.nan)
    has_vel = np.isfinite(gs) and np.isfinite(trk)
    lat = float(seg.lat_deg[k])
    dlon = np.degrees(east_offset_m / (6_371_000.0 * np.cos(np.radians(lat))))
    baro = alt_offset_m is not None
    return adsb(
        icao=seg.icao,
        lat_deg=lat,
        lon_deg=float(seg.lon_deg[k]) + dlon,
        alt_m=float(_altitudes(seg)[k]) + (alt_offset_m or 0.0),
        heading_deg=float(trk) if has_vel else 0.0,
        speed_mps=min(float(gs), 650.0) if has_vel else 0.0,
        vz_mps=float(np.nan_to_num(vr)),
        flags=0x1FF if has_vel else 0x1FF & ~(0x04 | 0x08 | 0x80),
        tslc=1,
        emitter=seg.emitter_type if emitter is None else emitter,
        altitude_type=0 if baro or not np.isfinite(seg.alt_m).all() else 1,
    )


def degraded_reports(seg: Recording, spec: dict, seed: int = 0) -> list[tuple[float, object]]:
    """The segment's reports degraded as ``spec`` says (the sim's ``replay`` keys,
    sitl_tests/sim/traffic.py ``replay_reports``): (receive time s from the segment's first
    report, ADSB_VEHICLE message) in the order received."""
    vel = seg.vel_enu_mps()
    send, index, rep_vel = replay_reports(seg.t_s, vel, spec, np.random.default_rng(seed), "test")
    out = []
    for t, k, v in zip(send, index, rep_vel, strict=True):
        if np.all(np.isfinite(v[:2])):
            velocity = (float(np.hypot(v[0], v[1])),
                        float(np.degrees(np.arctan2(v[0], v[1])) % 360.0), float(v[2]))  # fmt: skip
        else:
            velocity = ()
        out.append((float(t), report(seg, int(k), velocity=velocity,
                                     emitter=spec.get("emitter_type"),
                                     alt_offset_m=spec.get("barometric_offset_m"))))  # fmt: skip
    return out


def _altitudes(seg: Recording) -> np.ndarray:
    fill = float(np.nanmean(seg.alt_m)) if np.isfinite(seg.alt_m).any() else 0.0
    return np.nan_to_num(seg.alt_m, nan=fill)


def _replay_segment(
    seg: Recording, tracking: TrackingConfig, intake_cfg: IntakeConfig, horizons_s
) -> Replay:
    intake = intake_for(seg, tracking, intake_cfg)
    manager = intake.manager
    track_id = f"icao:{seg.icao:06X}"
    pos = seg.enu_m()
    r = intake.config.noise_for_emitter(seg.emitter_type).pos_sigma_m ** 2 * np.eye(2)
    outcomes: dict[str, int] = defaultdict(int)
    predictions = {}  # report index -> obstacle made just after it (confirmed track only)
    t = seg.t_s + 1.0  # vehicle time of each report (> 0)
    for k in range(len(seg)):
        outcomes[intake.handle(report(seg, k), float(t[k]))] += 1
        obstacles, _ = manager.obstacles(float(t[k]), 0.0, n_times=1)
        for obs in obstacles:
            if obs.name == track_id:
                predictions[k] = obs
    outcomes["restart"] = manager.counters.restarts
    outcomes["velocity_distrusted"] = manager.counters.velocity_distrusted
    interval = float(np.median(np.diff(seg.t_s)))
    tol = max(0.6, 0.5 * interval)
    rows: dict[str, list] = defaultdict(list)
    made = np.array(sorted(predictions))
    for j, obs in predictions.items():
        back = made[(t[made] <= t[j] - 5.0) & (t[made] >= t[j] - 20.0)]
        accel = np.nan
        if back.size:
            i = int(back[np.argmin(np.abs(t[back] - (t[j] - 10.0)))])
            accel = float(np.hypot(*(obs.state[2:] - predictions[i].state[2:]))) / (t[j] - t[i])
        targets = [("next", j + 1)] if j + 1 < len(seg) else []
        if j + 1 < len(seg):
            # The committed horizon after the next report: how far ahead a route checked just
            # before that report is predicted (a 0.1 Hz feed's are 10 s old, plus T_c).
            h = t[j + 1] - t[j] + COMMITTED_S
            k = int(np.argmin(np.abs(t - (t[j] + h))))
            if k > j and abs(t[k] - t[j] - h) <= tol:
                targets.append(("tc", k))
        for h in horizons_s:
            k = int(np.argmin(np.abs(t - (t[j] + h))))
            if k > j and abs(t[k] - t[j] - h) <= tol:
                targets.append((f"{h:g}s", k))
        bare = dataclasses.replace(obs, accel_psd=0.0, manoeuvre_sigma_mps=0.0)
        speed = speed_bound_mps(obs.state[2:], obs.state_cov[2:, 2:])
        for label, k in targets:
            mean, cov = bare.predict(np.array([t[k] - t[j]]))
            rows[label].append((t[k] - t[j] - obs.t0_s, pos[k, :2] - mean[0], cov[0], speed,
                                accel, bool(seg.alt_m[j] <= 0.0)))  # fmt: skip
    samples = {
        label: Samples(
            np.array([x[0] for x in got]),
            np.array([x[1] for x in got]).reshape(-1, 2),
            np.array([x[2] for x in got]).reshape(-1, 2, 2),
            np.broadcast_to(r, (len(got), 2, 2)).copy(),
            np.array([x[3] for x in got]),
            np.array([x[4] for x in got]),
            np.array([x[5] for x in got], dtype=bool),
        )
        for label, got in rows.items()
    }
    return Replay(samples, dict(outcomes))
