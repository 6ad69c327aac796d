"""Reference optimum (planner.optimum): pinned paper value, closed forms, feasibility, errors,
and deterministic zones (closed forms round their corners, the classic visibility graph)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.path import Path
from scipy.sparse.csgraph import shortest_path
from scipy.spatial import cKDTree

from planner.chance import chi2_threshold
from planner.obstacles import ConstantVelocityObstacle, GaussianObstacle
from planner.optimum import reference_optimum
from planner.scenario import Scenario, build_scenario, paper_scenario
from planner.zones import Zone, path_in_zones, zone_arrays
from tests.planner_checks import zone_clearance

K95 = float(chi2_threshold(0.05))


def _circle(centre: tuple[float, float], sigma: float, radius: float = 0.0) -> GaussianObstacle:
    return GaussianObstacle(np.array(centre), sigma**2 * np.eye(2), radius=radius, alpha=0.05)


def _path_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def _dense_clearance(scenario: Scenario, path: np.ndarray, step_m: float = 1e-3) -> float:
    """Smallest (distance to the risk ellipse - r) over points every ``step_m`` along the path.

    Independent of planner.geometry: the distance to each ellipse is taken to 200 000 points of
    its boundary (an overestimate by < 1e-8 m here at r > 0), or 0 when the point is inside it.
    """
    pts = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(2, math.ceil(np.linalg.norm(b - a) / step_m) + 1)
        pts.append(a + np.linspace(0.0, 1.0, n)[1:, None] * (b - a))
    pts = np.vstack(pts)
    worst = np.inf
    u = np.linspace(0.0, 2.0 * np.pi, 200_000, endpoint=False)
    circle = np.column_stack([np.cos(u), np.sin(u)])
    for obs, k in zip(scenario.obstacles, scenario.thresholds, strict=True):
        shape = k * obs.cov
        boundary = obs.mean + circle @ np.linalg.cholesky(shape).T
        dist, _ = cKDTree(boundary).query(pts, distance_upper_bound=obs.radius + 0.01)
        rel = pts - obs.mean
        dist[np.einsum("ij,jk,ik->i", rel, np.linalg.inv(shape), rel) <= 1.0] = 0.0
        worst = min(worst, float((dist - obs.radius).min()))
    return worst


def _check_path(scenario: Scenario, opt_path: np.ndarray, cost: float) -> None:
    assert np.allclose(opt_path[0], scenario.start)
    assert _path_length(opt_path) == pytest.approx(cost, abs=1e-9)
    assert np.all(opt_path >= scenario.bounds[:, 0]) and np.all(opt_path <= scenario.bounds[:, 1])
    assert _dense_clearance(scenario, opt_path) >= -1e-6


def test_paper_scenario_matches_the_independent_value():
    scenario = paper_scenario()
    opt = reference_optimum(scenario)
    assert opt.cost_to_region == pytest.approx(13.3120, abs=1e-3)
    assert opt.cost_to_goal == pytest.approx(13.6120, abs=1e-3)
    assert np.linalg.norm(opt.path[-1] - scenario.goal) == pytest.approx(scenario.goal_radius)
    assert np.allclose(opt.path_to_goal[-1], scenario.goal)
    _check_path(scenario, opt.path, opt.cost_to_region)
    _check_path(scenario, opt.path_to_goal, opt.cost_to_goal)


def test_paper_scenario_converges_from_above_as_the_polygons_are_refined():
    costs = [reference_optimum(paper_scenario(), n).cost_to_region for n in (64, 256, 1024)]
    assert costs[0] > costs[1] > costs[2]
    # O(1/sides^2): each 4x refinement cuts the excess over the limit about 16x.
    assert costs[1] - costs[2] < (costs[0] - costs[1]) / 8.0
    assert costs[0] - costs[2] > 1e-3  # the coarse polygon really is coarser


@pytest.mark.parametrize("radius", [0.0, 0.5])
def test_single_circle_is_tangent_arc_tangent(radius):
    sigma, d, goal_r = 1.0, 5.0, 0.3
    rho = math.sqrt(K95) * sigma + radius
    scenario = build_scenario(
        [[-10, 10], [-10, 10]], [-d, 0], [d, 0], goal_r, [_circle((0, 0), sigma, radius)], None
    )
    exact = 2.0 * math.sqrt(d * d - rho * rho) + rho * (math.pi - 2.0 * math.acos(rho / d))
    errors = []
    for sides in (64, 256, 1024):
        opt = reference_optimum(scenario, sides)
        assert opt.cost_to_goal >= exact - 1e-9  # circumscribed: never below the optimum
        assert opt.cost_to_region == pytest.approx(opt.cost_to_goal - goal_r, abs=1e-9)
        errors.append(opt.cost_to_goal - exact)
    assert errors[2] < 1e-4
    assert errors[2] < errors[1] < errors[0]
    _check_path(scenario, opt.path, opt.cost_to_region)


def test_no_obstacle_is_the_straight_line():
    scenario = build_scenario([[-1, 5], [-1, 5]], [0, 0], [3, 4], 0.5, [], None)
    opt = reference_optimum(scenario)
    assert opt.cost_to_goal == pytest.approx(5.0, abs=1e-12)
    assert opt.cost_to_region == pytest.approx(4.5, abs=1e-12)
    assert np.allclose(opt.path, [[0, 0], [2.7, 3.6]])


def test_obstacle_off_the_line_changes_nothing():
    scenario = build_scenario(
        [[-1, 5], [-4, 5]], [0, 0], [4, 0], 0.5, [_circle((2, -2.5), 0.3)], None
    )
    assert reference_optimum(scenario).cost_to_goal == pytest.approx(4.0, abs=1e-12)


def test_overlapping_circles_are_passed_round_their_union():
    # Two circles at (0, +-1) with radius rho > 1 overlap and block the x axis; the shortest path
    # wraps round one of them: tangent, arc over the far side, tangent.
    rho = math.sqrt(K95)
    d, a = 6.0, 1.0
    obstacles = [_circle((0, a), 1.0), _circle((0, -a), 1.0)]
    scenario = build_scenario([[-8, 8], [-8, 8]], [-d, 0], [d, 0], 0.3, obstacles, None)
    dist = math.hypot(d, a)
    arc = 2.0 * math.pi - 2.0 * math.atan(d / a) - 2.0 * math.acos(rho / dist)
    exact = 2.0 * math.sqrt(dist**2 - rho**2) + rho * arc
    opt = reference_optimum(scenario, 1024)
    assert exact - 1e-9 <= opt.cost_to_goal < exact + 1e-4
    _check_path(scenario, opt.path_to_goal, opt.cost_to_goal)


def test_goal_disk_overlapping_an_obstacle_matches_brute_force_over_the_circle():
    # The obstacle covers part of the goal disk and blocks the straight legs toward its centre,
    # so the best entry point is where the obstacle's boundary crosses the goal circle.
    goal, goal_r = np.array([10.0, 0.0]), 1.0
    obstacles = [_circle((8.4, 0.5), 0.5, radius=0.2)]

    def scenario(g: np.ndarray, r: float) -> Scenario:
        return build_scenario([[-2, 12], [-4, 4]], [0, 0], g, r, obstacles, None)

    sides = 256
    opt = reference_optimum(scenario(goal, goal_r), sides)
    _check_path(scenario(goal, goal_r), opt.path, opt.cost_to_region)
    assert np.linalg.norm(opt.path[-1] - goal) == pytest.approx(goal_r)

    rho = math.sqrt(K95) * 0.5 + 0.2

    def best_over(phis: np.ndarray) -> tuple[float, float]:
        best = (np.inf, 0.0)
        for phi in phis:
            p = goal + goal_r * np.array([np.cos(phi), np.sin(phi)])
            if np.linalg.norm(p - obstacles[0].mean) <= rho + 1e-6:
                continue
            best = min(best, (reference_optimum(scenario(p, 1e-6), sides).cost_to_goal, phi))
        return best

    coarse, phi0 = best_over(np.linspace(-np.pi, np.pi, 90, endpoint=False))
    fine, _ = best_over(np.linspace(phi0 - 0.08, phi0 + 0.08, 81))
    assert opt.cost_to_region <= fine + 1e-6
    assert fine - opt.cost_to_region < 1e-3
    # The straight leg toward the centre would have been clearly worse here.
    assert coarse - opt.cost_to_region > 0.01


def test_start_inside_the_goal_region_costs_nothing():
    scenario = build_scenario([[-5, 5], [-5, 5]], [0, 0], [0.1, 0], 0.3, [], None)
    opt = reference_optimum(scenario)
    assert opt.cost_to_region == 0.0
    assert opt.cost_to_goal == pytest.approx(0.1)


def test_moving_obstacle_is_refused():
    mover = ConstantVelocityObstacle(
        np.array([5.0, 5.0, 1.0, 0.0]), np.eye(4) * 0.1, alpha=0.05, name="intruder"
    )
    scenario = build_scenario([[-1, 10], [-1, 10]], [0, 0], [9, 9], 0.3, [mover], None)
    with pytest.raises(ValueError, match="static obstacles only.*intruder"):
        reference_optimum(scenario)


def test_blocked_corridor_has_no_feasible_path():
    # A wide obstacle spans the whole width of a narrow box.
    scenario = build_scenario(
        [[-1, 1], [-10, 10]], [0, -8], [0, 8], 0.3, [_circle((0, 0), 1.0)], None
    )
    with pytest.raises(ValueError, match="no feasible path"):
        reference_optimum(scenario)


def test_too_few_sides_is_refused():
    with pytest.raises(ValueError, match="sides"):
        reference_optimum(paper_scenario(), 4)


def test_squeeze_between_the_box_wall_and_an_obstacle():
    # The circle's top passes 1e-4 m under the box's upper wall and its bottom crosses the lower
    # wall, so the only way is over the top; the polygon's vertices there poke out of the box and
    # only its clipped vertices on the wall make the passage (258 sides put a vertex at the top).
    rho = math.sqrt(K95)
    d = 5.0
    bounds = [[-6.0, 6.0], [-rho + 0.1, rho + 1e-4]]
    scenario = build_scenario(bounds, [-d, 0], [d, 0], 0.3, [_circle((0, 0), 1.0)], None)
    exact = 2.0 * math.sqrt(d * d - rho * rho) + rho * (math.pi - 2.0 * math.acos(rho / d))
    opt = reference_optimum(scenario, 258)
    assert exact - 1e-9 <= opt.cost_to_goal < exact + 1e-3
    _check_path(scenario, opt.path_to_goal, opt.cost_to_goal)
    assert np.isclose(opt.path_to_goal[:, 1], bounds[1][1], atol=1e-12).sum() == 2


# --- Deterministic zones --------------------------------------------------------------------------


def _round_corners(p, centres, q, m: float, left: bool = True) -> float:
    """Length (m) of the taut path p -> q round circles of radius m at ``centres`` in order,
    keeping them on its left (on its right when ``left`` is False): tangent legs from p and to q,
    centre-to-centre legs between the circles (equal radii), and m times the total turn."""
    pts = np.array([p, *centres, q], float)
    if not left:
        pts[:, 1] *= -1.0  # a mirror turns a right-hand wrap into a left-hand one
    legs = np.diff(pts, axis=0)
    d = np.hypot(*legs.T)
    heading = np.arctan2(legs[:, 1], legs[:, 0])
    heading[0] -= math.asin(m / d[0])
    heading[-1] += math.asin(m / d[-1])
    straight = math.sqrt(d[0] ** 2 - m**2) + d[1:-1].sum() + math.sqrt(d[-1] ** 2 - m**2)
    return straight + m * float(np.mod(np.diff(heading), 2.0 * np.pi).sum())


def _zoned(bounds, start, goal, zones: list[Zone], margin: float, obstacles=()) -> Scenario:
    return build_scenario(bounds, start, goal, 0.5, list(obstacles), 0.05 if obstacles else None,
                          zones=zones, zone_margin_m=margin)  # fmt: skip


def _converges_from_above(scenario: Scenario, exact: float) -> None:
    """The optimum at 1024 sides is above ``exact`` by < 1e-4 m and below the one at 256, and
    its path keeps to the zones."""
    coarse, fine = (reference_optimum(scenario, sides) for sides in (256, 1024))
    assert exact - 1e-9 < fine.cost_to_goal < coarse.cost_to_goal
    assert fine.cost_to_goal - exact < 1e-4
    _check_zone_path(scenario, fine.path_to_goal, fine.cost_to_goal)


def _check_zone_path(scenario: Scenario, path: np.ndarray, cost: float) -> None:
    """Every leg passes the exact zone check, and dense samples (1 mm) keep the margin."""
    assert path_in_zones(zone_arrays(scenario.zones, scenario.zone_margin_m), path) == -1
    assert _path_length(path) == pytest.approx(cost, abs=1e-9)
    assert np.allclose(path[0], scenario.start)
    pts = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(2, math.ceil(np.linalg.norm(b - a) / 1e-3) + 1)
        pts.append(a + np.linspace(0.0, 1.0, n)[1:, None] * (b - a))
    assert zone_clearance(scenario.zones, np.vstack(pts)).min() > scenario.zone_margin_m


WALL = Zone("exclusion", polygon=np.array([[-30.0, -2.0], [20.0, -2.0], [20.0, 2.0], [-30.0, 2.0]]))


def test_wall_is_passed_round_its_nearer_end_on_arcs_of_the_margin():
    # Across the straight line, nearer its east end: tangent to the circle of radius m round
    # (20, -2), arc, 4 m along the east face at x = 20 + m, arc round (20, 2), tangent.
    m, p, q = 3.0, (0.0, -40.0), (0.0, 40.0)
    scenario = _zoned([[-60, 60], [-60, 60]], p, q, [WALL], m)
    exact = min(
        _round_corners(p, [(20, -2), (20, 2)], q, m),
        _round_corners(p, [(-30, -2), (-30, 2)], q, m, left=False),
    )
    # By hand: both tangents are sqrt(d^2 - m^2) long, the face 4 m, and the heading turns from
    # atan2(38, 20) - asin(m / d) to pi minus that.
    d = math.hypot(20.0, 38.0)
    heading = math.atan2(38.0, 20.0) - math.asin(m / d)
    by_hand = 2.0 * math.sqrt(d * d - m * m) + 4.0 + m * (math.pi - 2.0 * heading)
    assert exact == pytest.approx(by_hand)
    costs = []
    for sides in (64, 256, 1024):
        opt = reference_optimum(scenario, sides)
        assert opt.cost_to_goal >= exact - 1e-9  # feasible: never below the optimum
        costs.append(opt.cost_to_goal)
        _check_zone_path(scenario, opt.path_to_goal, opt.cost_to_goal)
        _check_zone_path(scenario, opt.path, opt.cost_to_region)
    assert costs[0] > costs[1] > costs[2]
    assert costs[2] - exact < 1e-3
    # O(1/sides^2): a 4x finer chain cuts the excess about 16x.
    assert costs[2] - exact < (costs[1] - exact) / 8.0
    assert costs[0] - exact > 1e-3  # the coarse chain really is coarser
    assert opt.path_to_goal[:, 0].max() == pytest.approx(20.0 + m, abs=1e-3)


def _visibility_graph_length(start, goal, polygons: list[np.ndarray]) -> float:
    """The classic shortest path among polygons touched at no margin: Dijkstra over the start,
    the goal and every vertex; an edge is a polygon side, or a segment that properly crosses no
    side and none of whose 999 interior samples lies inside a polygon (matplotlib's test)."""
    nodes = np.vstack([start, goal, *polygons])
    sides, edges, first = set(), [], 2
    for poly in polygons:
        n = len(poly)
        sides |= {frozenset((first + i, first + (i + 1) % n)) for i in range(n)}
        edges += [(poly[i], poly[(i + 1) % n]) for i in range(n)]
        first += n
    shapes = [Path(poly) for poly in polygons]

    def turn(a, b, c) -> float:
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    def crosses(a, b, c, d) -> bool:
        return turn(a, b, c) * turn(a, b, d) < 0 and turn(c, d, a) * turn(c, d, b) < 0

    t = np.linspace(0.0, 1.0, 1001)[1:-1, None]
    weights = np.full((len(nodes), len(nodes)), np.inf)
    for i in range(len(nodes)):
        for j in range(i + 1, len(nodes)):
            a, b = nodes[i], nodes[j]
            if frozenset((i, j)) in sides or not (
                any(crosses(a, b, c, d) for c, d in edges)
                or any(s.contains_points(a + t * (b - a)).any() for s in shapes)
            ):
                weights[i, j] = weights[j, i] = np.linalg.norm(b - a)
    return float(shortest_path(weights, directed=False)[0, 1])


@pytest.mark.parametrize("start, goal", [((0, 0), (20, 0)), ((0, -4), (18, -1))])
def test_margin_zero_is_the_classic_polygon_visibility_graph(start, goal):
    # A triangle and a non-convex L; the first route bends at a vertex of each, the second runs
    # along the L's bottom side.
    tri = np.array([[4.0, -3.0], [8.0, -1.0], [5.0, 4.0]])
    ell = np.array([[11, -5], [16, -5], [16, -3], [13, -3], [13, 3], [11, 3]], dtype=float)
    zones = [Zone("exclusion", polygon=tri), Zone("exclusion", polygon=ell)]
    scenario = _zoned([[-2, 22], [-8, 8]], start, goal, zones, 0.0)
    expected = _visibility_graph_length(np.array(start, float), np.array(goal, float), [tri, ell])
    assert expected > math.dist(start, goal) + 0.5  # the polygons are in the way
    opt = reference_optimum(scenario, 256)
    assert expected - 1e-9 <= opt.cost_to_goal < expected + 1e-6
    _check_zone_path(scenario, opt.path_to_goal, opt.cost_to_goal)


@pytest.mark.parametrize("half_width", [10.0, 1.5])
def test_u_shape_opening_toward_the_start_is_passed_round_its_hull(half_width):
    # The straight line runs into the U's notch, a dead end: the way is round the outside,
    # on arcs round the two outer corners of its nearer (east) side. At half-width 1.5 < m the
    # notch's offset walls overlap (their chains fall in each other's margin).
    m, p, q, w = 3.0, (5.0, -50.0), (0.0, 80.0), half_width
    u = np.array([[-30, 0], [-w, 0], [-w, 30], [w, 30], [w, 0], [30, 0], [30, 40], [-30, 40]])
    scenario = _zoned([[-60, 60], [-60, 90]], p, q, [Zone("exclusion", polygon=u)], m)
    exact = min(
        _round_corners(p, [(30, 0), (30, 40)], q, m),
        _round_corners(p, [(-30, 0), (-30, 40)], q, m, left=False),
    )
    _converges_from_above(scenario, exact)


def test_inclusion_area_bends_the_path_round_its_reflex_corner():
    # An L-shaped flying area: from one arm to the other round the inner corner (40, 40), on an
    # arc of radius m round it that keeps the corner on the path's right.
    m, p, q = 3.0, (80.0, 20.0), (20.0, 80.0)
    area = np.array([[0, 0], [100, 0], [100, 40], [40, 40], [40, 100], [0, 100]], dtype=float)
    scenario = _zoned([[-10, 110], [-10, 110]], p, q, [Zone("inclusion", polygon=area)], m)
    exact = _round_corners(p, [(40, 40)], q, m, left=False)
    assert exact > math.dist(p, q) + 1.0  # the straight line leaves the area
    _converges_from_above(scenario, exact)


def test_exclusion_circle_is_tangent_arc_tangent():
    m, p, q = 3.0, (-40.0, 1.0), (40.0, 0.0)
    disc = Zone("exclusion", center=np.array([0.0, 0.0]), radius_m=10.0)
    scenario = _zoned([[-60, 60], [-60, 60]], p, q, [disc], m)
    exact = min(_round_corners(p, [(0, 0)], q, 13.0, left) for left in (True, False))
    opt = reference_optimum(scenario, 1024)
    assert exact - 1e-9 < opt.cost_to_goal < exact + 1e-4
    _check_zone_path(scenario, opt.path_to_goal, opt.cost_to_goal)


def test_zones_and_gaussian_obstacles_together_converge_from_above():
    # The paper's obstacles with a wall across the box that leaves a passage at its west end,
    # inside a flying area: the path goes up the west side and bends round the wall's corner.
    paper, m = paper_scenario(), 0.2
    zones = [
        Zone("exclusion", polygon=np.array([[-0.5, 6.2], [9.0, 6.2], [9.0, 6.8], [-0.5, 6.8]])),
        Zone("inclusion", polygon=np.array([[-1.6, -1.9], [9.9, -1.9], [9.9, 11.9], [-1.6, 11.9]])),
    ]
    scenario = build_scenario(paper.bounds, paper.start, paper.goal, paper.goal_radius,
                              paper.obstacles, None, zones=zones, zone_margin_m=m)  # fmt: skip
    costs = [reference_optimum(scenario, sides).cost_to_region for sides in (64, 256, 1024)]
    assert costs[0] > costs[1] > costs[2] > reference_optimum(paper).cost_to_region + 0.5
    assert costs[1] - costs[2] < (costs[0] - costs[1]) / 8.0
    opt = reference_optimum(scenario, 1024)
    _check_path(scenario, opt.path, opt.cost_to_region)
    _check_zone_path(scenario, opt.path, opt.cost_to_region)
    near = np.linalg.norm(opt.path - [-0.5, 6.8], axis=1).min()  # bend vertices sit on the arc
    assert m < near < m + 1e-4
