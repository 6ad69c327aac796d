"""Timed paths: where the vehicle is when, as the planner plans and the autopilot flies it.

A timed path is points (N, 2) (ENU m) with times (N,) (s, non-decreasing), flown straight and at
constant speed between consecutive points; two consecutive equal points are a hover from the
first time to the second. Missions carry the same thing as vertices with a hold time at each
(the hover before leaving it: NAV_WAYPOINT param 1) and a speed per leg (DO_CHANGE_SPEED).
"""

from __future__ import annotations

import numpy as np

_SAME_M = 1e-9


def path_times(points: np.ndarray, speed_mps: float, t0_s: float = 0.0) -> np.ndarray:
    """Arrival time (s) at each vertex flying the polyline at constant speed from t0_s."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return t0_s + np.concatenate([[0.0], np.cumsum(seg)]) / speed_mps


def path_length(points: np.ndarray) -> float:
    """Length (m) of a polyline (hovers add nothing)."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


def timed_path(
    vertices: np.ndarray, holds_s: np.ndarray, leg_speeds_mps: np.ndarray, t0_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(points, times) of a path that hovers ``holds_s[k]`` at vertex k before flying leg k at
    ``leg_speeds_mps[k]`` (a hold at the last vertex is kept too)."""
    vertices = np.asarray(vertices, float)
    pts, times = [vertices[0]], [float(t0_s)]
    t = float(t0_s)
    for k in range(len(vertices)):
        if holds_s[k] > 0.0:
            t += float(holds_s[k])
            pts.append(vertices[k])
            times.append(t)
        if k + 1 < len(vertices):
            t += float(np.hypot(*(vertices[k + 1] - vertices[k]))) / float(leg_speeds_mps[k])
            pts.append(vertices[k + 1])
            times.append(t)
    return np.array(pts).reshape(-1, 2), np.array(times)


def timed_legs(
    points: np.ndarray, times_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inverse of ``timed_path``: (vertices (M, 2), holds (M,) s, leg speeds (M-1,) m/s)."""
    points = np.asarray(points, float)
    vertices, holds, speeds = [points[0]], [0.0], []
    for k in range(1, len(points)):
        dt = float(times_s[k] - times_s[k - 1])
        d = float(np.hypot(*(points[k] - points[k - 1])))
        if d <= _SAME_M:
            holds[-1] += dt
            continue
        vertices.append(points[k])
        holds.append(0.0)
        speeds.append(d / dt if dt > 0 else np.inf)
    return np.array(vertices).reshape(-1, 2), np.array(holds), np.array(speeds)


def position_at(points: np.ndarray, times_s: np.ndarray, t_s: float) -> tuple[np.ndarray, int]:
    """Where the timed path is at ``t_s`` (clamped to its span), and the index k of the piece
    [k, k + 1] it is on (times_s[k] <= t_s)."""
    if t_s <= times_s[0]:
        return points[0].copy(), 0
    if t_s >= times_s[-1]:
        return points[-1].copy(), len(points) - 2
    k = int(np.searchsorted(times_s, t_s, side="right")) - 1
    span = times_s[k + 1] - times_s[k]
    f = (t_s - times_s[k]) / span if span > 0 else 0.0
    return points[k] + f * (points[k + 1] - points[k]), k
