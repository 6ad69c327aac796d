"""The companion's route check and reported risk under both risk models (route_planning.py)."""

import dataclasses

import numpy as np
import pytest

from companion.config import PlanningConfig
from companion.guidance.route_planning import check_route, risk_bound
from planner.montecarlo import monte_carlo_risk
from planner.obstacles import ConstantVelocityObstacle
from planner.scenario import build_scenario


def _intruder(y_m: float) -> ConstantVelocityObstacle:
    """A slow intruder at (200, y) ENU m, position sigma 15 m, protected radius 50 m."""
    cov = np.diag([225.0, 225.0, 1.0, 1.0])
    return ConstantVelocityObstacle(
        np.array([200.0, y_m, 0.0, 0.5]), cov, 0.0, 0.5, radius=50.0, name="x"
    )


ROUTE = np.array([[0.0, 0.0], [400.0, 0.0]])
TIMES = np.array([0.0, 40.0])


@pytest.mark.parametrize("y_m", [120.0, 150.0, 200.0])
def test_reported_risk_bounds_the_monte_carlo_risk_at_each_step(y_m):
    # risk_bound is the half-plane tail Q(m - r / sigma_min) at the worst step: it must be at
    # least the measured per-step probability of a loss of separation, and not wildly above.
    obs = _intruder(y_m)
    bound = risk_bound(ROUTE, TIMES, [obs], 0.5)
    sc = build_scenario([[-100, 500], [-300, 500]], ROUTE[0], ROUTE[-1], 5.0, [obs], 0.05)
    est = monte_carlo_risk(sc, ROUTE, TIMES, 100_000, seed=2, dt_s=0.5)
    p_step = est.per_obstacle[0].p_step_max
    assert p_step <= bound + 4 * np.sqrt(max(bound, 1e-6) / 100_000)
    assert p_step > 0.0 and bound < 10 * p_step  # measured: 2.6-3.8x


def test_the_halfplane_model_passes_a_route_the_ellipse_refuses_with_the_same_delta():
    # Delta 0.05, one intruder 150 m off the route (sigma ~ 44 m when the route passes it): the
    # route crosses the chi-square ellipse grown by r (2.45 sigma + 50 m) but not the half-plane
    # domain (1.64 sigma + 50 m), and the Monte Carlo risk at every step stays below Delta.
    obs = _intruder(150.0)
    cfg = PlanningConfig(risk_delta=0.05, risk_model="ellipse")
    ellipse = check_route(ROUTE, TIMES, [obs], cfg)
    half = check_route(ROUTE, TIMES, [obs], dataclasses.replace(cfg, risk_model="halfplane"))
    assert not ellipse.free and half.free
    sc = build_scenario([[-100, 500], [-300, 500]], ROUTE[0], ROUTE[-1], 5.0, [obs], 0.05)
    est = monte_carlo_risk(sc, ROUTE, TIMES, 100_000, seed=3, dt_s=0.5)
    assert est.per_obstacle[0].ci95[0] > 0.0 and est.per_obstacle[0].p_step_max <= 0.05
