"""Gaussian obstacles: static N(mu, Sigma) and moving (constant-velocity) predictions.

Frames and units: positions in a local ENU frame, metres (the paper's scenario uses unitless
"metres" too); time in seconds on the planner's clock, where t = 0 is the moment the plan starts.
Each obstacle may carry a physical radius ``radius`` (metres): the protected zone around it plus
the ownship's own radius, so that "collision" means the ownship comes within ``radius`` of the
obstacle's true position. ``alpha`` is the obstacle's own risk level (paper Eq. 10: alpha_i =
Delta / B when it is left as None).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


def check_covariance(cov: np.ndarray, name: str, what: str = "cov") -> np.ndarray:
    """Return ``cov`` as a float array if it is a finite symmetric positive definite matrix.

    Raises ValueError naming the obstacle (``name``) and the field otherwise.
    """
    cov = np.asarray(cov, dtype=float)
    n = cov.shape[0] if cov.ndim == 2 else -1
    if cov.ndim != 2 or cov.shape != (n, n):
        raise ValueError(
            f"obstacle {name!r}: {what} must be a square matrix, got shape {cov.shape}"
        )
    if not np.all(np.isfinite(cov)):
        raise ValueError(f"obstacle {name!r}: {what} has non-finite entries")
    if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(cov).max()))):
        raise ValueError(f"obstacle {name!r}: {what} is not symmetric: {cov.tolist()}")
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise ValueError(
            f"obstacle {name!r}: {what} is not positive definite: {cov.tolist()}"
        ) from None
    return 0.5 * (cov + cov.T)


def _check_common(name: str, radius: float, alpha: float | None) -> None:
    if not np.isfinite(radius) or radius < 0.0:
        raise ValueError(f"obstacle {name!r}: radius must be finite and >= 0, got {radius}")
    if alpha is not None and not 0.0 < alpha < 1.0:
        raise ValueError(f"obstacle {name!r}: alpha must lie in (0, 1), got {alpha}")


@dataclass(frozen=True)
class GaussianObstacle:
    """A static obstacle whose position is N(mean, cov) in ENU metres (paper Eq. 3, d = 2)."""

    mean: np.ndarray
    cov: np.ndarray
    radius: float = 0.0
    alpha: float | None = None
    name: str = ""

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean, dtype=float)
        if mean.shape != (2,) or not np.all(np.isfinite(mean)):
            raise ValueError(
                f"obstacle {self.name!r}: mean must be 2 finite numbers, got {self.mean}"
            )
        object.__setattr__(self, "mean", mean)
        cov = check_covariance(self.cov, self.name)
        if cov.shape != (2, 2):
            raise ValueError(f"obstacle {self.name!r}: cov must be 2x2, got shape {cov.shape}")
        object.__setattr__(self, "cov", cov)
        _check_common(self.name, float(self.radius), self.alpha)

    @property
    def is_static(self) -> bool:
        return True

    def predict(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Means (T, 2) and covariances (T, 2, 2) at the given times (constant for a static one)."""
        t = np.atleast_1d(np.asarray(times_s, dtype=float))
        return (
            np.broadcast_to(self.mean, (t.size, 2)).copy(),
            np.broadcast_to(self.cov, (t.size, 2, 2)).copy(),
        )


def manoeuvre_variance(dt: np.ndarray, sigma_mps: float, tau_s: float) -> np.ndarray:
    """Position variance (m^2, per axis) after ``dt`` s of a velocity deviation that is an
    Ornstein-Uhlenbeck process of stationary std ``sigma_mps`` and time constant ``tau_s``
    (the integrated OU, or Singer-type velocity, model), starting from 0:
    2 sigma^2 tau^2 (dt/tau - 1 + exp(-dt/tau)). It grows as sigma^2 dt^2 for dt << tau (a
    velocity error) and only as 2 sigma^2 tau dt beyond (a random walk): the speed of an
    aircraft is bounded, so its position uncertainty does not grow as the t^3 of white
    acceleration. Convex and increasing in dt."""
    if sigma_mps <= 0.0 or tau_s <= 0.0:
        return np.zeros_like(dt)
    x = dt / tau_s
    return 2.0 * sigma_mps**2 * tau_s**2 * (x - 1.0 + np.exp(-x))


@dataclass(frozen=True)
class ConstantVelocityObstacle:
    """A moving obstacle predicted from a constant-velocity estimate with process noise.

    ``state`` is [E, N, vE, vN] (m, m/s) with covariance ``state_cov`` (4x4), valid at planner time
    ``t0_s`` (it may be negative: the last measurement came before the plan started). For
    dt = t - t0_s the mean is F x with F = [[I, dt I], [0, I]], and the position covariance is
    the position block of F P F^T plus, per axis:

    * ``accel_psd`` q (m^2/s^3): white-noise acceleration, q dt^3 / 3 (the exact discretisation);
    * ``manoeuvre_sigma_mps`` and ``manoeuvre_tau_s``: a velocity deviation that is an
      Ornstein-Uhlenbeck process (``manoeuvre_variance``), the bounded-speed model.

    ``cov_cap_s`` (planner time, or None): beyond it the covariance stays at its value there
    (the means go on moving). The companion checks routes with the full covariance over the
    horizon it commits to, and caps it there (planner/chance.py states the guarantee).
    ``mean_stop_s`` (planner time, or None; at least ``cov_cap_s``): beyond it the mean stays
    where it is there too, for an aircraft whose estimated velocity cannot be told from zero
    (a hover: its estimated drift is noise, and a mean that drifts with it beyond T_c would
    let routes pass behind an aircraft that is not leaving).
    For times before t0_s the state at t0_s is used (no back-prediction). n^T Sigma(t) n is
    convex in t up to the cap and constant after it, which the step bound of ``planner.risk``
    relies on.
    """

    state: np.ndarray
    state_cov: np.ndarray
    t0_s: float = 0.0
    accel_psd: float = 0.0
    radius: float = 0.0
    alpha: float | None = None
    name: str = ""
    manoeuvre_sigma_mps: float = 0.0
    manoeuvre_tau_s: float = 0.0
    cov_cap_s: float | None = None
    mean_stop_s: float | None = None
    _p: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        state = np.asarray(self.state, dtype=float)
        if state.shape != (4,) or not np.all(np.isfinite(state)):
            raise ValueError(
                f"obstacle {self.name!r}: state must be 4 finite numbers [E, N, vE, vN]"
            )
        object.__setattr__(self, "state", state)
        cov = check_covariance(self.state_cov, self.name, "state_cov")
        if cov.shape != (4, 4):
            raise ValueError(f"obstacle {self.name!r}: state_cov must be 4x4, got {cov.shape}")
        object.__setattr__(self, "state_cov", cov)
        if not np.isfinite(self.t0_s):
            raise ValueError(f"obstacle {self.name!r}: t0_s must be finite")
        if not np.isfinite(self.accel_psd) or self.accel_psd < 0.0:
            raise ValueError(f"obstacle {self.name!r}: accel_psd must be finite and >= 0")
        for label in ("manoeuvre_sigma_mps", "manoeuvre_tau_s"):
            value = getattr(self, label)
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"obstacle {self.name!r}: {label} must be finite and >= 0")
        if self.cov_cap_s is not None and not np.isfinite(self.cov_cap_s):
            raise ValueError(f"obstacle {self.name!r}: cov_cap_s must be finite or None")
        if self.mean_stop_s is not None and not (
            np.isfinite(self.mean_stop_s)
            and self.cov_cap_s is not None
            and self.mean_stop_s >= self.cov_cap_s
        ):
            raise ValueError(
                f"obstacle {self.name!r}: mean_stop_s must be None or finite and at least "
                f"cov_cap_s ({self.cov_cap_s}), got {self.mean_stop_s}"
            )
        _check_common(self.name, float(self.radius), self.alpha)
        # Position/velocity blocks of P, kept as 2x2 arrays for the closed-form prediction.
        object.__setattr__(self, "_p", (cov[:2, :2], cov[:2, 2:], cov[2:, 2:]))

    @property
    def is_static(self) -> bool:
        return False

    def predict(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Means (T, 2) and covariances (T, 2, 2) of position at planner times ``times_s``."""
        t = np.atleast_1d(np.asarray(times_s, dtype=float))
        t_mean = t if self.mean_stop_s is None else np.minimum(t, self.mean_stop_s)
        means = self.state[:2] + np.maximum(t_mean - self.t0_s, 0.0)[:, None] * self.state[2:]
        dt = np.maximum(t - self.t0_s, 0.0)
        if self.cov_cap_s is not None:
            dt = np.maximum(np.minimum(t, self.cov_cap_s) - self.t0_s, 0.0)
        ppp, ppv, pvv = self._p
        d = dt[:, None, None]
        noise = self.accel_psd * dt**3 / 3.0
        noise = noise + manoeuvre_variance(dt, self.manoeuvre_sigma_mps, self.manoeuvre_tau_s)
        covs = ppp + d * (ppv + ppv.T) + d**2 * pvv + noise[:, None, None] * np.eye(2)
        return means, 0.5 * (covs + np.transpose(covs, (0, 2, 1)))

    def shifted(self, shift_s: float) -> ConstantVelocityObstacle:
        """The same obstacle on a planner clock that starts ``shift_s`` s later."""
        cap = None if self.cov_cap_s is None else self.cov_cap_s - shift_s
        stop = None if self.mean_stop_s is None else self.mean_stop_s - shift_s
        return replace(self, t0_s=self.t0_s - shift_s, cov_cap_s=cap, mean_stop_s=stop)


Obstacle = GaussianObstacle | ConstantVelocityObstacle
