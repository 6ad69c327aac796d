"""Where the safe action holds (companion/guidance/safe_action.py): the candidates in the
order tried, and the choice among them, with a hand-made check of the approach and hover and
of the escape; the escape's margin against a turning intruder.
(The whole no-route decision is in tests/test_machine.py.)"""

from __future__ import annotations

import numpy as np

from companion.guidance.route_planning import (
    CheckedRoute,
    EscapeRisk,
    RouteCheck,
    escape_risk,
    risk_bound,
    turn_rates,
)
from companion.guidance.safe_action import hold_candidates, hold_point, rally_point, replaces
from planner.obstacles import ConstantVelocityObstacle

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


def escape_by(risk_of):
    """An escape check whose exposure is ``risk_of(point)`` s (None: leaves the airspace),
    margin 0."""

    def check(p):
        r = risk_of(p)
        return None if r is None else EscapeRisk(r, 0.0)

    return check


NEVER_FREE = check_by(lambda p: 0.5)


def test_hold_point_is_the_first_candidate_that_passes_else_the_safest_escape():
    pos, goal = np.array([0.0, 0.0]), np.array([0.0, 800.0])
    # Everything within 150 m is unsafe: the first clear candidate is 200 m toward the goal.
    point, safe = hold_point(pos, goal, 10.0, None, check_by(lambda p: float(np.hypot(*p) < 150)),
                             escape_by(lambda p: 0.0))  # fmt: skip
    assert safe and np.allclose(point, [0.0, 200.0])
    # Nothing passes, no escape: the candidate with the smallest risk bound, unchecked.
    south_is_safer = check_by(lambda p: 0.5 + 1e-4 * p[1])
    point, safe = hold_point(pos, goal, 10.0, None, south_is_safer)
    assert not safe and np.allclose(point, [0.0, -400.0])
    # With the escape: the candidate of least exposure, reported as unchecked.
    point, safe = hold_point(
        pos, goal, 10.0, None, NEVER_FREE, escape_by(lambda p: 0.5 + p[1] / 1e3)
    )
    assert not safe and np.allclose(point, [0.0, -400.0])
    # ... never one that leaves the airspace (here a disc of 150 m) ...
    fenced = escape_by(lambda p: None if np.hypot(*p) > 150 else 0.5 + p[1] / 1e3)
    point, _ = hold_point(pos, goal, 10.0, None, NEVER_FREE, fenced)
    assert np.allclose(point, [0.0, -100.0])
    # ... and here when every candidate would.
    point, _ = hold_point(pos, goal, 10.0, None, NEVER_FREE, escape_by(lambda p: None))
    assert np.allclose(point, pos)


def test_an_escape_gives_way_only_to_a_clearly_safer_one():
    assert replaces(EscapeRisk(3.8, 0.0), EscapeRisk(5.0, 0.0))
    assert not replaces(EscapeRisk(4.1, 0.0), EscapeRisk(5.0, 0.0))  # not a fifth less
    assert not replaces(EscapeRisk(0.0, 0.0), EscapeRisk(0.09, 0.0))  # not 0.1 s less
    assert replaces(EscapeRisk(1.0, -1.0), EscapeRisk(1.0, -1.3))  # as exposed, more margin
    assert not replaces(EscapeRisk(1.0, -1.2), EscapeRisk(1.0, -1.3))
    pos, goal = np.array([0.0, 0.0]), np.array([0.0, 800.0])
    current = np.array([100.0, 0.0])
    slightly_safer_south = escape_by(lambda p: 4.5 if p[1] < -300 else 5.0)
    point, _ = hold_point(pos, goal, 10.0, current, NEVER_FREE, slightly_safer_south)
    assert point is current
    safer_south = escape_by(lambda p: 3.0 + p[1] / 1e3 if p[1] < -300 else 5.0)
    point, _ = hold_point(pos, goal, 10.0, current, NEVER_FREE, safer_south)
    assert np.allclose(point, [0.0, -400.0])


def test_the_escape_exposure_sees_the_turn_that_the_straight_prediction_misses():
    """A rotorcraft at the origin flying north at 16 m/s, tracked to a few metres: straight,
    it passes 90 m west of a hover at (90, 0), and the route's risk bound says so; in a right
    turn (a 30-degree bank at the most: radius 45 m) it comes through that point within 9 s.
    A hover there is exposed, one 400 m east is not, and one on the straight line is more
    exposed than the one only the tighter turns reach (the prior weighs them less)."""
    heli = ConstantVelocityObstacle(np.array([0.0, 0.0, 0.0, 16.0]),
                                    np.diag([4.0, 4.0, 0.01, 0.01]), 0.0, radius=50.0)  # fmt: skip
    rates, prior = turn_rates(heli)
    assert 45.0 < 16.0 / rates.max() < 46.0 and len(rates) == 17
    assert np.isclose(prior.sum(), 1.0) and prior.argmax() == 8 and rates[8] == 0.0
    hover_s = np.array([0.0, 20.0])
    on_the_arc, far = np.array([[90.0, 0.0]] * 2), np.array([[400.0, 0.0]] * 2)
    assert risk_bound(on_the_arc, hover_s, [heli], 0.5) < 1e-6
    arc = escape_risk(on_the_arc, hover_s, [heli], 0.5)
    assert arc.exposure_s > 0.2 and arc.margin > 5.0  # the straight line misses it
    assert escape_risk(far, hover_s, [heli], 0.5).exposure_s < 1e-6
    on_the_line = escape_risk(np.array([[0.0, 200.0]] * 2), hover_s, [heli], 0.5)
    assert on_the_line.exposure_s > arc.exposure_s
    assert escape_risk(far, hover_s, [], 0.5) == EscapeRisk(0.0, float("inf"))


def test_the_escape_fan_is_centred_on_the_turn_the_track_has_been_flying():
    """A glider at the origin flying east at 30 m/s and circling left at 0.17 rad/s (its
    thermal: radius 176 m about (0, 176)). A hover at the top of that circle and one at the
    bottom of its mirror image (a right turn) are equally exposed to the fan of turns about
    the straight line; about the turn it has been flying, the one on its circle is by far the
    more exposed (sisteron's glider came round its thermal through the hold, 6 m)."""
    glider = ConstantVelocityObstacle(np.array([0.0, 0.0, 30.0, 0.0]),
                                      np.diag([25.0, 25.0, 1.0, 1.0]), 0.0, radius=50.0,
                                      name="icao:DD0891")  # fmt: skip
    rates, prior = turn_rates(glider, 0.17)
    assert np.isclose(rates[8], 0.17) and prior.argmax() == 8
    assert np.all(np.abs(turn_rates(glider, 0.9)[0]) <= 1.0)  # none tighter than the limit
    assert np.array_equal(turn_rates(glider, None)[0], turn_rates(glider)[0])
    hover_s = np.array([0.0, 40.0])
    on_its_circle = np.array([[0.0, 352.0]] * 2)
    on_the_mirror = np.array([[0.0, -352.0]] * 2)
    straight = [escape_risk(p, hover_s, [glider], 0.5).exposure_s
                for p in (on_its_circle, on_the_mirror)]  # fmt: skip
    assert straight[0] > 0.1 and np.isclose(straight[0], straight[1], rtol=1e-6)
    turns = {"icao:DD0891": 0.17}
    circling = [escape_risk(p, hover_s, [glider], 0.5, turns)
                for p in (on_its_circle, on_the_mirror)]  # fmt: skip
    assert circling[0].exposure_s > 0.5 and circling[0].margin < 0.0  # on its own arc
    assert circling[1].exposure_s < 1e-6 and circling[1].margin > 5.0


def test_the_exposure_ranks_escapes_that_share_a_bad_present():
    """The vehicle is inside an intruder's region now: the worst step is now for every escape
    (a bound of 0.5), but the farther it gets and the sooner, the less exposed."""
    parked = ConstantVelocityObstacle(np.array([0.0, 50.0, 0.0, 0.0]),
                                      np.diag([150.0**2, 150.0**2, 1e-4, 1e-4]), 0.0,
                                      radius=50.0)  # fmt: skip
    here = np.array([0.0, 0.0])
    exposures = []
    for away in (0.0, 100.0, 400.0):
        pts = np.array([here, [0.0, -away], [0.0, -away]])
        times = np.array([0.0, max(away / 10.0, 1e-3), 70.0])
        exposures.append(escape_risk(pts, times, [parked], 0.5).exposure_s)
    assert exposures[0] > exposures[1] > exposures[2] > 0.0


def test_rally_point_is_the_nearest_that_passes_the_current_one_first():
    pos = np.array([0.0, 0.0])
    rally = [(300.0, 0.0), (100.0, 0.0), (0.0, 200.0)]
    all_clear = check_by(lambda p: 0.0)
    assert np.allclose(rally_point(pos, rally, None, all_clear), [100.0, 0.0])
    assert np.allclose(rally_point(pos, rally, np.array([300.0, 0.0]), all_clear), [300.0, 0.0])
    blocked_east = check_by(lambda p: 1.0 if p[0] > 0 else 0.0)
    assert np.allclose(rally_point(pos, rally, None, blocked_east), [0.0, 200.0])
    assert rally_point(pos, rally, None, check_by(lambda p: 1.0)) is None
