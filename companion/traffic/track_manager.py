"""Track management: initiation and confirmation, the gate, competing hypotheses, coasting,
deletion, the two bounded pools, and the hand-over of confirmed tracks to the planner.

Policies (all from ``TrackingConfig``):

* **Initiation (N in a row).** A report for an unknown address starts a *tentative* track. It
  is *confirmed* by ``confirm_reports`` reports in a row that pass its gate, none more than
  ``confirm_gap_s`` after the one before; a tentative track silent for longer is deleted. Only
  confirmed tracks become planning obstacles; tentative ones are shown and counted. The cost: a
  real new aircraft steers planning (confirm_reports - 1) report intervals after its first
  report (2 s at 1 Hz, 10 s for a source that reports every 5 s).
* **The gate.** A report whose horizontal position lies outside the track's prediction at
  ``gate_prob`` (squared Mahalanobis distance of the innovation, position covariance of the
  prediction plus the report's, beyond the chi-square(2) quantile) does not update the track
  ("gate"). It updates a competing hypothesis for the address if it passes that one's gate,
  else starts one (tentative, from the report). A confirmed competing hypothesis is an obstacle
  of its own, ``<id>#2``: an address reported at two places is avoided at both. The hypothesis
  that goes on being reported outlives the other (each is deleted after ``delete_after_s``
  silent; a surviving ``#2`` takes the address's place). A ``#2`` whose estimate comes within
  the gate of its address's track is the same aircraft, and is deleted ("merged").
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
from dataclasses import asdict, dataclass

import numpy as np
from scipy.stats import chi2, norm

from companion.config import TrackingConfig
from companion.traffic.measurement import Measurement
from companion.traffic.picture import TrafficPicture
from companion.traffic.tracking import (
    HORIZONTAL,
    Track,
    TrackPrediction,
    predict_horizontal_batch,
)
from planner.obstacles import ConstantVelocityObstacle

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
        self._last_prune_s = -np.inf
        self._n_confirmed = 0
        self._n_tentative = 0
        self._singles: OrderedDict[str, None] = OrderedDict()  # tentative, one report, by age
        self._gate_d2 = float(chi2.isf(1.0 - self.config.gate_prob, 2))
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
            if main.gate_d2(meas) <= self._gate_d2:
                self._update(main, meas)
                return None
            self.counters.gated += 1
            alt_id = meas.track_id + ALT_SUFFIX
            alt = self._tracks.get(alt_id)
            if alt is not None and meas.t_s > alt.t_s and alt.gate_d2(meas) <= self._gate_d2:
                self._update(alt, meas)
            else:
                if alt is not None:
                    self._remove(alt_id)
                self._start(alt_id, meas)
            return "gate"

    def _update(self, track: Track, meas: Measurement) -> None:
        track.note_report(meas.t_s - track.t_s, self.config.confirm_gap_s)
        track.update(meas)
        self.counters.updated += 1
        self._range_m[track.track_id] = self._range_of(meas)
        self._singles.pop(track.track_id, None)
        if not track.confirmed:
            if track.run_length >= self.config.confirm_reports:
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
            manoeuvre_sigma_mps=manoeuvre.sigma_mps if manoeuvre else 0.0,
            manoeuvre_tau_s=manoeuvre.tau_s if manoeuvre else 0.0,
            manoeuvre_hover_sigma_mps=manoeuvre.hover_sigma_mps if manoeuvre else None,
            manoeuvre_full_speed_mps=manoeuvre.full_speed_mps if manoeuvre else 0.0,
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
        if cfg.confirm_reports <= 1:
            self._confirm(track)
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
                dead = tr.t_s < now_s - cfg.delete_after_s
            else:
                dead = tr.t_s < now_s - cfg.confirm_gap_s
                self.counters.unconfirmed += int(dead)
            if dead:
                self._remove(tid)
                gone.append(tid)
                self._deleted[tid] = None
                if len(self._deleted) > _REMEMBER_DELETED:
                    self._deleted.popitem(last=False)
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
            track.emitter_type, track.predict(t_s),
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
    ) -> tuple[list[ConstantVelocityObstacle], list[str]]:
        """Obstacles of the confirmed tracks for a plan starting at vehicle time ``plan_t0_s``
        over ``horizon_s``, and the ids set aside by the altitude rule. ``band_up_m`` is the
        ownship's altitude band (ENU up, m) over the plan; None uses the ownship's current
        altitude (no rule if unknown). ``cov_cap_s``: planner time after which the covariances
        stop growing (None: never)."""
        with self._lock:
            if band_up_m is None and self._ownship_up_m is not None:
                band_up_m = (self._ownship_up_m, self._ownship_up_m)
            times = plan_t0_s + np.linspace(0.0, horizon_s, n_times)
            kept: list[ConstantVelocityObstacle] = []
            set_aside: list[str] = []
            for tr in self._tracks.values():
                if not tr.confirmed:
                    continue
                if (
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
            return TrafficPicture(t_s, tuple(obstacles), confirmed, tuple(set_aside), tentative)
