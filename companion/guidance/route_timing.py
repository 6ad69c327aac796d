"""Routes as the vehicle will fly them from now, and the times and distances the loop's
decisions take from them: pure functions over plain values (a mission, positions, speeds,
vehicle times), no state and no clock.

Frames and units: positions are ENU metres around home, horizontal (the first two axes);
speeds m/s; "vehicle time" is seconds on the vehicle's clock (``Observation.t_s``); a route is
(points (N, 2), times (N,)) with times in seconds from now, its first point where the vehicle
is. A repeated point is a hover (``planner.timing``).
"""

from __future__ import annotations

import numpy as np

from companion.guidance.route_planning import along_route
from companion.mavlink.mission_items import Mission

REPLAN_POINT_MARGIN_M = 5.0
"""How much farther than its latency and braking distance the replan point P lies (m)."""

Route = tuple[np.ndarray, np.ndarray]
"""(points (N, 2) ENU m, times (N,) s from now)."""


def flight_s(from_enu_m: np.ndarray, to_enu_m: np.ndarray, speed_mps: float) -> float:
    """Seconds to fly straight between two points (ENU m) at ``speed_mps``."""
    return float(np.hypot(*(to_enu_m - from_enu_m))) / speed_mps


def climb_s(alt_rel_m: float, route_alt_rel_m: float, climb_mps: float) -> float:
    """Seconds until a vehicle at ``alt_rel_m`` (m above home; on the ground or climbing)
    reaches the route altitude, climbing at ``climb_mps``."""
    return max(route_alt_rel_m - max(alt_rel_m, 0.0), 0.0) / climb_mps


def mission_route(
    mission: Mission,
    pos_enu_m: np.ndarray,
    mission_seq: int,
    now_s: float,
    at_vertex: tuple[int, int, float] | None = None,
    first_leg_s: float | None = None,
) -> Route:
    """The rest of ``mission`` as the vehicle at ``pos_enu_m`` will fly it from now: to the
    vertex it flies to while item ``mission_seq`` is current (the first one when < 0), at that
    leg's speed, after ``first_leg_s`` seconds where it is when given (the rest of a climb
    there); what is left of its hold there; then the mission's own timing. ``at_vertex``
    (mission id, vertex, vehicle time of arrival): the vehicle holds at that vertex since then,
    so less of the hold is left (vehicle time ``now_s``)."""
    k = mission.target_vertex(mission_seq) if mission_seq >= 0 else mission.first_vertex
    t_k = flight_s(pos_enu_m, mission.path_enu_m[k], mission.speed_into(k))
    climb = [] if first_leg_s is None else [first_leg_s]
    pts, times = mission.timed_path(k, t_k + sum(climb))
    held = at_vertex
    if held is not None and held[:2] == (mission.mission_id, k) and mission.hold_at(k) > 0:
        spent = min(now_s - held[2], mission.hold_at(k))
        times = np.concatenate([times[:1], times[1:] - spent])
    start = np.repeat(np.asarray(pos_enu_m, float)[None, :2], 1 + len(climb), axis=0)
    return np.vstack([start, pts]), np.concatenate([[0.0], climb, times])


def ground_route(mission: Mission, pos_enu_m: np.ndarray, lead_s: float) -> Route:
    """A ground mission's route if the vehicle took off now: ``lead_s`` seconds at home
    (arming, the climb), then the mission from its first vertex."""
    pts, times = mission.timed_path(0, lead_s)
    return np.vstack([pos_enu_m, pts]), np.concatenate([[0.0], times])


def hold_route(
    pos_enu_m: np.ndarray,
    point_enu_m: np.ndarray,
    speed_mps: float,
    now_s: float,
    depart_s: float,
    mission: Mission | None = None,
) -> Route:
    """Straight to ``point_enu_m`` at ``speed_mps``, a hover there until vehicle time
    ``depart_s`` (none if the vehicle arrives later), then ``mission`` from its first vertex;
    without a mission the hover ends the route. ``now_s``: vehicle time now."""
    t_arr = flight_s(pos_enu_m, point_enu_m, speed_mps)
    t_dep = max(t_arr, depart_s - now_s)
    if mission is None:
        return np.vstack([pos_enu_m, point_enu_m, point_enu_m]), np.array([0.0, t_arr, t_dep])
    pts, times = mission.timed_path(0, t_dep)
    return (
        np.vstack([pos_enu_m, point_enu_m, pts]),
        np.concatenate([[0.0, t_arr], times]),
    )


def hover_route(
    pos_enu_m: np.ndarray, point_enu_m: np.ndarray, speed_mps: float, hover_s: float
) -> Route:
    """Straight to ``point_enu_m`` at ``speed_mps`` and a hover of ``hover_s`` seconds there
    (the route a hold point or a rally point is checked on; arrival at least 1 ms from now)."""
    t_arr = flight_s(pos_enu_m, point_enu_m, speed_mps)
    points = np.vstack([pos_enu_m, point_enu_m, point_enu_m])
    return points, np.array([0.0, max(t_arr, 1e-3), t_arr + hover_s])


def candidate_route(
    from_ground: bool,
    mission: Mission,
    depart_s: float,
    pos_enu_m: np.ndarray,
    speed_mps: float,
    now_s: float,
    takeoff_lead_s: float,
) -> Route:
    """The route of a mission about to be uploaded, as it would be flown from now: from the
    ground, ``ground_route`` after ``takeoff_lead_s``; in the air, ``hold_route`` to its first
    point, leaving it at vehicle time ``depart_s``."""
    if from_ground:
        return ground_route(mission, pos_enu_m, takeoff_lead_s)
    return hold_route(pos_enu_m, mission.path_enu_m[0], speed_mps, now_s, depart_s, mission)


def departure_due_s(
    pos_enu_m: np.ndarray, point_enu_m: np.ndarray, depart_s: float, speed_mps: float
) -> float:
    """Vehicle time to resume the mission so that, flying to its first point at ``speed_mps``,
    the vehicle leaves that point at vehicle time ``depart_s``."""
    return depart_s - flight_s(pos_enu_m, point_enu_m, speed_mps)


def brake_distance_m(speed_mps: float, decel_mps2: float) -> float:
    """Metres to stop from ``speed_mps`` at a constant ``decel_mps2``."""
    return speed_mps * speed_mps / (2.0 * decel_mps2)


def replan_point(route: Route, speed_mps: float, latency_s: float, decel_mps2: float) -> np.ndarray:
    """P: the point on ``route`` that the vehicle, flying it at ``speed_mps``, passes after the
    replan latency (``latency_s``, vehicle s) and its braking distance, plus
    ``REPLAN_POINT_MARGIN_M``: still cruising when the new mission takes over (ENU m; the
    route's end when it is shorter)."""
    ahead_m = speed_mps * latency_s + brake_distance_m(speed_mps, decel_mps2)
    point, _ = along_route(route[0], ahead_m + REPLAN_POINT_MARGIN_M)
    return point


def heading(route: Route) -> np.ndarray:
    """The unit vector (ENU) along the route's first leg; zero when it has none."""
    points = route[0]
    d = points[1] - points[0] if len(points) > 1 else np.zeros(2)
    n = float(np.hypot(*d))
    return d / n if n > 0 else np.zeros(2)


def positions_at(route: Route, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` times evenly over the route (s from now) and the positions there (n, 2)."""
    points, times = route
    ts = np.linspace(times[0], times[-1], n)
    xs = np.column_stack([np.interp(ts, times, points[:, 0]), np.interp(ts, times, points[:, 1])])
    return ts, xs
