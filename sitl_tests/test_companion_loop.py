"""The companion flown end to end against the simulated autopilot over UDP (issue 5).

Each test starts its own sim process (free loopback port, stopped afterwards) through
``companion.apps.demo.run_demo`` and judges the flight by the sim's truth file, not the companion's
belief.
"""

from __future__ import annotations

import json
import re
from dataclasses import replace

import numpy as np
import pytest

from companion.apps.demo import DEFAULT_HOME, SCENARIOS, DemoScenario, run_demo
from companion.config import CompanionConfig
from companion.geodesy import EnuFrame
from sitl_tests.audit_checks import assert_audited

SPEEDUP = 20.0


def _fly(tmp_path, scenario, speedup=SPEEDUP, max_s=600.0, cfg=None, **kw):
    cfg = cfg or CompanionConfig()
    return run_demo(scenario, speedup, 1, cfg, tmp_path, max_s=max_s, **kw)


def _uploads(events):
    return [e for e in events if e["event"] == "upload"]


def _auto_deviation_m(truth, events) -> float:
    """Largest distance of the vehicle, while it flies a mission (AUTO), from every route the
    companion verified on the vehicle: a mixed or stale mission would pull it off them."""
    segs = []
    for e in _uploads(events):
        p = np.asarray(e["path_enu_m"])
        segs += list(zip(p[:-1], p[1:], strict=True))
    replans = [np.asarray(e["replan_point_enu_m"]) for e in events if e["event"] == "replan"]
    worst = 0.0
    for rec in truth:
        own = rec["ownship"]
        if own.get("mode") not in ("AUTO", "MISSION") or own["enu_m"][2] < 20.0:
            continue  # take-off and landing are vertical, at the route's ends
        x = np.asarray(own["enu_m"][:2])
        d = min(_point_segment(x, a, b) for a, b in segs)
        # the approach to a replan point runs along the previous route, already covered
        if replans:
            d = min(d, min(np.hypot(*(x - r)) for r in replans))
        worst = max(worst, d)
    return worst


def _point_segment(x, a, b) -> float:
    ab = b - a
    t = np.clip(np.dot(x - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
    return float(np.hypot(*(a + t * ab - x)))


def test_no_traffic_flies_the_checked_mission_to_the_goal(tmp_path):
    downloaded = {}

    def inspect(port):
        from sitl_tests.mav_client import Client

        client = Client(port)
        try:
            client.connect()
            downloaded["items"] = client.download()
        finally:
            client.close()

    summary, truth, events, goal = _fly(tmp_path, "empty", on_done=inspect)
    assert summary["reached_goal"], summary
    assert_audited(summary["audit"], summary["uploads"], events)
    assert summary["uploads"] == 1 and summary["replans"] == 0
    # The mission on the vehicle is the one the planner checked, waypoint for waypoint.
    (upload,) = _uploads(events)
    frame = EnuFrame(*DEFAULT_HOME)
    waypoints = [i for i in downloaded["items"] if i.command == 16 and i.seq > 0]
    wp_enu = np.array(
        [frame.to_enu(i.x * 1e-7, i.y * 1e-7, DEFAULT_HOME[2])[:2] for i in waypoints]
    )
    assert np.allclose(wp_enu, np.asarray(upload["path_enu_m"])[1:], atol=0.05)
    assert [i.command for i in downloaded["items"]][:3] == [16, 22, 178]  # home, takeoff, speed
    assert _auto_deviation_m(truth, events) < 10.0


@pytest.mark.parametrize("scenario", ["crossing", "crossing-px4"])
def test_crossing_intruder_forces_a_replan_and_separation_holds(tmp_path, scenario):
    summary, truth, events, _ = _fly(tmp_path, scenario)
    assert summary["replans"] >= 1, summary
    assert summary["reached_goal"]
    radius = summary["protected_radius_m"]
    assert summary["min_separation_m"] and min(summary["min_separation_m"].values()) >= radius
    assert_audited(summary["audit"], summary["uploads"], events)
    assert all(e["checked"] and e["verified"] for e in _uploads(events))
    assert _auto_deviation_m(truth, events) < 15.0
    replan = next(e for e in events if e["event"] == "replan")
    assert replan["latency_ms"] < 1000.0


def test_several_intruders_and_a_mavlink_vehicle(tmp_path):
    sc = SCENARIOS["busy"]
    summary, truth, events, _ = _fly(tmp_path, sc)
    assert summary["reached_goal"], summary
    assert set(summary["min_separation_m"]) >= {"icao:4840D6", "icao:7C6DB2", "sysid:7"}
    assert not summary["loss_of_separation"], summary
    assert_audited(summary["audit"], summary["uploads"], events)


def test_lossy_link_and_a_rejected_upload(tmp_path):
    """20 % loss each way, the first upload refused, ArduCopter-like 1.0 s (wall) re-requests."""
    speedup = 5.0
    summary, truth, events, _ = _fly(
        tmp_path,
        "crossing",
        speedup=speedup,
        max_s=600.0,
        faults="loss=0.2,reject_upload=1",
        rerequest_s=1.0 * speedup,
    )
    assert summary["reached_goal"], summary
    assert "fault: rejecting this upload once" in (tmp_path / "sim.log").read_text()
    failures = [e for e in events if e["event"] == "upload_failed"]
    # The refusal's MISSION_ACK is itself lost one time in five: then the client's resent
    # MISSION_COUNT starts a fresh upload (as ArduPilot takes it) and no failure is seen. A
    # refusal that arrives is recorded as one, with the vehicle's reason (the injected
    # MAV_MISSION_ERROR, or OPERATION_CANCELLED when a lossy upload times out on ArduPilot).
    assert all(f["error"].startswith("mission ") for f in failures), failures
    refused = [f for f in failures if "rejected by the vehicle" in f["error"]]
    assert all("[MAV_MISSION_" in f["error"] for f in refused), refused
    assert_audited(summary["audit"], summary["uploads"], events)
    assert not summary["loss_of_separation"]
    assert _auto_deviation_m(truth, events) < 15.0
    assert (tmp_path / "events.jsonl").read_text().count('"upload_failed"') == len(failures)


def test_upload_cut_half_way_in_flight_never_flies_a_mixed_mission(tmp_path):
    """The link goes down half way through the first in-flight upload (upload 2)."""
    summary, truth, events, _ = _fly(tmp_path, "crossing", faults="cut_upload=2:4")
    assert summary["reached_goal"], summary
    cut = re.search(
        r"t_sim=\s*([\d.]+) sitl.mission INFO fault: link cut", (tmp_path / "sim.log").read_text()
    )
    assert cut, "the fault did not fire"
    t_cut = float(cut.group(1))
    # Strictly after the cut: a record stamped at the cut's own tick was taken before the
    # commands handled in that tick (the hold, then the upload), so it may still say AUTO.
    during = [r["ownship"]["mode"] for r in truth if t_cut < r["t_sim_s"] <= t_cut + 4.0]
    assert during and set(during) == {"GUIDED"}  # held while the mission was half written
    second = next(e for e in _uploads(events) if e["mission_id"] == 2)
    assert second["verified"] and second["checked"]
    # While the upload was broken the vehicle held (GUIDED); in AUTO it only ever flew
    # verified routes.
    assert _auto_deviation_m(truth, events) < 15.0
    assert not summary["loss_of_separation"]


def test_intruder_parked_on_the_goal_uploads_nothing_and_holds(tmp_path):
    frame = EnuFrame(*DEFAULT_HOME)
    goal = SCENARIOS["crossing"].goal_enu_m
    parked = {
        "intruders": [
            {
                "kind": "adsb",
                "icao": "ABCDEF",
                "callsign": "PARKED",
                "emitter_type": 14,
                "start_enu_m": [goal[0], goal[1], 30.0],
                "vel_enu_mps": [0.0, 0.0, 0.0],
                "start_s": 25.0,
                "rate_hz": 1.0,
                "pos_noise_m": 3.0,
                "alt_noise_m": 3.0,
                "vel_noise_mps": 0.2,
            }
        ]
    }
    traffic = tmp_path / "parked.json"
    traffic.write_text(json.dumps(parked))
    sc = DemoScenario(str(traffic), goal, "ardupilot")
    summary, truth, events, _ = _fly(tmp_path, sc, max_s=120.0)
    assert not summary["reached_goal"]
    assert any(e["event"] == "no_path" and "goal" in e["reason"] for e in events)
    appeared = min(e["t_vehicle_s"] for e in events if e["event"] == "no_path")
    assert not [e for e in _uploads(events) if e["t_vehicle_s"] > appeared]
    # The safe action: the vehicle holds position (GUIDED), well away from the goal.
    last = truth[-1]["ownship"]
    assert last["mode"] == "GUIDED" and np.hypot(*last["vel_enu_mps"][:2]) < 0.5
    assert np.hypot(*(np.asarray(last["enu_m"][:2]) - goal)) > summary["protected_radius_m"]
    del frame


def test_a_route_that_waits_keeps_the_vehicle_at_the_replan_point_until_it_is_due(
    tmp_path, monkeypatch
):
    """The checked route hovers at the replan point P until its departure time; the vehicle
    must not fly on earlier (it would fly the legs at unchecked times). The planner is made to
    pick the waiting departure, so the wait is certain to be exercised."""
    import companion.guidance.executor as executor

    real = executor.plan_route

    def latest_departure_only(start, goal, options, *args, **kw):
        return real(start, goal, options[-1:], *args, **kw)

    monkeypatch.setattr(executor, "plan_route", latest_departure_only)
    cfg = CompanionConfig()
    cfg = replace(
        cfg,
        loop=replace(cfg.loop, wait_options_s=[15.0]),
        planning=replace(cfg.planning, executor="inline"),
    )
    summary, truth, events, _ = _fly(tmp_path, "crossing", cfg=cfg, max_s=600.0)
    assert summary["reached_goal"] and not summary["loss_of_separation"], summary
    replans = [e for e in events if e["event"] == "replan"]
    assert replans, [e["event"] for e in events]
    for rp in replans:
        ack = max(
            u["t_vehicle_s"] for u in _uploads(events) if u["t_vehicle_s"] <= rp["t_vehicle_s"]
        )
        depart = rp["depart_s"]
        assert depart - ack > 10.0  # every route waits: the wait is ahead when the mission lands
        held = [r["ownship"] for r in truth if ack + 0.5 <= r["t_sim_s"] <= depart - 0.5]
        assert held and {o["mode"] for o in held} == {"GUIDED"}
        # Once there it hovers at P, not beyond it along the new route.
        p = np.asarray(rp["replan_point_enu_m"])
        assert np.hypot(*(np.asarray(held[-1]["enu_m"][:2]) - p)) < 5.0
        resumed = [r for r in truth if depart - 0.5 <= r["t_sim_s"] <= depart + 2.0]
        assert any(r["ownship"]["mode"] == "AUTO" for r in resumed)
