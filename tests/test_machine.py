"""The replanning loop's decisions (companion/guidance/machine.py), one transition at a time.

Pure: no socket, no clock, no planner run. A "blocked" picture is an intruder parked on the
route; a clear one has no traffic. Plans are answered with hand-made ``RoutePlan`` values.
Every decision of every test is also checked to record each phase change it makes, with why.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from companion.airspace import Airspace
from companion.config import CompanionConfig
from companion.geodesy import EnuFrame
from companion.guidance.decision_base import DecisionBase
from companion.guidance.machine import (
    AUTOPILOTS,
    Arm,
    Context,
    Disarm,
    Hold,
    LoopState,
    Notify,
    Observation,
    Phase,
    Plan,
    Record,
    Result,
    SetCurrent,
    SetMode,
    Takeoff,
    Upload,
    VehicleView,
    initial_state,
    leave_actions,
)
from companion.guidance.machine import decide as machine_decide
from companion.guidance.route_planning import RoutePlan
from companion.traffic.picture import TrafficPicture
from planner.obstacles import ConstantVelocityObstacle

HOME = (-35.363261, 149.165230, 584.0)
GOAL = np.array([0.0, 800.0])
CLEAR = TrafficPicture(0.0)


def blocked(t_s: float, at=(0.0, 400.0)) -> TrafficPicture:
    """An intruder hovering on the route (vehicle time ``t_s``)."""
    parked = ConstantVelocityObstacle(
        np.array([*at, 0.0, 0.0]),
        np.diag([4.0, 4.0, 1e-4, 1e-4]),
        0.0,
        1e-4,
        radius=50.0,
        name="icao:ABCDEF",
    )
    return TrafficPicture(t_s, (parked,), frozenset({"icao:ABCDEF"}))


def decide(state: LoopState, obs: Observation, ctx: Context):
    """``machine.decide``, checking that each phase change it made is recorded once ("phase":
    from, to, a reason), in order, from the phase it was given to the one it returns."""
    new, actions = machine_decide(state, obs, ctx)
    changes = [a.fields for a in actions if isinstance(a, Record) and a.event == "phase"]
    walked = [state.phase.value] + [c["to"] for c in changes]
    assert [c["from"] for c in changes] == walked[:-1], changes
    assert walked[-1] == new.phase.value, (changes, new.phase)
    assert all(c["why"] and c["from"] != c["to"] for c in changes), changes
    return new, actions


def phase_changes(actions) -> list[tuple[str, str]]:
    return [(a.fields["from"], a.fields["to"]) for a in actions
            if isinstance(a, Record) and a.event == "phase"]  # fmt: skip


def context(flavor: str = "ardupilot", fly: bool = True, **loop) -> Context:
    cfg = CompanionConfig()
    cfg = replace(cfg, loop=replace(cfg.loop, **loop))
    return Context(cfg, AUTOPILOTS[flavor], EnuFrame(*HOME), HOME, GOAL, fly, 1.0)


def vehicle(pos=(0.0, 0.0, 0.0), mode="GUIDED", armed=False, on_ground=True, seq=0, speed=0.0):
    return VehicleView(mode, armed, on_ground, np.array(pos, float), speed, seq)


def observe(t, v, picture=CLEAR, results=()) -> Observation:
    return Observation(t, t, 1.0, v, replace(picture, t_s=t), tuple(results))


def io(actions):
    return [a for a in actions if not isinstance(a, Record | Notify)]


def route(path, epoch, feasible=True) -> RoutePlan:
    path = np.asarray(path, float)
    times = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]) / 10
    return RoutePlan(feasible, path, times, epoch, float(times[-1] * 10), 0.01, 100, 1,
                     None if feasible else "no path")  # fmt: skip


def answer(state, ctx, t, v, ok=True, value=None, picture=CLEAR, error=None):
    """Feed back the result of the action awaited."""
    r = Result(state.pending, ok, error, value, t)
    return decide(state, observe(t, v, picture, [r]), ctx)


def on_ground_with_mission(ctx, t=10.0):
    """Settled, planned and uploaded: a verified mission straight to the goal, on the ground."""
    s = initial_state()
    v = vehicle()
    s, acts = decide(s, observe(t, v), ctx)
    (plan,) = io(acts)
    assert isinstance(plan, Plan) and plan.kind == "initial"
    s, acts = answer(s, ctx, t, v, value=route([[0.0, 0.0], [0.0, 795.0]], t + 13))
    (up,) = io(acts)
    assert isinstance(up, Upload) and up.check.free
    s, acts = answer(s, ctx, t, v)
    assert s.phase is Phase.GROUND and s.mission is not None
    return s


def cruising(ctx, t=30.0, pos=(0.0, 100.0, 30.0), mode="AUTO"):
    s = on_ground_with_mission(ctx)
    return replace(s, phase=Phase.CRUISE, mission_started=True), vehicle(
        pos, mode, armed=True, on_ground=False, seq=2, speed=10.0
    )


def test_settling_waits_for_the_traffic_picture_before_the_first_plan():
    ctx = context(settle_s=5.0)
    s, acts = decide(initial_state(), observe(3.0, vehicle()), ctx)
    assert s.phase is Phase.SETTLING and not io(acts)
    s, acts = decide(s, observe(6.5, vehicle()), ctx)
    assert [type(a) for a in io(acts)] == [Plan]


def test_on_the_ground_a_new_route_is_uploaded_directly_without_holding():
    """Disarmed on the ground nothing flies the mission: upload at once (no Hold, no mode)."""
    ctx = context(fly=False)
    s = on_ground_with_mission(ctx)
    s, acts = decide(s, observe(12.0, vehicle(), blocked(12.0)), ctx)
    (plan,) = io(acts)
    assert isinstance(plan, Plan)
    detour = [[0.0, 0.0], [400.0, 400.0], [0.0, 795.0]]
    s, acts = answer(s, ctx, 12.0, vehicle(), value=route(detour, 25.0), picture=blocked(12.0))
    assert [type(a) for a in io(acts)] == [Upload]


def test_no_route_on_the_ground_does_not_arm_and_tries_again_later():
    ctx = context(fly=True)
    s = on_ground_with_mission(ctx)
    s, acts = decide(s, observe(12.0, vehicle(), blocked(12.0, at=(0.0, 30.0))), ctx)
    assert [type(a) for a in io(acts)] == [Plan]
    s, acts = answer(s, ctx, 12.0, vehicle(), value=route([[0, 0], [0, 1]], 20.0, False))
    assert not io(acts) and any(isinstance(a, Notify) for a in acts)
    assert s.retry_at_s > 12.0
    s, acts = decide(s, observe(12.5, vehicle(), blocked(12.5, at=(0.0, 30.0))), ctx)
    assert not io(acts)  # waiting out the pause: no arming, no plan
    s, acts = decide(s, observe(s.retry_at_s + 0.1, vehicle(), blocked(14.0, (0.0, 30.0))), ctx)
    assert [type(a) for a in io(acts)] == [Plan]


def test_arms_only_after_the_route_passes_again_and_disarms_when_takeoff_is_refused():
    ctx = context(fly=True)
    s = on_ground_with_mission(ctx)
    s, acts = decide(s, observe(12.0, vehicle(mode="STABILIZE")), ctx)
    assert io(acts) == [SetMode("GUIDED")]
    s, acts = answer(s, ctx, 12.0, vehicle())
    assert io(acts) == [Arm()]
    s, acts = answer(s, ctx, 12.0, vehicle(armed=True))
    assert io(acts) == [Takeoff(30.0)]
    s, acts = answer(s, ctx, 12.0, vehicle(armed=True), ok=False, error="refused")
    assert io(acts) == [Disarm()]  # never left armed on the ground
    assert s.phase is Phase.GROUND and s.retry_at_s > 12.0


def test_guided_takeoff_enters_the_mission_mode_once_off_the_ground():
    ctx = context(fly=True)
    s = on_ground_with_mission(ctx)
    s, _ = decide(s, observe(12.0, vehicle()), ctx)
    s, _ = answer(s, ctx, 12.0, vehicle())
    s, acts = answer(s, ctx, 12.0, vehicle(armed=True))
    assert s.phase is Phase.TAKEOFF and io(acts) == []  # climbing: nothing more to ask yet
    records = [a for a in acts if isinstance(a, Record)]
    assert [a.event for a in records] == ["phase", "takeoff"]
    assert (records[0].fields["from"], records[0].fields["to"]) == ("ground", "takeoff")
    climbing = vehicle((0.0, 0.0, 5.0), "GUIDED", armed=True, on_ground=False)
    s, acts = decide(s, observe(14.0, climbing), ctx)
    first = s.mission.items[1].seq
    assert io(acts) == [SetCurrent(first)]
    s, acts = answer(s, ctx, 14.0, climbing)
    assert io(acts) == [SetMode("AUTO")]
    s, acts = answer(s, ctx, 14.0, climbing)
    assert s.mission_started


def test_a_replan_during_a_guided_takeoff_still_enters_the_mission_mode():
    """ArduCopter climbs in GUIDED; a route that fails its check then is replanned and
    uploaded, and the vehicle must still be put in AUTO at its departure (it once hovered in
    GUIDED for the rest of the flight, the loop believing it cruised)."""
    ctx = context(fly=True)
    s = on_ground_with_mission(ctx)
    s, _ = decide(s, observe(12.0, vehicle()), ctx)
    s, _ = answer(s, ctx, 12.0, vehicle())
    s, _ = answer(s, ctx, 12.0, vehicle(armed=True))
    assert s.phase is Phase.TAKEOFF and not s.mission_started
    climbing = vehicle((0.0, 0.0, 2.0), "GUIDED", armed=True, on_ground=False)
    pic = blocked(13.0, at=(0.0, 300.0))
    s, acts = decide(s, observe(13.0, climbing, pic), ctx)
    (plan,) = io(acts)
    assert isinstance(plan, Plan) and plan.kind == "replan"
    detour = [[0.0, 0.0], [300.0, 300.0], [0.0, 795.0]]
    s, acts = answer(s, ctx, 13.1, climbing, value=route(detour, 16.0), picture=pic)
    (up,) = io(acts)
    assert isinstance(up, Upload)
    s, acts = answer(s, ctx, 13.2, climbing, picture=pic)
    assert s.phase is Phase.DEPART and s.depart_s == 16.0
    up_there = replace(climbing, pos_enu_m=np.array([0.0, 0.0, 30.0]))
    s, acts = decide(s, observe(16.01, up_there, pic), ctx)
    assert io(acts) == [SetCurrent(s.mission.resume_seq)]
    s, acts = answer(s, ctx, 16.02, up_there, picture=pic)
    assert io(acts) == [SetMode("AUTO")]
    s, acts = answer(s, ctx, 16.03, up_there, picture=pic)
    assert s.phase is Phase.CRUISE and s.mission_started


def test_an_unsafe_route_in_auto_on_ardupilot_holds_before_any_upload():
    ctx = context()
    s, v = cruising(ctx)
    pic = blocked(30.0)
    s, acts = decide(s, observe(30.0, v, pic), ctx)
    (hold,) = io(acts)
    assert isinstance(hold, Hold) and s.phase is Phase.HOLD
    assert 100.0 < hold.point_enu_m[1] < 400.0  # ahead on the route, short of the intruder
    s, acts = answer(s, ctx, 30.1, v, picture=pic)  # hold accepted: now plan
    (plan,) = io(acts)
    assert isinstance(plan, Plan) and len(plan.options) == 3  # now, and two waits at P


def test_a_refused_hold_falls_back_to_brake_then_rtl_then_says_so():
    ctx = context()
    s, v = cruising(ctx)
    pic = blocked(30.0)
    s, _ = decide(s, observe(30.0, v, pic), ctx)
    s, acts = answer(s, ctx, 30.1, v, ok=False, error="DO_SET_MODE refused", picture=pic)
    assert io(acts) == [SetMode("BRAKE")]
    s, acts = answer(s, ctx, 30.2, v, ok=False, error="unsupported", picture=pic)
    assert io(acts) == [SetMode("RTL")]
    s, acts = answer(s, ctx, 30.3, v, ok=False, error="unsupported", picture=pic)
    assert not io(acts) and not any(isinstance(a, Upload) for a in acts)
    assert any(isinstance(a, Notify) and "cannot stop" in a.text for a in acts)


def test_brake_accepted_replans_from_where_it_stops():
    ctx = context()
    s, v = cruising(ctx)
    pic = blocked(30.0)
    s, _ = decide(s, observe(30.0, v, pic), ctx)
    s, _ = answer(s, ctx, 30.1, v, ok=False, error="refused", picture=pic)
    s, acts = answer(s, ctx, 30.2, v, picture=pic)
    (plan,) = io(acts)
    assert isinstance(plan, Plan)
    assert plan.start_enu_m[1] == pytest.approx(100.0 + 10.0**2 / (2 * 2.5))


def test_px4_in_mission_mode_uploads_without_holding_and_flies_the_new_mission():
    ctx = context("px4")
    s, v = cruising(ctx, mode="MISSION")
    pic = blocked(30.0)
    s, acts = decide(s, observe(30.0, v, pic), ctx)
    (plan,) = io(acts)
    assert isinstance(plan, Plan) and len(plan.options) == 1  # no waits without a hold
    p = plan.start_enu_m
    detour = [p, [400.0, 400.0], [0.0, 795.0]]
    s, acts = answer(s, ctx, 30.1, v, value=route(detour, plan.options[0][0]), picture=pic)
    assert [type(a) for a in io(acts)] == [Upload]
    s, acts = answer(s, ctx, 30.2, v, picture=pic)
    assert s.phase is Phase.CRUISE and not io(acts)


def _replanned_with_a_wait(ctx, wait_s=15.0):
    s, v = cruising(ctx)
    pic = blocked(30.0)
    s, _ = decide(s, observe(30.0, v, pic), ctx)
    s, acts = answer(s, ctx, 30.1, v, picture=pic)
    (plan,) = io(acts)
    p = plan.start_enu_m
    depart = plan.options[0][0] + wait_s
    detour = [p, [450.0, 400.0], [0.0, 795.0]]
    s, acts = answer(s, ctx, 30.2, v, value=route(detour, depart), picture=pic)
    s, acts = answer(s, ctx, 30.3, v, picture=pic)
    return s, v, pic, depart


def test_a_route_that_waits_holds_at_p_until_its_departure_is_due():
    ctx = context()
    s, v, pic, depart = _replanned_with_a_wait(ctx)
    assert s.phase is Phase.DEPART and s.depart_s == depart
    at_p = replace(v, pos_enu_m=np.array([*s.mission.path_enu_m[0], 30.0]), speed_mps=0.0)
    s, acts = decide(s, observe(depart - 5.0, at_p, pic), ctx)
    assert not io(acts)  # not yet
    s, acts = decide(s, observe(depart + 0.01, at_p, pic), ctx)
    assert io(acts) == [SetCurrent(s.mission.resume_seq)]
    s, acts = answer(s, ctx, depart + 0.02, at_p, picture=pic)
    assert io(acts) == [SetMode("AUTO")]
    s, acts = answer(s, ctx, depart + 0.03, at_p, picture=pic)
    assert s.phase is Phase.CRUISE


def test_a_resumed_mission_is_held_before_an_upload_even_before_telemetry_shows_it():
    """The resume's AUTO is accepted, the heartbeat in hand still says GUIDED, and the route
    fails its check in the same decision: ArduPilot writes an upload in place, so the vehicle
    must be held first (a lossy link once flew a half-written mission this way)."""
    ctx = context()
    s, v, pic, depart = _replanned_with_a_wait(ctx)
    at_p = replace(v, pos_enu_m=np.array([*s.mission.path_enu_m[0], 30.0]), mode="GUIDED")
    at_p = replace(at_p, mode_mono_s=depart)  # the last heartbeat: before the resume
    s, acts = decide(s, observe(depart + 0.01, at_p, pic), ctx)
    s, acts = answer(s, ctx, depart + 0.02, at_p, picture=pic)
    assert io(acts) == [SetMode("AUTO")]
    unsafe = blocked(depart + 0.04, at=tuple(s.mission.path_enu_m[1]))
    s, acts = answer(s, ctx, depart + 0.03, at_p, picture=pic)
    assert s.phase is Phase.CRUISE
    s, acts = decide(s, observe(depart + 0.04, at_p, unsafe), ctx)  # the next tick
    assert s.phase is Phase.HOLD and [type(a) for a in io(acts)] == [Hold]
    # Once a heartbeat newer than the ACK says GUIDED (the pilot, say), telemetry wins.
    s2 = replace(s, phase=Phase.CRUISE, replan=None, pending=None)
    newer = replace(at_p, mode_mono_s=depart + 0.5)
    s2, acts = decide(s2, observe(depart + 0.6, newer, unsafe), ctx)
    assert not any(isinstance(a, Hold) for a in io(acts))


def test_a_waiting_route_that_fails_its_check_replans_from_p():
    ctx = context()
    s, v, pic, depart = _replanned_with_a_wait(ctx)
    p = s.mission.path_enu_m[0]
    at_p = replace(v, pos_enu_m=np.array([*p, 30.0]), speed_mps=0.0, mode="GUIDED")
    worse = blocked(40.0, at=(p[0] + 20.0, p[1] + 60.0))
    s, acts = decide(s, observe(40.0, at_p, worse), ctx)
    (plan,) = io(acts)
    assert isinstance(plan, Plan) and np.allclose(plan.start_enu_m, p)


def test_failed_uploads_are_retried_after_growing_pauses_then_the_safe_action():
    ctx = context()
    s, v = cruising(ctx)
    pic = blocked(30.0)
    s, _ = decide(s, observe(30.0, v, pic), ctx)
    s, acts = answer(s, ctx, 30.1, v, picture=pic)
    p = io(acts)[0].start_enu_m
    s, acts = answer(s, ctx, 30.2, v, value=route([p, [450.0, 400.0], [0, 795.0]], 33.0),
                     picture=pic)  # fmt: skip
    t, pauses = 30.3, []
    for _ in range(ctx.cfg.mission.upload_retries):
        s, acts = answer(s, ctx, t, v, ok=False, error="timeout", picture=pic)
        assert not io(acts)
        pauses.append(s.candidate.retry_at_s - t)
        t = s.candidate.retry_at_s + 0.01
        s, acts = decide(s, observe(t, v, pic), ctx)
        assert [type(a) for a in io(acts)] == [Upload]
    assert pauses == sorted(pauses) and pauses[-1] > pauses[0]
    s, acts = answer(s, ctx, t, v, ok=False, error="timeout", picture=pic)
    assert s.phase is Phase.NO_ROUTE and s.candidate is None
    # The safe action: hold, here at P, where the vehicle already holds (a checked point).
    assert not io(acts) and s.hold_point is not None
    assert any(isinstance(a, Notify) and "no safe route" in a.text for a in acts)


def _no_route_in_flight(ctx):
    """Cruising, the route blocked, held at P, and the replan from P finds nothing."""
    s, v = cruising(ctx)
    pic = blocked(30.0)
    s, _ = decide(s, observe(30.0, v, pic), ctx)
    s, acts = answer(s, ctx, 30.1, v, picture=pic)
    p = io(acts)[0].start_enu_m
    s, acts = answer(s, ctx, 30.2, v, value=route([p, p], 33.0, feasible=False), picture=pic)
    no_path = [a.fields for a in acts if isinstance(a, Record) and a.event == "no_path"]
    return s, io(acts), no_path


def test_no_route_with_rally_flies_to_the_nearest_rally_point_that_passes_the_check():
    # The nearest rally point sits by the parked intruder (its approach fails the check); the
    # next one west of the route is clear; the far one is not chosen.
    rally = ((0.0, 380.0), (-300.0, 150.0), (600.0, -400.0))
    ctx = context(no_path_action="rally")
    ctx = replace(ctx, airspace=Airspace(rally_enu_m=rally))
    s, acts, no_path = _no_route_in_flight(ctx)
    (hold,) = acts
    assert isinstance(hold, Hold) and np.allclose(hold.point_enu_m, rally[1])
    assert s.phase is Phase.NO_ROUTE and no_path[0]["action"] == "rally"
    assert no_path[0]["hold_checked"] is True


def test_no_route_with_rally_and_no_safe_rally_point_holds_instead():
    ctx = context(no_path_action="rally")
    ctx = replace(ctx, airspace=Airspace(rally_enu_m=((0.0, 380.0),)))
    s, acts, no_path = _no_route_in_flight(ctx)
    assert no_path[0]["action"] == "hold" and s.hold_point is not None
    assert not np.allclose(s.hold_point, (0.0, 380.0))


def wide(t_s: float, at, turn_rps: float | None = None) -> TrafficPicture:
    """An intruder hovering at ``at`` known only to 150 m: no hold within 400 m passes;
    ``turn_rps``: the turn rate its track has been flying (the picture's)."""
    cov = np.diag([150.0**2, 150.0**2, 1e-4, 1e-4])
    parked = ConstantVelocityObstacle(np.array([*at, 0.0, 0.0]), cov, 0.0, radius=50.0,
                                      name="icao:ABCDEF")  # fmt: skip
    turns = {} if turn_rps is None else {"icao:ABCDEF": turn_rps}
    return TrafficPicture(t_s, (parked,), frozenset({"icao:ABCDEF"}), turn_rates_rps=turns)


def test_with_no_hold_that_passes_and_no_escape_the_vehicle_holds_where_the_bound_is_least():
    """``loop.escape`` off (the default): the candidate with the smallest risk bound, which
    is the worst step's, here now, where every candidate starts: a tie, kept by the current
    hold point. The vehicle stays 50 m from the intruder; the escape (next test) leaves."""
    ctx = context()
    s, v = cruising(ctx)
    pic = wide(30.0, (0.0, 150.0))
    s, acts = decide(s, observe(30.0, v, pic), ctx)
    (hold,) = io(acts)
    s, acts = answer(s, ctx, 30.1, v, picture=pic)
    (plan,) = io(acts)
    s, acts = answer(s, ctx, 30.2, v, value=route([plan.start_enu_m] * 2, 33.0, feasible=False),
                     picture=pic)  # fmt: skip
    no_path = [a.fields for a in acts if isinstance(a, Record) and a.event == "no_path"]
    assert s.phase is Phase.NO_ROUTE and no_path[-1]["hold_checked"] is False
    assert not s.escaping and not io(acts) and np.allclose(s.hold_point, hold.point_enu_m)
    s, acts = decide(s, observe(31.0, v, pic), ctx)  # the next attempt: a plan, no escape
    assert [type(a) for a in io(acts)] == [Plan]


def test_with_no_hold_that_passes_the_vehicle_escapes_steers_again_and_plans_on_the_way():
    ctx = context(escape=True)
    s, v = cruising(ctx)  # at (0, 100), flying north
    pic = wide(30.0, (0.0, 150.0))
    s, acts = decide(s, observe(30.0, v, pic), ctx)
    for _ in range(4):  # the trigger's hold here, then plans that find nothing
        (a,) = io(acts)
        if isinstance(a, Hold) and s.escaping:
            break
        value = route([a.start_enu_m] * 2, 33.0, feasible=False) if isinstance(a, Plan) else None
        s, acts = answer(s, ctx, 30.1, v, value=value, picture=pic)
    no_path = [a.fields for a in acts if isinstance(a, Record) and a.event == "no_path"]
    assert s.phase is Phase.NO_ROUTE and no_path[-1]["hold_checked"] is False and s.escaping
    # The escape: as far from the intruder as a candidate goes (400 m, straight away from it).
    (hold,) = io(acts)
    assert np.allclose(hold.point_enu_m, [0.0, -300.0])
    s, acts = answer(s, ctx, 30.2, v, picture=pic)
    # The intruder is now south of the vehicle: the next attempt steers the escape north.
    pic = wide(31.0, (0.0, -100.0))
    s, acts = decide(s, observe(31.0, v, pic), ctx)
    (hold,) = io(acts)
    escape = [a.fields for a in acts if isinstance(a, Record) and a.event == "escape"]
    assert isinstance(hold, Hold) and hold.point_enu_m[1] > 400.0 and escape
    s, acts = answer(s, ctx, 31.1, v, picture=pic)
    # The same picture: no new escape; the plan starts on the way there, a latency ahead.
    s, acts = decide(s, observe(33.0, v, pic), ctx)
    (plan,) = io(acts)
    lead = ctx.cfg.loop.initial_latency_s * ctx.cfg.planning.cruise_speed_mps
    assert isinstance(plan, Plan) and plan.kind == "replan"
    assert np.isclose(np.hypot(*(plan.start_enu_m - v.pos_enu_m[:2])), lead)
    assert plan.start_enu_m[1] > v.pos_enu_m[1]  # toward the escape point
    assert plan.options[0][0] == pytest.approx(33.0 + ctx.cfg.loop.initial_latency_s, abs=0.01)


def circling(t_s: float, at, turn_rps: float) -> TrafficPicture:
    """``wide``'s intruder hovering at (0, 150), and a glider at ``at`` that has been turning
    at ``turn_rps`` (the picture's turn rate), flying east at 30 m/s."""
    pic = wide(t_s, (0.0, 150.0))
    glider = ConstantVelocityObstacle(np.array([*at, 30.0, 0.0]), np.diag([100.0, 100.0, 1.0, 1.0]),
                                      0.0, radius=50.0, name="icao:C1C1C1")  # fmt: skip
    return replace(pic, obstacles=(*pic.obstacles, glider),
                   track_ids=pic.track_ids | {"icao:C1C1C1"},
                   turn_rates_rps={"icao:C1C1C1": turn_rps})  # fmt: skip


def no_hold_passes(ctx, pic):
    """Cruising, then the trigger's hold and plans that find nothing until no hold passes."""
    s, v = cruising(ctx)
    s, acts = decide(s, observe(30.0, v, pic), ctx)
    no_path = []
    for _ in range(4):
        no_path += [a.fields for a in acts if isinstance(a, Record) and a.event == "no_path"]
        if no_path and no_path[-1]["hold_checked"] is False:
            break
        (a,) = io(acts)
        value = route([a.start_enu_m] * 2, 33.0, feasible=False) if isinstance(a, Plan) else None
        s, acts = answer(s, ctx, 30.1, v, value=value, picture=pic)
    assert s.phase is Phase.NO_ROUTE and no_path[-1]["hold_checked"] is False
    return s, v


@pytest.mark.parametrize(("turn_rps", "at", "limit", "escapes"),
                         [(0.15, (400.0, 150.0), 0.1, True), (-0.15, (400.0, 150.0), 0.1, True),
                          (0.05, (400.0, 150.0), 0.1, False), (0.15, (400.0, 150.0), 0.0, False),
                          (0.15, (0.0, 20000.0), 0.1, False)])  # fmt: skip
def test_with_no_hold_that_passes_a_circling_intruder_within_reach_is_escaped_by_default(
    turn_rps, at, limit, escapes
):
    """``loop.escape`` off: the vehicle escapes all the same while a track within reach (it
    and the vehicle could meet within the escape's 70 s) has been turning at least
    ``loop.escape_turn_rps`` (circling), either way; not for a course change (0.05 rad/s),
    nor for a glider circling 20 km away, nor with the limit at 0."""
    ctx = context(escape_turn_rps=limit)
    s, _ = no_hold_passes(ctx, circling(30.0, at, turn_rps))
    assert s.escaping is escapes


def test_an_escape_from_a_circling_intruder_lasts_until_it_stops_circling():
    """The measured turn rate wavers about the limit: once escaping, the vehicle goes on
    escaping at 0.09 rad/s (no switching between the escape and the least-risk hold), and
    holds as for any other aircraft once the rate is below 0.08 (stopped circling)."""
    ctx = context()
    s, v = no_hold_passes(ctx, circling(30.0, (400.0, 150.0), 0.15))
    assert s.escaping
    s, acts = decide(s, observe(31.0, v, circling(31.0, (400.0, 150.0), 0.09)), ctx)
    assert s.escaping and s.phase is Phase.NO_ROUTE
    s, acts = decide(s, observe(32.0, v, circling(32.0, (400.0, 150.0), 0.07)), ctx)
    assert not s.escaping and s.phase is Phase.NO_ROUTE


def test_a_vehicle_the_pilot_flies_in_another_mode_is_not_held_nor_resumed():
    ctx = context()
    s, v = cruising(ctx, mode="LOITER")
    pic = blocked(30.0)
    s, acts = decide(s, observe(30.0, v, pic), ctx)
    (plan,) = io(acts)
    assert isinstance(plan, Plan)
    p = plan.start_enu_m
    s, acts = answer(s, ctx, 30.1, v, value=route([p, [450.0, 400.0], [0, 795.0]], 33.0),
                     picture=pic)  # fmt: skip
    s, acts = answer(s, ctx, 30.2, v, picture=pic)
    assert s.phase is Phase.CRUISE and not io(acts)


def test_landing_away_from_the_goal_ends_the_flight():
    ctx = context()
    s, v = cruising(ctx)
    s, acts = decide(s, observe(40.0, replace(v, armed=False, on_ground=True)), ctx)
    assert s.phase is Phase.DONE and not s.stats.reached_goal


def test_reaching_the_goal_lands_then_is_done():
    ctx = context()
    s, v = cruising(ctx)
    there = replace(v, pos_enu_m=np.array([0.0, 798.0, 30.0]))
    s, _ = decide(s, observe(120.0, there), ctx)
    assert s.phase is Phase.LANDING and s.stats.reached_goal
    s, _ = decide(s, observe(140.0, replace(there, on_ground=True, armed=False)), ctx)
    assert s.phase is Phase.DONE


def test_decisions_are_pure():
    """The same state and observation give the same decision, and the input is unchanged."""
    ctx = context()
    s, v = cruising(ctx)
    obs = observe(30.0, v, blocked(30.0))
    before = repr(s)
    a = decide(s, obs, ctx)
    b = decide(s, obs, ctx)
    assert repr(a) == repr(b) and repr(s) == before


def test_initial_state_is_settling():
    assert initial_state() == LoopState(Phase.SETTLING)


def test_no_arming_while_the_start_reads_are_under_way_then_arms_once_they_are_done():
    """A plan and its upload go ahead before the vehicle's fence is known; arming waits."""
    ctx = replace(context(fly=True), airspace_pending=True)
    s = on_ground_with_mission(ctx)
    s, acts = decide(s, observe(12.0, vehicle()), ctx)
    assert not io(acts) and not s.armed_by_us
    s, acts = decide(s, observe(12.5, vehicle()), replace(ctx, airspace_pending=False))
    assert io(acts) == [Arm()]


def test_leaving_the_vehicle_when_stopped_depends_on_where_it_is():
    ctx = context(fly=True)
    s = on_ground_with_mission(ctx)
    assert leave_actions(s, observe(12.0, vehicle()))[0] == []  # disarmed: untouched
    s, acts = decide(s, observe(12.0, vehicle()), ctx)
    s, acts = answer(s, ctx, 12.0, vehicle(armed=True))  # armed by us, still on the ground
    assert s.armed_by_us
    actions, said = leave_actions(s, observe(12.1, vehicle(armed=True)))
    assert actions == [Disarm()] and said.startswith("disarmed")
    # Armed by someone else on the ground: left as it is.
    assert leave_actions(replace(s, armed_by_us=False), observe(12.1, vehicle(armed=True)))[0] == []
    # Flying our mission: hold where it is; held already by us: left holding.
    s, v = cruising(ctx)
    (hold,), said = leave_actions(s, observe(30.0, v))
    assert isinstance(hold, Hold) and np.allclose(hold.point_enu_m, v.pos_enu_m[:2])
    assert leave_actions(replace(s, stopped=True), observe(30.0, v))[0] == []
    assert leave_actions(replace(s, phase=Phase.LANDING), observe(30.0, v))[0] == []


def test_every_phase_change_of_a_flight_is_recorded_with_why():
    """Settle, plan, upload, arm, take off, climb into the mission, meet traffic, hold, replan,
    wait at P, depart, reach the goal, land: one "phase" record per change, in order."""
    ctx = context(fly=True)
    seen: list[tuple[str, str]] = []
    s, v = initial_state(), vehicle()
    s, acts = decide(s, observe(10.0, v), ctx)  # settled: the first plan
    seen += phase_changes(acts)
    s, acts = answer(s, ctx, 10.0, v, value=route([[0.0, 0.0], [0.0, 795.0]], 23.0))
    s, acts = answer(s, ctx, 10.0, v)  # uploaded
    s, acts = decide(s, observe(12.0, v), ctx)  # the route passes again: GUIDED, arm, take off
    for armed in (False, True, True):
        s, acts = answer(s, ctx, 12.0, vehicle(armed=armed))
        seen += phase_changes(acts)
    climbing = vehicle((0.0, 0.0, 5.0), "GUIDED", armed=True, on_ground=False)
    s, _ = decide(s, observe(14.0, climbing), ctx)
    s, _ = answer(s, ctx, 14.0, climbing)
    s, _ = answer(s, ctx, 14.0, climbing)  # in AUTO
    up = vehicle((0.0, 100.0, 29.0), "AUTO", armed=True, on_ground=False, seq=2, speed=10.0)
    s, acts = decide(s, observe(30.0, up), ctx)
    seen += phase_changes(acts)
    pic = blocked(31.0)
    s, acts = decide(s, observe(31.0, up, pic), ctx)  # the route fails: hold at P
    seen += phase_changes(acts)
    s, acts = answer(s, ctx, 31.1, up, picture=pic)
    p = io(acts)[0].start_enu_m
    depart = 50.0
    s, _ = answer(s, ctx, 31.2, up, value=route([p, [450.0, 400.0], [0, 795.0]], depart),
                  picture=pic)  # fmt: skip
    s, acts = answer(s, ctx, 31.3, up, picture=pic)  # uploaded: wait at P
    seen += phase_changes(acts)
    at_p = replace(up, pos_enu_m=np.array([*p, 30.0]), mode="GUIDED", speed_mps=0.0)
    s, _ = decide(s, observe(depart + 0.01, at_p, pic), ctx)
    s, _ = answer(s, ctx, depart + 0.02, at_p, picture=pic)
    s, acts = answer(s, ctx, depart + 0.03, at_p, picture=pic)  # resumed
    seen += phase_changes(acts)
    there = replace(at_p, pos_enu_m=np.array([0.0, 798.0, 30.0]), mode="AUTO")
    s, acts = decide(s, observe(120.0, there), ctx)
    seen += phase_changes(acts)
    s, acts = decide(s, observe(140.0, replace(there, armed=False, on_ground=True)), ctx)
    seen += phase_changes(acts)
    assert seen == [
        ("settling", "ground"),
        ("ground", "takeoff"),
        ("takeoff", "cruise"),
        ("cruise", "hold"),
        ("hold", "depart"),
        ("depart", "cruise"),
        ("cruise", "landing"),
        ("landing", "done"),
    ]
    assert s.phase is Phase.DONE


def test_the_phase_changes_only_through_enter_which_records_it():
    d = DecisionBase(initial_state(), observe(0.0, vehicle()), context())
    with pytest.raises(ValueError, match="enter"):
        d.set(phase=Phase.GROUND)
    d.enter(Phase.SETTLING, "already there")  # no change, no record
    d.enter(Phase.GROUND, "settled")
    assert d.state.phase is Phase.GROUND
    assert d.actions == [Record("phase", {"from": "settling", "to": "ground", "why": "settled"})]
