"""Reference optimum: the shortest feasible path length for static Gaussian-obstacle scenarios.

The feasible set is the box ``scenario.bounds`` minus every obstacle's grown risk domain
    G_i = {x : dist(x, E_i) <= r_i},   E_i = {y : (y - mu_i)^T (k_i Sigma_i)^-1 (y - mu_i) <= 1},
with k_i = F^-1(1 - alpha_i, 2) (Eq. 9) and r_i the obstacle's radius (ENU metres throughout).

Method: a visibility graph over CIRCUMSCRIBED polygons. Each G_i is convex with support function
h(n) = n.mu + sqrt(n^T k Sigma n) + r, so the intersection of the half-planes n_j.x <= h(n_j) + eps
over ``sides`` equally spaced unit normals n_j is a convex polygon that contains G_i (eps ~ 1e-9 of
the scene's size keeps its edges strictly outside G_i). The polygons are clipped to the box. Graph
nodes are the start, the goal point, the polygons' vertices and the points where a polygon edge
crosses the goal circle; candidate edges are the ones a shortest path can use (polygon sides,
tangents from the points to each polygon, mutual tangents between polygons, straight legs into the
goal disk), and EVERY candidate edge is checked exactly against every grown risk domain with
``planner.geometry.segment_hits`` (no sampling). Hence the returned path is feasible and its length
is >= the true optimum; the excess is O(1/sides^2) (about 1.5e-4 m at 256 sides, 1e-5 m at 1024
for the paper scenario, see ``tests/test_optimum.py``), so refining ``sides`` converges to the
optimum from above.

Goal region: the disk of ``goal_radius`` around the goal. A shortest path to it ends on the circle,
either on a straight leg aimed at the centre from its last vertex (cost |v - g| - R when that leg is
free) or, when the disk overlaps an obstacle, where an obstacle's boundary crosses the circle; both
kinds of terminal edge are in the graph. Shortest paths: Dijkstra (``scipy.sparse.csgraph``).

Where polygons overlap, a vertex of one lying inside another's polygon takes no tangents to that
polygon (such vertices sit in the thin gap between polygon and region, which vanishes as ``sides``
grows); every path found is still exactly feasible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from planner.geometry import segment_hits
from planner.scenario import Scenario

DEFAULT_SIDES = 1024
_CHUNK_ELEMENTS = 1_000_000  # points x polygon vertices handled per numpy block (memory bound)


@dataclass(frozen=True)
class Optimum:
    """Shortest feasible path lengths (m) from the start, and the path to the goal region.

    ``path`` (K, 2) runs from the start to its entry point on the goal circle; ``path_to_goal``
    (L, 2) ends at the goal point itself. ``cost_to_goal`` is inf (and ``path_to_goal`` empty) when
    the goal region can be reached but the goal point cannot (an obstacle inside the disk).
    """

    cost_to_region: float
    cost_to_goal: float
    path: np.ndarray
    path_to_goal: np.ndarray
    sides: int


@njit(cache=True, nogil=True)
def _segments_clear(
    a: np.ndarray, b: np.ndarray, means: np.ndarray, shapes: np.ndarray, radii: np.ndarray
) -> np.ndarray:
    """For each segment a[e]-b[e], True when it keeps clear of every grown risk domain.

    Compiled because the graph has thousands of candidate edges times B obstacles and a Python loop
    over the kernel pays call overhead per pair: measured 83 ms against 7 ms here for the paper
    scenario at 1024 sides (the whole solve takes about 60 ms).
    """
    n = a.shape[0]
    out = np.ones(n, dtype=np.bool_)
    for e in range(n):
        for i in range(means.shape[0]):
            if segment_hits(
                a[e, 0], a[e, 1], b[e, 0], b[e, 1], means[i, 0], means[i, 1],
                shapes[i, 0, 0], shapes[i, 0, 1], shapes[i, 1, 1], radii[i],
            ):  # fmt: skip
                out[e] = False
                break
    return out


def circumscribed_polygon(
    mean: np.ndarray, shape: np.ndarray, radius: float, sides: int, margin: float = 0.0
) -> np.ndarray:
    """CCW vertices (sides, 2) of a polygon containing {x : dist(x, ellipse(mean, shape)) <= r}.

    Side j lies on the tangent line n_j.x = h(n_j) + margin, n_j at angle 2 pi j / sides, where
    h(n) = n.mean + sqrt(n^T shape n) + radius is the grown ellipse's support function (m).
    """
    theta = 2.0 * np.pi * np.arange(sides) / sides
    normals = np.column_stack([np.cos(theta), np.sin(theta)])
    offsets = (
        normals @ mean
        + np.sqrt(np.einsum("ji,ik,jk->j", normals, shape, normals))
        + radius
        + margin
    )
    # Vertex j is where sides j and j+1 meet: solve [n_j; n_j+1] x = [c_j; c_j+1].
    n2 = np.roll(normals, -1, axis=0)
    c2 = np.roll(offsets, -1)
    det = normals[:, 0] * n2[:, 1] - normals[:, 1] * n2[:, 0]
    x = (offsets * n2[:, 1] - c2 * normals[:, 1]) / det
    y = (normals[:, 0] * c2 - n2[:, 0] * offsets) / det
    return np.column_stack([x, y])


def _clip_to_box(poly: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex CCW polygon to the box [[xmin, xmax], [ymin, ymax]]."""
    for axis in (0, 1):
        for sign, limit in ((1.0, bounds[axis, 1]), (-1.0, -bounds[axis, 0])):
            inside = sign * poly[:, axis] <= limit
            if inside.all():
                continue
            if not inside.any():
                return np.zeros((0, 2))
            out = []
            for j in range(len(poly)):
                p, q = poly[j], poly[(j + 1) % len(poly)]
                pin, qin = inside[j], inside[(j + 1) % len(poly)]
                if pin:
                    out.append(p)
                if pin != qin:
                    t = (limit - sign * p[axis]) / (sign * (q[axis] - p[axis]))
                    out.append(p + t * (q - p))
            poly = np.array(out)
    return poly


def _tangents(points: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Support vertices of the convex CCW polygon ``poly`` seen from each of ``points`` (K, 2).

    Returns (point index, vertex index) pairs: vertex j supports a line through the point when
    exactly one of its two sides faces the point. Also returns a mask of the points that see no side
    (inside or on the polygon), for which the caller connects every vertex instead.
    """
    m = len(poly)
    edges = np.roll(poly, -1, axis=0) - poly
    outward = np.column_stack([edges[:, 1], -edges[:, 0]])  # side normals of a CCW polygon
    offsets = np.einsum("ij,ij->i", outward, poly)
    ks, js, blind = [], [], np.zeros(len(points), dtype=bool)
    step = max(1, _CHUNK_ELEMENTS // max(m, 1))
    for lo in range(0, len(points), step):
        facing = points[lo : lo + step] @ outward.T > offsets
        k, j = np.nonzero(facing != np.roll(facing, 1, axis=1))
        ks.append(k + lo)
        js.append(j)
        blind[lo : lo + step] = ~facing.any(axis=1)
    return np.concatenate(ks), np.concatenate(js), blind


def _circle_crossings(poly: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Points (K, 2) where the polygon's sides cross the circle, with the side index in column 2."""
    a = poly
    e = np.roll(poly, -1, axis=0) - poly
    f = a - centre
    qa = np.einsum("ij,ij->i", e, e)
    qb = np.einsum("ij,ij->i", e, f)
    qc = np.einsum("ij,ij->i", f, f) - radius**2
    disc = qb**2 - qa * qc
    out = []
    for sign in (-1.0, 1.0):
        with np.errstate(invalid="ignore"):
            t = (-qb + sign * np.sqrt(disc)) / qa
        ok = (disc >= 0.0) & (t >= 0.0) & (t <= 1.0)
        idx = np.nonzero(ok)[0]
        out.append(np.column_stack([a[idx] + t[idx, None] * e[idx], idx]))
    return np.concatenate(out)


def reference_optimum(scenario: Scenario, sides: int = DEFAULT_SIDES) -> Optimum:
    """Shortest feasible path from ``scenario.start`` to the goal disk and to the goal point (m).

    ``sides`` is the number of sides of each circumscribed polygon (>= 8); the result is feasible
    and >= the true optimum, converging to it as O(1/sides^2). Raises ValueError for a scenario
    with moving obstacles, a start inside a grown risk domain, or no feasible path to the region.
    """
    if sides < 8:
        raise ValueError(f"sides must be >= 8, got {sides}")
    moving = [
        o.name or f"obstacles[{i}]" for i, o in enumerate(scenario.obstacles) if not o.is_static
    ]
    if moving:
        raise ValueError(
            f"reference_optimum handles static obstacles only; moving: {', '.join(moving)}"
        )
    bounds = np.asarray(scenario.bounds, dtype=float)
    start = np.asarray(scenario.start, dtype=float)
    goal = np.asarray(scenario.goal, dtype=float)
    goal_r = float(scenario.goal_radius)
    nobs = len(scenario.obstacles)
    means = np.array([o.mean for o in scenario.obstacles]).reshape(nobs, 2)
    shapes = np.array(
        [k * o.cov for o, k in zip(scenario.obstacles, scenario.thresholds, strict=True)]
    ).reshape(nobs, 2, 2)
    radii = np.array([float(o.radius) for o in scenario.obstacles])
    margin = 1e-9 * (1.0 + float(np.abs(bounds).max()))

    def clear(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _segments_clear(
            np.ascontiguousarray(a), np.ascontiguousarray(b), means, shapes, radii
        )

    if not clear(start[None], start[None])[0]:
        raise ValueError(f"start {start.tolist()} lies inside a grown risk domain")

    polys = [
        _clip_to_box(circumscribed_polygon(means[i], shapes[i], radii[i], sides, margin), bounds)
        for i in range(nobs)
    ]
    polys = [p for p in polys if len(p) >= 3]

    # Point nodes: start, goal point, and the points where polygon sides cross the goal circle.
    crossings, crossing_ends = [], []
    offset = 0
    for p in polys:
        c = _circle_crossings(p, goal, goal_r)
        crossings.append(c[:, :2])
        side = c[:, 2].astype(int)
        crossing_ends.append(np.column_stack([side, (side + 1) % len(p)]) + offset)
        offset += len(p)
    points = np.vstack([start, goal, *crossings])
    n_pts = len(points)
    poly_first = n_pts + np.cumsum([0] + [len(p) for p in polys])
    nodes = np.vstack([points, *polys]) if polys else points
    sink = len(nodes)

    pairs = [np.array([[0, 1]])]  # start - goal
    if n_pts > 2:
        on_circle = np.arange(2, n_pts)
        pairs.append(np.column_stack([np.zeros_like(on_circle), on_circle]))  # start - crossing
        ends = np.vstack(crossing_ends) + n_pts  # the two ends of the side each crossing lies on
        pairs.append(np.column_stack([np.repeat(on_circle, 2), ends.ravel()]))
    for q, poly in enumerate(polys):
        base = poly_first[q]
        m = len(poly)
        pairs.append(np.column_stack([base + np.arange(m), base + (np.arange(m) + 1) % m]))
        k, j, blind = _tangents(points, poly)
        pairs.append(np.column_stack([k, base + j]))
        for kb in np.nonzero(blind)[0]:
            pairs.append(np.column_stack([np.full(m, kb), base + np.arange(m)]))
        for p_idx in range(q + 1, len(polys)):
            other = polys[p_idx]
            k1, j1, _ = _tangents(other, poly)  # other's vertex k1 supports a line onto poly's j1
            k2, j2, _ = _tangents(poly, other)  # poly's vertex k2 onto other's j2
            mutual = np.intersect1d(k1 * m + j1, j2 * m + k2)
            pairs.append(np.column_stack([base + mutual % m, poly_first[p_idx] + mutual // m]))
    pairs = np.unique(np.sort(np.vstack(pairs), axis=1), axis=0)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    ok = clear(nodes[pairs[:, 0]], nodes[pairs[:, 1]])
    pairs = pairs[ok]
    lengths = np.linalg.norm(nodes[pairs[:, 0]] - nodes[pairs[:, 1]], axis=1)

    # Terminal legs into the goal disk: from every node straight toward the centre.
    to_centre = goal - nodes
    dist_c = np.linalg.norm(to_centre, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        entry = np.where(
            (dist_c > goal_r)[:, None], goal - goal_r * to_centre / dist_c[:, None], nodes
        )
    in_box = np.all((entry >= bounds[:, 0]) & (entry <= bounds[:, 1]), axis=1)
    term = np.nonzero(in_box & clear(nodes, entry))[0]
    term = term[term != 1]  # the goal point is inside the disk; it is not a waypoint to it
    term_cost = np.maximum(dist_c[term] - goal_r, 0.0)

    rows = np.concatenate([pairs[:, 0], pairs[:, 1], term])
    cols = np.concatenate([pairs[:, 1], pairs[:, 0], np.full(len(term), sink)])
    weights = np.concatenate([lengths, lengths, term_cost])
    # csgraph treats explicit zeros as missing edges; a tiny floor keeps zero-length legs.
    weights = np.maximum(weights, 1e-300)
    graph = coo_matrix((weights, (rows, cols)), shape=(sink + 1, sink + 1)).tocsr()
    dist, pred = dijkstra(graph, directed=True, indices=0, return_predecessors=True)

    def walk(target: int) -> list[int]:
        chain = [target]
        while chain[-1] != 0:
            chain.append(int(pred[chain[-1]]))
        return chain[::-1]

    if not np.isfinite(dist[sink]):
        raise ValueError("no feasible path from the start to the goal region")
    chain = walk(sink)
    path = nodes[chain[:-1]]
    if dist_c[chain[-2]] > goal_r:
        path = np.vstack([path, entry[chain[-2]]])
    if np.isfinite(dist[1]):
        path_to_goal = nodes[walk(1)]
        cost_to_goal = float(dist[1])
    else:
        path_to_goal = np.zeros((0, 2))
        cost_to_goal = float("inf")
    # Dijkstra needed a positive weight on the zero-length leg of a start already in the disk.
    cost_to_region = 0.0 if dist_c[0] <= goal_r else float(dist[sink])
    return Optimum(cost_to_region, cost_to_goal, path, path_to_goal, sides)
