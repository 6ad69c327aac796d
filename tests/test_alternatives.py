"""Planning several departures side by side (``plan_alternatives``), restarts, and growing
CC-RRT before rewiring (``explore_first``), on crossing-traffic problems (ENU m, s, m/s)."""

import numpy as np
import pytest

from planner.obstacles import ConstantVelocityObstacle, GaussianObstacle
from planner.risk import RiskChecker
from planner.rrt import PlannerConfig, path_times, plan, plan_alternatives
from planner.scenario import build_scenario

SPEED = 10.0


def crossing_problem(wait_s: float = 0.0):
    """A replan from bench/replan_bench.py (three intruders crossing a 3 km route at 15 m/s,
    seen 27 s ago), departing ``wait_s`` later than it did (obstacle clocks shifted)."""
    cov = lambda p, c, v: np.array([[p, 0, c, 0], [0, p, 0, c], [c, 0, v, 0], [0, c, 0, v]])  # noqa: E731
    obstacles = [
        ConstantVelocityObstacle(np.array(s), cov(*c), -2.16 - wait_s, 0.05, radius=50.0, name=n)
        for n, s, c in [
            ("icao:C00000", [193.82, 510.3, -14.97, 0.0], (9.516, 0.64, 0.5)),
            ("icao:C00001", [-945.89, 760.59, 14.96, 0.02], (9.778, 0.629, 0.495)),
            ("icao:C00002", [1690.66, 1009.03, -15.03, 0.02], (33.719, 0.353, 0.521)),
        ]
    ]
    start, goal = np.array([33.78, 108.13]), np.array([0.0, 3000.0])
    bounds = np.column_stack([np.minimum(start, goal) - 1000.0, np.maximum(start, goal) + 1000.0])
    return build_scenario(bounds, start, goal, 5.0, obstacles, 0.025)


def config(**kw) -> PlannerConfig:
    base = dict(iterations=3000, speed_mps=SPEED, dt_s=0.5, horizon_s=2000.0, max_nodes=3001)
    return PlannerConfig(**{**base, **kw})


def is_free(scenario, path, times=None) -> bool:
    """Free at ``times`` (a timed path), or flown at cruise without them."""
    checker = RiskChecker.for_scenario(scenario, 0.5, 2000.0)
    return checker.path_free(path, path_times(path, SPEED) if times is None else times)[0]


def test_exploring_before_rewiring_finds_first_routes_through_crossing_traffic():
    """Rewiring before any route exists gives every node its earliest arrival; against
    crossing traffic such trees seldom reached the goal (3 of 40 in the measurement that led to
    explore_first, against 35 of 40, when a motion could hover 25 s at most). With hovers of
    up to 70 s both reach it here: the default (explore_first) must still find a first route
    in nearly every run, and never in fewer runs than plain rewiring."""
    sc = crossing_problem(wait_s=25.0)
    found = {}
    for explore in (False, True):
        runs = [
            plan(sc, config(seed=s, stop_on_first=True, explore_first=explore)) for s in range(10)
        ]
        found[explore] = sum(r.feasible for r in runs)
        assert all(is_free(sc, r.path, r.times_s) for r in runs if r.feasible)
    assert found[True] >= 9 and found[True] >= found[False], found


def test_the_earliest_arrival_wins_and_a_free_straight_line_ends_the_search():
    """Version 1 leaves 400 s later, when every intruder has crossed: its straight line is
    free. The result is the earlier arrival, wait included: a detour now if it beats 400 s +
    the straight line, else version 1's straight line."""
    late = crossing_problem(wait_s=400.0)
    assert is_free(late, np.vstack([late.start, late.goal]))
    k, r = plan_alternatives([late], config(time_budget_s=0.5))
    assert k == 0 and r.iterations == 0  # the straight line, at once
    now = crossing_problem()
    k, r = plan_alternatives([now, late], config(time_budget_s=0.3, explore_first=True,
                                                 restart_s=0.02), [0.0, 400.0])  # fmt: skip
    assert r.feasible
    if k == 0:  # a detour now arrives before the wait is over
        assert r.objective < 400.0 + np.hypot(*(late.goal - late.start)) / SPEED
        assert is_free(now, r.path, r.times_s)
    else:
        assert k == 1 and np.allclose(r.path[0], late.start) and len(r.path) == 2


def test_every_version_infeasible_is_reported_with_the_restarts_it_took():
    sc = crossing_problem()
    wall = GaussianObstacle(np.array([0.0, 1500.0]), np.diag([2000.0**2, 20.0**2]), name="wall")
    blocked = build_scenario(sc.bounds, sc.start, sc.goal, sc.goal_radius, [wall], 0.025)
    k, r = plan_alternatives(
        [blocked, blocked],
        config(iterations=10**6, max_nodes=10**5, time_budget_s=0.06, restart_s=0.01),
        [0.0, 10.0],  # fmt: skip
    )
    assert k == -1 and not r.feasible and len(r.path) == 0
    assert "earlier searches" in r.reason


@pytest.mark.parametrize("field, value", [("refine_s", -1.0), ("restart_s", 0.0),
                                          ("shortcut_budget_s", -0.1)])  # fmt: skip
def test_bad_search_limits_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        PlannerConfig(**{field: value})


def test_the_iteration_limit_counts_every_restart():
    """Without a time budget, restarts must not reset the iteration limit (it would never end
    on a problem with no route)."""
    sc = crossing_problem()
    wall = GaussianObstacle(np.array([0.0, 1500.0]), np.diag([2000.0**2, 20.0**2]), name="wall")
    blocked = build_scenario(sc.bounds, sc.start, sc.goal, sc.goal_radius, [wall], 0.025)
    r = plan(blocked, config(iterations=2000, restart_s=0.002))
    assert not r.feasible and "earlier searches" in r.reason
    assert r.iterations < 2000  # the last search's share of the 2000
    with pytest.raises(ValueError, match="at least one"):
        plan_alternatives([], config())
