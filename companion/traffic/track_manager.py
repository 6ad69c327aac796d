"""Track management: initiation and confirmation, the gate, competing hypotheses, coasting,
deletion, the two bounded pools, and the hand-over of confirmed tracks to the planner.

Policies (all from ``TrackingConfig``):

* **Initiation.** A report for an unknown address starts a *tentative* track. A report updates
  a track when it passes the track's gate, or when the track's own last reports explain it
  (``kinematics.plausible``: reachable at ``plausible_speed_mps``, and within what
  ``plausible_accel_mps2`` can make of the last two): then the track's horizontal estimate is
  made again from its reports' positions (``Track.restart_horizontal``, counted as
  ``restarts``), so a stale velocity field, a manoeuvre or jittered report times never orphan
  an aircraft. A track is *confirmed* by ``confirm_reports`` such reports in a row, none more
  than ``confirm_gap_s`` after the one before, or by ``confirm_reports_corroborated`` when the
  last two carry velocities that agree with their displacement (``kinematics.velocity_nis``);
  a tentative track silent for ``confirm_gap_s`` is deleted. Reports that fit neither the
  track nor its competing hypothesis (below) do not break its run. Only confirmed tracks
  become planning obstacles; tentative ones are shown and counted. The cost, the longest a
  real aircraft reported every 1/f seconds with report times off by up to j stays out of
  planning: (confirm_reports - 1) / f + 2 j (README, "Tracking traffic").
* **Velocity fields that disagree with the positions** are distrusted: when the displacement
  between two reports disagrees with their reported velocities (``velocity_nis`` beyond the
  chi-square(2) ``velocity_check_prob`` point, or the last ``VELOCITY_WINDOW`` of them together
  beyond theirs), the address's velocities stop being applied (position-only updates, velocity
  from the positions) until a full window agrees again (``velocity_distrusted`` counts it).
* **The gate.** A report whose horizontal position lies outside the track's prediction at
  ``gate_prob`` (squared Mahalanobis distance of the innovation, position covariance of the
  prediction plus the report's and its time error's, beyond the chi-square(2) quantile) and
  that the track's own reports do not explain does not update the track ("gate"). It updates a
  competing hypothesis for the address in the same way, else starts one (tentative, from the
  report). A confirmed competing hypothesis is an obstacle of its own, ``<id>#2``: an address
  reported at two places is avoided at both. The hypothesis that goes on being reported
  outlives the other (each is deleted after it is silent for ``delete_after_s``, or
  ``coast_intervals`` of its report intervals when longer: a 0.1 Hz source coasts 40 s; a
  surviving ``#2`` takes the address's place). A ``#2`` whose estimate comes within the gate of
  its address's track is the same aircraft, and is deleted ("merged"). A confirmed track that
  was deleted and reports again within ``reconfirm_s`` from where it could have reached is
  confirmed at once ("reconfirmed"): a dropout never makes an aircraft new again.
* **Bounds.** At most ``max_tracks`` confirmed and ``max_tentative`` tentative tracks, in
  separate pools. A new address with the tentative pool full replaces the tentative track with
  the fewest reports (the oldest among those), so single-shot invented addresses replace one
  another first: a new aircraft is confirmed whatever the flood, if fewer than
  ``max_tentative`` new addresses arrive between its first and second report. A track that
  confirms with the confirmed pool full replaces the confirmed track farthest from the ownship
  if it is nearer, else stays tentative. A tentative track never displaces a confirmed one.
  Memory and time per report are bounded by the pools whatever is sent.
* a report older than its track's state is dropped ("out_of_order"); a deleted address that
  comes back starts afresh ("reacquired"), never from the old state;
* **altitude set-aside**: an intruder whose probability of being inside the ownship's altitude
  band (widened by ``vertical_margin_m``) stays below ``set_aside_prob`` over the planning
  horizon is not handed to the planner; a track that never had an altitude is never set aside.

Thread-safety: every public method takes the manager's lock (the link's receive thread ingests
while the planner or the CLI reads), and readers get copies (``TrackSnapshot``,
``TrafficPicture``), never the live filters.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import asdict, dataclass, replace

import numpy as np
from scipy.stats import chi2, norm

from companion.config import TrackingConfig
from companion.traffic.kinematics import Fix, Limits, plausible, reachable, velocity_nis
from companion.traffic.measurement import Measurement
from companion.traffic.picture import TrafficPicture
from companion.traffic.tracking import (
    HORIZONTAL,
    VELOCITY_WINDOW,
    Track,
    TrackPrediction,
    predict_horizontal_batch,
    speed_bound_mps,
)
from planner.obstacles import ConstantVelocityObstacle, MixtureObstacle

_PRUNE_EVERY_S = 0.5
_REMEMBER_DELETED = 4096
ALT_SUFFIX = "#2"


@dataclass
class ManagerCounters:
    created: int = 0
    confirmed: int = 0
    updated: int = 0
    gated: int = 0
    deleted: int = 0
    unconfirmed: int = 0  # tentative tracks deleted before they were confirmed
    evicted: int = 0
    reacquired: int = 0
    merged: int = 0  # competing hypotheses found to be their address's own aircraft
    resets: int = 0
    restarts: int = 0  # gate failures the track's own reports explained (estimate made again)
    velocity_distrusted: int = 0  # tracks whose velocity field was found to disagree
    reconfirmed: int = 0  # deleted confirmed tracks back within reconfirm_s

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass(frozen=True)
class TrackSnapshot:
    """A copy of one track at its last update (ENU m, m/s, vehicle s)."""

    track_id: str
    source: str
    confirmed: bool
    t_s: float
    state: np.ndarray  # (6,) [E, N, U, vE, vN, vU]
    state_cov: np.ndarray  # (6, 6)
    n_updates: int
    has_altitude: bool
    callsign: str
    emitter_type: int | None
    prediction: TrackPrediction  # at the time the snapshot was asked for
    first_t_s: float = float("nan")  # vehicle time of the report that started the track


class TrackManager:
    """The tracks, keyed by track id ("icao:4840D6", "sysid:7", "icao:4840D6#2", ...)."""

    def __init__(self, config: TrackingConfig | None = None) -> None:
        self.config = config or TrackingConfig()
        if self.config.max_tracks < 1 or self.config.max_tentative < 1:
            raise ValueError("tracking.max_tracks and tracking.max_tentative must be >= 1")
        self._tracks: dict[str, Track] = {}
        self._range_m: dict[str, float] = {}
        self._deleted: OrderedDict[str, None] = OrderedDict()
        self._ownship_en_m = np.zeros(2)
        self._ownship_up_m: float | None = None
        self._ground_points = np.zeros((0, 2))  # where the ownship is low: take-off, landing
        self._ground_radius_m = 0.0
        self._last_prune_s = -np.inf
        self._n_confirmed = 0
        self._n_tentative = 0
        self._singles: OrderedDict[str, None] = OrderedDict()  # tentative, one report, by age
        self._gate_d2 = float(chi2.isf(1.0 - self.config.gate_prob, 2))
        self._limits = Limits(
            self.config.plausible_speed_mps, self.config.plausible_accel_mps2,
            math.sqrt(self._gate_d2),
        )  # fmt: skip
        p_vel = self.config.velocity_check_prob
        self._vel_bad = [float(chi2.isf(1.0 - p_vel, 2 * n)) for n in range(1, VELOCITY_WINDOW + 1)]
        self._vel_good = float(chi2.isf(0.5, 2 * VELOCITY_WINDOW))
        self._corroborated = float(chi2.isf(0.01, 2))
        self._lost: OrderedDict[str, Fix] = OrderedDict()  # deleted confirmed tracks, last fix
        hover = self.config.hover_prob
        self._hover_nis = float(chi2.isf(1.0 - hover, 2)) if hover > 0.0 else 0.0
        self._lock = threading.RLock()
        self.counters = ManagerCounters()

    # ----------------------------------------------------------------- input

    def set_ownship(self, pos_enu_m: np.ndarray) -> None:
        """The ownship's current ENU position (m), for the bounds and the altitude band."""
        with self._lock:
            self._ownship_en_m = np.asarray(pos_enu_m[:2], dtype=float)
            self._ownship_up_m = float(pos_enu_m[2])

    def set_ground_points(self, points_enu_m: np.ndarray, radius_m: float) -> None:
        """Where the ownship flies near the ground (ENU m: its take-off point, the goal): a
        track on the ground (``tracking.ground_types``) within ``radius_m`` of one is an
        obstacle; elsewhere it is set aside (the route is at altitude there)."""
        with self._lock:
            self._ground_points = np.asarray(points_enu_m, float).reshape(-1, 2)[:, :2]
            self._ground_radius_m = float(radius_m)

    def _on_ground_away(self, track: Track) -> bool:
        """A ground vehicle (by its category) far from where the ownship is low."""
        if track.emitter_type not in self.config.ground_types:
            return False
        if not len(self._ground_points):
            return True
        d = np.hypot(*(self._ground_points - track.kf.x[:2]).T)
        return bool(np.min(d) > self._ground_radius_m)

    def ingest(self, meas: Measurement) -> str | None:
        """Apply a validated measurement: None if it updated or started a track, else the reason
        it did not ("out_of_order", "gate", "table_full")."""
        with self._lock:
            if meas.t_s - self._last_prune_s >= _PRUNE_EVERY_S:
                self._prune(meas.t_s)
            main = self._tracks.get(meas.track_id)
            if main is None:
                return self._start(meas.track_id, meas)
            if meas.t_s <= main.t_s:
                return "out_of_order"
            if self._take(main, meas):
                return None
            self.counters.gated += 1
            alt_id = meas.track_id + ALT_SUFFIX
            alt = self._tracks.get(alt_id)
            if alt is None or not meas.t_s > alt.t_s or not self._take(alt, meas):
                if alt is not None:
                    self._remove(alt_id)
                self._start(alt_id, meas)
            return "gate"

    def _take(self, track: Track, meas: Measurement) -> bool:
        """Update ``track`` with ``meas`` if its gate passes or its own last reports explain
        the report (module docstring: its horizontal estimate is then made again); False
        leaves the track as it was."""
        fix = Fix.of(meas)
        nis = velocity_nis(track.fixes[-1], fix, self._limits)
        window = [*track.velocity_nis, nis][-VELOCITY_WINDOW:] if nis is not None else []
        trusted = self._velocity_trust(track.velocity_trusted, window)
        used = meas
        if not trusted and meas.vel_enu_mps is not None:
            used = replace(meas, vel_enu_mps=None, vel_cov_m2ps2=None)
        restart = False
        if track.gate_d2(used) > self._gate_d2:
            speed = speed_bound_mps(track.kf.x[3:5], track.kf.P[3:5, 3:5])
            if not plausible(track.fixes, fix, self._limits, speed):
                return False
            restart = True
        if nis is not None:
            track.velocity_nis.append(nis)
        if track.velocity_trusted and not trusted:
            self.counters.velocity_distrusted += 1
        track.velocity_trusted = trusted
        if restart:
            track.restart_horizontal(self.config.plausible_accel_mps2)
            self.counters.restarts += 1
        self._update(track, used, fix)
        return True

    def _velocity_trust(self, trusted: bool, window: list[float]) -> bool:
        """Whether an address's velocity field is applied after the velocity tests ``window``
        (newest last): distrusted when the newest, or the window together, is beyond its
        ``velocity_check_prob`` point; trusted again only when a full window agrees."""
        if not window:
            return trusted
        if window[-1] > self._vel_bad[0] or sum(window) > self._vel_bad[len(window) - 1]:
            return False
        if trusted:
            return True
        return len(window) == VELOCITY_WINDOW and sum(window) <= self._vel_good

    def _update(self, track: Track, meas: Measurement, fix: Fix) -> None:
        track.note_report(meas.t_s - track.t_s, self.config.confirm_gap_s)
        track.update(meas, fix)
        self.counters.updated += 1
        self._range_m[track.track_id] = self._range_of(meas)
        self._singles.pop(track.track_id, None)
        if not track.confirmed:
            need = self.config.confirm_reports
            if (
                track.velocity_trusted
                and meas.vel_enu_mps is not None
                and track.velocity_nis
                and track.velocity_nis[-1] <= self._corroborated
            ):
                need = min(need, self.config.confirm_reports_corroborated)
            if track.run_length >= need:
                self._confirm(track)

    def _confirm(self, track: Track) -> None:
        if self._n_confirmed >= self.config.max_tracks:
            confirmed = [t for t in self._tracks.values() if t.confirmed]
            farthest = max(confirmed, key=lambda t: self._range_m[t.track_id])
            if self._range_m[track.track_id] >= self._range_m[farthest.track_id]:
                return  # stays tentative: it does not displace a nearer confirmed track
            self._remove(farthest.track_id)
            self.counters.evicted += 1
        track.confirmed = True
        self._n_confirmed += 1
        self._n_tentative -= 1
        self.counters.confirmed += 1

    def _range_of(self, meas: Measurement) -> float:
        own = self._ownship_en_m
        return math.hypot(meas.pos_enu_m[0] - own[0], meas.pos_enu_m[1] - own[1])

    def _start(self, track_id: str, meas: Measurement) -> str | None:
        if self._n_tentative >= self.config.max_tentative:
            if self._singles:  # the tentative tracks with one report, oldest first
                victim = next(iter(self._singles))
            else:  # rare: every tentative track has had two reports or more
                tentative = (t for t in self._tracks.values() if not t.confirmed)
                victim = min(tentative, key=lambda t: (t.n_updates, t.t_s)).track_id
            self._remove(victim)
            self.counters.evicted += 1
        cfg = self.config
        kind = cfg.kind_of(meas.source, meas.emitter_type)
        q = cfg.accel_psd_by_emitter.get(kind, cfg.accel_psd_m2ps3)
        q_pred = cfg.predict_accel_psd_by_emitter.get(kind, cfg.predict_accel_psd_m2ps3)
        manoeuvre = cfg.manoeuvre.get(kind)
        track = Track(
            meas,
            accel_psd_m2ps3=q,
            vert_accel_psd_m2ps3=cfg.vert_accel_psd_m2ps3,
            init_speed_sigma_mps=cfg.init_speed_sigma_mps,
            init_vspeed_sigma_mps=cfg.init_vspeed_sigma_mps,
            unknown_alt_sigma_m=cfg.unknown_alt_sigma_m,
            predict_accel_psd_m2ps3=q_pred,
            manoeuvre=manoeuvre,
            fallback=cfg.manoeuvre.get("default"),
            track_id=track_id,
        )
        self._tracks[track_id] = track
        self._range_m[track_id] = self._range_of(meas)
        self._n_tentative += 1
        self._singles[track_id] = None
        self.counters.created += 1
        if track_id in self._deleted:
            del self._deleted[track_id]
            self.counters.reacquired += 1
        lost = self._lost.pop(track_id, None)
        back = (
            lost is not None
            and meas.t_s - lost.t_s <= cfg.reconfirm_s
            and reachable(lost, track.fixes[-1], self._limits)
        )
        if cfg.confirm_reports <= 1 or back:
            self._confirm(track)
            self.counters.reconfirmed += int(back and track.confirmed)
        return None

    def _remove(self, track_id: str) -> None:
        track = self._tracks.pop(track_id)
        del self._range_m[track_id]
        self._singles.pop(track_id, None)
        if track.confirmed:
            self._n_confirmed -= 1
        else:
            self._n_tentative -= 1

    def prune(self, now_s: float) -> list[str]:
        """Delete tracks silent for more than ``delete_after_s`` at vehicle time ``now_s``, and
        tentative ones not confirmed in time; a surviving ``#2`` takes its address's place."""
        with self._lock:
            return self._prune(now_s)

    def _prune(self, now_s: float) -> list[str]:
        self._last_prune_s = now_s
        cfg = self.config
        gone = []
        for tid, tr in list(self._tracks.items()):
            if tr.confirmed:
                coast = max(cfg.delete_after_s, cfg.coast_intervals * (tr.interval_s or 0.0))
                dead = tr.t_s < now_s - coast
            else:
                dead = tr.t_s < now_s - cfg.confirm_gap_s
                self.counters.unconfirmed += int(dead)
            if dead:
                self._remove(tid)
                gone.append(tid)
                self._deleted[tid] = None
                if len(self._deleted) > _REMEMBER_DELETED:
                    self._deleted.popitem(last=False)
                if tr.confirmed:
                    self._lost[tid] = tr.fixes[-1]
                    if len(self._lost) > _REMEMBER_DELETED:
                        self._lost.popitem(last=False)
        self._merge_shadows(now_s)
        for tid in gone:
            alt_id = tid + ALT_SUFFIX
            if not tid.endswith(ALT_SUFFIX) and alt_id in self._tracks:
                # The competing hypothesis outlived the first: it is the address's track now.
                rng = self._range_m[alt_id]
                alt = self._tracks[alt_id]
                self._remove(alt_id)
                alt.track_id = tid
                self._tracks[tid] = alt
                self._range_m[tid] = rng
                if alt.confirmed:
                    self._n_confirmed += 1
                else:
                    self._n_tentative += 1
        self.counters.deleted += len(gone)
        return gone

    def _merge_shadows(self, now_s: float) -> None:
        """Delete a competing hypothesis that has come back within the gate of its address's
        track (predicted to ``now_s``, both covariances): the same aircraft, not a second one
        (a few delayed reports start such a shadow). Predictions as planning makes them."""
        for alt_id in [tid for tid in self._tracks if tid.endswith(ALT_SUFFIX)]:
            main = self._tracks.get(alt_id[: -len(ALT_SUFFIX)])
            if main is None:
                continue
            mean_a, cov_a = main.horizontal_prediction(now_s)
            mean_b, cov_b = self._tracks[alt_id].horizontal_prediction(now_s)
            err = mean_a - mean_b
            if float(err @ np.linalg.solve(cov_a + cov_b, err)) <= self._gate_d2:
                self._remove(alt_id)
                self.counters.merged += 1

    def reset(self) -> None:
        """Drop every track (the time base changed: their time stamps mean nothing now)."""
        with self._lock:
            self._tracks.clear()
            self._range_m.clear()
            self._singles.clear()
            self._lost.clear()
            self._n_confirmed = self._n_tentative = 0
            self._last_prune_s = -np.inf
            self.counters.resets += 1

    # ----------------------------------------------------------------- output

    @property
    def lock(self) -> threading.RLock:
        """Hold it to read several tracks consistently while the receive thread updates them."""
        return self._lock

    def __len__(self) -> int:
        return len(self._tracks)

    @property
    def n_confirmed(self) -> int:
        return self._n_confirmed

    def get(self, track_id: str) -> TrackSnapshot | None:
        with self._lock:
            track = self._tracks.get(track_id)
            return None if track is None else self._snapshot(track, track.t_s)

    def tracks(self, t_s: float | None = None, confirmed_only: bool = False) -> list[TrackSnapshot]:
        """Copies of the tracks (one consistent set), with predictions at vehicle time ``t_s``
        (each track's own time when None)."""
        with self._lock:
            return [
                self._snapshot(tr, tr.t_s if t_s is None else t_s)
                for tr in self._tracks.values()
                if tr.confirmed or not confirmed_only
            ]

    @staticmethod
    def _snapshot(track: Track, t_s: float) -> TrackSnapshot:
        return TrackSnapshot(
            track.track_id, track.source, track.confirmed, track.t_s, track.kf.x.copy(),
            track.kf.P.copy(), track.n_updates, track.has_altitude, track.callsign,
            track.emitter_type, track.predict(t_s), track.first_t_s,
        )  # fmt: skip

    def predict_horizontal(self, times_s: np.ndarray) -> tuple[list[str], np.ndarray, np.ndarray]:
        """Ids, horizontal means (K, T, 2) and covariances (K, T, 2, 2) of all tracks at vehicle
        times ``times_s`` (vectorised; see ``tracking.predict_horizontal_batch``)."""
        with self._lock:
            tracks = list(self._tracks.values())
            ids = [tr.track_id for tr in tracks]
            sel = np.ix_(HORIZONTAL, HORIZONTAL)
            states = np.array([tr.kf.x[HORIZONTAL] for tr in tracks]).reshape(-1, 4)
            covs = np.array([tr.kf.P[sel] for tr in tracks]).reshape(-1, 4, 4)
            t0 = np.array([tr.t_s for tr in tracks], dtype=float)
            q = np.array([tr.predict_accel_psd_m2ps3 for tr in tracks], dtype=float)
        means, pcovs = predict_horizontal_batch(states, covs, t0, q, np.asarray(times_s, float))
        return ids, means, pcovs

    def band_probability(
        self, track: Track | TrackSnapshot, band_up_m: tuple[float, float], times_s: np.ndarray
    ) -> float:
        """Largest probability over ``times_s`` that the track's altitude (ENU up, m) lies in
        ``band_up_m`` widened by ``vertical_margin_m``; 1.0 for a track without altitude."""
        if not track.has_altitude:
            return 1.0
        lo = band_up_m[0] - self.config.vertical_margin_m
        hi = band_up_m[1] + self.config.vertical_margin_m
        dt = np.maximum(np.asarray(times_s, dtype=float) - track.t_s, 0.0)
        x = track.state
        p = track.state_cov
        mean = x[2] + dt * x[5]
        qv = self.config.vert_accel_psd_m2ps3
        var = p[2, 2] + 2.0 * dt * p[2, 5] + dt**2 * p[5, 5] + qv * dt**3 / 3.0
        sd = np.sqrt(np.maximum(var, 1e-12))
        prob = norm.cdf((hi - mean) / sd) - norm.cdf((lo - mean) / sd)
        return float(np.max(prob))

    def obstacles(
        self,
        plan_t0_s: float,
        horizon_s: float,
        band_up_m: tuple[float, float] | None = None,
        radius_m: float = 0.0,
        alpha: float | None = None,
        n_times: int = 21,
        cov_cap_s: float | None = None,
    ) -> tuple[list[ConstantVelocityObstacle | MixtureObstacle], list[str]]:
        """Obstacles of the confirmed tracks for a plan starting at vehicle time ``plan_t0_s``
        over ``horizon_s``, and the ids set aside by the altitude rule. ``band_up_m`` is the
        ownship's altitude band (ENU up, m) over the plan; None uses the ownship's current
        altitude (no rule if unknown). ``cov_cap_s``: planner time after which the covariances
        stop growing (None: never)."""
        with self._lock:
            if band_up_m is None and self._ownship_up_m is not None:
                band_up_m = (self._ownship_up_m, self._ownship_up_m)
            times = plan_t0_s + np.linspace(0.0, horizon_s, n_times)
            kept: list[ConstantVelocityObstacle | MixtureObstacle] = []
            set_aside: list[str] = []
            for tr in self._tracks.values():
                if not tr.confirmed:
                    continue
                if self._on_ground_away(tr) or (
                    band_up_m is not None
                    and self.band_probability(tr, band_up_m, times) < self.config.set_aside_prob
                ):
                    set_aside.append(tr.track_id)
                else:
                    kept.append(
                        tr.to_obstacle(
                            plan_t0_s,
                            radius_m,
                            alpha,
                            cov_cap_s,
                            self._hover_nis,
                            self.config.hover_speed_mps,
                            self.config if self.config.mixture else None,
                        )
                    )
            return kept, set_aside

    def picture(
        self,
        t_s: float,
        horizon_s: float,
        band_up_m: tuple[float, float] | None = None,
        radius_m: float = 0.0,
        committed_s: float | None = None,
    ) -> TrafficPicture:
        """The traffic picture at vehicle time ``t_s`` (``obstacles`` over ``horizon_s``), taken
        under the lock: copies, one consistent set. ``committed_s``: the covariances stop
        growing that many seconds after ``t_s`` (planner/chance.py)."""
        with self._lock:
            obstacles, set_aside = self.obstacles(
                t_s, horizon_s, band_up_m, radius_m, cov_cap_s=committed_s
            )
            confirmed = frozenset(t for t, tr in self._tracks.items() if tr.confirmed)
            tentative = len(self._tracks) - len(confirmed)
            window = self.config.turn_window_s
            turns = {
                o.name: rate
                for o in obstacles
                if (rate := self._tracks[o.name].turn_rate(window)) is not None
            }
            return TrafficPicture(
                t_s, tuple(obstacles), confirmed, tuple(set_aside), tentative, turns
            )
