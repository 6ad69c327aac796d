"""Deterministic zones: the airspace a route must keep to (ENU metres).

A zone is a simple polygon (vertices in order, not self-intersecting) or a circle, and it is an
``exclusion`` zone (never entered: a no-fly zone) or an ``inclusion`` zone (never left: the
flying area; with several, the vehicle must be inside every one of them, as ArduPilot's fence
checks them). Every zone is kept with a ``margin`` (m): the autopilot's own fence margin plus
the expected deviation from the path.

Zones take no share of the risk bound Delta: they are certain, and a route that passes these
checks never comes within ``margin`` of a zone's boundary on the wrong side.

The checks are exact and closed-form (no sampling). A straight segment whose two endpoints are
valid and that stays farther than ``margin`` from every polygon edge never crosses a boundary,
so it is inside or outside each polygon as its endpoints are: the segment is valid. Circles:
an exclusion circle needs the segment's distance to its centre above r + margin; an inclusion
circle needs both endpoints within r - margin (a disc is convex).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

KINDS = ("exclusion", "inclusion")


class ZoneBundle(NamedTuple):
    """The zones as the compiled checks read them (``zone_arrays``; ENU m); kinds are indices
    into ``KINDS`` (0 exclusion, 1 inclusion)."""

    edges: np.ndarray  # (E, 4) polygon edges as ax, ay, bx, by
    verts: np.ndarray  # (V, 2) polygon vertices
    start: np.ndarray  # (P + 1,) each polygon's first vertex; the last entry is V
    poly_kind: np.ndarray  # (P,)
    circles: np.ndarray  # (C, 3) as x, y, r
    circle_kind: np.ndarray  # (C,)
    margin_m: float


@dataclass(frozen=True)
class Zone:
    """A polygon ((N >= 3, 2) ENU m) or a circle (centre ENU m, radius m) that is an
    exclusion or an inclusion zone."""

    kind: str
    polygon: np.ndarray | None = None
    center: np.ndarray | None = None
    radius_m: float = 0.0
    name: str = ""

    def __post_init__(self) -> None:
        label = "zone" if not self.name else f"zone {self.name!r}"
        if self.kind not in KINDS:
            raise ValueError(f"{label}: kind must be one of {KINDS}, got {self.kind!r}")
        if (self.polygon is None) == (self.center is None):
            raise ValueError(f"{label}: give either a polygon or a circle")
        if self.polygon is not None:
            p = np.asarray(self.polygon, float)
            if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3 or not np.all(np.isfinite(p)):
                raise ValueError(
                    f"{label}: polygon must be >= 3 finite [x, y] vertices, got shape {p.shape}"
                )
            if _self_intersecting(p):
                raise ValueError(f"{label}: polygon edges cross each other")
            object.__setattr__(self, "polygon", p)
        else:
            c = np.asarray(self.center, float)
            if c.shape != (2,) or not np.all(np.isfinite(c)):
                raise ValueError(f"{label}: circle centre must be finite [x, y]")
            if not (math.isfinite(self.radius_m) and self.radius_m > 0.0):
                raise ValueError(f"{label}: circle radius must be > 0, got {self.radius_m}")
            object.__setattr__(self, "center", c)


def _self_intersecting(p: np.ndarray) -> bool:
    n = len(p)
    for i in range(n):
        a, b = p[i], p[(i + 1) % n]
        for j in range(i + 1, n):
            if (j + 1) % n == i or j == (i + 1) % n:
                continue  # neighbours share a vertex
            if _seg_seg_dist(a[0], a[1], b[0], b[1], *p[j], *p[(j + 1) % n]) == 0.0:
                return True
    return False


def zone_arrays(zones: Sequence[Zone], margin_m: float = 0.0) -> ZoneBundle:
    """The zone bundle the compiled checks read."""
    polys = [z for z in zones if z.polygon is not None]
    circles = [z for z in zones if z.center is not None]
    verts = np.concatenate([z.polygon for z in polys]) if polys else np.zeros((0, 2))
    start = np.zeros(len(polys) + 1, np.int64)
    start[1:] = np.cumsum([len(z.polygon) for z in polys])
    edges = np.zeros((len(verts), 4))
    for k, z in enumerate(polys):
        p = z.polygon
        edges[start[k] : start[k + 1]] = np.column_stack([p, np.roll(p, -1, axis=0)])
    return ZoneBundle(
        edges=np.ascontiguousarray(edges),
        verts=np.ascontiguousarray(verts),
        start=start,
        poly_kind=np.array([KINDS.index(z.kind) for z in polys], np.int64),
        circles=np.array([[*z.center, z.radius_m] for z in circles]).reshape(-1, 3),
        circle_kind=np.array([KINDS.index(z.kind) for z in circles], np.int64),
        margin_m=float(margin_m),
    )


@njit(cache=True, nogil=True)
def _seg_point_dist(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> float:
    dx, dy = bx - ax, by - ay
    L = dx * dx + dy * dy
    t = 0.0 if L <= 0.0 else min(1.0, max(0.0, ((px - ax) * dx + (py - ay) * dy) / L))
    return math.hypot(ax + t * dx - px, ay + t * dy - py)


@njit(cache=True, nogil=True)
def _cross(ox: float, oy: float, ax: float, ay: float, bx: float, by: float) -> float:
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@njit(cache=True, nogil=True)
def _seg_seg_dist(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, dx: float, dy: float
) -> float:
    """Distance between segments ab and cd (0 when they touch or cross)."""
    d1 = _cross(cx, cy, dx, dy, ax, ay)
    d2 = _cross(cx, cy, dx, dy, bx, by)
    d3 = _cross(ax, ay, bx, by, cx, cy)
    d4 = _cross(ax, ay, bx, by, dx, dy)
    if ((d1 > 0.0 and d2 < 0.0) or (d1 < 0.0 and d2 > 0.0)) and (
        (d3 > 0.0 and d4 < 0.0) or (d3 < 0.0 and d4 > 0.0)
    ):
        return 0.0  # a proper crossing
    return min(
        min(_seg_point_dist(cx, cy, dx, dy, ax, ay), _seg_point_dist(cx, cy, dx, dy, bx, by)),
        min(_seg_point_dist(ax, ay, bx, by, cx, cy), _seg_point_dist(ax, ay, bx, by, dx, dy)),
    )


@njit(cache=True, nogil=True)
def _inside(verts: np.ndarray, lo: int, hi: int, x: float, y: float) -> bool:
    """Point in polygon verts[lo:hi] (even-odd ray casting)."""
    inside = False
    j = hi - 1
    for i in range(lo, hi):
        xi, yi, xj, yj = verts[i, 0], verts[i, 1], verts[j, 0], verts[j, 1]
        if (yi > y) != (yj > y) and x < xi + (y - yi) * (xj - xi) / (yj - yi):
            inside = not inside
        j = i
    return inside


@njit(cache=True, nogil=True)
def zones_point_ok(zones, x: float, y: float) -> bool:
    """(x, y) is outside every exclusion zone and inside every inclusion zone, farther than
    the margin from each boundary."""
    verts, start, pkind = zones.verts, zones.start, zones.poly_kind
    edges, margin = zones.edges, zones.margin_m
    for k in range(pkind.shape[0]):
        if _inside(verts, start[k], start[k + 1], x, y) != (pkind[k] == 1):
            return False
        for e in range(start[k], start[k + 1]):
            if _seg_point_dist(edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3], x, y) <= margin:
                return False
    circles, ckind = zones.circles, zones.circle_kind
    for c in range(ckind.shape[0]):
        d = math.hypot(x - circles[c, 0], y - circles[c, 1])
        if ckind[c] == 0 and d <= circles[c, 2] + margin:
            return False
        if ckind[c] == 1 and d >= circles[c, 2] - margin:
            return False
    return True


@njit(cache=True, nogil=True)
def zones_segment_ok(zones, ax: float, ay: float, bx: float, by: float) -> bool:
    """The segment a -> b keeps to every zone with its margin (module docstring)."""
    # Every edge farther than the margin (this covers both endpoints' distances too): the
    # segment crosses no boundary, so b's side of each polygon is the whole segment's.
    edges, margin = zones.edges, zones.margin_m
    for e in range(edges.shape[0]):
        d = _seg_seg_dist(ax, ay, bx, by, edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3])
        if d <= margin:
            return False
    verts, start, pkind = zones.verts, zones.start, zones.poly_kind
    for k in range(pkind.shape[0]):
        if _inside(verts, start[k], start[k + 1], bx, by) != (pkind[k] == 1):
            return False
    circles, ckind = zones.circles, zones.circle_kind
    for c in range(ckind.shape[0]):
        cx, cy, r = circles[c, 0], circles[c, 1], circles[c, 2]
        if ckind[c] == 0 and _seg_point_dist(ax, ay, bx, by, cx, cy) <= r + margin:
            return False
        if ckind[c] == 1 and max(math.hypot(ax - cx, ay - cy), math.hypot(bx - cx, by - cy)) >= (
            r - margin
        ):
            return False
    return True


def zone_violation(zones: Sequence[Zone], margin_m: float, point: np.ndarray) -> str | None:
    """Why ``point`` breaks the first zone it breaks (with the margin), or None."""
    x, y = float(point[0]), float(point[1])
    for i, z in enumerate(zones):
        if not zones_point_ok(zone_arrays([z], margin_m), x, y):
            side = "inside" if z.kind == "exclusion" else "outside"
            name = z.name or f"zones[{i}]"
            return f"{side} {z.kind} zone {name} (or within {margin_m:g} m of its edge)"
    return None


def path_in_zones(zones: ZoneBundle, points: np.ndarray) -> int:
    """-1 when every leg of the path keeps to the zones, else the first leg that does not."""
    p = np.asarray(points, float)
    for i in range(len(p) - 1):
        if not zones_segment_ok(zones, p[i, 0], p[i, 1], p[i + 1, 0], p[i + 1, 1]):
            return i
    return -1


def point_in_zones(zones: ZoneBundle, point: np.ndarray) -> bool:
    return bool(zones_point_ok(zones, float(point[0]), float(point[1])))
