"""Deterministic zones (planner/zones.py): exact segment checks, scenario files, the planner."""

import json

import numpy as np
import pytest

from planner.rrt import PlannerConfig, plan
from planner.scenario import ScenarioError, build_scenario, scenario_from_dict
from planner.zones import Zone, path_in_zones, point_in_zones, zone_arrays, zones_segment_ok
from tests.planner_checks import zone_clearance

# A non-convex exclusion polygon (a "U" open to the north) and an exclusion circle inside an
# inclusion square.
U_SHAPE = np.array([[0, 0], [60, 0], [60, 60], [40, 60], [40, 20], [20, 20], [20, 60], [0, 60]])
ZONES = [
    Zone("exclusion", polygon=U_SHAPE),
    Zone("exclusion", center=np.array([100.0, 30.0]), radius_m=15.0),
    Zone("inclusion", polygon=np.array([[-50, -50], [150, -50], [150, 120], [-50, 120]])),
]


@pytest.mark.parametrize("margin", [0.0, 5.0])
def test_segment_checks_agree_with_dense_sampling(margin):
    """Exact where it says "free" (every point of the segment keeps the margin), and never
    refuses a segment that keeps it by more than the sampling step."""
    arrays = zone_arrays(ZONES, margin)
    rng = np.random.default_rng(3)
    free = refused = 0
    for _ in range(2000):
        a, b = rng.uniform([-60, -60], [160, 130], (2, 2))
        f = np.linspace(0.0, 1.0, 2001)[:, None]
        worst = zone_clearance(ZONES, a + f * (b - a)).min()
        step = np.hypot(*(b - a)) / 2000
        if zones_segment_ok(arrays, a[0], a[1], b[0], b[1]):
            free += 1
            assert worst > margin - 1e-9, (a, b, worst)
        else:
            refused += 1
            assert worst <= margin + step, (a, b, worst)
    assert free > 300 and refused > 300


def test_a_segment_through_the_notch_of_the_u_is_free_and_one_across_an_arm_is_not():
    arrays = zone_arrays(ZONES, 2.0)
    assert zones_segment_ok(arrays, 30.0, 25.0, 30.0, 100.0)  # up the notch, out to the north
    assert not zones_segment_ok(arrays, 30.0, 25.0, 70.0, 25.0)  # through the right arm
    assert not zones_segment_ok(arrays, 30.0, 25.0, 30.0, 130.0)  # out of the inclusion square
    assert not zones_segment_ok(arrays, 80.0, 30.0, 120.0, 30.0)  # through the circle
    assert not point_in_zones(arrays, np.array([10.0, 10.0]))  # inside the U's wall
    assert path_in_zones(arrays, np.array([[30, 25], [30, 100], [140, 100]])) == -1


def test_zone_values_are_checked():
    with pytest.raises(ValueError, match="cross"):
        Zone("exclusion", polygon=np.array([[0, 0], [10, 10], [10, 0], [0, 10]]))
    with pytest.raises(ValueError, match="kind"):
        Zone("forbidden", center=np.zeros(2), radius_m=1.0)
    with pytest.raises(ValueError, match="radius"):
        Zone("exclusion", center=np.zeros(2), radius_m=0.0)


def test_the_planner_goes_round_an_exclusion_zone_and_stays_inside_the_inclusion_zone():
    """A wall across the straight line, from beyond the flying area's west side: the route goes
    round the wall's east end within the area, every leg exact, near the exact optimum."""
    wall = Zone("exclusion", polygon=np.array([[-80, 45], [80, 45], [80, 55], [-80, 55]]))
    area = Zone("inclusion", polygon=np.array([[-60, -10], [110, -10], [110, 110], [-60, 110]]))
    sc = build_scenario([[-70, 120], [-20, 120]], [0, 0], [0, 100], 2.0, [], 0.05,
                        zones=[wall, area], zone_margin_m=3.0)  # fmt: skip
    res = plan(sc, PlannerConfig(iterations=4000, seed=2))
    assert res.feasible
    assert path_in_zones(zone_arrays([wall, area], 3.0), res.path) == -1
    assert max(res.path[:, 0]) > 80.0  # round the open (east) end: the west one is closed
    # The exact optimum goes round the wall's corners (80 + 3, 45 / 55): 2 legs via each.
    corner = np.array([[0, 0], [83, 45 - 3], [83, 55 + 3], [0, 100]])
    optimum = np.sum(np.linalg.norm(np.diff(corner, axis=0), axis=1))
    length = np.sum(np.linalg.norm(np.diff(res.path, axis=0), axis=1))
    assert optimum - 3.0 <= length <= 1.1 * optimum


def test_scenario_files_take_zones_and_errors_name_the_field():
    base = {"bounds": [[-10, 110], [-10, 110]], "start": [0, 0], "goal": [100, 100],
            "obstacles": [], "delta": 0.1, "zone_margin": 2.0}  # fmt: skip
    doc = dict(base, zones=[{"polygon": [[40, 40], [60, 40], [60, 60]], "kind": "exclusion"},
                            {"circle": {"center": [20, 80], "radius": 5}}])  # fmt: skip
    sc = scenario_from_dict(json.loads(json.dumps(doc)))
    assert len(sc.zones) == 2 and sc.zone_margin_m == 2.0 and sc.zones[1].kind == "exclusion"
    cases = [
        ({"polygon": [[0, 0], [1, 1]]}, r"zones\[0\]: .*>= 3"),
        ({"circle": {"center": [1, 2, 3], "radius": 1}}, r"zones\[0\]\.circle\.center"),
        ({"circle": {"center": [1, 2], "radius": -1}}, r"zones\[0\]: .*radius"),
        ({"polygon": [[0, 0], [1, 0], [0, 1]], "kind": "nofly"}, r"zones\[0\]\.kind"),
        ({"polygon": [[0, 0], [1, 0], [0, 1]], "circle": {}}, r"zones\[0\]: give exactly one"),
        ({"polygon": [[90, 90], [110, 90], [110, 110], [90, 110]]}, r"goal: .*exclusion zone"),
        ({"polygon": [[-5, -5], [50, -5], [50, 50], [-5, 50]], "kind": "inclusion"},
         r"goal: .*outside inclusion zone"),
    ]  # fmt: skip
    for zone, message in cases:
        with pytest.raises(ScenarioError, match=message):
            scenario_from_dict(dict(base, zones=[zone]))
