"""The audit of uploads (companion/guidance/audit.py) and the runner's guard before an upload.

Uploads come from the real decisions (``machine.decide``, as in test_machine.py) and are sent
by the real runner (``Companion._upload``) to a vehicle that only records what it is sent; the
event log is the file the runner writes, audited as ``ccrrt audit`` reads it.
"""

from __future__ import annotations

import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from companion.airspace import Airspace
from companion.apps.audit import main as audit_main
from companion.guidance.audit import AuditError, audit_file
from companion.guidance.events import (
    EventRecordError,
    event_json,
    obstacle_from_record,
    obstacle_record,
)
from companion.guidance.machine import Upload, decide
from companion.guidance.route_planning import check_route
from companion.guidance.runner import Companion
from companion.mavlink.link import MavLink
from companion.mavlink.mission_client import UploadReport
from companion.mavlink.mission_items import DO_CHANGE_SPEED, NAV_WAYPOINT
from planner.obstacles import ConstantVelocityObstacle
from planner.risk import RiskChecker
from planner.zones import Zone
from tests.test_machine import (
    answer,
    blocked,
    context,
    cruising,
    initial_state,
    io,
    observe,
    route,
    vehicle,
)


class RecordingVehicle:
    """A vehicle's mission store that keeps what it is sent (upload/download as MissionClient)."""

    def __init__(self) -> None:
        self.sent: list[list] = []
        self.stored: list = []

    def upload(self, items, deadline_s=None) -> UploadReport:
        self.sent.append(list(items))
        self.stored = list(items)
        return UploadReport(0.01, 0, len(items), 0, True)

    def download(self, mission_type=0) -> list:
        return list(self.stored)


def runner(tmp_path, ctx) -> Companion:
    """The runner with its event log in ``tmp_path``, its vehicle a ``RecordingVehicle``."""
    cfg = replace(ctx.cfg, loop=replace(ctx.cfg.loop, event_log=str(tmp_path / "events.jsonl")))
    c = Companion(cfg, None, MavLink(cfg.link))
    c.missions = RecordingVehicle()
    c.vehicle = SimpleNamespace(flavor=ctx.autopilot.flavor)
    c.ctx = ctx
    return c


def initial_upload(ctx) -> Upload:
    """The first upload of a flight on the ground (a straight route to the goal)."""
    s, acts = decide(initial_state(), observe(10.0, vehicle()), ctx)
    s, acts = answer(s, ctx, 10.0, vehicle(), value=route([[0.0, 0.0], [0.0, 795.0]], 23.0))
    (up,) = io(acts)
    assert isinstance(up, Upload) and up.check.free
    return up


def replan_upload(ctx) -> tuple[Upload, float]:
    """A replan in flight round an intruder parked on the route, leaving P 15 s late (a wait
    there): the upload and the intruder's picture time."""
    s, v = cruising(ctx, mode=ctx.autopilot.auto_mode)
    pic = blocked(30.0)
    s, acts = decide(s, observe(30.0, v, pic), ctx)
    if ctx.autopilot.uploads_in_place:  # ArduPilot: the hold at P first, then the plan
        s, acts = answer(s, ctx, 30.1, v, picture=pic)
    (plan,) = io(acts)
    p = plan.start_enu_m
    detour = [p, [450.0, 400.0], [0.0, 795.0]]
    s, acts = answer(s, ctx, 30.2, v, value=route(detour, plan.options[0][0] + 15.0), picture=pic)
    (up,) = io(acts)
    assert isinstance(up, Upload) and up.check.free and up.check.obstacles == 1
    return up, 30.2


def failing(up: Upload, ctx, t_s: float) -> Upload:
    """The same mission, its route checked against an intruder parked on its second leg."""
    pts = up.check.route.points_enu_m
    on_route = tuple(0.5 * (pts[-2] + pts[-1]))
    obstacles = blocked(t_s, at=on_route).at(up.epoch_s)
    r = up.check.route
    check = check_route(r.points_enu_m, r.times_s, obstacles, ctx.cfg.planning, ctx.airspace)
    assert not check.free
    return replace(up, check=check)


def events(tmp_path) -> list[dict]:
    return [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]


def write(tmp_path, evs) -> str:
    path = tmp_path / "edited.jsonl"
    path.write_text("".join(event_json(e) + "\n" for e in evs))
    return str(path)


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_every_upload_of_a_flight_passes_the_audit_from_its_log(tmp_path, flavor):
    ctx = context(flavor)
    c = runner(tmp_path, ctx)
    up, _ = replan_upload(ctx)
    for a in (initial_upload(ctx), up):
        assert c._upload(a).ok
    report = audit_file(tmp_path / "events.jsonl")
    assert [u.kind for u in report.uploads] == ["initial", "replan"]
    assert [u.passed for u in report.uploads] == [True, True], [str(u) for u in report.uploads]
    assert report.uploads[1].obstacles == 1 and report.uploads[1].samples > 1000
    assert report.summary()["verified"] == 2 and report.refused == 0
    assert audit_main([str(tmp_path / "events.jsonl")]) == 0


def test_a_hover_over_the_take_off_point_is_audited_as_uploaded(tmp_path):
    """A first route that waits 5 s over home after the climb: the take-off item and a
    waypoint there with its hold (param 1) make one vertex with a hover."""
    ctx = context()
    c = runner(tmp_path, ctx)
    s, acts = decide(initial_state(), observe(10.0, vehicle()), ctx)
    hover = route([[0.0, 0.0], [0.0, 795.0]], 23.0)
    hover = replace(hover, path_enu_m=hover.path_enu_m[[0, 0, 1]],
                    times_s=np.array([0.0, 5.0, 5.0 + hover.times_s[1]]))  # fmt: skip
    s, acts = answer(s, ctx, 10.0, vehicle(), value=hover)
    (up,) = io(acts)
    assert up.mission.holds_s[0] == 5.0 and up.mission.first_vertex == 0
    assert c._upload(up).ok
    (audit,) = audit_file(tmp_path / "events.jsonl").uploads
    assert audit.passed, str(audit)
    (event,) = [e for e in events(tmp_path) if e["event"] == "upload"]
    _edit_first_hold(event["mission_items"])
    (audit,) = audit_file(write(tmp_path, [event])).uploads
    assert [f.check for f in audit.findings] == ["timing"], str(audit)


def _edit_first_hold(items):
    k = next(i for i, it in enumerate(items) if it["command"] == NAV_WAYPOINT and it["seq"] > 0)
    items[k]["param1"] = 2.0


def test_the_guard_refuses_an_upload_whose_check_failed_and_sends_nothing(tmp_path):
    ctx = context()
    c = runner(tmp_path, ctx)
    up, t = replan_upload(ctx)
    result = c._upload(failing(up, ctx, t))
    assert not result.ok and result.error.startswith("refused: ")
    assert c.missions.sent == []  # nothing went to the vehicle
    (refused,) = [e for e in events(tmp_path) if e["event"] == "upload_refused"]
    assert refused["mission_id"] == up.mission.mission_id
    assert not [e for e in events(tmp_path) if e["event"] == "upload"]
    report = audit_file(tmp_path / "events.jsonl")
    assert report.refused == 1 and not report.uploads


def test_the_audit_fails_an_uploaded_route_through_a_recorded_risk_domain(tmp_path, capsys):
    """A check that says "free" of a route it failed (a fault in the deciding code): the
    guard lets it through, the vehicle holds it, and the audit, from the log, fails it with
    the leg, the time and the intruder."""
    ctx = context()
    c = runner(tmp_path, ctx)
    up, t = replan_upload(ctx)
    bad = failing(up, ctx, t)
    assert c._upload(replace(bad, check=replace(bad.check, free=True))).ok
    assert len(c.missions.sent) == 1
    (audit,) = audit_file(tmp_path / "events.jsonl").uploads
    assert not audit.passed
    exact = [f for f in audit.findings if f.check == "exact"]
    dense = [f for f in audit.findings if f.check == "dense"]
    assert len(exact) == 1 and exact[0].leg == bad.check.bad_leg
    assert exact[0].obstacle == "icao:ABCDEF" and dense and dense[0].obstacle == "icao:ABCDEF"
    r = bad.check.route
    lo, hi = up.epoch_s + r.times_s[dense[0].leg], up.epoch_s + r.times_s[dense[0].leg + 1]
    assert lo <= dense[0].t_s <= hi
    assert audit_main([str(tmp_path / "events.jsonl")]) == 1
    assert "FAILED" in capsys.readouterr().out


def test_the_dense_check_fails_what_a_faulty_exact_checker_passes(tmp_path, monkeypatch):
    ctx = context()
    c = runner(tmp_path, ctx)
    up, t = replan_upload(ctx)
    bad = failing(up, ctx, t)
    c._upload(replace(bad, check=replace(bad.check, free=True)))
    monkeypatch.setattr(RiskChecker, "path_free", lambda self, p, ts: (True, -1))
    (audit,) = audit_file(tmp_path / "events.jsonl").uploads
    assert [f.check for f in audit.findings] == ["dense"]


def _edit_speed(items):
    k = next(i for i, it in enumerate(items) if it["command"] == DO_CHANGE_SPEED)
    items[k]["param2"] *= 0.5


def _edit_hold(items):
    k = [i for i, it in enumerate(items) if it["command"] == NAV_WAYPOINT][-2]
    items[k]["param1"] += 5.0


def _edit_position(items):
    k = [i for i, it in enumerate(items) if it["command"] == NAV_WAYPOINT][-2]
    items[k]["y"] += 100  # degE7 of longitude: about 0.9 m east here


@pytest.mark.parametrize("edit", [_edit_speed, _edit_hold, _edit_position])
def test_the_audit_fails_an_upload_whose_items_differ_from_the_checked_route(tmp_path, edit):
    """The items as uploaded fly other times or places than the route the decision checked
    (a leg's speed, a hover, a waypoint): the audit rebuilds the route from the items."""
    ctx = context()
    c = runner(tmp_path, ctx)
    up, _ = replan_upload(ctx)
    assert c._upload(up).ok
    (event,) = [e for e in events(tmp_path) if e["event"] == "upload"]
    edit(event["mission_items"])
    (audit,) = audit_file(write(tmp_path, [event])).uploads
    assert not audit.passed
    assert {f.check for f in audit.findings} == {"timing"}, [str(f) for f in audit.findings]


def test_the_audit_checks_the_zones_in_force(tmp_path):
    """A route planned before a no-fly zone over it was recorded: the exact and the dense
    checks both name the zone."""
    ctx = context()
    c = runner(tmp_path, ctx)
    assert c._upload(initial_upload(ctx)).ok
    (event,) = [e for e in events(tmp_path) if e["event"] == "upload"]
    assert audit_file(write(tmp_path, [event])).uploads[0].passed
    wall = [[-50.0, 400.0], [50.0, 400.0], [50.0, 420.0], [-50.0, 420.0]]
    event["zones"] = [{"name": "wall", "kind": "exclusion", "polygon": wall}]
    (audit,) = audit_file(write(tmp_path, [event])).uploads
    assert {f.check for f in audit.findings} == {"exact", "dense"}
    assert all("wall" in str(f) for f in audit.findings)


def test_a_fenced_upload_records_its_zones_exactly(tmp_path):
    """Zones at full precision: a margin the route keeps by a hair is kept in the audit too."""
    ctx = context()
    area = Zone("inclusion", np.array([[-30.1234567, -50.0], [30.0, -50.0], [30.0, 900.0],
                                        [-30.1234567, 900.0]]), name="area")  # fmt: skip
    ctx = replace(ctx, airspace=Airspace((area,), 20.0))
    c = runner(tmp_path, ctx)
    assert c._upload(initial_upload(ctx)).ok
    (event,) = [e for e in events(tmp_path) if e["event"] == "upload"]
    assert event["zones"][0]["polygon"][0][0] == -30.1234567
    assert event["zone_margin_m"] == ctx.airspace.check_margin_m
    assert audit_file(tmp_path / "events.jsonl").uploads[0].passed


def test_obstacle_records_rebuild_the_obstacles_exactly():
    o = ConstantVelocityObstacle(
        np.array([1.0 / 3.0, 2.0, -3.5, 0.1]), np.diag([4.1, 4.2, 0.31, 0.32]) + 0.01, -0.7,
        0.0123, radius=50.5, alpha=0.011, name="icao:ABCDEF", manoeuvre_sigma_mps=3.3,
        manoeuvre_tau_s=21.0, cov_cap_s=15.0, mean_stop_s=16.0,
    )  # fmt: skip
    back = obstacle_from_record(json.loads(event_json(obstacle_record(o))))
    ts = np.linspace(-2.0, 60.0, 50)
    for a, b in zip(o.predict(ts), back.predict(ts), strict=True):
        assert np.array_equal(a, b)
    assert repr(back) == repr(o)
    with pytest.raises(EventRecordError, match=r"obstacles\[3\]\.type: unknown"):
        obstacle_from_record({"type": "kite"}, "obstacles[3]")
    with pytest.raises(EventRecordError, match=r"obstacles\[0\]: missing .*state_cov"):
        obstacle_from_record({"state": [0, 0, 0, 0], "t0_s": 0.0}, "obstacles[0]")


def test_an_unreadable_log_exits_2_naming_the_line_and_the_field(tmp_path, capsys):
    ctx = context()
    c = runner(tmp_path, ctx)
    assert c._upload(initial_upload(ctx)).ok
    (event,) = [e for e in events(tmp_path) if e["event"] == "upload"]
    del event["route_times_s"]
    path = write(tmp_path, [{"event": "connected"}, event])
    with pytest.raises(AuditError, match=r"line 2: upload event without \['route_times_s'\]"):
        audit_file(path)
    assert audit_main([path]) == 2
    assert "line 2" in capsys.readouterr().err
    (tmp_path / "bad.jsonl").write_text('{"event": "connected"}\n{"event": \n')
    assert audit_main([str(tmp_path / "bad.jsonl")]) == 2
    assert "line 2: not JSON" in capsys.readouterr().err
    assert audit_main([str(tmp_path / "missing.jsonl")]) == 2
