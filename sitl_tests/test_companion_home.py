"""The vehicle's home moving before arming, over sockets (lock-step, the sim's PX4 flavour).

The real PX4 1.15, disarmed, sends a new HOME_POSITION with each update of its position
estimate (about 5 Hz, successive ones 0.1-0.5 m apart horizontally) and fixes the home at arming
(README, "Found on the real PX4 (1.15 SITL) about home"); the sim's PX4 flavour does the same
(``sitl_tests/sim/estimate.py``). The companion takes its ENU frame from the first HOME_POSITION
it hears and keeps it; everything it sends and reads is WGS84. This reproduces the rally offset
once seen on the real PX4 (rally points read back 1.2-1.3 m off): compared in the frame of the
vehicle's final home, the points the companion reads back are off by the home's drift; in the
companion's own frame they are where they were put. A listener beside the companion hears every
HOME_POSITION the sim sends.
"""

from __future__ import annotations

import json
import os
import threading

os.environ["MAVLINK20"] = "1"

import numpy as np
from pymavlink import mavutil

from companion.apps.demo import DEFAULT_HOME, DemoScenario, run_demo
from companion.config import CompanionConfig
from companion.geodesy import EnuFrame
from planner.zones import Zone, path_in_zones, zone_arrays
from sitl_tests.audit_checks import assert_audited
from sitl_tests.sim.fence import SimZone

WALL = [[-250.0, 330.0], [250.0, 330.0], [250.0, 380.0], [-250.0, 380.0]]  # across the route
RALLY = [[-300.0, 100.0], [300.0, 600.0]]
POSITION_ITEMS = (16, 21, 22)  # NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF


class _Listener:
    """A second client of the sim: every HOME_POSITION it sends, as (time_usec, lat, lon, alt),
    and every GLOBAL_POSITION_INT of the vehicle, as (time_boot_ms, lat, lon, alt, relative
    alt), in degrees and metres. Registered (its heartbeat) before the companion's first grant,
    so in lock-step it hears the sim from its first step."""

    def __init__(self) -> None:
        self.homes: list[tuple[int, float, float, float]] = []
        self.positions: list[tuple[int, float, float, float, float]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._conn = None

    def start(self, port: int) -> None:
        self._conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=251, source_component=190
        )
        self._conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
        self._thread = threading.Thread(target=self._run, name="home-listener", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self._conn.recv_match(
                type=["HOME_POSITION", "GLOBAL_POSITION_INT"], blocking=True, timeout=0.2
            )
            if m is None or m.get_srcSystem() != 1:
                continue  # intruders have sysids of their own
            if m.get_type() == "GLOBAL_POSITION_INT":
                self.positions.append((m.time_boot_ms, m.lat * 1e-7, m.lon * 1e-7,
                                       m.alt * 1e-3, m.relative_alt * 1e-3))  # fmt: skip
            else:
                self.homes.append((m.time_usec, m.latitude * 1e-7, m.longitude * 1e-7,
                                   m.altitude * 1e-3))  # fmt: skip

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        if self._conn is not None:
            self._conn.close()


def _armed_span_s(truth: list[dict]) -> tuple[float, float]:
    """Sim times (s) of the first and the last truth record with the vehicle armed."""
    armed = [r["t_sim_s"] for r in truth if r["ownship"]["armed"]]
    return armed[0], armed[-1]


def test_px4_moves_its_home_until_arming_and_the_companion_keeps_one_frame(tmp_path):
    fence = tmp_path / "fence.json"
    fence.write_text(json.dumps({"zones": [{"polygon": WALL, "kind": "exclusion"}],
                                 "rally": RALLY}))  # fmt: skip
    scenario = DemoScenario("demo_crossing.json", (0.0, 700.0), "px4", fence=str(fence))
    heard = _Listener()
    try:
        summary, truth, events, _ = run_demo(scenario, 20.0, 1, CompanionConfig(), tmp_path,
                                             max_s=400.0, on_start=heard.start)  # fmt: skip
    finally:
        heard.stop()
    origin = EnuFrame(*DEFAULT_HOME)  # the sim's frame: where the fence and rally were put
    # HOME_POSITION's time_usec is the sim's unix time; the truth gives its offset to sim time.
    unix0_s = truth[0]["time_unix"] - truth[0]["t_sim_s"]
    t_home = np.array([h[0] * 1e-6 - unix0_s for h in heard.homes])
    home_enu = np.array([origin.to_enu(*h[1:]) for h in heard.homes])
    t_arm, t_last_armed = _armed_span_s(truth)

    # (a) Disarmed, the home moves with the estimate (about 5 Hz); armed, it stays put.
    before = t_home < t_arm - 0.1 - 1e-3  # the truth is every 0.1 s: arming was after this
    during = (t_home >= t_arm) & (t_home <= t_last_armed)
    assert before.sum() >= 20, before.sum()
    rate_hz = (before.sum() - 1) / (t_home[before][-1] - t_home[before][0])
    steps = np.hypot(*np.diff(home_enu[before][:, :2], axis=0).T)
    moves = steps[steps > 0.02]  # the 0.5 Hz stream repeats the latest home between moves
    print(f"disarmed: {before.sum()} HOME_POSITION in {t_home[before][-1] - t_home[before][0]:.1f}"
          f" s ({rate_hz:.1f} Hz), steps {np.median(moves):.2f} m median, "
          f"{moves.min():.2f}-{moves.max():.2f} m")  # fmt: skip
    assert 4.5 <= rate_hz <= 6.5  # the real PX4: 149 in 28 s, 5.3 Hz
    assert 4.5 <= len(moves) / (t_home[before][-1] - t_home[before][0]) <= 5.5  # 5 Hz moves
    assert 0.09 <= moves.min() and moves.max() <= 0.51
    fixed = home_enu[during]
    assert len(fixed) >= 10  # the 0.5 Hz stream in flight
    final = heard.homes[int(np.flatnonzero(during)[0])][1:]
    assert np.abs(fixed - fixed[0]).max() < 0.02  # 1e-7 degree steps: about 1 cm
    # Disarmed, the vehicle reports the position its home is at (relative altitude 0).
    t_pos = np.array([p[0] * 1e-3 for p in heard.positions])
    pos_enu = np.array([origin.to_enu(*p[1:4]) for p in heard.positions])
    on_ground = (t_pos >= t_home[0]) & (t_pos < t_arm - 0.1 - 1e-3)
    assert on_ground.sum() >= 10
    latest = np.searchsorted(t_home, t_pos[on_ground] + 0.01) - 1  # the home then (ms clocks)
    assert np.abs(pos_enu[on_ground] - home_enu[latest]).max() < 0.02
    assert all(heard.positions[k][4] == 0.0 for k in np.flatnonzero(on_ground))
    # set where the vehicle was at arming (it then climbs straight up)
    took_off = next(r["ownship"]["enu_m"] for r in truth if r["ownship"]["armed"])
    assert np.hypot(*(fixed[0][:2] - took_off[:2])) < 0.02

    # (b) The companion's frame is the first HOME_POSITION; the rally points it read back, in
    # that frame, are where they were put.
    connected = next(e for e in events if e["event"] == "connected")
    airspace = next(e for e in events if e["event"] == "airspace")
    first = connected["home"]
    assert np.allclose(first, heard.homes[0][1:], atol=1e-6)
    companion = EnuFrame(*first)

    def put_in(frame: EnuFrame, points) -> np.ndarray:
        lla = origin.to_lla(np.column_stack([points, np.zeros(len(points))]))
        return np.array([frame.to_enu(*p)[:2] for p in lla])

    read = np.asarray(airspace["rally_enu_m"])
    assert np.allclose(read, put_in(companion, RALLY), atol=0.5), (read, put_in(companion, RALLY))

    # (c) The reproduction: in the frame of the final home the same points are off by the
    # home's drift since the companion's first sample, which here exceeds the 0.5 m tolerance.
    drift = companion.to_enu(*final)[:2]
    in_final = put_in(EnuFrame(*final), RALLY)
    print(
        f"home drift from the first HOME_POSITION to arming: {np.hypot(*drift):.2f} m "
        f"horizontally, {companion.to_enu(*final)[2]:+.2f} m vertically"
    )
    assert np.allclose(read - in_final, drift, atol=0.05)
    assert np.hypot(*drift) > 0.5
    assert not np.allclose(read, in_final, atol=0.5)

    # One frame throughout: the zones read back and every upload are in the companion's frame.
    (wall,) = airspace["zones"]
    assert np.allclose(wall["polygon"], put_in(companion, WALL), atol=0.05)
    uploads = [e for e in events if e["event"] == "upload"]
    assert uploads and all(np.allclose(e["home_lla"], first) for e in uploads)
    # What was sent (WGS84 waypoints) keeps the check margin from the wall where the vehicle
    # holds it (the sim's frame).
    keep = zone_arrays([Zone("exclusion", np.asarray(WALL))], airspace["fence_margin_m"] / 2 - 0.05)
    for e in uploads:
        wps = [(i["x"] * 1e-7, i["y"] * 1e-7) for i in e["mission_items"]
               if i["command"] in POSITION_ITEMS and (i["x"] or i["y"])]  # fmt: skip
        route = np.array([origin.to_enu(lat, lon, DEFAULT_HOME[2])[:2] for lat, lon in wps])
        assert path_in_zones(keep, route) == -1, e["mission_id"]

    # The flight: to the goal, round the wall, no breach, separation kept, every upload audited.
    assert summary["reached_goal"], summary
    assert not summary["loss_of_separation"]
    assert_audited(summary["audit"], summary["uploads"], events)
    flying = [r["ownship"] for r in truth if r["ownship"]["armed"]]
    assert not any(o["fence_breach"] for o in flying)
    assert not any(o["mode"] == "RTL" for o in flying)
    inside = SimZone("exclusion", tuple(map(tuple, WALL))).inside
    assert not any(inside(*o["enu_m"][:2]) for o in flying)


def test_only_the_px4_flavours_home_moves_and_only_while_disarmed():
    """The walk itself (no sockets): PX4's home moves with the estimate every 0.2 s once there
    is a fix, stays put armed, and moves again after the disarm; ArduPilot's never moves."""
    from sitl_tests.sim.estimate import RADIUS_M, VERTICAL_M, EstimateWander
    from sitl_tests.sim.flavors import ARDUPILOT, PX4
    from sitl_tests.sim.vehicle import Vehicle

    def homes(flavor, steps, arm_at=None, disarm_at=None):
        v = Vehicle(flavor, DEFAULT_HOME, list, gps_fix_s=1.0)
        v.wander = EstimateWander(np.random.default_rng(3))
        out = []
        for k in range(steps):
            if k == arm_at:
                assert v.arm() == 0
            if k == disarm_at:
                assert v.disarm() == 0
            v.step(0.05)
            out.append(v.home.copy())
        return np.array(out)

    ap = homes(ARDUPILOT, 400)
    assert not ap.any()
    px4 = homes(PX4, 400, arm_at=200, disarm_at=300)  # 20 sim s: 10 s disarmed, 5 s armed
    moved = np.flatnonzero(np.any(np.diff(px4, axis=0) != 0.0, axis=1)) + 1
    assert moved[0] == 19  # the first step with the fix (t = 1.0 s)
    assert set(np.diff(moved[moved < 200])) == {4}  # every 0.2 s
    assert not np.any((moved >= 200) & (moved < 300))  # armed: fixed
    assert np.any(moved >= 300)  # disarmed again: it follows the estimate
    assert np.hypot(px4[:, 0], px4[:, 1]).max() <= RADIUS_M + 1e-9
    assert np.abs(px4[:, 2]).max() <= VERTICAL_M + 1e-9
