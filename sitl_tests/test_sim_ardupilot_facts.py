"""Each measured ArduCopter fact (../shared/notes/mavlink-facts.md) pinned against the sim.

All run with ``--flavor ardupilot --rerequest-s 1.0`` (ArduCopter's own re-request interval).
Times are sim seconds, read from the vehicle's time_boot_ms (resolution 0.25 s at 4 Hz).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import math
from dataclasses import replace

import pymap3d
import pytest

from sitl_tests.conftest import HOME
from sitl_tests.mav_client import Item, waypoint_items

AP = ("--flavor", "ardupilot", "--rerequest-s", "1.0")
REQ = ("MISSION_REQUEST", "MISSION_REQUEST_INT")


def _saw_text(c, text: str, timeout_s: float = 1.0) -> bool:
    """True if STATUSTEXT ``text`` was already received or arrives within ``timeout_s``."""
    if text in c.statustexts:
        return True
    return c.recv("STATUSTEXT", timeout_s, lambda m: m.text == text) is not None


def _ap(start_sim, client_factory, *extra: str):
    sim = start_sim(*AP, "--speedup", "10", *extra)
    c = client_factory(sim.port)
    c.connect()
    return sim, c


def test_requests_with_mission_request_and_cancels_at_8_s(start_sim, client_factory):
    sim, c = _ap(start_sim, client_factory)
    items = waypoint_items(HOME, 4)
    c.mav.mission_count_send(1, 1, len(items), 0)
    kinds, times = [], []
    while True:
        m = c.recv((*REQ, "MISSION_ACK"), 3.0)
        assert m is not None
        if m.get_type() == "MISSION_ACK":
            ack, t_ack = m, c.last_boot_ms / 1000
            break
        kinds.append(m.get_type())
        times.append(c.last_boot_ms / 1000)
    assert set(kinds) == {"MISSION_REQUEST"}  # never MISSION_REQUEST_INT
    assert len(times) == 8  # first request and 7 re-requests of seq 0
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert all(abs(g - 1.0) <= 0.3 for g in gaps), gaps
    assert ack.type == 15  # OPERATION_CANCELLED
    assert t_ack - times[0] == pytest.approx(8.0, abs=0.4)
    assert _saw_text(c, "Mission upload timeout")
    # a normal upload answered with MISSION_ITEM_INT is still requested with MISSION_REQUEST
    c.mav.mission_count_send(1, 1, len(items), 0)
    for _ in items:
        m = c.recv(REQ, 2.0)
        assert m.get_type() == "MISSION_REQUEST"
        c._send_item(items[m.seq])
    assert c.recv("MISSION_ACK", 2.0).type == 0


def _store(c, n: int, alt_m: float) -> list[Item]:
    items = waypoint_items(HOME, n, alt_m=alt_m)
    assert c.upload(items) == 0
    return items


def _wait_cancel(c) -> None:
    ack = c.recv("MISSION_ACK", 3.0)
    assert ack is not None and ack.type == 15


def test_uploads_are_written_in_place(start_sim, client_factory):
    sim, c = _ap(start_sim, client_factory)
    old = _store(c, 6, alt_m=30.0)
    c.mav.mission_count_send(1, 1, 3, 0)  # COUNT 3 over 6 stored, no item sent
    _wait_cancel(c)
    got = c.download()
    assert len(got) == 3 and [g.z for g in got[1:]] == [old[1].z, old[2].z]
    old = _store(c, 6, alt_m=30.0)
    new = waypoint_items(HOME, 8, alt_m=60.0)
    c.mav.mission_count_send(1, 1, 8, 0)
    for _ in range(3):  # only items 0-2, then silence
        m = c.recv(REQ, 2.0)
        c._send_item(new[m.seq])
    _wait_cancel(c)
    got = c.download()
    assert len(got) == 6  # count still 6
    assert [g.z for g in got[1:3]] == [new[1].z, new[2].z]  # new 1-2
    assert [g.z for g in got[3:]] == [o.z for o in old[3:6]]  # old 3-5


def test_protocol_errors(start_sim, client_factory):
    sim, c = _ap(start_sim, client_factory)
    items = waypoint_items(HOME, 5)
    # out-of-sequence item: ACK 13, the upload stays alive and seq 0 is re-requested
    c.mav.mission_count_send(1, 1, len(items), 0)
    assert c.recv(REQ, 2.0).seq == 0
    c._send_item(items[2])
    assert c.recv("MISSION_ACK", 2.0).type == 13
    again = c.recv(REQ, 2.0)
    assert again.seq == 0
    # a download request during the upload: ACK 14 (DENIED)
    c.mav.mission_request_list_send(1, 1, 0)
    assert c.recv("MISSION_ACK", 2.0).type == 14
    # a new MISSION_COUNT from the same sender restarts the upload, which then completes
    assert c.upload(items) == 0
    # an item with no upload running: ACK 1
    c._send_item(items[1])
    assert c.recv("MISSION_ACK", 2.0).type == 1
    # COUNT 0 clears, "Flight plan received"
    assert c.upload([]) == 0
    assert _saw_text(c, "Flight plan received")
    assert len(c.download()) == 0  # nothing left, not even home (real ArduCopter, measured)
    for count in (700, 1000, 65535):
        c.mav.mission_count_send(1, 1, count, 0)
        assert c.recv("MISSION_ACK", 2.0).type == 4  # NO_SPACE
    assert _saw_text(c, "Only 650 items are supported")


def test_frames_and_invalid_items(start_sim, client_factory):
    sim, c = _ap(start_sim, client_factory)
    base = waypoint_items(HOME, 2)
    accepted = {6: 3, 5: 0, 0: 0, 3: 3, 10: 10, 11: 10, 2: 0}
    for sent, stored in accepted.items():
        z = base[1].z + (HOME[2] if sent in (0, 5) else 0.0)
        assert c.upload([base[0], replace(base[1], frame=sent, z=z)]) == 0, sent
        assert c.download()[1].frame == stored, sent
    for bad in (1, 4, 7, 12):
        assert c.upload([base[0], replace(base[1], frame=bad)]) == 2, bad  # UNSUPPORTED_FRAME
    cases = [
        (replace(base[1], x=95 * 10**7), 10),
        (replace(base[1], x=-91 * 10**7), 10),
        (replace(base[1], y=181 * 10**7), 11),
        (replace(base[1], z=1e6), 12),
        (replace(base[1], command=12345), 3),
    ]
    for item, result in cases:
        assert c.upload([base[0], item]) == result
    # a rejected item ends the upload; the items before it stay stored
    good = waypoint_items(HOME, 4, alt_m=70.0)
    assert c.upload(good[:3] + [replace(good[3], frame=1)]) == 2
    got = c.download()
    assert [g.z for g in got[1:3]] == [good[1].z, good[2].z]


def test_set_current(start_sim, client_factory):
    sim, c = _ap(start_sim, client_factory)
    _store(c, 6, alt_m=30.0)
    assert c.set_current(3)  # MISSION_CURRENT with the new seq
    c.mav.mission_set_current_send(1, 1, 40)  # invalid: no reply at all
    replies = c.collect(0.5)
    assert not [m for m in replies if m.get_type() == "MISSION_ACK"]
    assert all(m.seq == 3 for m in replies if m.get_type() == "MISSION_CURRENT")
    assert c.command(224, 4) == 0
    assert c.recv("MISSION_CURRENT", 1.0, lambda m: m.seq == 4) is not None
    assert c.command(224, 40) == 2  # DENIED


def _at(e_m: float, n_m: float, alt_m: float, seq: int) -> Item:
    lat, lon, _ = pymap3d.enu2geodetic(e_m, n_m, 0.0, *HOME)
    return Item(seq, 6, 16, x=round(lat * 1e7), y=round(lon * 1e7), z=alt_m)


def _course_deg(gpi) -> float:
    return math.degrees(math.atan2(gpi.vy, gpi.vx)) % 360  # NED: vy east, vx north


def test_mission_changes_in_flight(start_sim, client_factory):
    sim, c = _ap(start_sim, client_factory, "--gps-fix-s", "0.5", "--speedup", "20")
    home = Item(0, 0, 16, x=round(HOME[0] * 1e7), y=round(HOME[1] * 1e7), z=HOME[2])
    takeoff = Item(1, 6, 22, z=20.0)
    mission = [home, takeoff, _at(0, 150, 20, 2), _at(0, 300, 20, 3), _at(0, 450, 20, 4)]
    assert c.upload(mission) == 0
    c.recv("HOME_POSITION", 2.0)
    # Take off in GUIDED, then AUTO (on the ground AUTO waits for throttle: the next test).
    assert c.set_mode(4) == 0 and c.arm() == 0 and c.command(22, 0, 0, 0, 0, 0, 0, 20.0) == 0
    assert c.recv("GLOBAL_POSITION_INT", 5.0, lambda m: m.relative_alt > 3000) is not None
    assert c.set_mode(3) == 0
    hb = c.recv("HEARTBEAT", 2.0, lambda m: m.get_srcSystem() == 1 and m.custom_mode == 3)
    assert (hb.base_mode, hb.system_status) == (0xD9, 4)
    assert c.recv("MISSION_CURRENT", 20.0, lambda m: m.seq == 3 and m.mission_state == 3)
    c.mav.mission_clear_all_send(1, 1, 0)  # cannot clear a running mission: ACK 1
    assert c.recv("MISSION_ACK", 2.0).type == 1
    # same length, new item 3 to the east: restarts the command and turns toward it at once
    changed = mission[:3] + [_at(300, 150, 20, 3), mission[4]]
    assert c.upload(changed) == 0
    assert _saw_text(c, "Auto mission changed, restarted command")
    turned = c.recv("GLOBAL_POSITION_INT", 5.0, lambda m: 60 < _course_deg(m) < 120 and m.vy > 300)
    assert turned is not None, "did not turn toward the new item 3 (east)"
    # shorter than the current index: fails to restart, flies on to the OLD cached item 3
    c.statustexts.clear()
    assert c.upload(changed[:3]) == 0
    assert _saw_text(c, "Auto mission changed but failed to restart command")
    cur = c.recv("MISSION_CURRENT", 2.0)
    assert (cur.seq, cur.total) == (3, 2)
    done = c.recv("MISSION_CURRENT", 30.0, lambda m: m.mission_state == 5)
    assert done is not None and done.mission_mode == 1  # complete, still in AUTO
    pos = c.recv("GLOBAL_POSITION_INT", 1.0)
    e, n, _ = pymap3d.geodetic2enu(pos.lat * 1e-7, pos.lon * 1e-7, HOME[2], *HOME)
    assert math.hypot(e - 300, n - 150) < 3.0  # hovering at the cached (east) item 3
    hb = c.recv("HEARTBEAT", 2.0, lambda m: m.get_srcSystem() == 1)
    assert hb.custom_mode == 3
    # completed mission: DO_SET_MISSION_CURRENT p2=0 sets the index without moving ...
    assert c.command(224, 2, 0) == 0
    cur = c.recv("MISSION_CURRENT", 2.0, lambda m: m.seq == 2)
    assert cur.mission_state == 2
    for m in c.collect(0.3):  # ~6 sim s: it stays at the cached item 3, not off to item 2
        if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 1:
            e, n, _ = pymap3d.geodetic2enu(m.lat * 1e-7, m.lon * 1e-7, HOME[2], *HOME)
            assert math.hypot(e - 300, n - 150) < 3.0
    # ... p2=1 resets and flies again
    assert c.command(224, 2, 1) == 0
    assert c.recv("MISSION_CURRENT", 2.0, lambda m: m.seq == 2 and m.mission_state == 3)
    assert c.recv("GLOBAL_POSITION_INT", 5.0, lambda m: math.hypot(m.vx, m.vy) > 300)
    # LOITER with no RC input descends at about 2.5 m/s
    assert c.set_mode(5) == 0
    sinking = c.recv("GLOBAL_POSITION_INT", 5.0, lambda m: m.vz > 240)
    assert sinking is not None and sinking.vz == pytest.approx(250, abs=10)


def test_auto_on_the_ground_does_not_take_off_and_disarms_after_the_disarm_delay(
    start_sim, client_factory
):
    """Measured on the real ArduCopter (AUTO_OPTIONS 0, no RC throttle in SITL): armed in
    GUIDED, switched to AUTO with a take-off first, it stays on the ground and disarms after
    DISARM_DELAY (10 s); with AUTO_OPTIONS 2 it takes off by itself."""
    sim, c = _ap(start_sim, client_factory, "--gps-fix-s", "0.5", "--speedup", "20")
    home = Item(0, 0, 16, x=round(HOME[0] * 1e7), y=round(HOME[1] * 1e7), z=HOME[2])
    mission = [home, Item(1, 6, 22, z=20.0), _at(0, 150, 20, 2)]
    assert c.upload(mission) == 0
    c.recv("HOME_POSITION", 2.0)
    assert c.set_mode(4) == 0 and c.arm() == 0 and c.set_mode(3) == 0
    for m in c.collect(0.4):  # 8 sim s
        if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 1:
            assert m.relative_alt < 100
    disarmed = c.recv("HEARTBEAT", 1.0, lambda m: m.get_srcSystem() == 1 and not m.base_mode & 128)
    assert disarmed is not None
    c.mav.param_set_send(1, 1, b"AUTO_OPTIONS", 2.0, 9)
    assert c.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == "AUTO_OPTIONS").param_value == 2.0
    assert c.set_mode(4) == 0 and c.arm() == 0 and c.set_mode(3) == 0
    assert c.recv("GLOBAL_POSITION_INT", 5.0, lambda m: m.relative_alt > 5000) is not None
