"""A plain pymavlink (MAVLink 2) client uploads, downloads, clears and sets the current item."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from dataclasses import replace

import pytest

from sitl_tests.conftest import HOME
from sitl_tests.mav_client import waypoint_items


def _expected_frame(flavor: str, frame: int) -> int:
    return {6: 3, 5: 0}.get(frame, frame) if flavor == "ardupilot" else frame


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_upload_download_clear_set_current(start_sim, client_factory, flavor):
    sim = start_sim("--flavor", flavor, "--speedup", "5")
    c = client_factory(sim.port)
    c.connect()
    items = waypoint_items(HOME, 50)
    assert c.upload(items) == 0
    got = c.download()
    assert len(got) == 50
    start = 0
    if flavor == "ardupilot":  # seq 0 is home, overwritten on upload
        assert (got[0].x, got[0].y) == (round(HOME[0] * 1e7), round(HOME[1] * 1e7))
        assert got[0].z == pytest.approx(HOME[2])
        start = 1
    for sent, back in zip(items[start:], got[start:], strict=True):
        assert back.seq == sent.seq
        assert back.command == sent.command
        assert back.frame == _expected_frame(flavor, sent.frame)
        assert (back.x, back.y) == (sent.x, sent.y)
        assert back.z == pytest.approx(sent.z, abs=1e-4)
        assert (back.param1, back.param2, back.autocontinue) == (sent.param1, sent.param2, 1)

    assert c.set_current(10)
    if flavor == "ardupilot":
        assert c.command(224, 20) == 0
        assert c.command(224, 100) == 2  # not in the mission: DENIED
    else:
        assert c.command(224, 20) == 3  # PX4 1.15: UNSUPPORTED (measured)
        assert c.set_current(20)
    assert c.recv("MISSION_CURRENT", 2.0, lambda m: m.seq == 20) is not None
    cur = c.recv("MISSION_CURRENT", 2.0)
    assert cur.seq == 20
    assert cur.total == (49 if flavor == "ardupilot" else 50)

    assert c.clear() == 0
    left = c.download()
    assert len(left) == 0  # ArduCopter too: home is not kept after a clear (measured)
    cur = c.recv("MISSION_CURRENT", 2.0)
    assert cur.mission_state == 1  # no mission


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_fence_and_rally_uploads_are_stored_apart_from_the_mission(
    start_sim, client_factory, flavor
):
    sim = start_sim("--flavor", flavor, "--speedup", "5")
    c = client_factory(sim.port)
    c.connect()
    assert c.download(mission_type=1) == [] and c.download(mission_type=2) == []
    square = waypoint_items(HOME, 4, spacing_m=50.0)
    fence = [replace(f, frame=5, command=5002, param1=4.0) for f in square]
    rally = [replace(r, frame=3, command=5100) for r in waypoint_items(HOME, 2, alt_m=40.0)]
    assert c.upload(fence, 1) == 0 and c.upload(rally, 2) == 0
    got = c.download(mission_type=1)
    assert [(m.command, m.x, m.y, m.param1) for m in got] == [(5002, f.x, f.y, 4.0) for f in fence]
    assert all(m.mission_type == 1 for m in got)
    got = c.download(mission_type=2)
    assert [(m.command, m.x, m.y, m.z) for m in got] == [(5100, r.x, r.y, r.z) for r in rally]
    mission = c.download()
    assert all(m.command == 16 for m in mission)  # the mission is untouched
    # Not fence items: refused (UNSUPPORTED), and the stored fence stays.
    assert c.upload([replace(f, command=16) for f in square], 1) == 3
    assert len(c.download(mission_type=1)) == 4
    # A polygon that claims 5 vertices but has 4: refused (ERROR), the fence stays.
    assert c.upload([replace(f, param1=5.0) for f in fence], 1) == 1
    assert len(c.download(mission_type=1)) == 4
    assert c.clear(mission_type=2) == 0 and c.download(mission_type=2) == []
    assert len(c.download(mission_type=1)) == 4


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_count_zero_clears_and_too_many_items_is_no_space(start_sim, client_factory, flavor):
    sim = start_sim("--flavor", flavor, "--speedup", "5", "--max-items", "60")
    c = client_factory(sim.port)
    c.connect()
    assert c.upload(waypoint_items(HOME, 5)) == 0
    assert c.upload([]) == 0
    assert len(c.download()) == 0  # ArduCopter too: nothing left, home included (measured)
    c.mav.mission_count_send(1, 1, 61, 0)
    ack = c.recv("MISSION_ACK", 2.0)
    assert ack.type == 4  # NO_SPACE


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_client_cancel_with_ack_15(start_sim, client_factory, flavor):
    """PX4 honours MISSION_ACK OPERATION_CANCELLED during an upload; ArduPilot does not (it keeps
    re-requesting until its own timeout)."""
    sim = start_sim("--flavor", flavor, "--speedup", "5")
    c = client_factory(sim.port)
    c.connect()
    items = waypoint_items(HOME, 5)
    c.mav.mission_count_send(1, 1, len(items), 0)
    assert c.recv(("MISSION_REQUEST", "MISSION_REQUEST_INT"), 2.0).seq == 0
    c.mav.mission_ack_send(1, 1, 15, 0)  # OPERATION_CANCELLED
    late = [m for m in c.collect(0.6) if m.get_type().startswith("MISSION_REQUEST")]
    if flavor == "px4":
        assert len(late) <= 1  # at most one already on the wire; not the ~12 of 3 sim s
    else:
        assert len(late) >= 8  # re-requests every 0.25 sim s go on
    assert c.upload(items) == 0  # and a new upload is accepted at once


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_integer_parameters_travel_as_each_autopilot_sends_them(start_sim, client_factory, flavor):
    """Measured on the real SITLs: ArduPilot casts an integer parameter to the float field
    (FENCE_TYPE 7 -> 7.0), PX4 copies its bytes (GF_ACTION 2 -> 2.8e-45); a PX4 PARAM_SET is
    read the same way, so 3 must be sent as its bytes."""
    import struct

    sim = start_sim("--flavor", flavor, "--speedup", "5")
    c = client_factory(sim.port)
    c.connect()
    name, value, ptype = ("FENCE_TYPE", 7, 2) if flavor == "ardupilot" else ("GF_ACTION", 2, 6)

    def field(v: int) -> float:
        return float(v) if flavor == "ardupilot" else struct.unpack("<f", struct.pack("<i", v))[0]

    c.mav.param_request_read_send(1, 1, name.encode(), -1)
    msg = c.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == name)
    assert msg.param_type == ptype and msg.param_value == pytest.approx(field(value), abs=0)
    c.mav.param_set_send(1, 1, name.encode(), field(3), ptype)
    msg = c.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == name)
    assert msg.param_value == pytest.approx(field(3), abs=0)
