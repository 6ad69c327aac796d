"""Reference optimum: the shortest feasible path length for static scenarios (ENU metres).

The feasible set is the box ``scenario.bounds`` minus every obstacle's grown risk domain
    G_i = {x : dist(x, E_i) <= r_i},   E_i = {y : (y - mu_i)^T (k_i Sigma_i)^-1 (y - mu_i) <= 1},
with k_i = F^-1(1 - alpha_i, 2) (Eq. 9) and r_i the obstacle's radius, intersected with the
deterministic zones kept with ``scenario.zone_margin_m`` = m (``planner.zones``): farther than m
from every polygon edge on the allowed side, farther than r + m from an exclusion circle's centre,
nearer than r - m to an inclusion circle's.

Method: a visibility graph over polygons that approximate every obstacle FROM THE FREE SIDE, so
that their vertices are feasible points and straight legs between them can pass the exact checks.

* Gaussian obstacles: each G_i is convex with support function h(n) = n.mu + sqrt(n^T k Sigma n)
  + r, so the intersection of the half-planes n_j.x <= h(n_j) + eps over ``sides`` equally spaced
  unit normals n_j is a CIRCUMSCRIBED convex polygon containing G_i, clipped to the box.
* Polygon zones (convex or not): with the forbidden side on the left (an exclusion polygon
  counter-clockwise, an inclusion polygon clockwise), every edge is offset to its right by
  m + eps. At a left turn, i.e. a convex corner of what is forbidden (an exclusion polygon's
  convex vertex, an inclusion polygon's reflex vertex seen from the inside), the true boundary of
  the margin region is an arc of radius m round the vertex spanning the turn; it is replaced by
  ceil(turn * sides / 2 pi) sides tangent to the circle of radius m + eps (a circumscribed
  polygon of that corner's circle, restricted to the arc), whose vertices are graph nodes. A
  shortest path never bends at the other corners (the free side is convex there), where the
  offset edges just meet; those meeting points are not nodes.
* Exclusion circles: a circumscribed polygon of radius r + m + eps with ``sides`` sides.
  Inclusion circles have a convex inside and carry no node (an inscribed polygon of radius
  r - m - eps only gives the goal-circle crossings below).

eps ~ 1e-9 of the scene's size keeps the approximations strictly on the free side. Graph nodes
are the start, the goal point, the Gaussian polygons' vertices, the zones' bend vertices that are
feasible points, and the points where a Gaussian polygon or a zone's outline crosses the goal
circle. Candidate edges are the ones a shortest path can use: outline sides, and straight legs
that are tangent at each end that is a vertex (the other end sees exactly one of the vertex's two
sides; a point that sees no side of a Gaussian polygon is joined to all its vertices). Among the
Gaussian polygons these are found per polygon (tangents from the points, mutual tangents); every
pair of a zone vertex with any node is tested by a compiled loop. EVERY candidate edge is then
checked exactly against every grown risk domain (``planner.geometry.segment_hits``) and every
zone (``planner.zones.zones_segment_ok`` over ``zone_arrays(scenario.zones,
scenario.zone_margin_m)``), with no sampling. Hence the returned path is feasible and its length
is >= the true optimum; the excess is O(1/sides^2) (about 1.5e-4 m at 256 sides, 1e-5 m at 1024
for the paper scenario, 2e-4 and 1.2e-5 m for the zones scenario of ``bench/plan_bench.py``;
round a zone corner of turn theta, k chain sides are longer than the arc by about
m theta^3 / (12 k^2); see ``tests/test_optimum.py``), so refining ``sides`` converges to the
optimum from above.

Goal region: the disk of ``goal_radius`` around the goal. A shortest path to it ends on the circle,
either on a straight leg aimed at the centre from its last vertex (cost |v - g| - R when that leg is
free) or, when the disk overlaps an obstacle or a zone's margin, where an approximating polygon
crosses the circle; both kinds of terminal edge are in the graph. Shortest paths: Dijkstra
(``scipy.sparse.csgraph``).

Where approximations overlap (two Gaussian polygons, a vertex in another obstacle's polygon or
in a zone's margin, a zone's polygon outside the box), a vertex inside another's approximation
takes no tangents to it or is dropped as infeasible. Such vertices sit in the thin gap between an
approximation and the region it approximates, which vanishes as ``sides`` grows; a passage
narrower than that gap is lost (only the Gaussian polygons are clipped to the box, so a squeeze
between a Gaussian obstacle and the box wall is kept). Every path found is still exactly feasible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from planner.geometry import segment_hits
from planner.scenario import Scenario
from planner.zones import Zone, ZoneBundle, zone_arrays, zones_segment_ok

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
    a: np.ndarray,
    b: np.ndarray,
    means: np.ndarray,
    shapes: np.ndarray,
    radii: np.ndarray,
    zones: ZoneBundle,
) -> np.ndarray:
    """For each segment a[e]-b[e], True when it keeps clear of every grown risk domain and keeps
    to every zone (``zones``: the ``planner.zones.zone_arrays`` bundle).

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
        if out[e]:
            out[e] = zones_segment_ok(zones, a[e, 0], a[e, 1], b[e, 0], b[e, 1])
    return out


@njit(cache=True, nogil=True, inline="always")
def _sees_one_side(before: np.ndarray, after: np.ndarray, x: float, y: float) -> bool:
    """(x, y) is on the free side (n.x > c) of exactly one of a vertex's two side lines."""
    return (before[0] * x + before[1] * y > before[2]) != (after[0] * x + after[1] * y > after[2])


@njit(cache=True, nogil=True)
def _tangent_pairs(
    nodes: np.ndarray, before: np.ndarray, after: np.ndarray, bends: np.ndarray, first: int
) -> np.ndarray:
    """Candidate edges (i, j), i < j, j >= ``first`` (the zone vertices, all bends): the segment
    is tangent at j, and at i too when node i is a polygon vertex (``bends[i]``).

    ``before`` / ``after`` (N, 3) hold each vertex's side lines n.x = c (free side n.x > c).
    Compiled: zone vertices times all nodes is about 10 million pairs (50 ms) for the zones
    scenario of ``bench/plan_bench.py`` at 1024 sides.
    """
    out = np.empty((1024, 2), np.int64)
    m = 0
    for j in range(first, nodes.shape[0]):
        for i in range(j):
            if not _sees_one_side(before[j], after[j], nodes[i, 0], nodes[i, 1]):
                continue
            if bends[i] and not _sees_one_side(before[i], after[i], nodes[j, 0], nodes[j, 1]):
                continue
            if m == out.shape[0]:
                grown = np.empty((2 * m, 2), np.int64)
                grown[:m] = out
                out = grown
            out[m, 0] = i
            out[m, 1] = j
            m += 1
    return out[:m]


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


def _side_lines(ring: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each ring point's side lines (n_x, n_y, c) (R, 3): the side before it and the side after.

    Side j runs ring[j] -> ring[j + 1] with n its right-hand normal (outward for a CCW polygon),
    so its free side is n.x > c.
    """
    edges = np.roll(ring, -1, axis=0) - ring
    normals = np.column_stack([edges[:, 1], -edges[:, 0]])
    after = np.column_stack([normals, np.einsum("ij,ij->i", normals, ring)])
    return np.roll(after, 1, axis=0), after


def _polygon_ring(
    poly: np.ndarray, exclusion: bool, offset: float, sides: int
) -> tuple[np.ndarray, np.ndarray]:
    """A polygon zone's margin boundary approximated from the free side (module docstring).

    ``offset`` = margin + eps (m). Returns the ring (R, 2) with the forbidden side on its left and
    which ring points are bend vertices (the arc chains' vertices, at the left turns).
    """
    twice_area = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    p = poly if (twice_area > 0.0) == exclusion else poly[::-1]
    d_in = p - np.roll(p, 1, axis=0)
    d_out = np.roll(p, -1, axis=0) - p
    n_in = np.column_stack([d_in[:, 1], -d_in[:, 0]]) / np.hypot(*d_in.T)[:, None]
    n_out = np.column_stack([d_out[:, 1], -d_out[:, 0]]) / np.hypot(*d_out.T)[:, None]
    cross = n_in[:, 0] * n_out[:, 1] - n_in[:, 1] * n_out[:, 0]
    turns = np.arctan2(cross, np.einsum("ij,ij->i", n_in, n_out))
    pts, bend = [], []
    for v, a, b, turn in zip(p, n_in, n_out, turns, strict=True):
        if turn > 0.0:
            # Tangent lines at normal angles phi_a + i turn / k (i = 0..k) meet at these k points.
            k = math.ceil(turn * sides / (2.0 * math.pi))
            phi = math.atan2(a[1], a[0]) + (np.arange(k) + 0.5) * turn / k
            reach = offset / math.cos(0.5 * turn / k)
            pts.append(v + reach * np.column_stack([np.cos(phi), np.sin(phi)]))
            bend.append(np.ones(k, dtype=bool))
        else:  # the two offset lines meet here
            pts.append((v + offset * (a + b) / (1.0 + a @ b))[None])
            bend.append(np.zeros(1, dtype=bool))
    return np.vstack(pts), np.concatenate(bend)


def _zone_rings(
    zones: tuple[Zone, ...], margin_m: float, sides: int, eps: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every zone's margin boundary approximated from the free side (module docstring): the ring
    (R, 2) in m and which of its points are bend vertices."""
    rings = []
    for z in zones:
        exclusion = z.kind == "exclusion"
        if z.polygon is not None:
            rings.append(_polygon_ring(z.polygon, exclusion, margin_m + eps, sides))
        elif exclusion:
            grown = z.radius_m + margin_m
            ring = circumscribed_polygon(z.center, np.zeros((2, 2)), grown, sides, eps)
            rings.append((ring, np.ones(sides, dtype=bool)))
        elif z.radius_m - margin_m - eps > 0.0:
            theta = 2.0 * np.pi * np.arange(sides) / sides
            inset = (z.radius_m - margin_m - eps) * np.column_stack([np.cos(theta), np.sin(theta)])
            rings.append((z.center + inset, np.zeros(sides, dtype=bool)))
    return rings


def _gaussian_tangents(points: np.ndarray, polys: list[np.ndarray], first: list[int]) -> list:
    """Candidate edges from the points to the Gaussian polygons' vertices and between polygons
    (global indices; polygon q's vertices start at ``first[q]``): point tangents (every vertex
    for a point that sees no side) and mutual tangents."""
    pairs = []
    for q, poly in enumerate(polys):
        base = first[q]
        m = len(poly)
        k, j, blind = _tangents(points, poly)
        pairs.append(np.column_stack([k, base + j]))
        for kb in np.nonzero(blind)[0]:
            pairs.append(np.column_stack([np.full(m, kb), base + np.arange(m)]))
        for p_idx in range(q + 1, len(polys)):
            other = polys[p_idx]
            k1, j1, _ = _tangents(other, poly)  # other's vertex k1 supports a line onto poly's j1
            k2, j2, _ = _tangents(poly, other)  # poly's vertex k2 onto other's j2
            mutual = np.intersect1d(k1 * m + j1, j2 * m + k2)
            pairs.append(np.column_stack([base + mutual % m, first[p_idx] + mutual // m]))
    return pairs


def _node_ids(kept: list[np.ndarray], first: int) -> list[np.ndarray]:
    """Per outline, each point's node index (numbered from ``first`` over the kept points of all
    outlines in order), or -1 where the point is not a node."""
    ids, n = [], first
    for keep in kept:
        idx = np.full(len(keep), -1)
        idx[keep] = n + np.arange(int(keep.sum()))
        n += int(keep.sum())
        ids.append(idx)
    return ids


def _outline_pairs(
    outlines: list[np.ndarray], ids: list[np.ndarray], crossings: list[np.ndarray], first: int
) -> list:
    """Outline sides between two nodes, and each goal-circle crossing (node indices from
    ``first``, outline by outline) to the node ends of the side it lies on."""
    pairs, k = [], first
    for outline, idx, c in zip(outlines, ids, crossings, strict=True):
        nxt = np.roll(idx, -1)
        both = (idx >= 0) & (nxt >= 0)
        pairs.append(np.column_stack([idx[both], nxt[both]]))
        side = c[:, 2].astype(int)
        ends = idx[np.column_stack([side, (side + 1) % len(outline)])]
        pairs.append(np.column_stack([np.repeat(k + np.arange(len(c)), 2), ends.ravel()]))
        k += len(c)
    return pairs


def _side_line_arrays(
    n_nodes: int, outlines: list[np.ndarray], ids: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Every node's side lines (N, 3) before and after it (``_side_lines``; zeros for points)."""
    before, after = np.zeros((n_nodes, 3)), np.zeros((n_nodes, 3))
    for outline, idx in zip(outlines, ids, strict=True):
        b, a = _side_lines(outline)
        keep = idx >= 0
        before[idx[keep]], after[idx[keep]] = b[keep], a[keep]
    return before, after


def reference_optimum(scenario: Scenario, sides: int = DEFAULT_SIDES) -> Optimum:
    """Shortest feasible path from ``scenario.start`` to the goal disk and to the goal point (m).

    ``sides`` is the resolution (>= 8): the number of sides of each circumscribed polygon, and of
    a full turn round a zone's corner; the result is feasible and >= the true optimum, converging
    to it as O(1/sides^2). Raises ValueError for a scenario with moving obstacles, a start inside a
    grown risk domain or a zone's margin, or no feasible path to the region.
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
    zones = zone_arrays(scenario.zones, scenario.zone_margin_m)
    margin = 1e-9 * (1.0 + float(np.abs(bounds).max()))

    def clear(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _segments_clear(
            np.ascontiguousarray(a), np.ascontiguousarray(b), means, shapes, radii, zones
        )

    def in_box(p: np.ndarray) -> np.ndarray:
        return np.all((p >= bounds[:, 0]) & (p <= bounds[:, 1]), axis=1)

    if not clear(start[None], start[None])[0]:
        raise ValueError(
            f"start {start.tolist()} lies inside a grown risk domain or a zone's margin"
        )

    # Outlines: the Gaussian polygons (every vertex a node), then the zone rings (their bend
    # points that are feasible are nodes).
    polys = [
        _clip_to_box(circumscribed_polygon(means[i], shapes[i], radii[i], sides, margin), bounds)
        for i in range(nobs)
    ]
    polys = [p for p in polys if len(p) >= 3]
    rings = _zone_rings(scenario.zones, scenario.zone_margin_m, sides, margin)
    outlines = polys + [ring for ring, _ in rings]
    kept = [np.ones(len(p), dtype=bool) for p in polys]
    kept += [bend & in_box(ring) & clear(ring, ring) for ring, bend in rings]

    # Nodes: start, goal point, the outlines' crossings of the goal circle, the outlines' nodes.
    crossings = [_circle_crossings(o, goal, goal_r) for o in outlines]
    points = np.vstack([start, goal, *(c[:, :2] for c in crossings)])
    n_pts = len(points)
    nodes = np.vstack([points, *(o[k] for o, k in zip(outlines, kept, strict=True))])
    sink = len(nodes)
    ids = _node_ids(kept, n_pts)
    zone_first = n_pts + sum(len(p) for p in polys)
    before, after = _side_line_arrays(sink, outlines, ids)
    bends = np.arange(sink) >= n_pts

    on_circle = np.arange(2, n_pts)
    pairs = [
        np.array([[0, 1]]),  # start - goal
        np.column_stack([np.zeros_like(on_circle), on_circle]),  # start - crossing
        *_outline_pairs(outlines, ids, crossings, 2),
        *_gaussian_tangents(points, polys, [int(i[0]) for i in ids[: len(polys)]]),
        _tangent_pairs(nodes, before, after, bends, zone_first),
    ]
    pairs = np.vstack(pairs)
    pairs = np.unique(np.sort(pairs[pairs.min(axis=1) >= 0], axis=1), axis=0)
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
    term = np.nonzero(in_box(entry) & clear(nodes, entry))[0]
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
