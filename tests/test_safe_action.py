"""Where the safe action holds (companion/guidance/safe_action.py): the candidates in the
order tried, and the choice among them, with a hand-made check of the approach and hover.
(The whole no-route decision is in tests/test_machine.py.)"""

from __future__ import annotations

import numpy as np

from companion.guidance.route_planning import CheckedRoute, RouteCheck
from companion.guidance.safe_action import hold_candidates, hold_point, rally_point

NOWHERE = CheckedRoute(np.zeros((0, 2)), np.zeros(0), (), 0.05, "halfplane", 0.5, (), 0.0)


def check_by(risk_of):
    """A hover check whose risk bound is ``risk_of(point)``; free below 0.05."""
    return lambda p: RouteCheck(risk_of(p) < 0.05, -1, risk_of(p), 0, NOWHERE)


def test_hold_candidates_are_the_current_point_here_then_nearest_and_toward_the_goal_first():
    pos, goal = np.array([0.0, 0.0]), np.array([0.0, 800.0])
    current = np.array([50.0, 50.0])
    cands = hold_candidates(pos, goal, 10.0, current)
    assert len(cands) == 2 + 3 * 16
    assert np.array_equal(cands[0], current) and np.array_equal(cands[1], pos)
    dists = [float(np.hypot(*c)) for c in cands[2:]]
    assert np.allclose(dists, [100.0] * 16 + [200.0] * 16 + [400.0] * 16)
    assert np.allclose(cands[2], [0.0, 100.0])  # toward the goal first
    assert np.allclose(cands[17], [0.0, -100.0])  # away from it last at that distance
    assert len(hold_candidates(pos, goal, 10.0, None)) == 1 + 3 * 16


def test_hold_point_is_the_first_candidate_that_passes_else_the_least_risky():
    pos, goal = np.array([0.0, 0.0]), np.array([0.0, 800.0])
    # Everything within 150 m is unsafe: the first clear candidate is 200 m toward the goal.
    point, safe = hold_point(pos, goal, 10.0, None, check_by(lambda p: float(np.hypot(*p) < 150)))
    assert safe and np.allclose(point, [0.0, 200.0])
    # Nothing passes: the candidate with the smallest risk bound, reported as unchecked.
    south_is_safer = check_by(lambda p: 0.5 + 1e-4 * p[1])
    point, safe = hold_point(pos, goal, 10.0, None, south_is_safer)
    assert not safe and np.allclose(point, [0.0, -400.0])


def test_rally_point_is_the_nearest_that_passes_the_current_one_first():
    pos = np.array([0.0, 0.0])
    rally = [(300.0, 0.0), (100.0, 0.0), (0.0, 200.0)]
    all_clear = check_by(lambda p: 0.0)
    assert np.allclose(rally_point(pos, rally, None, all_clear), [100.0, 0.0])
    assert np.allclose(rally_point(pos, rally, np.array([300.0, 0.0]), all_clear), [300.0, 0.0])
    blocked_east = check_by(lambda p: 1.0 if p[0] > 0 else 0.0)
    assert np.allclose(rally_point(pos, rally, None, blocked_east), [0.0, 200.0])
    assert rally_point(pos, rally, None, check_by(lambda p: 1.0)) is None
