"""Iterative risk allocation (planner/allocation.py): used risk and the re-shared Delta."""

import dataclasses

import numpy as np
import pytest
from scipy.stats import norm

from planner.allocation import iterative_risk_allocation, used_risk
from planner.montecarlo import monte_carlo_risk
from planner.obstacles import GaussianObstacle
from planner.optimum import reference_optimum
from planner.scenario import build_scenario


@pytest.mark.parametrize("model", ["ellipse", "halfplane"])
def test_used_risk_of_a_straight_pass_matches_the_closed_form(model):
    # An isotropic obstacle (sigma 0.5 m, r 0.3 m) 2 m from a straight path: the grown domain
    # touches the path when sqrt(k) sigma + r = 2, so alpha* = exp(-k / 2) (ellipse) or
    # Q(sqrt(k)) (half-plane).
    sigma, r, d = 0.5, 0.3, 2.0
    obs = GaussianObstacle(np.array([5.0, d]), sigma**2 * np.eye(2), radius=r, name="o")
    far = GaussianObstacle(np.array([5.0, -9.0]), np.eye(2) * 0.1, radius=r, name="far")
    sc = build_scenario([[-1, 11], [-10, 10]], [0, 0], [10, 0], 0.3, [obs, far], 0.1)
    sc = dataclasses.replace(sc, risk_model=model)
    used = used_risk(sc, np.array([[0.0, 0.0], [10.0, 0.0]]))
    z = (d - r) / sigma
    expected = np.exp(-(z**2) / 2) if model == "ellipse" else norm.sf(z)
    assert used[0] == pytest.approx(expected, rel=1e-6)
    assert used[1] < 1e-30  # 9 m and 28 sigmas away


def _two_obstacle_scenario():
    # One obstacle squeezes the straight route, one lies well off it.
    near = GaussianObstacle(np.array([5.0, 0.3]), np.diag([0.6, 0.3]), radius=0.2, name="near")
    off = GaussianObstacle(np.array([5.0, -6.0]), np.diag([0.3, 0.3]), radius=0.2, name="off")
    return build_scenario([[-1, 11], [-8, 8]], [0, 0], [10, 0], 0.3, [near, off], 0.1)


def test_allocation_moves_unused_risk_to_the_active_obstacle_and_keeps_the_total():
    sc = _two_obstacle_scenario()

    def solve(s):
        return reference_optimum(s, 256).path

    alloc = iterative_risk_allocation(sc, solve, rounds=6, beta=0.5)
    first = alloc.rounds[0]
    assert first.alphas == pytest.approx([0.05, 0.05])  # Eq. 10 to start with
    assert first.used[0] == pytest.approx(0.05, rel=1e-3) and first.used[1] < 1e-6
    for rnd in alloc.rounds:
        assert rnd.alphas.sum() <= 0.1 + 1e-12  # the bound is never exceeded
        assert np.all(rnd.used <= rnd.alphas * (1 + 1e-6))  # each plan clears its allocation
    assert alloc.scenario.alphas[0] > 0.09 and alloc.length_m < first.length_m - 0.05
    assert [r.length_m for r in alloc.rounds] == sorted(r.length_m for r in alloc.rounds)[::-1]


def test_the_reallocated_route_keeps_the_bound_by_monte_carlo():
    sc = _two_obstacle_scenario()
    alloc = iterative_risk_allocation(sc, lambda s: reference_optimum(s, 256).path, rounds=6)
    path = alloc.path
    times = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    est = monte_carlo_risk(alloc.scenario, path, times, 100_000, seed=4)
    for ob in est.per_obstacle:
        assert ob.ci95[0] <= ob.alpha, ob  # the ellipse bounds the whole route
    assert est.per_obstacle[0].p > 0.01  # and it is close to its (larger) share: not vacuous


def test_moving_obstacles_are_refused():
    from planner.obstacles import ConstantVelocityObstacle

    mv = ConstantVelocityObstacle(np.array([5.0, 5.0, 0.0, -1.0]), np.eye(4) * 0.1, 0.0, 0.1)
    sc = build_scenario([[-1, 11], [-1, 11]], [0, 0], [10, 0], 0.3, [mv], 0.1)
    with pytest.raises(ValueError, match="static obstacles only"):
        used_risk(sc, np.array([[0.0, 0.0], [10.0, 0.0]]))
