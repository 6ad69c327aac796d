"""The vehicle's geofence over sockets: the companion reads it from the simulated autopilot
(mission type FENCE), plans around an exclusion zone across the route with traffic at the same
time, and refuses a goal the fence forbids (exit status 2, nothing uploaded). The sim enforces
the fence as ArduCopter does (a breach: STATUSTEXT and RTL), from its own code."""

from __future__ import annotations

import json

import numpy as np

from companion.apps.demo import (
    DEFAULT_HOME,
    SCENARIO_DIR,
    SCENARIOS,
    DemoScenario,
    run_demo,
    start_sim,
)
from companion.apps.run import main as companion_main
from companion.config import CompanionConfig
from companion.geodesy import EnuFrame
from sitl_tests.audit_checks import assert_audited
from sitl_tests.sim.fence import SimZone

# The shipped `fenced` demo scenario's fence: a wall 400 m north across the straight route,
# open at both ends, inside the flying area.
_FENCE = json.loads((SCENARIO_DIR / SCENARIOS["fenced"].fence).read_text())["zones"]
WALL, AREA = _FENCE[0]["polygon"], _FENCE[1]["polygon"]


def _inside(poly, x, y) -> bool:
    return SimZone("exclusion", tuple(map(tuple, poly))).inside(x, y)


def _fence(tmp_path, zones) -> str:
    path = tmp_path / "fence.json"
    path.write_text(json.dumps({"zones": zones}))
    return str(path)


def test_a_fenced_flight_goes_round_the_exclusion_zone_with_traffic(tmp_path):
    assert _FENCE[0]["kind"] == "exclusion" and _FENCE[1]["kind"] == "inclusion"
    summary, truth, events, _ = run_demo(
        "fenced", 20.0, 1, CompanionConfig(), tmp_path, max_s=400.0
    )
    assert summary["reached_goal"], summary
    assert not summary["loss_of_separation"]
    assert_audited(summary["audit"], summary["uploads"], events)
    airspace = next(e for e in events if e["event"] == "airspace")
    assert len(airspace["zones"]) == 2  # read from the vehicle, not given to the companion
    flying = [r["ownship"] for r in truth if r["ownship"]["armed"]]
    assert not any(o["fence_breach"] for o in flying)
    assert "fence breached" not in (tmp_path / "sim.log").read_text()
    assert not any(_inside(WALL, *o["enu_m"][:2]) for o in flying)
    assert all(_inside(AREA, *o["enu_m"][:2]) for o in flying)
    assert not any(o["mode"] == "RTL" for o in flying)
    # It went round: at the wall's latitude the vehicle was east or west of it.
    at_wall = [o["enu_m"][0] for o in flying if 380.0 <= o["enu_m"][1] <= 430.0]
    assert at_wall and min(abs(x) for x in at_wall) > 250.0


def test_the_sim_enforces_its_fence_when_a_route_crosses_it(tmp_path):
    """The check the test above relies on can fail: with the companion told nothing of the
    fence (read_fence off), the straight route flies into the wall and the sim breaches."""
    from dataclasses import replace

    fence = _fence(tmp_path, [{"polygon": WALL, "kind": "exclusion"}])
    cfg = CompanionConfig()
    cfg = replace(cfg, planning=replace(cfg.planning, read_fence=False))
    sc = DemoScenario(None, (0.0, 800.0), "ardupilot", fence=fence)
    summary, truth, _, _ = run_demo(sc, 20.0, 1, cfg, tmp_path, max_s=200.0)
    assert not summary["reached_goal"]
    assert any(r["ownship"]["fence_breach"] for r in truth)
    assert "Polygon fence breached" in (tmp_path / "sim.log").read_text()
    assert truth[-1]["ownship"]["mode"] == "RTL"


def test_a_goal_inside_an_exclusion_zone_is_refused_with_status_2(tmp_path, capsys):
    frame = EnuFrame(*DEFAULT_HOME)
    fence = _fence(tmp_path, [{"circle": {"center": [0.0, 800.0], "radius": 60.0}}])
    home = ",".join(str(x) for x in DEFAULT_HOME)
    sim, port = start_sim(["--flavor", "ardupilot", f"--home={home}", "--speedup", "5",
                           "--fence", fence], tmp_path)  # fmt: skip
    try:
        lat, lon, _ = frame.to_lla(np.array([10.0, 790.0, 0.0]))
        status = companion_main(
            ["--connect", f"udpout:127.0.0.1:{port}", "--goal", f"{lat},{lon},30"]
        )
    finally:
        sim.stop()
    assert status == 2
    err = capsys.readouterr().err
    assert "inside exclusion zone" in err and "refusing to plan" in err
    assert "MISSION_COUNT" not in (tmp_path / "sim.log").read_text()  # nothing uploaded


def test_no_route_with_rally_flies_to_the_vehicles_rally_point_and_holds_there(tmp_path):
    """An intruder parks on the goal in flight: with ``no_path_action = "rally"`` the vehicle
    flies to the rally point it keeps (read from the vehicle, mission type RALLY) whose approach
    passes the check, not to the one beside the intruder, and holds there; nothing is uploaded
    once the route is gone."""
    from dataclasses import replace

    goal = (0.0, 800.0)
    parked = {"intruders": [{
        "kind": "adsb", "icao": "ABCDEF", "callsign": "PARKED", "emitter_type": 14,
        "start_enu_m": [goal[0], goal[1], 30.0], "vel_enu_mps": [0.0, 0.0, 0.0],
        "start_s": 25.0, "rate_hz": 1.0, "pos_noise_m": 3.0, "alt_noise_m": 3.0,
        "vel_noise_mps": 0.2,
    }]}  # fmt: skip
    traffic = tmp_path / "parked.json"
    traffic.write_text(json.dumps(parked))
    rally = [[20.0, 760.0], [-250.0, 150.0]]  # by the intruder; west of the route
    fence = tmp_path / "rally.json"
    fence.write_text(json.dumps({"zones": [], "rally": rally}))
    cfg = CompanionConfig()
    cfg = replace(cfg, loop=replace(cfg.loop, no_path_action="rally"))
    sc = DemoScenario(str(traffic), goal, "ardupilot", fence=str(fence))
    summary, truth, events, _ = run_demo(sc, 20.0, 1, cfg, tmp_path, max_s=150.0)
    assert not summary["reached_goal"]
    airspace = next(e for e in events if e["event"] == "airspace")
    assert np.allclose(airspace["rally_enu_m"], rally, atol=0.5)
    no_path = [e for e in events if e["event"] == "no_path"]
    assert no_path and all(e["action"] == "rally" for e in no_path)
    assert np.allclose(no_path[-1]["hold_point_enu_m"], rally[1], atol=0.5)
    appeared = min(e["t_vehicle_s"] for e in no_path)
    assert not [e for e in events if e["event"] == "upload" and e["t_vehicle_s"] > appeared]
    last = truth[-1]["ownship"]
    assert last["mode"] == "GUIDED" and np.hypot(*last["vel_enu_mps"][:2]) < 0.5
    assert np.hypot(*(np.asarray(last["enu_m"][:2]) - rally[1])) < 5.0
    assert not summary["loss_of_separation"]


def test_a_route_above_the_fences_maximum_altitude_is_refused_with_status_2(tmp_path, capsys):
    """ArduPilot's altitude fence (FENCE_TYPE bit 1, FENCE_ALT_MAX) is read by parameter:
    a route altitude above it, less the check margin, exits 2 before anything is uploaded.
    (The fenced flights above run with the sim's FENCE_TYPE 4: no altitude limit.)"""
    fence = _fence(tmp_path, [{"polygon": WALL, "kind": "exclusion"}])
    home = ",".join(str(x) for x in DEFAULT_HOME)
    sim, port = start_sim(["--flavor", "ardupilot", f"--home={home}", "--speedup", "5",
                           "--fence", fence], tmp_path)  # fmt: skip
    try:
        from sitl_tests.mav_client import Client

        c = Client(port)
        try:
            c.connect()
            for name, value, ptype in (("FENCE_TYPE", 5.0, 2), ("FENCE_ALT_MAX", 28.0, 9)):
                c.mav.param_set_send(1, 1, name.encode(), value, ptype)
                assert c.recv("PARAM_VALUE", 2.0, lambda m, n=name: m.param_id == n)
        finally:
            c.close()
        lat, lon, _ = EnuFrame(*DEFAULT_HOME).to_lla(np.array([0.0, 600.0, 0.0]))
        status = companion_main(["--connect", f"udpout:127.0.0.1:{port}",
                                 "--goal", f"{lat},{lon},30", "--alt", "30"])  # fmt: skip
    finally:
        sim.stop()
    assert status == 2
    err = capsys.readouterr().err
    assert "route altitude 30 m" in err and "28 m above home (FENCE_ALT_MAX)" in err
    assert "MISSION_COUNT" not in (tmp_path / "sim.log").read_text()


def test_a_fence_changed_in_flight_is_read_again_and_kept_to(tmp_path):
    """The sim's fence gains the wall 30 s into the flight (as a ground station's upload would
    change it): the companion re-reads the FENCE mission (every planning.fence_refresh_s), finds
    the straight route crossing the new zone, replans round it, and the sim sees no breach."""
    area = _fence(tmp_path, [{"polygon": AREA, "kind": "inclusion"}])
    walled = tmp_path / "walled.json"
    walled.write_text(json.dumps({"zones": _FENCE}))
    sc = DemoScenario(None, (0.0, 800.0), "ardupilot", fence=area, fence_change=(30.0, str(walled)))
    summary, truth, events, _ = run_demo(sc, 20.0, 1, CompanionConfig(), tmp_path, max_s=300.0)
    assert summary["reached_goal"], summary
    changed = [e for e in events if e["event"] == "fence_changed"]
    assert len(changed) == 1 and len(changed[0]["zones"]) == 2
    assert (
        30.0 <= changed[0]["t_vehicle_s"] <= 30.0 + CompanionConfig().planning.fence_refresh_s + 2
    )
    flying = [r["ownship"] for r in truth if r["ownship"]["armed"]]
    assert not any(o["fence_breach"] for o in flying)
    assert not any(_inside(WALL, *o["enu_m"][:2]) for o in flying)
    at_wall = [o["enu_m"][0] for o in flying if 380.0 <= o["enu_m"][1] <= 430.0]
    assert at_wall and min(abs(x) for x in at_wall) > 250.0  # round the wall's end
