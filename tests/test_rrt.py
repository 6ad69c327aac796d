"""CC-RRT* and CC-RRT on the paper's scenario and on scenarios with moving obstacles."""

import numpy as np
import pytest

from planner.geometry import segment_hits_ellipse
from planner.kinodynamic import DoubleIntegrator, plan_kinodynamic
from planner.obstacles import ConstantVelocityObstacle, GaussianObstacle
from planner.rrt import PlannerConfig, plan
from planner.scenario import build_scenario, paper_scenario
from tests.planner_checks import dense_clearance

PAPER_OPTIMUM = 13.3120  # independent computation, issue 2


def test_paper_scenario_is_solved_within_two_percent_of_the_optimum():
    r = plan(paper_scenario(), PlannerConfig(iterations=20_000, seed=1))
    assert r.feasible and r.reason is None
    assert r.cost <= 1.02 * PAPER_OPTIMUM
    assert r.raw_cost <= 1.02 * PAPER_OPTIMUM
    assert r.cost >= PAPER_OPTIMUM - 1e-6  # nothing beats the optimum
    assert np.linalg.norm(r.path[-1] - [6, 10]) <= 0.3 + 1e-9
    assert np.allclose(r.path[0], [0, 0])


def test_rrtstar_cost_falls_with_iterations_over_seeds():
    sc = paper_scenario()
    medians = []
    for n in (300, 1500, 8000):
        costs = [
            plan(sc, PlannerConfig(iterations=n, seed=s, shortcut=False)).raw_cost for s in range(8)
        ]
        medians.append(np.median(costs))
    assert medians[0] > medians[1] > medians[2]
    assert medians[2] < 1.03 * PAPER_OPTIMUM


def test_rrt_is_worse_than_rrtstar_but_feasible():
    sc = paper_scenario()
    star = [
        plan(sc, PlannerConfig(iterations=4000, seed=s, shortcut=False)).raw_cost for s in range(5)
    ]
    rrt = [
        plan(sc, PlannerConfig(algorithm="rrt", iterations=4000, seed=s, shortcut=False))
        for s in range(5)
    ]
    assert all(r.feasible for r in rrt)
    assert np.median([r.raw_cost for r in rrt]) > 1.05 * np.median(star)


def test_same_seed_same_path_other_seed_other_path():
    sc = paper_scenario()
    a = plan(sc, PlannerConfig(iterations=3000, seed=5))
    b = plan(sc, PlannerConfig(iterations=3000, seed=5))
    c = plan(sc, PlannerConfig(iterations=3000, seed=6))
    assert np.array_equal(a.path, b.path) and a.iterations == b.iterations
    assert not np.array_equal(a.path, c.path)


def test_time_budget_is_honoured():
    r = plan(paper_scenario(), PlannerConfig(iterations=10**9, time_budget_s=0.1, seed=0))
    assert r.feasible
    assert 0.1 <= r.time_s < 0.15


def _random_static_scenario(rng, radius):
    obstacles = []
    while len(obstacles) < 6:
        mean = rng.uniform([1, 1], [9, 9])
        a = rng.uniform(0.2, 0.8)
        th = rng.uniform(0, np.pi)
        rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        cov = rot @ np.diag([a, a * rng.uniform(0.05, 0.5)]) @ rot.T
        if np.linalg.norm(mean) > 3 and np.linalg.norm(mean - [10, 10]) > 3:
            obstacles.append(GaussianObstacle(mean, cov, radius=radius, name=f"o{len(obstacles)}"))
    return build_scenario([[-1, 11], [-1, 11]], [0, 0], [10, 10], 0.3, obstacles, delta=0.1)


@pytest.mark.parametrize("seed", range(5))
def test_returned_paths_pass_an_independent_dense_check(seed):
    rng = np.random.default_rng(100 + seed)
    sc = _random_static_scenario(rng, radius=rng.uniform(0.0, 0.4))
    for algorithm in ("rrtstar", "rrt"):
        r = plan(sc, PlannerConfig(algorithm=algorithm, iterations=3000, seed=seed))
        assert r.feasible, r.reason
        assert np.linalg.norm(r.path[-1] - sc.goal) <= sc.goal_radius + 1e-9
        assert dense_clearance(r.path, r.times_s, sc.obstacles, sc.thresholds) > -0.02


def _crossing_scenario(speed_y):
    """An obstacle sweeping across the straight route from start to goal."""
    state_cov = np.diag([0.05, 0.05, 0.01, 0.01])
    crosser = ConstantVelocityObstacle(
        np.array([-4.0, 5.0, 1.0, speed_y]), state_cov, 0.0, 0.005, radius=0.5, name="crosser"
    )
    still = GaussianObstacle(np.array([7.0, 3.0]), np.diag([0.3, 0.3]), radius=0.2, name="still")
    return build_scenario([[-6, 12], [-2, 12]], [0, 0], [0, 10], 0.3, [crosser, still], 0.1)


@pytest.mark.parametrize("seed", range(4))
def test_moving_obstacle_paths_are_feasible_at_the_times_flown(seed):
    sc = _crossing_scenario(0.0)
    r = plan(sc, PlannerConfig(iterations=4000, seed=seed, speed_mps=1.0, dt_s=0.25))
    assert r.feasible, r.reason
    # Never faster than cruise (1 m/s); slower legs and hovers are the planner's to choose.
    seg = np.linalg.norm(np.diff(r.path, axis=0), axis=1)
    assert np.all(np.diff(r.times_s) >= seg - 1e-9)
    assert dense_clearance(r.path, r.times_s, sc.obstacles, sc.thresholds, step=0.02) > 0.0
    # The straight route would meet the crosser: the planner must have deviated or timed around it.
    straight = np.array([[0.0, 0.0], [0.0, 10.0]])
    assert dense_clearance(straight, np.array([0.0, 10.0]), sc.obstacles, sc.thresholds) < 0


def test_infeasible_problem_returns_no_path_with_a_reason():
    walls = [
        GaussianObstacle(np.array([x, 5.0]), np.diag([0.4, 0.05]), name=f"w{i}")
        for i, x in enumerate(np.arange(-2.0, 12.5, 1.0))
    ]
    sc = build_scenario([[-2, 12], [-2, 12]], [0, 0], [6, 10], 0.3, walls, delta=0.3)
    r = plan(sc, PlannerConfig(iterations=3000, seed=0))
    assert not r.feasible
    assert "no path" in r.reason
    assert len(r.path) == 0


def test_penalty_keeps_the_path_further_from_the_risk_domains():
    sc = paper_scenario()
    plain = plan(sc, PlannerConfig(iterations=6000, seed=2, shortcut=False))
    shy = plan(
        sc,
        PlannerConfig(
            iterations=6000, seed=2, shortcut=False, penalty_weight=2.0, penalty_scale_m=0.3
        ),
    )
    assert shy.feasible
    c_plain = dense_clearance(plain.path, plain.times_s, sc.obstacles, sc.thresholds, step=0.02)
    c_shy = dense_clearance(shy.path, shy.times_s, sc.obstacles, sc.thresholds, step=0.02)
    assert c_shy > c_plain + 0.05
    assert shy.objective > shy.times_s[-1]  # J = t_goal + penalty (Eq. 5)


def test_double_integrator_respects_its_input_bounds_and_the_risk_domains():
    sc = paper_scenario()
    model = DoubleIntegrator(max_speed=1.0, max_accel=0.5, dt=0.25)
    r = plan_kinodynamic(sc, PlannerConfig(algorithm="rrtstar", iterations=800, seed=3), model)
    assert r.feasible, r.reason
    vel = np.diff(r.path, axis=0) / model.dt  # mean velocity over each step
    acc = np.diff(vel, axis=0) / model.dt
    assert np.linalg.norm(vel, axis=1).max() <= model.max_speed + 1e-9
    assert np.linalg.norm(acc, axis=1).max() <= model.max_accel + 1e-9
    assert dense_clearance(r.path, r.times_s, sc.obstacles, sc.thresholds) > -0.02


def test_free_straight_line_is_returned_as_is():
    sc = build_scenario(
        [[0, 10], [0, 10]],
        [1, 1],
        [9, 9],
        0.3,
        [GaussianObstacle(np.array([8.0, 2.0]), np.eye(2) * 0.1)],
        0.05,
    )
    r = plan(sc, PlannerConfig(iterations=1000, seed=0))
    assert r.feasible and len(r.path) == 2
    assert r.cost == pytest.approx(np.hypot(8, 8) - 0.3)


def test_shortcut_leaves_no_removable_vertex():
    sc = paper_scenario()
    r = plan(sc, PlannerConfig(iterations=4000, seed=0))
    raw = plan(sc, PlannerConfig(iterations=4000, seed=0, shortcut=False))
    assert len(r.path) < len(raw.path) and r.cost <= raw.cost
    shapes = [k * o.cov for o, k in zip(sc.obstacles, sc.thresholds, strict=True)]
    for a, b in zip(r.path[:-2], r.path[2:], strict=True):
        # Skipping any interior vertex would cut through a risk domain.
        assert any(
            segment_hits_ellipse(a, b, o.mean, s, 0.0)
            for o, s in zip(sc.obstacles, shapes, strict=True)
        )


@pytest.mark.parametrize("seed", [4, 5])
def test_paths_end_in_the_goal_region_after_rewiring(seed):
    """A companion replan (ENU metres, a crossing ADS-B track, 5 m goal region, 250 m steps)
    where goal nodes lie beyond the region with an edge through it: a rewire gave one of them a
    parent whose edge misses the region, and the planner used to return a path ending there
    (163 m from the goal with seed 5). A returned path must end inside the region."""
    cov = np.array(
        [[11.59, 0, 0.687, 0], [0, 11.59, 0, 0.687], [0.687, 0, 0.518, 0], [0, 0.687, 0, 0.518]]
    )
    crosser = ConstantVelocityObstacle(
        np.array([810.8, 401.4, -19.85, 0.21]), cov, -20.32, 0.5, radius=50.0, name="icao:4840D6"
    )
    start, goal = np.array([0.0, 77.0]), np.array([0.0, 800.0])
    lo, hi = np.minimum(start, goal) - 1000.0, np.maximum(start, goal) + 1000.0
    sc = build_scenario(np.column_stack([lo, hi]), start, goal, 5.0, [crosser], 0.025)
    r = plan(
        sc,
        PlannerConfig(
            iterations=2000, seed=seed, speed_mps=10.0, horizon_s=4 * np.hypot(*(hi - lo)) / 10.0
        ),
    )
    assert r.feasible, r.reason
    assert np.linalg.norm(r.path[-1] - sc.goal) <= sc.goal_radius + 1e-9
