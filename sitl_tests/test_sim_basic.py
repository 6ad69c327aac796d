"""The sim process as a MAVLink endpoint: READY, heartbeats, telemetry rates, clients, errors."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import subprocess
import sys

import pytest

from sitl_tests.conftest import HOME, REPO
from sitl_tests.mav_client import waypoint_items
from sitl_tests.sim.flavors import px4_custom_mode


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_heartbeat_and_telemetry_rates(start_sim, client_factory, flavor):
    sim = start_sim("--flavor", flavor, "--speedup", "4")
    c = client_factory(sim.port)
    hb = c.connect()
    assert hb.type == 2  # MAV_TYPE_QUADROTOR
    if flavor == "ardupilot":
        assert (hb.autopilot, hb.custom_mode, hb.base_mode, hb.system_status) == (3, 0, 0x59, 3)
    else:
        assert hb.autopilot == 12
        assert hb.custom_mode == px4_custom_mode(4, 3)  # AUTO.LOITER ("Hold")
    msgs = c.collect(1.5)  # 6 sim seconds
    by_type: dict[str, list] = {}
    for m in msgs:
        if m.get_srcSystem() == 1:
            by_type.setdefault(m.get_type(), []).append(m)
    for kind in ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"):
        times = [m.time_boot_ms for m in by_type[kind]]
        span_s = (times[-1] - times[0]) / 1000
        assert span_s > 4
        assert (len(times) - 1) / span_s >= 4.0 - 1e-6, kind
    hb_times = [m for m in by_type["HEARTBEAT"]]
    assert 4 <= len(hb_times) <= 8  # 1 Hz in sim time over ~6 sim s
    assert len(by_type["SYS_STATUS"]) >= 4 * 5
    for kind in ("SYSTEM_TIME", "MISSION_CURRENT", "EXTENDED_SYS_STATE", "HOME_POSITION"):
        assert kind in by_type, kind
    st = by_type["SYSTEM_TIME"][-1]
    assert st.time_unix_usec > 1.7e15
    assert sim.stop() < 1.0  # SIGTERM stops it within a second
    assert sim.proc.returncode == 0


def test_serves_two_clients_and_routes_replies(start_sim, client_factory):
    sim = start_sim("--speedup", "2")
    a = client_factory(sim.port, sysid=255)
    b = client_factory(sim.port, sysid=254)
    a.connect()
    b.connect()
    # a command from b is answered to b only
    b.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
    assert b.recv("AUTOPILOT_VERSION", 2.0) is not None
    assert a.recv("AUTOPILOT_VERSION", 0.5) is None
    # both keep getting telemetry; b's heartbeat is routed to a
    assert a.recv("GLOBAL_POSITION_INT", 1.0) is not None
    assert b.recv("GLOBAL_POSITION_INT", 1.0) is not None
    b.heartbeat()
    assert a.recv("HEARTBEAT", 1.0, lambda m: m.get_srcSystem() == 254) is not None
    # one upload at a time: while a uploads, b's MISSION_COUNT is DENIED (ArduPilot)
    a.mav.mission_count_send(1, 1, 3, 0)
    assert a.recv(("MISSION_REQUEST", "MISSION_REQUEST_INT"), 2.0).seq == 0
    b.mav.mission_count_send(1, 1, 2, 0)
    assert b.recv("MISSION_ACK", 2.0).type == 14
    b._send_item(waypoint_items(HOME, 3)[0])  # b's item for a's upload: DENIED too
    assert b.recv("MISSION_ACK", 2.0).type == 14
    assert a.upload(waypoint_items(HOME, 3)) == 0  # a's own new COUNT restarts it


def test_malformed_input_is_counted_and_dropped(start_sim, client_factory):
    sim = start_sim("--speedup", "2")
    c = client_factory(sim.port)
    c.connect()
    c.conn.write(b"\xfd\x09\x00\x00\x00\xff\xbe\x00\x00\x00garbage-garbage" * 20)
    c.conn.write(bytes(range(256)))
    assert c.command(512, 148) == 0  # still answering
    sim.stop()
    assert "bad messages dropped: " in sim.log_text()
    dropped = int(sim.log_text().split("bad messages dropped: ")[1].split(";")[0])
    assert dropped >= 1


def test_zero_streams_until_requested(start_sim, client_factory):
    sim = start_sim("--streams", "zero", "--speedup", "4")
    c = client_factory(sim.port)
    c.connect()
    assert c.recv("GLOBAL_POSITION_INT", 0.75) is None  # 3 sim s: nothing but heartbeats
    assert c.set_interval(33, 10.0) == 0
    msgs = [m for m in c.collect(1.0) if m.get_type() == "GLOBAL_POSITION_INT"]
    span_s = (msgs[-1].time_boot_ms - msgs[0].time_boot_ms) / 1000
    assert (len(msgs) - 1) / span_s == pytest.approx(10.0, rel=0.1)
    assert c.set_interval(33, 0) == 0  # -1: off
    c.collect(0.2)
    assert c.recv("GLOBAL_POSITION_INT", 0.5) is None
    # REQUEST_DATA_STREAM (legacy) turns on the POSITION group
    c.mav.request_data_stream_send(1, 1, 6, 2, 1)
    assert c.recv("LOCAL_POSITION_NED", 1.5) is not None
    # MAV_CMD_REQUEST_MESSAGE and REQUEST_AUTOPILOT_CAPABILITIES
    assert c.command(512, 245) == 0
    assert c.recv("EXTENDED_SYS_STATE", 1.0) is not None
    assert c.command(520, 1) == 0
    ver = c.recv("AUTOPILOT_VERSION", 1.0)
    assert ver is not None and ver.capabilities & 4  # MISSION_INT
    assert c.command(12345) == 3  # unknown command: UNSUPPORTED


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sitl_tests.sim", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=30,
    )


def test_bad_arguments_are_named():
    r = _run_cli("--faults", "loss=0.2,lsos=0.1")
    assert r.returncode == 2 and "lsos" in r.stderr
    r = _run_cli("--faults", "loss=1.5")
    assert r.returncode == 2 and "'loss'" in r.stderr
    r = _run_cli("--faults", "flood=150")
    assert r.returncode == 2 and "RATE:RADIUS_M" in r.stderr
    r = _run_cli("--faults", "spoof=XYZ:5:500")
    assert r.returncode == 2 and "ICAO:START_S:OFFSET_M" in r.stderr
    r = _run_cli("--home", "-95,149,584")
    assert r.returncode == 2 and "latitude" in r.stderr
    r = _run_cli("--listen", "udp:127.0.0.1:0")
    assert r.returncode == 2 and "--listen" in r.stderr


def test_bad_traffic_file_is_named(tmp_path):
    bad = tmp_path / "t.json"
    bad.write_text('{"intruders": [{"kind": "adsb", "icao": "ZZZ", "start_enu_m": [0, 0, 0]}]}')
    r = _run_cli("--traffic", str(bad))
    assert r.returncode == 2 and "intruder 0" in r.stderr and "icao" in r.stderr


def test_tcp_listener(tmp_path, client_factory):
    port_file = tmp_path / "tcp.port"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl_tests.sim", "--listen", "tcpin:127.0.0.1:0",
         "--port-file", str(port_file), "--speedup", "2"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        line = proc.stdout.readline().strip()
        port = int(port_file.read_text())
        assert line == f"READY tcpin:127.0.0.1:{port}"
        c = client_factory(port, scheme="tcp")
        assert c.connect().autopilot == 3
        assert c.command(512, 148) == 0
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=3)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_parameter_protocol(start_sim, client_factory, flavor):
    sim = start_sim("--flavor", flavor, "--speedup", "2")
    c = client_factory(sim.port)
    c.connect()
    c.mav.param_request_list_send(1, 1)
    first = c.recv("PARAM_VALUE", 2.0)
    values = {first.param_id: first.param_value}
    while len(values) < first.param_count:
        m = c.recv("PARAM_VALUE", 1.0)
        assert m is not None
        values[m.param_id] = m.param_value
    name, new = ("WPNAV_SPEED", 500.0) if flavor == "ardupilot" else ("MPC_XY_CRUISE", 8.0)
    assert name in values
    c.mav.param_set_send(1, 1, name.encode(), new, 9)
    echo = c.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == name)
    assert echo.param_value == new
    c.mav.param_request_read_send(1, 1, name.encode(), -1)
    assert c.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == name).param_value == new


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_set_mode_message_and_command_int(start_sim, client_factory, flavor):
    sim = start_sim("--flavor", flavor, "--speedup", "4", "--gps-fix-s", "0.1")
    c = client_factory(sim.port)
    c.connect()
    assert c.recv("HOME_POSITION", 2.0) is not None  # position fix: RTL is allowed now
    rtl = 6 if flavor == "ardupilot" else px4_custom_mode(4, 5)
    c.mav.set_mode_send(1, 1, rtl)
    assert c.recv("COMMAND_ACK", 2.0, lambda m: m.command == 11).result == 0
    hb = c.recv("HEARTBEAT", 2.0, lambda m: m.get_srcSystem() == 1 and m.custom_mode == rtl)
    assert hb is not None
    c.mav.command_int_send(1, 1, 0, 512, 0, 0, 148, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE
    assert c.recv("AUTOPILOT_VERSION", 2.0) is not None
    c.mav.timesync_send(0, 12345)
    ts = c.recv("TIMESYNC", 2.0, lambda m: m.ts1 == 12345)
    assert ts is not None and ts.tc1 > 0
