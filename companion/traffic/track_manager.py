"""Track management: creation, update, coasting, deletion, re-acquisition, the track bound, and
the hand-over of tracks to the planner as Gaussian obstacles.

Policies (all from ``TrackingConfig``):

* a report for an unknown id starts a track (a previously deleted id counts as re-acquired and
  starts afresh from the report, never from the old state);
* a report older than its track's state is dropped ("out_of_order");
* a report that would need more than ``max_jump_speed_mps`` from the current estimate (after 3
  sigma of slack) is dropped ("implausible_jump"); after ``max_consecutive_jumps`` of them in a
  row the track restarts from the new report (the old estimate is the likelier culprit);
* a track with no update for ``delete_after_s`` is deleted; until then it coasts, its prediction
  uncertainty growing with the white-noise acceleration model;
* at most ``max_tracks`` tracks: when full, a new intruder replaces the track farthest from the
  ownship (distance at that track's last update) if it is nearer than that one, otherwise its
  report is dropped ("table_full"). A flood of invented addresses thus costs bounded memory and
  cannot push out nearby traffic with far-away fakes;
* altitude set-aside: an intruder whose probability of being inside the ownship's altitude band
  (widened by ``vertical_margin_m`` on both sides) stays below ``set_aside_prob`` at every sampled
  time of the planning horizon is not handed to the planner. The probability is from the track's
  predicted vertical Gaussian; a track that never had an altitude is never set aside.

Thread-safety: every public method takes the manager's lock (the link's receive thread ingests
while the planner or the CLI reads).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import asdict, dataclass

import numpy as np
from scipy.stats import norm

from companion.config import TrackingConfig
from companion.traffic.measurement import Measurement
from companion.traffic.picture import TrafficPicture
from companion.traffic.tracking import HORIZONTAL, Track, predict_horizontal_batch
from planner.obstacles import ConstantVelocityObstacle

_PRUNE_EVERY_S = 0.5
_REMEMBER_DELETED = 4096


@dataclass
class ManagerCounters:
    created: int = 0
    updated: int = 0
    deleted: int = 0
    evicted: int = 0
    reacquired: int = 0
    restarted: int = 0
    resets: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class TrackManager:
    """The table of tracks, keyed by track id ("icao:4840D6", "sysid:7", ...)."""

    def __init__(self, config: TrackingConfig | None = None) -> None:
        self.config = config or TrackingConfig()
        if self.config.max_tracks < 1:
            raise ValueError(f"tracking.max_tracks must be >= 1, got {self.config.max_tracks}")
        self._tracks: dict[str, Track] = {}
        self._range_m: dict[str, float] = {}
        self._deleted: OrderedDict[str, None] = OrderedDict()
        self._ownship_en_m = np.zeros(2)
        self._ownship_up_m: float | None = None
        self._last_prune_s = -np.inf
        self._lock = threading.RLock()
        self.counters = ManagerCounters()

    # ----------------------------------------------------------------- input

    def set_ownship(self, pos_enu_m: np.ndarray) -> None:
        """The ownship's current ENU position (m), for the track bound and the altitude band."""
        with self._lock:
            self._ownship_en_m = np.asarray(pos_enu_m[:2], dtype=float)
            self._ownship_up_m = float(pos_enu_m[2])

    def ingest(self, meas: Measurement) -> str | None:
        """Apply a validated measurement: None if it updated or started a track, else the reason
        it was dropped ("out_of_order", "implausible_jump", "table_full")."""
        with self._lock:
            if meas.t_s - self._last_prune_s >= _PRUNE_EVERY_S:
                self._prune(meas.t_s)
            track = self._tracks.get(meas.track_id)
            if track is None:
                return self._start(meas)
            if meas.t_s <= track.t_s:
                return "out_of_order"
            if track.implied_speed_mps(meas) > self.config.max_jump_speed_mps:
                track.consecutive_jumps += 1
                if track.consecutive_jumps < self.config.max_consecutive_jumps:
                    return "implausible_jump"
                self.counters.restarted += 1
                self._remove(meas.track_id)
                return self._start(meas, count_created=False)
            track.consecutive_jumps = 0
            reason = track.update(meas)
            if reason is None:
                self.counters.updated += 1
                self._range_m[meas.track_id] = self._range_of(meas)
            return reason

    def _range_of(self, meas: Measurement) -> float:
        own = self._ownship_en_m
        return math.hypot(meas.pos_enu_m[0] - own[0], meas.pos_enu_m[1] - own[1])

    def _start(self, meas: Measurement, count_created: bool = True) -> str | None:
        rng = self._range_of(meas)
        if len(self._tracks) >= self.config.max_tracks:
            self._prune(meas.t_s)
        if len(self._tracks) >= self.config.max_tracks:
            farthest = max(self._range_m, key=self._range_m.__getitem__)
            if rng >= self._range_m[farthest]:
                return "table_full"
            self._remove(farthest)
            self.counters.evicted += 1
        cfg = self.config
        q, q_pred = cfg.accel_psd_m2ps3, cfg.predict_accel_psd_m2ps3
        kind = "mavlink" if meas.source == "mavlink" else "default"
        if meas.emitter_type is not None:
            q = cfg.accel_psd_by_emitter.get(str(meas.emitter_type), q)
            q_pred = cfg.predict_accel_psd_by_emitter.get(str(meas.emitter_type), q_pred)
            kind = str(meas.emitter_type) if str(meas.emitter_type) in cfg.manoeuvre else kind
        manoeuvre = cfg.manoeuvre.get(kind, cfg.manoeuvre.get("default"))
        self._tracks[meas.track_id] = Track(
            meas,
            accel_psd_m2ps3=q,
            vert_accel_psd_m2ps3=cfg.vert_accel_psd_m2ps3,
            init_speed_sigma_mps=cfg.init_speed_sigma_mps,
            init_vspeed_sigma_mps=cfg.init_vspeed_sigma_mps,
            unknown_alt_sigma_m=cfg.unknown_alt_sigma_m,
            predict_accel_psd_m2ps3=q_pred,
            manoeuvre_sigma_mps=manoeuvre.sigma_mps if manoeuvre else 0.0,
            manoeuvre_tau_s=manoeuvre.tau_s if manoeuvre else 0.0,
        )
        self._range_m[meas.track_id] = rng
        if count_created:
            self.counters.created += 1
            if meas.track_id in self._deleted:
                del self._deleted[meas.track_id]
                self.counters.reacquired += 1
        return None

    def _remove(self, track_id: str) -> None:
        del self._tracks[track_id]
        del self._range_m[track_id]

    def prune(self, now_s: float) -> list[str]:
        """Delete tracks silent for more than ``delete_after_s`` at vehicle time ``now_s``."""
        with self._lock:
            return self._prune(now_s)

    def _prune(self, now_s: float) -> list[str]:
        self._last_prune_s = now_s
        limit = now_s - self.config.delete_after_s
        gone = [tid for tid, tr in self._tracks.items() if tr.t_s < limit]
        for tid in gone:
            self._remove(tid)
            self._deleted[tid] = None
            if len(self._deleted) > _REMEMBER_DELETED:
                self._deleted.popitem(last=False)
        self.counters.deleted += len(gone)
        return gone

    def reset(self) -> None:
        """Drop every track (the time base changed: their time stamps mean nothing now)."""
        with self._lock:
            self._tracks.clear()
            self._range_m.clear()
            self._last_prune_s = -np.inf
            self.counters.resets += 1

    # ----------------------------------------------------------------- output

    @property
    def lock(self) -> threading.RLock:
        """Hold it to read several tracks consistently while the receive thread updates them."""
        return self._lock

    def __len__(self) -> int:
        return len(self._tracks)

    def get(self, track_id: str) -> Track | None:
        with self._lock:
            return self._tracks.get(track_id)

    def tracks(self) -> list[Track]:
        """The current tracks (a list snapshot; the Track objects are live)."""
        with self._lock:
            return list(self._tracks.values())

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
        self, track: Track, band_up_m: tuple[float, float], times_s: np.ndarray
    ) -> float:
        """Largest probability over ``times_s`` that the track's altitude (ENU up, m) lies in
        ``band_up_m`` widened by ``vertical_margin_m``; 1.0 for a track without altitude."""
        if not track.has_altitude:
            return 1.0
        lo = band_up_m[0] - self.config.vertical_margin_m
        hi = band_up_m[1] + self.config.vertical_margin_m
        dt = np.maximum(np.asarray(times_s, dtype=float) - track.t_s, 0.0)
        u, vu = track.kf.x[2], track.kf.x[5]
        p = track.kf.P
        mean = u + dt * vu
        qv = track.vert_accel_psd_m2ps3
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
    ) -> tuple[list[ConstantVelocityObstacle], list[str]]:
        """Obstacles for a plan starting at vehicle time ``plan_t0_s`` over ``horizon_s``, and
        the ids set aside by the altitude rule. ``band_up_m`` is the ownship's altitude band (ENU
        up, m) over the plan; None uses the ownship's current altitude (no rule if unknown).
        ``cov_cap_s``: planner time after which the covariances stop growing (None: never)."""
        with self._lock:
            if band_up_m is None and self._ownship_up_m is not None:
                band_up_m = (self._ownship_up_m, self._ownship_up_m)
            times = plan_t0_s + np.linspace(0.0, horizon_s, n_times)
            kept: list[ConstantVelocityObstacle] = []
            set_aside: list[str] = []
            for tr in self._tracks.values():
                if (
                    band_up_m is not None
                    and self.band_probability(tr, band_up_m, times) < self.config.set_aside_prob
                ):
                    set_aside.append(tr.track_id)
                else:
                    kept.append(tr.to_obstacle(plan_t0_s, radius_m, alpha, cov_cap_s))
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
            return TrafficPicture(t_s, tuple(obstacles), frozenset(self._tracks), tuple(set_aside))
