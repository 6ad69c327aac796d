"""The vehicle: arming refusals, takeoff, AUTO missions, turn overshoot bound, speed, landing."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import json
import time
from dataclasses import replace

import numpy as np
import pymap3d
import pytest

from sitl_tests.conftest import HOME
from sitl_tests.mav_client import Item
from sitl_tests.sim.flavors import px4_custom_mode
from sitl_tests.sim.vehicle import CORNER_OVERSHOOT_M


def _wp(seq: int, e_m: float, n_m: float, alt_m: float, command: int = 16, **kw) -> Item:
    lat, lon, _ = pymap3d.enu2geodetic(e_m, n_m, 0.0, *HOME)
    return Item(seq, 6, command, x=round(lat * 1e7), y=round(lon * 1e7), z=alt_m, **kw)


ACCEPT_M = 6.0
LOITER_S = 3.0
ZIGZAG_EN = [(0.0, 60.0), (50.0, 20.0), (60.0, 90.0), (-10.0, 60.0)]  # sharp turns (> 90 deg)


def _mission(flavor: str) -> tuple[list[Item], int]:
    """TAKEOFF, zigzag waypoints, DO_CHANGE_SPEED 4 m/s, one more waypoint, LAND."""
    items: list[Item] = []
    if flavor == "ardupilot":
        items.append(_wp(0, 0, 0, 0))  # placeholder for home
    s = len(items)
    items.append(Item(s, 6, 22, z=15.0))
    for e, n in ZIGZAG_EN:
        items.append(_wp(len(items), e, n, 15.0))
    items.append(Item(len(items), 2, 178, param1=1, param2=4.0, param3=-1))
    wp = _wp(len(items), -10.0, 0.0, HOME[2] + 15.0)  # GLOBAL_INT (AMSL), 6 m radius
    items.append(replace(wp, frame=5, param2=ACCEPT_M))
    items.append(_wp(len(items), -10.0, 0.0, 15.0, command=19, param1=LOITER_S))
    items.append(_wp(len(items), -10.0, 0.0, 0.0, command=21))
    return items, s


def _distance_to_polyline(p: np.ndarray, pts: np.ndarray) -> float:
    best = np.inf
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        ab = b - a
        t = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - (a + t * ab))))
    return best


def _armed(hb) -> bool:
    return bool(hb.base_mode & 128)


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_fly_mission_in_auto(start_sim, client_factory, tmp_path, flavor):
    truth = tmp_path / "truth.jsonl"
    # The flight in the frame of a fixed home: PX4's, moving with its estimate until arming,
    # would shift the truth's ENU by up to 2 m (test_companion_home.py covers that).
    sim = start_sim("--flavor", flavor, "--speedup", "40", "--gps-fix-s", "6",
                    "--truth", str(truth), "--fixed-home")  # fmt: skip
    c = client_factory(sim.port)
    c.connect()
    refused = 4 if flavor == "ardupilot" else 1
    assert c.arm() == refused  # no position fix yet
    assert c.recv("STATUSTEXT", 1.0, lambda m: "osition" in m.text) is not None
    auto = (3, 0) if flavor == "ardupilot" else (4, 4)
    assert c.set_mode(*auto) == refused  # AUTO with no mission
    items, first = _mission(flavor)
    assert c.upload(items) == 0
    assert c.recv("HOME_POSITION", 3.0) is not None  # sent once the fix is there
    if flavor == "ardupilot":  # GUIDED take-off first: AUTO waits for throttle on the ground
        assert c.set_mode(4) == 0
        assert c.arm() == 0 and c.command(22, 0, 0, 0, 0, 0, 0, 10.0) == 0
        assert c.recv("GLOBAL_POSITION_INT", 5.0, lambda m: m.relative_alt > 3000) is not None
    else:
        assert c.arm() == 0
    assert c.set_mode(*auto) == 0
    reached: list[int] = []
    deadline = time.monotonic() + 20.0
    landed_disarmed = False
    while time.monotonic() < deadline and not landed_disarmed:
        m = c.recv(("MISSION_ITEM_REACHED", "HEARTBEAT"), 1.0)
        if m is None:
            continue
        if m.get_type() == "MISSION_ITEM_REACHED":
            if not reached or reached[-1] != m.seq:
                reached.append(m.seq)
        elif m.get_srcSystem() == 1 and reached and not _armed(m):
            landed_disarmed = True
    nav = [it.seq for it in items[first:] if it.command != 178]
    assert reached == nav
    assert landed_disarmed
    sim.stop()
    recs = [json.loads(line) for line in truth.read_text().splitlines()]
    t_s = np.array([r["t_sim_s"] for r in recs])
    assert np.allclose(np.diff(t_s), 0.1, atol=1e-6)  # truth at 10 Hz sim time
    pos = np.array([r["ownship"]["enu_m"] for r in recs])
    vel = np.array([r["ownship"]["vel_enu_mps"] for r in recs])
    seq = np.array([r["ownship"]["mission_seq"] for r in recs])
    # turning through the zigzag: never farther than R + B from the planned polyline
    poly = np.array([(0.0, 0.0)] + ZIGZAG_EN + [(-10.0, 0.0)])
    zig = (seq >= first + 1) & (seq <= first + 5) & (pos[:, 2] > 14.0)
    dev = max(_distance_to_polyline(p[:2], poly) for p in pos[zig])
    bound = 2.0 + CORNER_OVERSHOOT_M
    assert dev <= bound + 0.3, f"max deviation {dev:.2f} m > bound {bound} m"
    speed = np.hypot(vel[:, 0], vel[:, 1])
    cruise = 10.0 if flavor == "ardupilot" else 5.0
    assert speed.max() <= cruise + 0.05
    assert speed[zig].max() > 0.8 * cruise  # it did reach cruise on the long legs
    after_change = seq == first + 6
    assert speed[after_change].max() <= 4.0 + 0.05  # DO_CHANGE_SPEED 4 m/s
    # the GLOBAL_INT waypoint with param2 = 6 m is reached 6 m out (it was approached slowly)
    loiter_seq = first + 7
    k = int(np.argmax(seq == loiter_seq))
    d_switch = float(np.linalg.norm(pos[k] - (-10.0, 0.0, 15.0)))
    assert ACCEPT_M - 1.0 <= d_switch <= ACCEPT_M + 0.2, d_switch
    # LOITER_TIME: from reaching the point (2 m radius) it holds there for param1 seconds
    at_wp = (seq == loiter_seq) & (np.linalg.norm(pos - (-10.0, 0.0, 15.0), axis=1) <= 2.0)
    assert LOITER_S - 0.15 <= at_wp.sum() * 0.1 <= LOITER_S + 0.15
    climb = np.diff(pos[:, 2]) / 0.1
    assert climb.max() <= (2.5 if flavor == "ardupilot" else 3.0) + 0.05
    assert pos[-1, 2] == pytest.approx(0.0, abs=0.01)
    assert np.hypot(*(pos[-1, :2] - (-10.0, 0.0))) < 2.0


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_guided_takeoff_rtl_and_land(start_sim, client_factory, flavor):
    sim = start_sim("--flavor", flavor, "--speedup", "40", "--gps-fix-s", "0.5")
    c = client_factory(sim.port)
    c.connect()
    c.recv("HOME_POSITION", 3.0)
    if flavor == "ardupilot":
        assert c.command(22, 0, 0, 0, 0, 0, 0, 12.0) == 4  # not armed
        assert c.set_mode(5) == 0  # LOITER
        assert c.set_mode(3) == 4  # AUTO with no mission
        assert c.set_mode(4) == 0  # GUIDED
    assert c.arm() == 0
    assert c.command(22, 0, 0, 0, 0, 0, 0, 12.0 if flavor == "ardupilot" else HOME[2] + 12) == 0
    top = c.recv("GLOBAL_POSITION_INT", 10.0, lambda m: m.relative_alt > 11_700)
    assert top is not None
    ext = c.recv("EXTENDED_SYS_STATE", 2.0)
    assert ext.landed_state == 2  # in air
    assert c.arm() == 0 and c.command(400, 0) == 4  # disarm in the air refused
    # reposition (COMMAND_INT DO_REPOSITION, relative altitude) 40 m north at 20 m
    lat, lon, _ = pymap3d.enu2geodetic(0.0, 40.0, 0.0, *HOME)
    # PX4 reads DO_REPOSITION's altitude as AMSL whatever the frame (measured); ArduCopter
    # honours the frame.
    alt = 20.0 if flavor == "ardupilot" else HOME[2] + 20.0
    c.mav.command_int_send(1, 1, 6, 192, 0, 0, -1, 1, 0, float("nan"),
                           round(lat * 1e7), round(lon * 1e7), alt)  # fmt: skip
    assert c.recv("COMMAND_ACK", 2.0, lambda m: m.command == 192).result == 0
    there = c.recv(
        "GLOBAL_POSITION_INT",
        15.0,
        lambda m: abs(m.lat - lat * 1e7) < 20 and abs(m.relative_alt - 20_000) < 300,
    )
    assert there is not None  # fmt: skip
    assert c.command(20) == 0  # RTL
    rtl = (6, 0) if flavor == "ardupilot" else (px4_custom_mode(4, 5), 0)
    hb = c.recv("HEARTBEAT", 2.0, lambda m: m.get_srcSystem() == 1 and m.custom_mode == rtl[0])
    assert hb is not None
    done = c.recv("HEARTBEAT", 25.0, lambda m: m.get_srcSystem() == 1 and not _armed(m))
    assert done is not None  # landed at home and disarmed
    pos = c.recv("GLOBAL_POSITION_INT", 2.0)
    assert abs(pos.relative_alt) < 50
    n, e = (pos.lat * 1e-7 - HOME[0]) * 111_320, (pos.lon * 1e-7 - HOME[1]) * 90_800
    assert np.hypot(n, e) < 2.0
