"""Independent dense checks of planned paths for the planner tests (numpy only)."""

import numpy as np


def dense_clearance(path, times, obstacles, thresholds, step=0.02):
    """Smallest (distance to risk domain - radius) over dense samples of a path flown in time.

    Each sample point (spacing ``step`` m) is compared with each obstacle's ellipse at that
    sample's time; the distance to the ellipse is measured to a dense sampling of its boundary.
    """
    worst = np.inf
    th = np.linspace(0.0, 2 * np.pi, 720, endpoint=False)
    circle = np.stack([np.cos(th), np.sin(th)], 1)
    for a, b, ta, tb in zip(path[:-1], path[1:], times[:-1], times[1:], strict=True):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
        s = np.linspace(0.0, 1.0, n)
        pts = a + s[:, None] * (b - a)
        ts = ta + s * (tb - ta)
        for obs, k in zip(obstacles, thresholds, strict=True):
            means, covs = obs.predict(ts)
            shapes = k * covs
            d = pts - means
            q = np.einsum("ni,nij,nj->n", d, np.linalg.inv(shapes), d)
            if np.any(q <= 1.0):
                return -np.inf
            chol = np.linalg.cholesky(shapes)
            rings = means[:, None, :] + np.einsum("mk,njk->nmj", circle, chol)
            dist = np.linalg.norm(rings - pts[:, None, :], axis=2).min(axis=1)
            worst = min(worst, float((dist - obs.radius).min()))
    return worst


def zone_clearance(zones, pts):
    """Signed distance (m) of each point (N, 2) to the nearest wrong side of the zones (> 0:
    keeps to every zone), by brute force over every polygon edge and circle (even-odd rule)."""
    worst = np.full(len(pts), np.inf)
    for z in zones:
        if z.polygon is not None:
            p = z.polygon
            a, b = p, np.roll(p, -1, axis=0)  # edges a -> b
            ab = b - a
            t = np.clip(np.einsum("nek,ek->ne", pts[:, None] - a, ab) / (ab**2).sum(1), 0, 1)
            d = np.linalg.norm(a + t[..., None] * ab - pts[:, None], axis=2).min(axis=1)
            y1, y2 = a[:, 1], b[:, 1]
            x_cross = a[:, 0] + (pts[:, 1:2] - y1) * ab[:, 0] / np.where(ab[:, 1] == 0, 1, ab[:, 1])
            hits = ((y1 > pts[:, 1:2]) != (y2 > pts[:, 1:2])) & (pts[:, 0:1] < x_cross)
            inside = hits.sum(axis=1) % 2 == 1
            ok = inside if z.kind == "inclusion" else ~inside
        else:
            r = np.hypot(*(pts - z.center).T)
            d = np.abs(r - z.radius_m)
            ok = (r < z.radius_m) if z.kind == "inclusion" else (r > z.radius_m)
        worst = np.minimum(worst, np.where(ok, d, -d))
    return worst
