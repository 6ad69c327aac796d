"""Exact geometry of points and segments against risk-domain ellipses grown by a radius.

An ellipse is given by its centre ``mu`` and shape matrix ``S = k Sigma`` (k = F^-1(1 - alpha, 2),
Eq. 9), so that it is {y : (y - mu)^T S^-1 (y - mu) <= 1}. A point or segment "hits" the grown risk
domain when its Euclidean distance to the ellipse is <= r. Everything is decided exactly, with no
sampling resolution:

* r = 0: along a segment a + s (b - a) the quadratic form is a quadratic in s, minimised in closed
  form (this is the segment-versus-unit-circle test in the ellipse's whitened frame).
* r > 0: the distance from a segment to a convex set is attained either at an endpoint or at an
  interior point whose closest ellipse point is the support point in the direction normal to the
  segment; that support point is closed-form (y* = mu -+ S n / sqrt(n^T S n)). Endpoint-to-ellipse
  distance is the root of a monotone convex secular equation in the Lagrange multiplier, solved by
  Newton's method from the left (monotone, no overshoot) to machine precision.

The scalar kernels are compiled with numba because the planner calls them hundreds of thousands of
times a second (a numpy call costs about a microsecond of overhead each, which alone would cap the
planner far below its 30 000 iterations/s target). The numpy functions at the end call the same
kernels; an independent brute-force check lives in the tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_NEWTON_ITERS = 60


@njit(cache=True, nogil=True, inline="always")
def _inv2(s11: float, s12: float, s22: float) -> tuple[float, float, float]:
    det = s11 * s22 - s12 * s12
    return s22 / det, -s12 / det, s11 / det


@njit(cache=True, nogil=True)
def point_ellipse_distance(
    px: float, py: float, mx: float, my: float, s11: float, s12: float, s22: float
) -> float:
    """Euclidean distance from (px, py) to the ellipse (mu, S); 0 inside. Metres."""
    i11, i12, i22 = _inv2(s11, s12, s22)
    dx = px - mx
    dy = py - my
    if i11 * dx * dx + 2.0 * i12 * dx * dy + i22 * dy * dy <= 1.0:
        return 0.0
    # Eigen-decomposition of the 2x2 shape matrix, closed form.
    half_tr = 0.5 * (s11 + s22)
    rad = math.sqrt(0.25 * (s11 - s22) ** 2 + s12 * s12)
    e1 = half_tr + rad
    e2 = half_tr - rad
    if rad == 0.0:
        ux, uy = 1.0, 0.0
    else:
        ax_, ay_ = s12, e1 - s11
        bx_, by_ = e1 - s22, s12
        if ax_ * ax_ + ay_ * ay_ >= bx_ * bx_ + by_ * by_:
            n = math.hypot(ax_, ay_)
            ux, uy = ax_ / n, ay_ / n
        else:
            n = math.hypot(bx_, by_)
            ux, uy = bx_ / n, by_ / n
    z1 = ux * dx + uy * dy
    z2 = -uy * dx + ux * dy
    # f(lam) = sum z_i^2 e_i / (e_i + lam)^2 - 1 is convex and decreasing for lam >= 0, f(0) > 0.
    lam = 0.0
    for _ in range(_NEWTON_ITERS):
        a1 = e1 + lam
        a2 = e2 + lam
        t1 = z1 * z1 * e1 / (a1 * a1)
        t2 = z2 * z2 * e2 / (a2 * a2)
        f = t1 + t2 - 1.0
        if f <= 1e-15:
            break
        df = -2.0 * (t1 / a1 + t2 / a2)
        step = -f / df
        lam += step
        if step <= 1e-16 * (1.0 + lam):
            break
    y1 = z1 * e1 / (e1 + lam)
    y2 = z2 * e2 / (e2 + lam)
    return math.hypot(z1 - y1, z2 - y2)


@njit(cache=True, nogil=True)
def segment_hits(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    mx: float,
    my: float,
    s11: float,
    s12: float,
    s22: float,
    r: float,
) -> bool:
    """True when some point of segment a-b lies within distance r of the ellipse (mu, S)."""
    i11, i12, i22 = _inv2(s11, s12, s22)
    ux = ax - mx
    uy = ay - my
    dx = bx - ax
    dy = by - ay
    qa = i11 * dx * dx + 2.0 * i12 * dx * dy + i22 * dy * dy
    qb = i11 * dx * ux + i12 * (dx * uy + dy * ux) + i22 * dy * uy
    qc = i11 * ux * ux + 2.0 * i12 * ux * uy + i22 * uy * uy
    s = 0.0
    if qa > 0.0:
        s = min(1.0, max(0.0, -qb / qa))
    if qa * s * s + 2.0 * qb * s + qc <= 1.0:
        return True
    if r <= 0.0:
        return False
    length = math.hypot(dx, dy)
    if length > 0.0:
        nx = -dy / length
        ny = dx / length
        h = math.sqrt(s11 * nx * nx + 2.0 * s12 * nx * ny + s22 * ny * ny)
        offset = nx * (mx - ax) + ny * (my - ay)
        if abs(offset) > h:
            sign = 1.0 if offset > 0.0 else -1.0
            # Support point of the ellipse facing the line, and where it projects on the segment.
            yx = mx - sign * (s11 * nx + s12 * ny) / h
            yy = my - sign * (s12 * nx + s22 * ny) / h
            sp = (dx * (yx - ax) + dy * (yy - ay)) / (length * length)
            if 0.0 <= sp <= 1.0:
                return abs(offset) - h <= r
    if point_ellipse_distance(ax, ay, mx, my, s11, s12, s22) <= r:
        return True
    return point_ellipse_distance(bx, by, mx, my, s11, s12, s22) <= r


def point_distance_to_ellipse(p: np.ndarray, mean: np.ndarray, shape: np.ndarray) -> float:
    """Distance (m) from point ``p`` to the ellipse {y: (y-mean)^T shape^-1 (y-mean) <= 1}."""
    return float(
        point_ellipse_distance(
            float(p[0]),
            float(p[1]),
            float(mean[0]),
            float(mean[1]),
            float(shape[0, 0]),
            float(shape[0, 1]),
            float(shape[1, 1]),
        )
    )


def segment_hits_ellipse(
    a: np.ndarray, b: np.ndarray, mean: np.ndarray, shape: np.ndarray, radius: float
) -> bool:
    """True when segment a-b comes within ``radius`` (m) of the ellipse (mean, shape)."""
    return bool(
        segment_hits(
            float(a[0]),
            float(a[1]),
            float(b[0]),
            float(b[1]),
            float(mean[0]),
            float(mean[1]),
            float(shape[0, 0]),
            float(shape[0, 1]),
            float(shape[1, 1]),
            float(radius),
        )
    )
