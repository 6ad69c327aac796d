"""Chance constraints for Gaussian obstacles (paper section 3).

The risk domain of an obstacle N(mu, Sigma) at risk level alpha is the ellipse
    (x - mu)^T Sigma^-1 (x - mu) <= F^-1(1 - alpha, d)            (Eqs. 8-9)
with F the chi-square CDF with d degrees of freedom (Eq. 6); for d = 2, F^-1(1 - alpha, 2) =
-2 ln(alpha) (Eq. 7). The total risk bound Delta is shared as alpha_i = Delta / B (Eq. 10, the
Bonferroni / Boole bound of Eq. 11) unless an obstacle carries its own alpha, in which case the
bound actually guaranteed is sum(alpha_i).

Why keeping distance r from the risk domain bounds P(collision) by alpha: "collision" with an
obstacle of radius r means |x - X| <= r for the obstacle's true position X ~ N(mu, Sigma). If every
point within r of x lies outside the risk domain D (equivalently dist(x, D) > r), then the event
|x - X| <= r implies X is in the disk B(x, r), which is disjoint from D, so X lies outside D; hence
P(collision) <= P(X not in D) = alpha. The same holds for each point of a path at each time step.

A tighter risk domain with the same per-instant bound (Blackmore and Ono's linear chance
constraints, ``risk_model = "halfplane"``). For any unit vector n, n^T X ~ N(n^T mu, n^T Sigma n),
and |x - X| <= r implies n^T X >= n^T x - r. So if some n has
    n^T (x - mu) - r >= z sqrt(n^T Sigma n),   z = Phi^-1(1 - alpha)            (half-plane)
then P(|x - X| <= r) <= P(n^T X - n^T mu >= z sqrt(n^T Sigma n)) = alpha. The right-hand side
is the support function of the ellipse {(y - mu)^T Sigma^-1 (y - mu) <= z^2} grown by r, and a
point lies outside a convex set exactly when some half-plane separates it: the points that
satisfy the half-plane condition for some n are exactly the points outside that grown ellipse.
So the half-plane model is the same geometry with threshold z^2 = Phi^-1(1 - alpha)^2 instead
of F^-1(1 - alpha, 2) (``HalfPlaneRisk``): a smaller ellipse (radius 1.64 against 2.45 sigma at
alpha = 5 %, 3.09 against 3.72 at 0.1 %), and the same bound alpha per point and instant. What it
gives up: for a STATIC obstacle the chi-square ellipse also bounds the whole path (the path's
r-neighbourhood misses the ellipse, so P(X within r of any point of it) <= alpha); the
half-plane bound holds per point, and a path that bends round an obstacle can meet it with
probability up to exp(-z^2 / 2) over its whole length. The companion's guarantee is per
instant (below), so either model keeps it; ``bench/risk_models.py`` measures both.

Mixture obstacles (``planner.obstacles.MixtureObstacle``): X ~ sum_k w_k N(mu_k(t), Sigma_k(t)).
The event |x - X| <= r has probability sum_k w_k P_k(|x - X_k| <= r), and for each component the
argument above bounds P_k(|x - X_k| <= r) by alpha_k when x keeps r from component k's domain at
level alpha_k (either model). So if the levels satisfy sum_k w_k alpha_k <= alpha_i, keeping r
from every component's domain bounds P(|x - X| <= r) by sum_k w_k alpha_k <= alpha_i: the
obstacle's share of Delta, as for a single Gaussian, so Eq. 11 and the guarantee below are
unchanged. The levels may differ from one instant to the next (the bound is per instant): the
checker (``planner.risk``) chooses them per check step, for every instant of the step.
``mixture_levels`` chooses them so that the domains are small: alpha_k = alpha_i a_k / (w_k
sum_j a_j), with a_k = sqrt(det Sigma_k) the component's spread. For the chi-square ellipse
this is the exact minimiser of the domains' total area sum_k pi k_k a_k under sum_k w_k alpha_k
= alpha_i (Lagrange: k_k = -2 ln alpha_k, so d(area)/d(alpha_k) = -2 pi a_k / alpha_k must be
proportional to w_k); for the half-plane it is a valid allocation, not the exact optimum. A
component of small weight or large spread gets a large level, one of small spread a small
level at little cost in area. A level at or above the model's alpha limit is capped just
below it (capping only lowers the sum) and what it frees is shared among the others again.

The guarantee for a companion that replans (ccrrt's statement; the README's "The guarantee").
A route is a timed path x(t) (planner/timing.py: a speed on each leg, a hover at a vertex),
checked against obstacles N(mu_i(t), Sigma_i(t)) predicted by the tracker from its reports:

1. Committed horizon. For every t in [t0, t0 + T_c], t0 the plan's epoch and T_c what the
   vehicle flies before the next checks can change its route (monitor period, report interval,
   replan latency, braking to a hold), P(|x(t) - X_i(t)| <= r for some i) <= sum_i alpha_i =
   Delta, with the full predicted covariance (Eq. 11 at each instant, not over the whole path:
   the paper's bound is per time step).
2. Beyond T_c the route is checked against Sigma_i frozen at its value at t0 + T_c
   (``ConstantVelocityObstacle.cov_cap_s``), and the mean of an aircraft whose estimated
   velocity cannot be told from zero stays where it is at t0 + T_c (``mean_stop_s``: a hover's
   estimated drift is noise). That is a nominal check, not a probability
   bound: it keeps the route clear of where the traffic is going, and it is re-checked with
   fresh reports (every report and every monitor tick) before any of it enters a committed
   horizon.
3. Contingency. When a re-check fails, the vehicle is sent to hold at a point P ahead whose
   approach and a hover there (the companion's ``loop.hold_check_s``, 30 s) pass the check; a
   replan departs from P. So the committed part
   always ends where a checked contingency exists (or the vehicle stops where it is, or RTLs,
   when even that is unsafe), and the vehicle never flies an unchecked mission.

The bound holds under the predictions' model; how far real traffic follows it is measured
(README: motion models on real ADS-B, NIS per kind up to T_c), and end to end by Monte Carlo
(``bench/campaign.py``: the loss-of-separation rate per instant and per flight with their
intervals). A whole flight spans many plans: its loss rate is not bounded by Delta.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
from scipy.special import ndtr
from scipy.stats import chi2, norm


def chi2_threshold(alpha: float | np.ndarray, dof: int = 2) -> float | np.ndarray:
    """F^-1(1 - alpha, d) (`scipy.stats.chi2`): squared Mahalanobis radius of the risk domain."""
    alpha = np.asarray(alpha, dtype=float)
    if np.any((alpha <= 0.0) | (alpha >= 1.0)):
        raise ValueError(f"alpha must lie in (0, 1), got {alpha}")
    # isf(alpha) == ppf(1 - alpha) without the rounding of 1 - alpha for small alpha.
    k = chi2.isf(alpha, dof)
    return float(k) if k.ndim == 0 else k


class RiskModel(ABC):
    """A risk domain's size as a function of the risk level: the threshold k(alpha) of the
    ellipse (mu, k Sigma) that keeping r away from bounds P(collision) by alpha (module
    docstring), its inverse, and the risk levels the model allows, (0, ``alpha_limit``).

    One instance per model, looked up by name (``risk_model_named``); every threshold, level
    and alpha limit in ccrrt comes from here. Each method takes one alpha or an array of them
    (one per obstacle, or per component of an obstacle)."""

    name: str
    """The key in ``RISK_MODELS`` and in configuration (``planning.risk_model``)."""
    label: str
    """The model's name in messages."""
    alpha_limit: float
    """Every risk level must lie in (0, alpha_limit)."""

    def admits(self, alpha: float | np.ndarray) -> bool:
        """Every alpha lies in (0, alpha_limit)."""
        alpha = np.asarray(alpha, dtype=float)
        return bool(np.all((alpha > 0.0) & (alpha < self.alpha_limit)))

    def threshold(self, alpha: float | np.ndarray) -> float | np.ndarray:
        """k(alpha): the squared Mahalanobis radius of the risk domain at level alpha."""
        alpha = np.asarray(alpha, dtype=float)
        if not self.admits(alpha):
            raise ValueError(
                f"alpha must lie in (0, {self.alpha_limit:g}) for the {self.label} model, "
                f"got {alpha}"
            )
        k = self._threshold(alpha)
        return float(k) if k.ndim == 0 else k

    def level(self, k: float | np.ndarray) -> float | np.ndarray:
        """The inverse of ``threshold``: the alpha whose risk domain has squared radius k (k = 0,
        a domain that is the mean alone, gives ``alpha_limit``)."""
        a = self._level(np.asarray(k, dtype=float))
        return float(a) if a.ndim == 0 else a

    @abstractmethod
    def _threshold(self, alpha: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _level(self, k: np.ndarray) -> np.ndarray: ...


class EllipseRisk(RiskModel):
    """The paper's chi-square ellipse: k = F^-1(1 - alpha, 2) (Eq. 9; ``chi2_threshold``)."""

    name = "ellipse"
    label = "ellipse"
    alpha_limit = 1.0

    def _threshold(self, alpha: np.ndarray) -> np.ndarray:
        return chi2.isf(alpha, 2)

    def _level(self, k: np.ndarray) -> np.ndarray:
        return np.exp(-0.5 * np.maximum(k, 0.0))  # chi2.sf(k, 2), without its overhead


class HalfPlaneRisk(RiskModel):
    """The half-plane (linear chance constraint) domain: k = Phi^-1(1 - alpha)^2 (module
    docstring). Needs alpha < 1/2, so that the half-plane lies beyond the mean."""

    name = "halfplane"
    label = "half-plane"
    alpha_limit = 0.5

    def _threshold(self, alpha: np.ndarray) -> np.ndarray:
        return norm.isf(alpha) ** 2

    def _level(self, k: np.ndarray) -> np.ndarray:
        return ndtr(-np.sqrt(np.maximum(k, 0.0)))  # norm.sf, without its overhead


RISK_MODELS: dict[str, RiskModel] = {m.name: m for m in (EllipseRisk(), HalfPlaneRisk())}


def risk_model_named(name: str) -> RiskModel:
    """The risk model called ``name`` ("ellipse" or "halfplane"); ValueError naming the choices."""
    try:
        return RISK_MODELS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"risk model must be one of {', '.join(RISK_MODELS)}, got {name!r}"
        ) from None


def allocate_risk(delta: float | None, per_obstacle: Sequence[float | None]) -> np.ndarray:
    """Per-obstacle risk levels alpha_i.

    Obstacles with their own alpha keep it; the rest share what Delta leaves equally (Eq. 10 when no
    obstacle has its own alpha: alpha_i = Delta / B). Raises ValueError when Delta is needed but
    missing or when the explicit alphas already exceed it.
    """
    given = [a for a in per_obstacle if a is not None]
    free = sum(1 for a in per_obstacle if a is None)
    if delta is not None and not 0.0 < delta < 1.0:
        raise ValueError(f"delta must lie in (0, 1), got {delta}")
    for i, a in enumerate(per_obstacle):
        if a is not None and not 0.0 < a < 1.0:
            raise ValueError(f"obstacles[{i}].alpha must lie in (0, 1), got {a}")
    if free == 0:
        return np.array(given, dtype=float)
    if delta is None:
        raise ValueError("delta is required when some obstacle has no alpha of its own")
    left = delta - sum(given)
    if left <= 0.0:
        raise ValueError(f"the obstacles' own alphas sum to {sum(given)} >= delta = {delta}")
    share = left / free
    return np.array([share if a is None else a for a in per_obstacle], dtype=float)


def mixture_levels(
    alpha: float | np.ndarray, weights: np.ndarray, spreads: np.ndarray, model: RiskModel
) -> tuple[np.ndarray, np.ndarray]:
    """Per-component levels alpha_k and thresholds k_k of a mixture obstacle at level ``alpha``
    (module docstring): alpha_k = alpha a_k / (w_k sum_j a_j), so sum_k w_k alpha_k = alpha,
    each capped just below the model's alpha limit with what capping frees shared again.

    ``spreads`` (K,) or (K, J): each component's a_k = sqrt(det Sigma_k) (m^2), per check step
    or instant j; each column is allocated on its own, with ``weights`` (K,) or (K, J) (each
    column's sum 1; a zero weight pads a column of fewer components: its level is 0 and
    counts for nothing) and ``alpha`` one level or (J,). Returns (alpha_k, k_k) shaped like
    ``spreads``, k_k = ``model.threshold(alpha_k)`` (0 where the weight is 0). Closed form,
    vectorised over the columns (several obstacles' steps may be allocated in one call), and
    each run of equal columns allocated once."""
    a = np.asarray(spreads, dtype=float)
    flat = a.reshape(a.shape[0], -1)
    given_w = np.asarray(weights, dtype=float).reshape(a.shape[0], -1)
    given_alpha = np.asarray(alpha, dtype=float).reshape(-1)
    if not model.admits(given_alpha):
        raise ValueError(
            f"alpha must lie in (0, {model.alpha_limit:g}) for the {model.label} model, got {alpha}"
        )
    if not np.all(flat > 0.0) or not np.all(np.isfinite(flat)):  # NaN fails the first
        raise ValueError(f"spreads must be finite and > 0, got {spreads!r}")
    if np.any(given_w < 0.0) or np.any(np.abs(given_w.sum(axis=0) - 1.0) > 1e-9):
        raise ValueError(f"weights must be >= 0 and sum to 1 per column, got {weights!r}")
    w = np.broadcast_to(given_w, flat.shape)
    level = np.broadcast_to(given_alpha, (flat.shape[1],))
    # Once per run of equal columns (beyond the covariance cap every step's are the same).
    new = np.ones(flat.shape[1], dtype=bool)
    new[1:] = np.any(flat[:, 1:] != flat[:, :-1], axis=0)
    if given_w.shape[1] > 1:
        new[1:] |= np.any(w[:, 1:] != w[:, :-1], axis=0)
    if given_alpha.size > 1:
        new[1:] |= level[1:] != level[:-1]
    first = np.flatnonzero(new)
    lengths = np.diff(np.append(first, flat.shape[1]))
    levels, ks = _area_levels(level[first], w[:, first], flat[:, first], model)
    return (
        np.repeat(levels, lengths, axis=1).reshape(a.shape),
        np.repeat(ks, lengths, axis=1).reshape(a.shape),
    )


def _area_levels(
    level: np.ndarray, w: np.ndarray, a: np.ndarray, model: RiskModel
) -> tuple[np.ndarray, np.ndarray]:
    """``mixture_levels`` on distinct columns: levels and thresholds (K, J)."""
    cap = model.alpha_limit * (1.0 - 1e-9)
    used = w > 0.0
    capped = np.zeros(a.shape, dtype=bool)
    levels = np.zeros(a.shape)
    # 1 - 1e-12: rounding never takes sum_k w_k alpha_k above alpha.
    target = level * (1.0 - 1e-12)
    for _ in range(a.shape[0]):  # each pass caps at least one more, or settles
        free = used & ~capped
        budget = target - np.sum(np.where(capped, w * cap, 0.0), axis=0)
        total = np.sum(np.where(free, a, 0.0), axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            share = np.where(free, budget * a / (np.where(free, w, 1.0) * total), 0.0)
        levels = np.where(capped, cap, share)
        over = free & (levels >= cap)
        if not over.any():
            break
        capped |= over
    levels = np.where(used, np.minimum(levels, cap), 0.0)
    alone = used & (used.sum(axis=0) == 1)  # one component: its level is the obstacle's
    levels = np.where(alone, level, levels)
    ks = np.zeros(a.shape)
    ks[used] = model.threshold(levels[used])
    return levels, ks


def mahalanobis_sq(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(x - mu)^T Sigma^-1 (x - mu) for points x (..., 2)."""
    d = np.asarray(x, dtype=float) - mean
    return np.einsum("...i,ij,...j->...", d, np.linalg.inv(cov), d)
