"""Sharing Delta between the obstacles: iterative risk allocation (Ono and Williams, 2008).

Eq. 10 shares the bound uniformly, alpha_i = Delta / B, although a route that passes far from an
obstacle uses almost none of its share while the one it squeezes past needs more. Iterative risk
allocation (IRA) moves the unused risk to where it is used:

1. plan with the current alpha_i (a ``solve`` callback: the exact optimum, CC-RRT*, ...);
2. measure the risk the path actually takes from each obstacle, ``used_risk``: the alpha_i* whose
   grown risk domain the path just touches (bisection on the domain's size with the exact
   segment test of ``planner.geometry``, so alpha_i* <= alpha_i for a path the planner accepted);
3. an obstacle is active when alpha_i* >= ``active_ratio`` alpha_i. Each inactive one keeps
   beta alpha_i + (1 - beta) alpha_i* (so it still has room after the next plan moves); what that
   frees is shared equally among the active ones; repeat.

Every round plans against an allocation with sum(alpha_i) <= Delta and returns a path that
clears it, so the round kept (the shortest) carries the same bound as the uniform one: the
allocation is chosen before its plan and checked by it, never after. Static obstacles only (a
moving obstacle's share would have to be re-decided at every replan).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner.geometry import segment_hits
from planner.obstacles import GaussianObstacle
from planner.scenario import Scenario

_K_MAX = 400.0  # squared Mahalanobis radius beyond which an obstacle's used risk is ~0
_BISECTIONS = 50


def _path_clears(path: np.ndarray, obs: GaussianObstacle, k: float) -> bool:
    """Every leg of ``path`` (N, 2) ENU m stays beyond r of the ellipse (mu, k Sigma)."""
    s = k * obs.cov
    if len(path) == 1:
        path = np.vstack([path, path])
    return not any(
        segment_hits(
            a[0],
            a[1],
            b[0],
            b[1],
            obs.mean[0],
            obs.mean[1],
            s[0, 0],
            s[0, 1],
            s[1, 1],
            float(obs.radius),
        )  # fmt: skip
        for a, b in zip(path[:-1], path[1:], strict=True)
    )


def used_risk(scenario: Scenario, path: np.ndarray) -> np.ndarray:
    """Per obstacle, the smallest alpha_i whose grown risk domain ``path`` still clears (the
    risk the path takes from it under ``scenario.risk``); the model's alpha limit (1 for the
    ellipse, 1/2 for the half-plane) when the path comes within r of the mean itself."""
    used = np.empty(len(scenario.obstacles))
    for i, obs in enumerate(scenario.obstacles):
        if not isinstance(obs, GaussianObstacle):
            raise ValueError(
                f"{obs.name or f'obstacles[{i}]'}: risk allocation is for static obstacles only"
            )
        lo, hi = 0.0, np.sqrt(_K_MAX)  # on sqrt(k), the domain's size
        if _path_clears(path, obs, hi**2):
            used[i] = scenario.risk.level(_K_MAX)
            continue
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if not _path_clears(path, obs, mid**2) else (mid, hi)
        used[i] = scenario.risk.level(lo**2)
    return used


@dataclass(frozen=True)
class AllocationRound:
    """One IRA round: the allocation planned against, the risk the path took, its length (m)."""

    alphas: np.ndarray
    used: np.ndarray
    length_m: float


@dataclass(frozen=True)
class Allocation:
    """The shortest round's scenario (its ``alphas``), path (N, 2) ENU m, and every round."""

    scenario: Scenario
    path: np.ndarray
    length_m: float
    rounds: tuple[AllocationRound, ...]


def _length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def iterative_risk_allocation(
    scenario: Scenario,
    solve: Callable[[Scenario], np.ndarray | None],
    rounds: int = 6,
    beta: float = 0.7,
    active_ratio: float = 0.9,
) -> Allocation | None:
    """IRA (module docstring) from the scenario's own allocation, at most ``rounds`` plans.

    ``solve(scenario)`` returns a path (N >= 2, 2) that clears the scenario's risk domains, or
    None (an empty path counts as None).
    Returns None when the first plan finds no path. The total, ``scenario.risk_bound``, is
    never exceeded; an alpha is kept below the model's limit (``RiskModel.alpha_limit``).
    """
    if not 0.0 <= beta < 1.0 or not 0.0 < active_ratio <= 1.0:
        raise ValueError(
            f"beta must lie in [0, 1) and active_ratio in (0, 1], got {beta}, {active_ratio}"
        )
    total = scenario.risk_bound
    cap = scenario.risk.alpha_limit
    history: list[AllocationRound] = []
    best: Allocation | None = None
    current = scenario
    for _ in range(rounds):
        path = solve(current)
        if path is None or len(path) < 2:
            break
        used = used_risk(current, path)
        length = _length(path)
        history.append(AllocationRound(current.alphas.copy(), used, length))
        if best is None or length < best.length_m:
            best = Allocation(current, np.asarray(path, float), length, ())
        active = used >= active_ratio * current.alphas
        if active.all() or not active.any():
            break
        alphas = current.alphas.copy()
        alphas[~active] = beta * alphas[~active] + (1.0 - beta) * used[~active]
        alphas[active] += (total - alphas.sum()) / active.sum()
        alphas = np.minimum(alphas, 0.999 * cap)
        current = dataclasses.replace(current, alphas=alphas)
    if best is None:
        return None
    return dataclasses.replace(best, rounds=tuple(history))
