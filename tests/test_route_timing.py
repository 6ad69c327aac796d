"""Routes as flown from now, and the times and distances taken from them
(companion/guidance/route_timing.py): each function on hand-worked values."""

from __future__ import annotations

import numpy as np
import pytest

from companion.geodesy import EnuFrame
from companion.guidance import route_timing as rt
from companion.mavlink.mission_items import Mission, build_mission

HOME = (-35.363261, 149.165230, 584.0)


def mission(takeoff: bool = False) -> Mission:
    """(0, 0) -> (0, 100) -> (100, 100): 10 m/s into (0, 100), a 5 s hover there, then 5 m/s."""
    path = np.array([[0.0, 0.0], [0.0, 100.0], [100.0, 100.0]])
    return build_mission(path, EnuFrame(*HOME), HOME, 30.0, 10.0, 2.0, "land", "ardupilot",
                         takeoff, mission_id=3, holds_s=np.array([0.0, 5.0, 0.0]),
                         leg_speeds_mps=np.array([10.0, 5.0]))  # fmt: skip


def seq_of(m: Mission, vertex: int) -> int:
    """The seq of the waypoint that flies to ``vertex``."""
    return m.waypoint_seq[vertex - m.first_vertex]


def test_flight_and_climb_times():
    assert rt.flight_s(np.array([0.0, 0.0]), np.array([30.0, 40.0]), 10.0) == 5.0
    assert rt.climb_s(10.0, 30.0, 2.5) == 8.0
    assert rt.climb_s(-1.0, 30.0, 2.5) == 12.0  # below home (baro) counts as on the ground
    assert rt.climb_s(31.0, 30.0, 2.5) == 0.0


def test_mission_route_flies_to_the_current_vertex_then_the_missions_timing():
    m = mission()
    pos = np.array([0.0, 50.0])
    points, times = rt.mission_route(m, pos, seq_of(m, 1), now_s=100.0)
    # 50 m at 10 m/s to (0, 100), its 5 s hover, 100 m at 5 m/s.
    assert np.allclose(points, [[0, 50], [0, 100], [0, 100], [100, 100]])
    assert np.allclose(times, [0.0, 5.0, 10.0, 30.0])
    # The rest of a climb (7 s) where the vehicle is, then the leg at its speed: the climb
    # does not shorten the leg (it once replaced the leg's time, and a first leg of 800 m was
    # checked as flown in the climb's 11 s: a conflict during the climb went unseen).
    points, times = rt.mission_route(m, pos, seq_of(m, 1), 100.0, first_leg_s=7.0)
    assert np.allclose(points, [[0, 50], [0, 50], [0, 100], [0, 100], [100, 100]])
    assert np.allclose(times, [0.0, 7.0, 12.0, 17.0, 37.0])
    # No current item yet (seq < 0): from the mission's first vertex.
    points, _ = rt.mission_route(m, pos, -1, 100.0)
    assert np.allclose(points[1], [0.0, 0.0])


def test_mission_route_counts_only_what_is_left_of_a_hold_under_way():
    m = mission()
    there = np.array([0.0, 100.0])
    _, fresh = rt.mission_route(m, there, seq_of(m, 1), 100.0)
    assert np.allclose(fresh, [0.0, 0.0, 5.0, 25.0])
    # Arrived 2 s ago: 3 s of the hover left; a hold of another mission or vertex is not it.
    _, held = rt.mission_route(m, there, seq_of(m, 1), 100.0, at_vertex=(3, 1, 98.0))
    assert np.allclose(held, [0.0, 0.0, 3.0, 23.0])
    for other in ((4, 1, 98.0), (3, 2, 98.0)):
        _, times = rt.mission_route(m, there, seq_of(m, 1), 100.0, at_vertex=other)
        assert np.allclose(times, fresh)
    # Held longer than the hold: none of it is left (never negative).
    _, done = rt.mission_route(m, there, seq_of(m, 1), 100.0, at_vertex=(3, 1, 50.0))
    assert np.allclose(done, [0.0, 0.0, 0.0, 20.0])


def test_ground_route_waits_the_lead_at_home_then_flies_the_mission():
    m = mission(takeoff=True)
    points, times = rt.ground_route(m, np.array([0.0, 0.0]), lead_s=12.0)
    assert np.allclose(points[:2], [[0, 0], [0, 0]])
    assert times[0] == 0.0 and times[1] == 12.0
    assert times[2] == pytest.approx(12.0 + 10.0)  # 100 m at 10 m/s


def test_hold_route_hovers_at_the_point_until_the_departure():
    pos, p = np.array([0.0, 0.0]), np.array([0.0, 100.0])
    points, times = rt.hold_route(pos, p, 10.0, now_s=100.0, depart_s=120.0)
    assert np.allclose(points, [pos, p, p]) and np.allclose(times, [0.0, 10.0, 20.0])
    # Arriving after the departure time: it leaves at once.
    _, late = rt.hold_route(pos, p, 10.0, now_s=100.0, depart_s=105.0)
    assert np.allclose(late, [0.0, 10.0, 10.0])
    # Then the mission from its first vertex, leaving P at the departure.
    m = mission()
    points, times = rt.hold_route(pos, m.path_enu_m[0], 10.0, 100.0, 103.0, m)
    assert np.allclose(points[:3], [[0, 0], [0, 0], [0, 0]])
    assert np.allclose(times[:4], [0.0, 0.0, 3.0, 13.0])


def test_hover_route_arrives_and_hovers():
    pos = np.array([0.0, 0.0])
    points, times = rt.hover_route(pos, np.array([30.0, 40.0]), 10.0, hover_s=30.0)
    assert np.allclose(points, [[0, 0], [30, 40], [30, 40]]) and np.allclose(times, [0, 5, 35])
    _, here = rt.hover_route(pos, pos, 10.0, hover_s=30.0)
    assert np.allclose(here, [0.0, 1e-3, 30.0])  # times stay increasing


def test_candidate_route_from_the_ground_or_from_p():
    pos = np.array([0.0, -50.0])
    m = mission()
    ground = rt.candidate_route(True, m, 200.0, pos, 10.0, 100.0, takeoff_lead_s=12.0)
    expect = rt.ground_route(m, pos, 12.0)
    assert all(np.array_equal(a, b) for a, b in zip(ground, expect, strict=True))
    air = rt.candidate_route(False, m, 110.0, pos, 10.0, 100.0, takeoff_lead_s=12.0)
    expect = rt.hold_route(pos, m.path_enu_m[0], 10.0, 100.0, 110.0, m)
    assert all(np.array_equal(a, b) for a, b in zip(air, expect, strict=True))


def test_departure_is_due_the_flight_time_before_it():
    pos, p = np.array([0.0, 0.0]), np.array([0.0, 100.0])
    assert rt.departure_due_s(pos, p, depart_s=50.0, speed_mps=10.0) == 40.0


def test_replan_point_lies_beyond_the_latency_and_the_braking_distance():
    assert rt.brake_distance_m(10.0, 2.5) == 20.0
    route = (np.array([[0.0, 0.0], [0.0, 1000.0]]), np.array([0.0, 100.0]))
    # 2 s at 10 m/s, 20 m of braking, 5 m more.
    point = rt.replan_point(route, 10.0, latency_s=2.0, decel_mps2=2.5)
    assert np.allclose(point, [0.0, 20.0 + 20.0 + rt.REPLAN_POINT_MARGIN_M])
    short = (np.array([[0.0, 0.0], [0.0, 30.0]]), np.array([0.0, 3.0]))
    assert np.allclose(rt.replan_point(short, 10.0, 2.0, 2.5), [0.0, 30.0])


def test_heading_is_along_the_first_leg():
    route = (np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 10.0]]), np.array([0.0, 0.5, 1.1]))
    assert np.allclose(rt.heading(route), [0.6, 0.8])
    assert np.array_equal(rt.heading((np.array([[1.0, 1.0]]), np.array([0.0]))), [0.0, 0.0])
    still = (np.array([[1.0, 1.0], [1.0, 1.0]]), np.array([0.0, 5.0]))
    assert np.array_equal(rt.heading(still), [0.0, 0.0])


def test_positions_at_sample_the_route_in_time():
    route = (np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0]]), np.array([0.0, 1.0, 3.0]))
    ts, xs = rt.positions_at(route, 4)
    assert np.allclose(ts, [0.0, 1.0, 2.0, 3.0])
    assert np.allclose(xs, [[0, 0], [10, 0], [10, 0], [10, 0]])
