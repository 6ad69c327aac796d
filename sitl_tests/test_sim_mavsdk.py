"""MAVSDK-Python 4.x (the native binding, no mavsdk_server) as an independent client, both flavors.

ArduPilot uses ``mission_raw``: MAVSDK's high-level Mission plugin puts its first waypoint at seq 0,
which ArduPilot overwrites with home (real ArduPilot behaviour, reproduced by the sim).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import time

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

from sitl_tests.conftest import HOME  # noqa: E402
from sitl_tests.mav_client import waypoint_items  # noqa: E402


def _items(n: int, spacing_m: float = 20.0) -> list[MissionItem]:
    return [
        MissionItem(
            seq=it.seq, frame=it.frame, command=it.command, current=1 if it.seq == 0 else 0,
            autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=0.0, x=it.x, y=it.y,
            z=it.z, mission_type=0,
        )
        for it in waypoint_items(HOME, n, spacing_m=spacing_m)
    ]  # fmt: skip


def _wait(pred, timeout_s: float) -> bool:
    """Poll ``pred`` (a state read from MAVSDK) until true or ``timeout_s`` passes."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture
def mavsdk_system(start_sim, request):
    flavor = request.param
    sim = start_sim("--flavor", flavor, "--speedup", "10", "--gps-fix-s", "1")
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    sdk.add_any_connection(f"udpout://127.0.0.1:{sim.port}")
    try:
        system = sdk.first_autopilot(10.0)
        assert system is not None
        yield flavor, sim, system
    finally:
        sdk.destroy()


@pytest.mark.parametrize("mavsdk_system", ["ardupilot", "px4"], indirect=True)
def test_mavsdk_mission_raw_upload_download_clear_set_current(mavsdk_system):
    flavor, sim, system = mavsdk_system
    mission = MissionRaw(system)
    items = _items(50)
    mission.upload_mission(items)
    back = mission.download_mission()
    assert len(back) == 50
    first = 1 if flavor == "ardupilot" else 0
    if flavor == "ardupilot":
        assert (back[0].x, back[0].y) == (round(HOME[0] * 1e7), round(HOME[1] * 1e7))
    for sent, got in zip(items[first:], back[first:], strict=True):
        assert got.seq == sent.seq and got.command == sent.command
        assert got.frame == (3 if flavor == "ardupilot" else 6)
        assert (got.x, got.y) == (sent.x, sent.y)
        assert got.z == pytest.approx(sent.z, abs=1e-4)
        assert (got.param1, got.param2, got.autocontinue) == (0.0, 0.0, 1)
    mission.set_current_mission_item(12)
    assert _wait(lambda: mission.mission_progress().current == 12, 3.0)
    mission.clear_mission()
    try:
        left = mission.download_mission()
    except mavsdk.plugins.mission_raw.MissionRawError:  # "no mission available"
        left = []
    # MAVSDK "clears" an ArduPilot mission by uploading a lone home item (MISSION_COUNT 1).
    assert len(left) == (1 if flavor == "ardupilot" else 0)


@pytest.mark.parametrize("mavsdk_system", ["ardupilot", "px4"], indirect=True)
def test_mavsdk_arm_takeoff_and_fly_mission(mavsdk_system):
    flavor, sim, system = mavsdk_system
    mission = MissionRaw(system)
    telemetry = Telemetry(system)
    action = Action(system)
    items = _items(5, spacing_m=30.0)
    if flavor == "ardupilot":  # seq 0 is home; put a takeoff at seq 1 so AUTO can start
        takeoff = MissionItem(seq=1, frame=6, command=22, current=0, autocontinue=1, param1=0.0,
                              param2=0.0, param3=0.0, param4=0.0, x=0, y=0, z=20.0,
                              mission_type=0)  # fmt: skip
        items = [items[0], takeoff] + [
            MissionItem(**{**vars(it), "seq": it.seq + 1}) for it in items[1:]
        ]
    mission.upload_mission(items)
    progress: list[tuple[int, int]] = []
    mission.subscribe_mission_progress(lambda p, _ud: progress.append((p.current, p.total)))
    assert _wait(lambda: telemetry.health().is_global_position_ok, 5.0)
    action.arm()
    assert _wait(telemetry.armed, 2.0)
    action.takeoff()
    assert _wait(lambda: telemetry.position().relative_altitude_m > 1.5, 10.0)  # MAVSDK: 2 m
    mission.start_mission()
    total = len(items) - 1 if flavor == "ardupilot" else len(items)
    done = _wait(lambda: mission.mission_progress().current >= total - 1
                 and mission.is_mission_finished(), 20.0)  # fmt: skip
    assert done, f"mission did not finish; progress {progress[-5:]}"
    mode = telemetry.flight_mode()
    assert mode.name == "MISSION", mode
    pos = telemetry.position()
    last = items[-1]
    assert pos.latitude_deg == pytest.approx(last.x * 1e-7, abs=3e-5)
    assert pos.longitude_deg == pytest.approx(last.y * 1e-7, abs=3e-5)
    assert pos.relative_altitude_m == pytest.approx(last.z, abs=1.0)
    currents = [c for c, _ in progress]
    assert currents == sorted(currents) and len(set(currents)) >= 4  # progress reported


@pytest.mark.parametrize("mavsdk_system", ["ardupilot", "px4"], indirect=True)
def test_mavsdk_mission_plugin_first_waypoint_lost_on_ardupilot(mavsdk_system):
    """MAVSDK's high-level Mission plugin puts its first waypoint at seq 0; ArduPilot keeps home
    there, so that waypoint is gone (mavlink-facts.md); PX4 keeps all three."""
    from mavsdk.plugins.mission import Mission, MissionPlan
    from mavsdk.plugins.mission import MissionItem as PlanItem

    flavor, sim, system = mavsdk_system
    nan = float("nan")
    lats = [HOME[0] + 0.001 * (i + 1) for i in range(3)]
    plan = MissionPlan(
        [
            PlanItem(latitude_deg=lat, longitude_deg=HOME[1], relative_altitude_m=20.0,
                     speed_m_s=nan, is_fly_through=True, gimbal_pitch_deg=nan, gimbal_yaw_deg=nan,
                     camera_action=PlanItem.CameraAction.NONE, loiter_time_s=nan,
                     camera_photo_interval_s=nan, acceptance_radius_m=nan, yaw_deg=nan,
                     camera_photo_distance_m=nan, vehicle_action=PlanItem.VehicleAction.NONE)
            for lat in lats
        ]
    )  # fmt: skip
    Mission(system).upload_mission(plan)
    stored = MissionRaw(system).download_mission()
    stored_lats = [round(it.x * 1e-7, 6) for it in stored]
    if flavor == "ardupilot":
        assert stored_lats == [round(HOME[0], 6)] + [round(x, 6) for x in lats[1:]]
    else:
        assert stored_lats == [round(x, 6) for x in lats]
