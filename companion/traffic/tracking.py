"""Kalman tracking of one intruder (filterpy), and its prediction as a Gaussian obstacle.

Model: constant velocity with white-noise acceleration, per axis, continuous form discretised
exactly for the actual interval dt (Bar-Shalom, Li, Kirubarajan, *Estimation with Applications to
Tracking and Navigation*, sec. 6.2.2):

    F = [[I, dt I], [0, I]],   Q = [[dt^3/3 Qc, dt^2/2 Qc], [dt^2/2 Qc, dt Qc]],

with Qc = diag(q_h, q_h, q_v) (m^2/s^3), the model ``planner.obstacles.ConstantVelocityObstacle``
predicts with. One ``filterpy.kalman.KalmanFilter`` per intruder holds the state
x = [E, N, U, vE, vN, vU] (ENU metres, m/s); horizontal (E, N, vE, vN) and vertical (U, vU) are
uncoupled blocks of it, and each report updates the components it carries (position, altitude,
velocity, vertical speed). A report older than the track's state is never applied (the caller
counts it as out of order).

Two PSDs: the filter's q (between reports, ~1 s apart) and the prediction's q (``predict``,
``to_obstacle``: the planner's horizon, tens of seconds). A real manoeuvre is correlated over
seconds, not white: its position effect grows like h^4 at short horizons h, the model's like h^3,
so one q cannot be consistent at both ~1 s and ~10 s. Matching each at its own horizon keeps both
the estimate and the prediction consistent (tests/test_tracking.py); with only the filter q given
the prediction uses it too.

The filter's q is sized for reports about 1 s apart. A report 5-20 s after the last (a ground
network, a 0.1 Hz feed) of an aircraft that turned meanwhile lies far outside the filter's
white-noise prior although the gate (the prediction model) takes it: blending the two would
leave the estimate between the straight-line prior and the report, tens of metres from the
report at a claimed sigma of ten (a circling glider reported every 5-10 s: 40-130 m off at
sigma 12-20 m).
So a report whose horizontal innovation is beyond the chi-square ``PRIOR_CHECK_PROB`` point of
the prior scales the prior's horizontal covariance until the innovation is an ordinary one (its
normalised square equal to its degrees of freedom, the chi-square mean: the adaptive
fading-memory filter, Bar-Shalom, Li, Kirubarajan sec. 11.2, the prior admitted too sure) and
then updates: the estimate follows the report, with a covariance that says how far the
aircraft surprised it (``Track.inflations`` counts them).

``F`` and ``Q`` are built here in closed form rather than with ``filterpy.common``'s
``Q_continuous_white_noise`` because the vertical axis has its own q and because the filterpy
helper costs about 10 us per call against about 2 us here (measured, once per update); the test
checks both agree.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter
from numba import njit
from scipy.stats import chi2

from companion.config import Manoeuvre, TrackingConfig
from companion.traffic.kinematics import Fix
from companion.traffic.measurement import Measurement
from companion.traffic.turns import turn_mixture, turn_rate_rps
from planner.obstacles import ConstantVelocityObstacle, MixtureObstacle

# Index sets into the 6-state [E, N, U, vE, vN, vU].
POS = np.array([0, 1, 2])
VEL = np.array([3, 4, 5])
HORIZONTAL = np.array([0, 1, 3, 4])  # [E, N, vE, vN], the planner's state order
_EYE6 = np.eye(6)
FIXES_KEPT = 4  # reports a track keeps for the kinematic checks (companion/traffic/kinematics.py)
VELOCITY_WINDOW = 3  # velocity-consistency tests a track remembers
_VEL_HISTORY_S = 35.0  # velocity estimates kept (recent_accel_mps2, turn_rate)
PRIOR_CHECK_PROB = 0.999  # beyond it a report inflates the prior (module docstring)
_PRIOR_LIMITS = chi2.ppf(PRIOR_CHECK_PROB, np.arange(5))  # by degrees of freedom (2 or 4 used)
_LOG_MAX_INFLATION = math.log(1e6)  # a bound on the scale, should the prior be near-singular


def cv_transition(dt_s: float) -> np.ndarray:
    """The 6x6 constant-velocity transition over ``dt_s`` seconds."""
    f = _EYE6.copy()
    f[0, 3] = f[1, 4] = f[2, 5] = dt_s
    return f


def process_noise_blocks(accel_psd_m2ps3: float, vert_accel_psd_m2ps3: float) -> np.ndarray:
    """(3, 6, 6) A, B, C with Q(dt) = dt^3/3 A + dt^2/2 B + dt C for PSDs (q_h, q_h, q_v)."""
    q = np.diag([accel_psd_m2ps3, accel_psd_m2ps3, vert_accel_psd_m2ps3])
    z = np.zeros((3, 3))
    return np.array(
        [np.block([[q, z], [z, z]]), np.block([[z, q], [q, z]]), np.block([[z, z], [z, q]])]
    )


def cv_process_noise(
    dt_s: float, accel_psd_m2ps3: float, vert_accel_psd_m2ps3: float
) -> np.ndarray:
    """The exact 6x6 process noise of white acceleration with PSDs (q_h, q_h, q_v) over dt_s."""
    return process_noise(dt_s, process_noise_blocks(accel_psd_m2ps3, vert_accel_psd_m2ps3))


@njit(cache=True, nogil=True)
def process_noise(dt_s: float, blocks: np.ndarray) -> np.ndarray:
    """Q(dt) from the ``process_noise_blocks`` of a pair of PSDs (built once per track).

    Compiled: once per report, ~0.5 us against ~3 us for the numpy expression."""
    return (dt_s**3 / 3.0) * blocks[0] + (dt_s**2 / 2.0) * blocks[1] + dt_s * blocks[2]


@njit(cache=True, nogil=True)
def _symmetrize(p: np.ndarray) -> None:
    """p <- (p + p^T) / 2 in place (rounding in the update leaves it slightly asymmetric)."""
    n = p.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            m = 0.5 * (p[i, j] + p[j, i])
            p[i, j] = m
            p[j, i] = m


@njit(cache=True, nogil=True)
def _small_inv(a: np.ndarray) -> np.ndarray:
    """Inverse of the (at most 6x6) innovation covariance, as ``KalmanFilter.inv``.

    filterpy lets a filter choose its inverse; numpy's ``linalg.inv`` spends about 4 us per call
    in Python-level checks around a 1 us LAPACK call, and the update runs for every report
    (bench/track_bench.py), so the same LAPACK routine is called from compiled code (~1.3 us).
    """
    return np.linalg.inv(a)


@njit(cache=True, nogil=True)
def _prior_scale(
    x: np.ndarray,
    p: np.ndarray,
    z: np.ndarray,
    h: np.ndarray,
    r: np.ndarray,
    horizontal: np.ndarray,
    limits: np.ndarray,
    log_max: float,
) -> float:
    """The scale c of the prior's horizontal covariance for ``Track._inflate_prior``: 1 when
    the horizontal innovation's NIS is within ``limits[dof]``, else the c with
    y^T (c H P H^T + R)^-1 y = dof (the NIS falls monotonically in c: bisected on log c, at
    most ``exp(log_max)``). Compiled: it runs for every report; the numpy version added about
    75 us to an update of 40 us, this about 4 us (timeit, 2000 steady 1 Hz updates)."""
    # H selects components (``_measurement_model``): row a measures state col[a].
    rows = np.empty(z.shape[0], dtype=np.int64)
    cols = np.empty(z.shape[0], dtype=np.int64)
    n = 0
    for a in range(z.shape[0]):
        for j in horizontal:
            if h[a, j] != 0.0:
                rows[n], cols[n] = a, j
                n += 1
                break
    y = np.empty(n)
    hph = np.empty((n, n))
    rr = np.empty((n, n))
    for a in range(n):
        y[a] = z[rows[a]] - x[cols[a]]
        for b in range(n):
            hph[a, b] = p[cols[a], cols[b]]
            rr[a, b] = r[rows[a], rows[b]]
    if y @ np.linalg.solve(hph + rr, y) <= limits[n]:
        return 1.0
    dof = float(n)
    lo, hi = 0.0, log_max
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if y @ np.linalg.solve(np.exp(mid) * hph + rr, y) > dof:
            lo = mid
        else:
            hi = mid
    return float(np.exp(hi))


def _mahalanobis2(dx: float, dy: float, cov: np.ndarray) -> float:
    """[dx, dy] cov^-1 [dx, dy]^T for a 2x2 covariance, in closed form (it runs for every
    report); inf for a singular one."""
    det = cov[0, 0] * cov[1, 1] - cov[0, 1] ** 2
    if not det > 0.0:
        return math.inf
    return float((cov[1, 1] * dx * dx - 2 * cov[0, 1] * dx * dy + cov[0, 0] * dy * dy) / det)


def _jitter_cov(x: np.ndarray, p: np.ndarray, time_sigma_s: float) -> np.ndarray:
    """Horizontal position covariance (2, 2) of a report whose time is off by N(0, sigma_t^2):
    sigma_t^2 (v v^T + P_vv) for the track's velocity estimate v (state ``x``, covariance
    ``p``)."""
    v = x[3:5]
    return time_sigma_s**2 * (np.outer(v, v) + p[3:5, 3:5])


def speed_bound_mps(vel_mps: np.ndarray, vel_cov_m2ps2: np.ndarray) -> float:
    """A horizontal speed (m/s) the aircraft is unlikely to be above now: the estimated speed
    plus two sigma along the velocity covariance's major axis. A track with no velocity
    measured yet (40 m/s sigma) is fast by this bound, whatever its estimate. The 2x2 major
    eigenvalue in closed form: it runs for every report of such a track (the gate)."""
    a, b, c = vel_cov_m2ps2[0, 0], vel_cov_m2ps2[0, 1], vel_cov_m2ps2[1, 1]
    major = 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)
    return float(math.hypot(vel_mps[0], vel_mps[1]) + 2.0 * math.sqrt(max(major, 0.0)))


def manoeuvre_sigma_at(
    sigma_mps: float, hover_sigma_mps: float | None, full_speed_mps: float, speed_mps
) -> np.ndarray:
    """The manoeuvre std (m/s) at a speed bound (``config.Manoeuvre``): ``sigma_mps``, or with
    ``hover_sigma_mps`` a linear rise from it at rest to ``sigma_mps`` at ``full_speed_mps``
    and above; ``speed_mps`` a number or an array (the calibration's samples)."""
    speed = np.asarray(speed_mps, dtype=float)
    if hover_sigma_mps is None:
        return np.full_like(speed, sigma_mps)
    return hover_sigma_mps + (sigma_mps - hover_sigma_mps) * np.minimum(speed / full_speed_mps, 1.0)


@dataclass(frozen=True)
class TrackPrediction:
    """A track's predicted state at vehicle time ``t_s`` (ENU metres, m/s)."""

    t_s: float
    pos_enu_m: np.ndarray  # (3,)
    pos_cov_m2: np.ndarray  # (3, 3)
    vel_enu_mps: np.ndarray  # (3,)
    vel_cov_m2ps2: np.ndarray  # (3, 3)
    state: np.ndarray  # (6,) [E, N, U, vE, vN, vU]
    state_cov: np.ndarray  # (6, 6)


class Track:
    """One intruder's filter, started from its first measurement."""

    def __init__(
        self,
        first: Measurement,
        accel_psd_m2ps3: float,
        vert_accel_psd_m2ps3: float,
        init_speed_sigma_mps: float = 40.0,
        init_vspeed_sigma_mps: float = 5.0,
        unknown_alt_sigma_m: float = 10000.0,
        predict_accel_psd_m2ps3: float | None = None,
        manoeuvre: Manoeuvre | None = None,
        track_id: str | None = None,
        fallback: Manoeuvre | None = None,
    ) -> None:
        self.track_id = track_id or first.track_id
        self.source = first.source
        self.callsign = first.callsign
        self.emitter_type = first.emitter_type
        self.accel_psd_m2ps3 = float(accel_psd_m2ps3)
        self.vert_accel_psd_m2ps3 = float(vert_accel_psd_m2ps3)
        self.predict_accel_psd_m2ps3 = float(
            accel_psd_m2ps3 if predict_accel_psd_m2ps3 is None else predict_accel_psd_m2ps3
        )
        self.manoeuvre = manoeuvre or Manoeuvre(0.0, 0.0)
        self.fallback = fallback  # the model of a track faster than its kind flies
        self._q_filter = process_noise_blocks(self.accel_psd_m2ps3, self.vert_accel_psd_m2ps3)
        self._q_predict = process_noise_blocks(
            self.predict_accel_psd_m2ps3, self.vert_accel_psd_m2ps3
        )
        self.t_s = first.t_s
        self.first_t_s = first.t_s  # vehicle time of the report that started the track
        self.n_updates = 1
        self.has_altitude = first.has_altitude
        self.confirmed = False
        self.run_length = 1  # reports in a row, none further than the confirmation gap apart
        self.fixes: deque[Fix] = deque([Fix.of(first)], maxlen=FIXES_KEPT)
        self.velocity_trusted = True
        self.velocity_nis: deque[float] = deque(maxlen=VELOCITY_WINDOW)
        self.interval_s: float | None = None  # typical report interval (EWMA of the gaps), s
        # (t_s, vE, vN) of the estimate after each update over the last _VEL_HISTORY_S.
        self.velocities: deque[tuple[float, float, float]] = deque()
        self._turn_rate: tuple[tuple[int, float] | None, float | None] = (None, None)
        self.init_speed_sigma_mps = float(init_speed_sigma_mps)
        self.inflations = 0  # updates whose prior was inflated (module docstring)

        x = np.zeros(6)
        p = np.zeros((6, 6))
        x[:2] = first.pos_enu_m[:2]
        p[:2, :2] = first.pos_cov_m2[:2, :2]
        if first.has_altitude:
            x[2] = first.pos_enu_m[2]
            p[2, 2] = first.pos_cov_m2[2, 2]
        else:
            p[2, 2] = unknown_alt_sigma_m**2
        if first.has_velocity:
            x[3:5] = first.vel_enu_mps[:2]
            p[3:5, 3:5] = first.vel_cov_m2ps2[:2, :2]
        else:
            p[3, 3] = p[4, 4] = init_speed_sigma_mps**2
        if first.has_vertical_velocity:
            x[5] = first.vel_enu_mps[2]
            p[5, 5] = first.vel_cov_m2ps2[2, 2]
        else:
            p[5, 5] = init_vspeed_sigma_mps**2

        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.x = x
        kf.P = p
        kf.inv = _small_inv
        self.kf = kf
        self._transition = _EYE6.copy()  # F, rewritten in place for each update's dt

    @property
    def state(self) -> np.ndarray:
        """(6,) state [E, N, U, vE, vN, vU] at ``t_s``."""
        return self.kf.x

    @property
    def state_cov(self) -> np.ndarray:
        return self.kf.P

    def update(self, meas: Measurement, fix: Fix | None = None) -> str | None:
        """Apply a newer measurement; returns None, or "out_of_order" (state left unchanged).
        ``fix``: the report as the kinematic checks keep it (default: from ``meas``; the
        manager passes the report as received when it strips a distrusted velocity)."""
        dt = meas.t_s - self.t_s
        if not dt > 0.0:
            return "out_of_order"
        self._filter(meas, dt)
        gap = dt
        self.interval_s = gap if self.interval_s is None else 0.8 * self.interval_s + 0.2 * gap
        self.t_s = meas.t_s
        self.velocities.append((self.t_s, float(self.kf.x[3]), float(self.kf.x[4])))
        while self.velocities[0][0] < self.t_s - _VEL_HISTORY_S:
            self.velocities.popleft()
        self.n_updates += 1
        self.has_altitude = self.has_altitude or meas.has_altitude
        if meas.callsign:
            self.callsign = meas.callsign
        self.fixes.append(fix if fix is not None else Fix.of(meas))
        return None

    def _filter(self, meas: Measurement, dt: float) -> None:
        """Kalman predict over ``dt`` and update with ``meas``; a report time's error
        (``meas.time_sigma_s``) adds sigma_t^2 (v v^T + P_vv) to the position noise: the
        position is where the aircraft was up to sigma_t earlier or later."""
        kf = self.kf
        f = self._transition
        f[0, 3] = f[1, 4] = f[2, 5] = dt
        kf.predict(F=f, Q=process_noise(dt, self._q_filter))
        z, h, r = _measurement_model(meas)
        if meas.time_sigma_s > 0.0:
            r[:2, :2] += _jitter_cov(kf.x, kf.P, meas.time_sigma_s)
        self._inflate_prior(z, h, r)
        kf.update(z, R=r, H=h)
        _symmetrize(kf.P)  # a fresh array from update

    def _inflate_prior(self, z: np.ndarray, h: np.ndarray, r: np.ndarray) -> None:
        """When the report's horizontal innovation (E, N and, when carried, vE, vN) lies beyond
        the chi-square ``PRIOR_CHECK_PROB`` point, scale the prior's horizontal covariance until
        its normalised square is its degrees of freedom (module docstring)."""
        kf = self.kf
        scale = _prior_scale(kf.x, kf.P, z, h, r, HORIZONTAL, _PRIOR_LIMITS, _LOG_MAX_INFLATION)
        if scale > 1.0:
            kf.P[np.ix_(HORIZONTAL, HORIZONTAL)] *= scale
            self.inflations += 1

    def restart_horizontal(self, accel_mps2: float) -> None:
        """Forget the horizontal estimate and make it again from the positions of the last
        reports kept (``fixes``), at the track's time: position from the last, velocity from
        the positions alone (a Kalman pass over them with white acceleration of
        ``accel_mps2``^2 x 1 s as PSD). For a track whose own reports explain a report its
        prediction did not (a stale velocity field, a manoeuvre, jittered times): the
        reported velocities are not used, the vertical state is kept."""
        fixes = list(self.fixes)
        x = np.zeros(4)
        p = np.diag([fixes[0].var_m2, fixes[0].var_m2, self.init_speed_sigma_mps**2,
                     self.init_speed_sigma_mps**2])  # fmt: skip
        x[:2] = fixes[0].en_m
        q = accel_mps2**2
        for prev, fix in zip(fixes[:-1], fixes[1:], strict=True):
            dt = fix.t_s - prev.t_s
            f = np.eye(4)
            f[0, 2] = f[1, 3] = dt
            qd = q * np.block([[dt**3 / 3 * np.eye(2), dt**2 / 2 * np.eye(2)],
                               [dt**2 / 2 * np.eye(2), dt * np.eye(2)]])  # fmt: skip
            x, p = f @ x, f @ p @ f.T + qd
            r = fix.var_m2 * np.eye(2) + fix.time_sigma_s**2 * (np.outer(x[2:], x[2:]) + p[2:, 2:])
            s = p[:2, :2] + r
            gain = p[:, :2] @ np.linalg.inv(s)
            x = x + gain @ (fix.en_m - x[:2])
            p = p - gain @ p[:2, :]
            p = 0.5 * (p + p.T)
        kf = self.kf
        kf.x[HORIZONTAL] = x
        keep = np.array([2, 5])
        vert = kf.P[np.ix_(keep, keep)].copy()
        kf.P = np.zeros((6, 6))
        kf.P[np.ix_(HORIZONTAL, HORIZONTAL)] = p
        kf.P[np.ix_(keep, keep)] = vert

    def note_report(self, gap_s: float, max_gap_s: float) -> None:
        """Count a report that came ``gap_s`` after the previous one toward confirmation: the
        run of reports starts again after a gap longer than ``max_gap_s``."""
        self.run_length = self.run_length + 1 if gap_s <= max_gap_s else 1

    def recent_accel_mps2(self) -> float:
        """How fast the estimated horizontal velocity has been changing (m/s^2): |v(t) - v(t -
        d)| / d for the estimate nearest 10 s before (d within 5-20 s); inf without one (a new
        track is taken to manoeuvre)."""
        t, vx, vy = self.t_s, self.kf.x[3], self.kf.x[4]
        best = None
        for tk, ex, ey in self.velocities:
            d = t - tk
            if 5.0 <= d <= 20.0 and (best is None or abs(d - 10.0) < abs(best[0] - 10.0)):
                best = (d, ex, ey)
        if best is None:
            return math.inf
        d, ex, ey = best
        return math.hypot(vx - ex, vy - ey) / d

    def effective_manoeuvre(self) -> Manoeuvre:
        """The kind's manoeuvre model, or ``fallback`` (the "default" one) when the track is
        known to fly faster than the kind does (``Manoeuvre.max_speed_mps``): the observed
        motion wins over the declared category."""
        m = self.manoeuvre
        if m.max_speed_mps is not None and self.fallback is not None:
            v = self.kf.x[3:5]
            sd = math.sqrt(max(float(np.linalg.eigvalsh(self.kf.P[3:5, 3:5])[-1]), 0.0))
            if math.hypot(v[0], v[1]) - 2.0 * sd > m.max_speed_mps:
                return self.fallback
        return m

    def predict_psd(self) -> float:
        """The white q of predictions made now (m^2/s^3): the kind's, scaled like the speed-
        dependent allowance below its full speed (0 at rest: a hovering or parked target is
        allowed the rest allowance alone, ``Manoeuvre.hover_sigma_mps``)."""
        m = self.effective_manoeuvre()
        if m.hover_sigma_mps is None:
            return self.predict_accel_psd_m2ps3
        speed = speed_bound_mps(self.kf.x[3:5], self.kf.P[3:5, 3:5])
        return self.predict_accel_psd_m2ps3 * min(speed / m.full_speed_mps, 1.0)

    def manoeuvre_sigma(self) -> float:
        """The manoeuvre std (m/s) of predictions made now: the kind's allowance
        (``effective_manoeuvre``) at the track's speed bound (``speed_bound_mps``,
        ``manoeuvre_sigma_at``), the steady one when the track has been flying steadily."""
        m = self.effective_manoeuvre()
        sigma = m.sigma_mps
        if m.steady_sigma_mps is not None and self.recent_accel_mps2() <= m.steady_accel_mps2:
            sigma = m.steady_sigma_mps
        if m.hover_sigma_mps is None:
            return sigma
        speed = speed_bound_mps(self.kf.x[3:5], self.kf.P[3:5, 3:5])
        return float(manoeuvre_sigma_at(sigma, m.hover_sigma_mps, m.full_speed_mps, speed))

    def horizontal_prediction(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal position mean (2,) and covariance (2, 2) at vehicle time ``t_s`` with the
        prediction model planning uses (the white q of predictions and the manoeuvre model, as
        ``to_obstacle``), in closed form: it runs for every report (the gate)."""
        dt = max(t_s - self.t_s, 0.0)
        x, p = self.kf.x, self.kf.P
        q = self.predict_psd() * dt**3 / 3.0
        sigma, tau = self.manoeuvre_sigma(), self.effective_manoeuvre().tau_s
        if sigma > 0.0 and tau > 0.0:
            u = dt / tau
            q += 2.0 * (sigma * tau) ** 2 * (u - 1.0 + math.exp(-u))  # manoeuvre_variance
        s11 = p[0, 0] + 2 * dt * p[0, 3] + dt * dt * p[3, 3] + q
        s22 = p[1, 1] + 2 * dt * p[1, 4] + dt * dt * p[4, 4] + q
        s12 = p[0, 1] + dt * (p[0, 4] + p[1, 3]) + dt * dt * p[3, 4]
        mean = np.array([x[0] + dt * x[3], x[1] + dt * x[4]])
        return mean, np.array([[s11, s12], [s12, s22]])

    def gate_d2(self, meas: Measurement) -> float:
        """Squared Mahalanobis distance of the measurement's horizontal position from the
        track's prediction to its time (``horizontal_prediction``, the model planning uses)
        with the report's covariance added (and its time's error along the velocity). The gate
        asks whether the aircraft could be there, which is what that model is calibrated for
        on real traffic (README)."""
        mean, cov = self.horizontal_prediction(meas.t_s)
        cov = cov + meas.pos_cov_m2[:2, :2]
        if meas.time_sigma_s > 0.0:
            cov = cov + _jitter_cov(self.kf.x, self.kf.P, meas.time_sigma_s)
        return _mahalanobis2(meas.pos_enu_m[0] - mean[0], meas.pos_enu_m[1] - mean[1], cov)

    def predict(self, t_s: float) -> TrackPrediction:
        """Mean and covariance at vehicle time ``t_s`` without changing the track (no
        back-prediction: for t_s before the state time the state itself is returned)."""
        dt = max(t_s - self.t_s, 0.0)
        f = cv_transition(dt)
        x = f @ self.kf.x
        p = f @ self.kf.P @ f.T + process_noise(dt, self._q_predict)
        p = 0.5 * (p + p.T)
        return TrackPrediction(
            t_s=max(t_s, self.t_s),
            pos_enu_m=x[POS],
            pos_cov_m2=p[np.ix_(POS, POS)],
            vel_enu_mps=x[VEL],
            vel_cov_m2ps2=p[np.ix_(VEL, VEL)],
            state=x,
            state_cov=p,
        )

    def turn_rate(self, window_s: float) -> float | None:
        """The turn rate (rad/s, counter-clockwise positive) of the velocity estimates over the
        last ``window_s`` (``turns.turn_rate_rps``), or None where it cannot be measured: too
        few estimates, too slow for a heading, or two in a row more than 135 degrees apart (a
        0.35 rad/s turn reported every 10 s would unwrap as a turn the other way; a right
        angle was too strict for a glider circling at 0.17 rad/s reported every 10 s). Kept
        until the next update: every traffic picture asks it of every track, under the
        manager's lock (about 90 us a track)."""
        key = (self.n_updates, window_s)
        if self._turn_rate[0] != key:
            rate = turn_rate_rps(self.velocities, self.t_s, window_s, 0.75 * math.pi)
            self._turn_rate = (key, rate)
        return self._turn_rate[1]

    def hovering(self, hover_nis: float, max_speed_mps: float) -> bool:
        """True when the estimated horizontal velocity cannot be told from zero (its squared
        Mahalanobis distance from 0 under the velocity covariance is at most ``hover_nis``,
        e.g. the chi-square(2) 99 % point, 9.21; 0: never) and the track is known to be slow
        (``speed_bound_mps`` at most ``max_speed_mps``: a velocity not measured yet is not a
        hover)."""
        v = self.kf.x[3:5]
        p = self.kf.P[3:5, 3:5]
        if not hover_nis > 0.0 or speed_bound_mps(v, p) > max_speed_mps:
            return False
        return _mahalanobis2(v[0], v[1], p) <= hover_nis

    def to_obstacle(
        self,
        plan_t0_s: float,
        radius_m: float = 0.0,
        alpha: float | None = None,
        cov_cap_s: float | None = None,
        hover_nis: float = 0.0,
        hover_speed_mps: float = 0.0,
        mixture: TrackingConfig | None = None,
    ) -> ConstantVelocityObstacle | MixtureObstacle:
        """The planner's moving Gaussian obstacle; planner time 0 is vehicle time ``plan_t0_s``;
        its covariance stops growing at planner time ``cov_cap_s`` (None: never), and so does
        its mean when the track is ``hovering(hover_nis, hover_speed_mps)``. ``mixture``: the
        tracking settings of a straight-and-turning mixture (``turns.turn_mixture``) for a
        track that turns."""
        hover = cov_cap_s is not None and self.hovering(hover_nis, hover_speed_mps)
        stop = cov_cap_s if hover else None
        straight = ConstantVelocityObstacle(
            state=self.kf.x[HORIZONTAL],
            state_cov=self.kf.P[np.ix_(HORIZONTAL, HORIZONTAL)],
            t0_s=self.t_s - plan_t0_s,
            accel_psd=self.predict_psd(),
            radius=radius_m,
            alpha=alpha,
            name=self.track_id,
            manoeuvre_sigma_mps=self.manoeuvre_sigma(),
            manoeuvre_tau_s=self.effective_manoeuvre().tau_s,
            cov_cap_s=cov_cap_s,
            mean_stop_s=stop,
        )
        if mixture is None:
            return straight
        rate = turn_rate_rps(self.velocities, self.t_s, mixture.mixture_window_s)
        m = mixture
        return turn_mixture(
            straight, rate, m.mixture_min_turn_rate_rps, m.mixture_turn_weight,
            m.mixture_turn_sigma_fraction, m.mixture_straight_sigma_fraction,
        )  # fmt: skip


@njit(cache=True, nogil=True)
def _measurement_model_kernel(
    pos: np.ndarray, pos_cov: np.ndarray, vel: np.ndarray, vel_cov: np.ndarray, has_vel: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """z, H, R over the carried components of [E, N, U, vE, vN, vU]: E, N always, U when
    finite, vE, vN with ``has_vel``, vU with it when finite (vel, vel_cov ignored without it)."""
    full = np.empty(6)
    cov = np.zeros((6, 6))
    full[:3] = pos
    cov[:3, :3] = pos_cov
    if has_vel:
        full[3:] = vel
        cov[3:, 3:] = vel_cov
    idx = np.empty(6, dtype=np.int64)
    n = 0
    for i in range(6):
        if i < 2 or (i == 2 and np.isfinite(pos[2])) or (has_vel and np.isfinite(full[i])):
            idx[n] = i
            n += 1
    z = np.empty(n)
    h = np.zeros((n, 6))
    r = np.empty((n, n))
    for a in range(n):
        z[a] = full[idx[a]]
        h[a, idx[a]] = 1.0
        for b in range(n):
            r[a, b] = cov[idx[a], idx[b]]
    return z, h, r


def _measurement_model(meas: Measurement) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """z, H, R for the components the measurement carries.

    Compiled (numba): it runs for every report, and the numpy version cost ~5.6 us per call
    against ~1 us here (bench/track_bench.py); tests/test_tracking.py checks the selection."""
    vel = meas.vel_enu_mps
    if vel is None:
        return _measurement_model_kernel(
            meas.pos_enu_m, meas.pos_cov_m2, meas.pos_enu_m, meas.pos_cov_m2, False
        )
    return _measurement_model_kernel(meas.pos_enu_m, meas.pos_cov_m2, vel, meas.vel_cov_m2ps2, True)


def predict_horizontal_batch(
    states: np.ndarray,
    state_covs: np.ndarray,
    t0_s: np.ndarray,
    accel_psd_m2ps3: np.ndarray,
    times_s: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal position means (K, T, 2) and covariances (K, T, 2, 2) of K tracks at T times.

    ``states`` (K, 4) [E, N, vE, vN] with covariances (K, 4, 4) valid at ``t0_s`` (K,), PSDs (K,).
    The closed form of F P F^T + Q for the position block, vectorised across tracks and times:
    one planning pass asks for every track at every time, and looping over filterpy objects for
    that costs ~100x more (bench/track_bench.py measures both). No back-prediction (dt >= 0).
    """
    dt = np.maximum(np.asarray(times_s, dtype=float)[None, :] - t0_s[:, None], 0.0)  # (K, T)
    means = states[:, None, :2] + dt[..., None] * states[:, None, 2:]
    ppp = state_covs[:, None, :2, :2]
    ppv = state_covs[:, None, :2, 2:]
    pvv = state_covs[:, None, 2:, 2:]
    d = dt[..., None, None]
    q = accel_psd_m2ps3[:, None, None, None]
    covs = ppp + d * (ppv + np.swapaxes(ppv, -1, -2)) + d**2 * pvv + (q * d**3 / 3.0) * np.eye(2)
    return means, covs


def exercise_kernels() -> None:
    """Run every compiled kernel of this module once (see ``planner.warmup``): an update with
    a position-only report and one with velocity, and a prediction."""
    cov = np.eye(3) * 25.0
    first = Measurement("warmup", "adsb", 0.0, np.array([0.0, 0.0, 30.0]), cov)
    track = Track(first, 0.5, 0.1)
    track.update(Measurement("warmup", "adsb", 1.0, np.array([5.0, 0.0, np.nan]), cov))
    vel = np.array([5.0, 0.0, 0.0])
    track.update(Measurement("warmup", "adsb", 2.0, np.array([10.0, 0.0, 30.0]), cov, vel, cov))
    track.predict(10.0)
