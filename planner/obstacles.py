"""Gaussian obstacles: static N(mu, Sigma), moving (constant-velocity) predictions, and mixtures
of moving ones.

Frames and units: positions in a local ENU frame, metres (the paper's scenario uses unitless
"metres" too); time in seconds on the planner's clock, where t = 0 is the moment the plan starts.
Each obstacle may carry a physical radius ``radius`` (metres): the protected zone around it plus
the ownship's own radius, so that "collision" means the ownship comes within ``radius`` of the
obstacle's true position. ``alpha`` is the obstacle's own risk level (paper Eq. 10: alpha_i =
Delta / B when it is left as None). A ``MixtureObstacle`` is a weighted sum of moving Gaussian
predictions (a straight one, a coordinated turn, a hover): its level alpha is shared among its
components by ``planner.chance.mixture_levels``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from planner.chance import RiskModel, mixture_levels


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


MAX_TURN_RATE_RPS = 1.0
"""The largest turn rate a turning component may have (rad/s, 57 deg/s: beyond any aircraft's
coordinated turn); with the check step at most pi s the step bound holds."""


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
    ``turn_rate_rps`` (rad/s, counter-clockwise positive; 0: straight): the mean flies a
    coordinated turn instead, along a circular arc at the estimated speed, with the same
    covariance (a mixture's turning component, ``MixtureObstacle``). Within a check step the
    mean then stays inside the disc on its chord (an arc of at most pi subtends at least a
    right angle), which is what the step bound needs: |turn_rate_rps| dt_s <= pi.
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
    turn_rate_rps: float = 0.0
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
        if not (np.isfinite(self.turn_rate_rps) and abs(self.turn_rate_rps) <= MAX_TURN_RATE_RPS):
            raise ValueError(
                f"obstacle {self.name!r}: turn_rate_rps must be finite and at most "
                f"{MAX_TURN_RATE_RPS} rad/s in size, got {self.turn_rate_rps}"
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
        means = self.mean_positions(t)
        dt = np.maximum(t - self.t0_s, 0.0)
        if self.cov_cap_s is not None:
            dt = np.maximum(np.minimum(t, self.cov_cap_s) - self.t0_s, 0.0)
        # Beyond the cap (or before t0_s) many times share one dt: each distinct dt once (the
        # checker asks for thousands of steps, of which the first T_c / dt_s differ).
        rows = None
        if len(dt) > 64:
            step = np.diff(dt)
            if np.all(step >= 0.0):  # times in order: runs of one dt
                first = np.flatnonzero(np.concatenate([[True], step != 0.0]))
                rows = np.repeat(np.arange(len(first)), np.diff(np.append(first, len(dt))))
                dt = dt[first]
            else:
                dt, rows = np.unique(dt, return_inverse=True)
        ppp, ppv, pvv = self._p
        d = dt[:, None, None]
        noise = self.accel_psd * dt**3 / 3.0
        noise = noise + manoeuvre_variance(dt, self.manoeuvre_sigma_mps, self.manoeuvre_tau_s)
        covs = ppp + d * (ppv + ppv.T) + d**2 * pvv + noise[:, None, None] * np.eye(2)
        covs = 0.5 * (covs + np.transpose(covs, (0, 2, 1)))
        return means, covs if rows is None else covs[rows.reshape(-1)]

    def mean_positions(self, times_s: np.ndarray) -> np.ndarray:
        """Means (T, 2) of position at planner times ``times_s`` (1-D): straight at the
        estimated velocity, or along the arc of ``turn_rate_rps``; stopped at ``mean_stop_s``."""
        if self.turn_rate_rps != 0.0:
            return self.arc_means(times_s, np.array([self.turn_rate_rps]))[0]
        t = times_s if self.mean_stop_s is None else np.minimum(times_s, self.mean_stop_s)
        return self.state[:2] + np.maximum(t - self.t0_s, 0.0)[:, None] * self.state[2:]

    def arc_means(self, times_s: np.ndarray, rates_rps: np.ndarray) -> np.ndarray:
        """Means (R, T, 2) of position at planner times ``times_s`` (T,) were the mean to fly
        each of the turn rates ``rates_rps`` (R,; rad/s, 0 straight) instead of its own."""
        t = times_s if self.mean_stop_s is None else np.minimum(times_s, self.mean_stop_s)
        d = np.maximum(t - self.t0_s, 0.0)[None, :]
        w = np.asarray(rates_rps, float)[:, None]
        turning = w != 0.0
        safe_w = np.where(turning, w, 1.0)
        # The integral of the velocity rotated by w s over s in [0, d] (d itself when w = 0).
        a = np.where(turning, np.sin(safe_w * d) / safe_w, d)
        b = np.where(turning, (1.0 - np.cos(safe_w * d)) / safe_w, 0.0)
        v = self.state[2:]
        return self.state[:2] + np.stack([a * v[0] - b * v[1], b * v[0] + a * v[1]], axis=-1)

    def shifted(self, shift_s: float) -> ConstantVelocityObstacle:
        """The same obstacle on a planner clock that starts ``shift_s`` s later."""
        cap = None if self.cov_cap_s is None else self.cov_cap_s - shift_s
        stop = None if self.mean_stop_s is None else self.mean_stop_s - shift_s
        return replace(self, t0_s=self.t0_s - shift_s, cov_cap_s=cap, mean_stop_s=stop)


@dataclass(frozen=True)
class MixtureObstacle:
    """A moving obstacle whose position is a Gaussian mixture: with probability ``weights[k]``
    it follows the prediction ``components[k]`` (each a ``ConstantVelocityObstacle`` on the
    same planner clock: straight, turning or hovering).

    ``radius`` (m) is the mixture's, and every component's: None takes the components' own,
    which must then agree; a number replaces theirs (so ``dataclasses.replace(mixture,
    radius=r)`` grows them all). ``alpha`` is the mixture's level; the components carry none
    (``planner.chance.mixture_levels`` shares it among them). Weights are positive and sum to 1
    (within 1e-9). The components share ``t0_s``."""

    weights: np.ndarray
    components: tuple[ConstantVelocityObstacle, ...]
    radius: float | None = None
    alpha: float | None = None
    name: str = ""

    def __post_init__(self) -> None:
        who = f"obstacle {self.name!r}"
        comps = tuple(self.components)
        if not comps or not all(isinstance(c, ConstantVelocityObstacle) for c in comps):
            raise ValueError(
                f"{who}: components must be one or more ConstantVelocityObstacle, got "
                f"{[type(c).__name__ for c in comps]}"
            )
        try:
            w = np.asarray(self.weights, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{who}: weights must be numbers, got {self.weights!r}") from None
        if w.shape != (len(comps),) or not np.all(np.isfinite(w)) or np.any(w <= 0.0):
            raise ValueError(
                f"{who}: weights must be {len(comps)} finite positive numbers (one per "
                f"component), got {self.weights!r}"
            )
        if abs(w.sum() - 1.0) > 1e-9:
            raise ValueError(f"{who}: weights must sum to 1, got {w.sum()!r}")
        if len({c.t0_s for c in comps}) > 1:
            raise ValueError(
                f"{who}: components must share t0_s (one estimate's predictions), got "
                f"{[c.t0_s for c in comps]}"
            )
        if any(c.alpha is not None for c in comps):
            raise ValueError(f"{who}: components carry no alpha of their own (the mixture's rules)")
        radius = self.radius
        if radius is None:
            radii = {float(c.radius) for c in comps}
            if len(radii) > 1:
                raise ValueError(f"{who}: components have different radii {sorted(radii)}")
            radius = radii.pop()
        _check_common(self.name, float(radius), self.alpha)
        comps = tuple(c if c.radius == radius else replace(c, radius=float(radius)) for c in comps)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "components", comps)
        object.__setattr__(self, "radius", float(radius))

    @property
    def is_static(self) -> bool:
        return False

    def predict(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The mixture's moment-matched mean (T, 2) and covariance (T, 2, 2) at planner times
        ``times_s``: sum_k w_k m_k and sum_k w_k (Sigma_k + (m_k - m)(m_k - m)^T). For plots and
        distance tests; the risk domains are the components' (``planner.risk``)."""
        parts = [c.predict(times_s) for c in self.components]
        w = self.weights
        mean = sum(wk * m for wk, (m, _) in zip(w, parts, strict=True))
        cov = sum(
            wk * (c + np.einsum("ti,tj->tij", m - mean, m - mean))
            for wk, (m, c) in zip(w, parts, strict=True)
        )
        return mean, cov

    def shifted(self, shift_s: float) -> MixtureObstacle:
        """The same mixture on a planner clock that starts ``shift_s`` s later."""
        return replace(self, components=tuple(c.shifted(shift_s) for c in self.components))


Obstacle = GaussianObstacle | ConstantVelocityObstacle | MixtureObstacle


def risk_domains(
    obs: Obstacle, alpha: float, model: RiskModel, times_s: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The risk domains of ``obs`` at level ``alpha`` at the instants ``times_s``: per domain,
    means (T, 2) and shapes k Sigma (T, 2, 2) (ENU m), each to be kept ``obs.radius`` from.
    One for a Gaussian; one per component for a mixture, its level shared at each instant
    (``planner.chance.mixture_levels``, with the instant's spreads sqrt(det Sigma_k)). For
    start and goal tests and plots; the checker allocates per check step (``planner.risk``)."""
    t = np.atleast_1d(np.asarray(times_s, dtype=float))
    if not isinstance(obs, MixtureObstacle):
        means, covs = obs.predict(t)
        return [(means, model.threshold(alpha) * covs)]
    parts = [c.predict(t) for c in obs.components]
    spreads = np.array([np.sqrt(np.maximum(np.linalg.det(c), 1e-24)) for _, c in parts])
    _, ks = mixture_levels(alpha, obs.weights, spreads, model)
    return [(m, k[:, None, None] * c) for (m, c), k in zip(parts, ks, strict=True)]
