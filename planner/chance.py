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

The guarantee for a companion that replans (ccrrt's statement; the README's "The guarantee").
A route is a timed path x(t) (planner/timing.py: a speed on each leg, a hover at a vertex),
checked against obstacles N(mu_i(t), Sigma_i(t)) predicted by the tracker from its reports:

1. Committed horizon. For every t in [t0, t0 + T_c], t0 the plan's epoch and T_c what the
   vehicle flies before the next checks can change its route (monitor period, report interval,
   replan latency, braking to a hold), P(|x(t) - X_i(t)| <= r for some i) <= sum_i alpha_i =
   Delta, with the full predicted covariance (Eq. 11 at each instant, not over the whole path:
   the paper's bound is per time step).
2. Beyond T_c the route is checked against Sigma_i frozen at its value at t0 + T_c
   (``ConstantVelocityObstacle.cov_cap_s``). That is a nominal check, not a probability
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

from collections.abc import Sequence

import numpy as np
from scipy.stats import chi2


def chi2_threshold(alpha: float | np.ndarray, dof: int = 2) -> float | np.ndarray:
    """F^-1(1 - alpha, d) (`scipy.stats.chi2`): squared Mahalanobis radius of the risk domain."""
    alpha = np.asarray(alpha, dtype=float)
    if np.any((alpha <= 0.0) | (alpha >= 1.0)):
        raise ValueError(f"alpha must lie in (0, 1), got {alpha}")
    # isf(alpha) == ppf(1 - alpha) without the rounding of 1 - alpha for small alpha.
    k = chi2.isf(alpha, dof)
    return float(k) if k.ndim == 0 else k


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


def mahalanobis_sq(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(x - mu)^T Sigma^-1 (x - mu) for points x (..., 2)."""
    d = np.asarray(x, dtype=float) - mean
    return np.einsum("...i,ij,...j->...", d, np.linalg.inv(cov), d)
