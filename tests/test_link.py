"""The MAVLink link over loopback UDP against a scripted peer (a bare pymavlink endpoint)."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import hashlib
import time

import numpy as np
import pytest
from pymavlink import mavutil

from companion.config import LinkConfig
from companion.mavlink.link import (
    MAV_COMP_ID_ONBOARD_COMPUTER,
    LinkEvent,
    MavLink,
    load_signing_key,
    parse_connection,
)
from companion.mavlink.timebase import WallTimebase

mavlink = mavutil.mavlink
KEY = hashlib.sha256(b"ccrrt test key").digest()


class FakeTime(WallTimebase):
    """A timebase whose clock the test advances by hand (silence detection without sleeping)."""

    def __init__(self) -> None:
        self.t = 1000.0

    def monotonic(self) -> float:
        return self.t


class Peer:
    """A scripted MAVLink endpoint (autopilot or stranger) on loopback."""

    def __init__(self, device: str, sysid: int, compid: int = 1, key: bytes | None = None):
        self.conn = mavutil.mavlink_connection(
            device, source_system=sysid, source_component=compid, dialect="ardupilotmega"
        )
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.received: list = []

    @property
    def port(self) -> int:
        return self.conn.port.getsockname()[1]

    def heartbeat(self, autopilot: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA) -> None:
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, autopilot, 0x59, 0, 3)

    def drain(self) -> list:
        while (msg := self.conn.recv_msg()) is not None:
            if msg.get_type() != "BAD_DATA":
                self.received.append(msg)
        return self.received

    def close(self) -> None:
        self.conn.close()


def pump(link: MavLink, peer: Peer | None, until, timeout_s: float = 3.0) -> None:
    """Poll the link (and drain the peer) until ``until()`` holds; fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not until():
        assert time.monotonic() < deadline, "condition not reached in time"
        link.poll(0.01)
        if peer is not None:
            peer.drain()


@pytest.fixture
def autopilot():
    peer = Peer("udpin:127.0.0.1:0", sysid=7)
    yield peer
    peer.close()


def test_parse_connection_accepts_mavproxy_strings():
    assert parse_connection("udpin:0.0.0.0:14550").device == "udpin:0.0.0.0:14550"
    assert parse_connection("udp:0.0.0.0:14550").device == "udpin:0.0.0.0:14550"
    assert parse_connection("udpout:10.0.0.2:14550").is_network
    assert parse_connection("tcp:127.0.0.1:5760").device == "tcp:127.0.0.1:5760"
    serial = parse_connection("/dev/ttyACM0,115200")
    assert (serial.device, serial.baud, serial.is_network) == ("/dev/ttyACM0", 115200, False)
    assert parse_connection("/dev/ttyUSB0", default_baud=921600).baud == 921600


@pytest.mark.parametrize(
    "text, words",
    [
        ("", "empty"),
        ("udpin:14550", "HOST:PORT"),
        ("tcp:host:99999", "port"),
        ("/dev/x,fast", "baud"),
    ],
)
def test_parse_connection_names_the_bad_part(text, words):
    with pytest.raises(ValueError, match=words):
        parse_connection(text)


def test_signing_key_file_formats(tmp_path):
    hex_file = tmp_path / "hex.key"
    hex_file.write_text(KEY.hex() + "\n")
    raw_file = tmp_path / "raw.key"
    raw_file.write_bytes(KEY)
    phrase = tmp_path / "phrase.key"
    phrase.write_text("ccrrt test key\n")
    assert load_signing_key(hex_file) == KEY
    assert load_signing_key(raw_file) == KEY
    assert load_signing_key(phrase) == KEY
    with pytest.raises(ValueError, match="missing.key"):
        load_signing_key(tmp_path / "missing.key")


def test_identifies_as_onboard_computer_adopts_sysid_and_requests_streams(autopilot):
    link = MavLink(LinkConfig(connect=f"udpout:127.0.0.1:{autopilot.port}")).open()
    events = []
    link.subscribe_events(lambda event, ap: events.append((event, ap.sysid)))
    try:
        # Before discovery: onboard-computer heartbeat from the provisional id.
        pump(link, autopilot, lambda: any(m.get_type() == "HEARTBEAT" for m in autopilot.received))
        hb = next(m for m in autopilot.received if m.get_type() == "HEARTBEAT")
        assert hb.get_srcComponent() == MAV_COMP_ID_ONBOARD_COMPUTER
        assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        autopilot.received.clear()
        autopilot.heartbeat()
        info = link.wait_autopilot(3.0)
        assert (info.sysid, info.compid, info.flavor) == (7, 1, "ardupilot")
        assert events == [(LinkEvent.AUTOPILOT_FOUND, 7)]

        def requested() -> set[int]:
            return {
                int(m.param1)
                for m in autopilot.received
                if m.get_type() == "COMMAND_LONG"
                and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
            }

        pump(link, autopilot, lambda: mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE in requested())
        assert {33, 246, 2}.issubset(requested())
        pump(
            link,
            autopilot,
            lambda: any(
                m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 7 for m in autopilot.received
            ),
        )
        command = next(m for m in autopilot.received if m.get_type() == "COMMAND_LONG")
        assert (command.target_system, command.target_component) == (7, 1)
        assert command.get_srcSystem() == 7  # an onboard computer shares its vehicle's sysid
        assert all(m.get_msgbuf()[0] == 0xFD for m in autopilot.received)  # MAVLink 2 only
    finally:
        link.close()


def test_px4_flavor_and_target_system_filter(autopilot):
    link = MavLink(
        LinkConfig(connect=f"udpout:127.0.0.1:{autopilot.port}", target_system=9, sysid=42)
    ).open()
    try:
        pump(link, autopilot, lambda: bool(autopilot.received))
        autopilot.heartbeat(mavlink.MAV_AUTOPILOT_PX4)  # sysid 7: not the wanted target
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            link.poll(0.01)
        assert link.autopilot is None
    finally:
        link.close()
    target = Peer("udpin:127.0.0.1:0", sysid=9)
    link = MavLink(LinkConfig(connect=f"udpout:127.0.0.1:{target.port}", sysid=42)).open()
    try:
        pump(link, target, lambda: bool(target.received))
        target.heartbeat(mavlink.MAV_AUTOPILOT_PX4)
        info = link.wait_autopilot(3.0)
        assert info.flavor == "px4"
        assert link.sysid == 42  # a configured sysid is kept
    finally:
        link.close()
        target.close()


def test_silence_and_return_are_noticed_and_streams_rerequested(autopilot):
    fake = FakeTime()
    link = MavLink(
        LinkConfig(connect=f"udpout:127.0.0.1:{autopilot.port}", silence_s=3.0),
        fake,
    ).open()
    events = []
    link.subscribe_events(lambda event, ap: events.append(event))
    try:
        pump(link, autopilot, lambda: bool(autopilot.received))
        autopilot.heartbeat()
        link.wait_autopilot(3.0)
        fake.t += 2.0
        link.poll(0.0)
        assert link.autopilot_alive
        fake.t += 1.5  # 3.5 s since the heartbeat
        link.poll(0.0)
        assert not link.autopilot_alive
        assert events == [LinkEvent.AUTOPILOT_FOUND, LinkEvent.AUTOPILOT_LOST]
        autopilot.drain()
        autopilot.received.clear()
        autopilot.heartbeat()
        pump(link, autopilot, lambda: link.autopilot_alive)
        assert events[-1] == LinkEvent.AUTOPILOT_BACK
        pump(
            link, autopilot, lambda: any(m.get_type() == "COMMAND_LONG" for m in autopilot.received)
        )
    finally:
        link.close()


def test_unseen_stream_is_requested_again_with_growing_pauses_a_bounded_number_of_times(
    autopilot,
):
    fake = FakeTime()
    link = MavLink(
        LinkConfig(
            connect=f"udpout:127.0.0.1:{autopilot.port}",
            streams_hz={"ADSB_VEHICLE": 5.0},
            stream_rerequest_s=2.0,
            stream_tries=4,
            silence_s=1e9,
        ),
        fake,
    ).open()
    try:
        pump(link, autopilot, lambda: bool(autopilot.received))
        autopilot.heartbeat()
        link.wait_autopilot(3.0)
        sent_at = []
        for _ in range(60):  # 30 s in steps of 0.5 s
            fake.t += 0.5
            before = sum(m.get_type() == "COMMAND_LONG" for m in autopilot.received)
            link.poll(0.0)
            autopilot.drain()
            if sum(m.get_type() == "COMMAND_LONG" for m in autopilot.received) > before:
                sent_at.append(fake.t)
        link.poll(0.05)
        autopilot.drain()
        commands = [m for m in autopilot.received if m.get_type() == "COMMAND_LONG"]
        assert len(commands) == 4  # the first request and three more, then no more
        assert commands[0].param2 == pytest.approx(200000.0)  # 5 Hz = 200 ms interval
        gaps = np.diff(sent_at)
        assert len(gaps) >= 2 and np.all(np.diff(gaps) > 0)  # growing pauses
    finally:
        link.close()


def test_dispatch_queue_and_failing_subscriber():
    link = MavLink(LinkConfig(connect="udpin:127.0.0.1:0")).open()
    ap = Peer(f"udpout:127.0.0.1:{link.local_port}", sysid=1)
    seen = []
    try:

        def broken(msg):
            raise RuntimeError("subscriber bug")

        link.subscribe("ADSB_VEHICLE", broken)
        sub = link.subscribe(["ADSB_VEHICLE", "HEARTBEAT"], lambda m: seen.append(m.get_type()))
        with link.queue("ADSB_VEHICLE", predicate=lambda m: m.ICAO_address == 2) as q:
            ap.heartbeat()
            for icao in (1, 2, 3):
                ap.conn.mav.adsb_vehicle_send(icao, 0, 0, 0, 0, 0, 0, 0, b"X", 14, 1, 0x1FF, 0)
            got = q.get(timeout_s=3.0)
            assert got is not None and got.ICAO_address == 2
            assert q.get(timeout_s=0.05) is None
        assert seen.count("ADSB_VEHICLE") == 3 and "HEARTBEAT" in seen
        assert link.counters.dispatch_errors == 3
        sub.cancel()
        ap.conn.mav.adsb_vehicle_send(4, 0, 0, 0, 0, 0, 0, 0, b"X", 14, 1, 0x1FF, 0)
        ap.conn.write(b"\xfd\x05\x00\x00\x00garbage-bytes-that-are-not-mavlink")
        pump(link, None, lambda: link.counters.dispatch_errors == 4)
        assert seen.count("ADSB_VEHICLE") == 3
        pump(link, None, lambda: link.counters.bad_data >= 1)
    finally:
        link.close()
        ap.close()


def test_background_thread_serves_queue_while_other_subscribers_run():
    link = MavLink(LinkConfig(connect="udpin:127.0.0.1:0")).start()
    ap = Peer(f"udpout:127.0.0.1:{link.local_port}", sysid=1)
    traffic = []
    try:
        link.subscribe("ADSB_VEHICLE", traffic.append)
        ap.heartbeat()
        assert link.wait_autopilot(3.0).sysid == 1
        with link.queue("MISSION_ACK") as acks:
            for icao in range(50):
                ap.conn.mav.adsb_vehicle_send(icao, 0, 0, 0, 0, 0, 0, 0, b"X", 14, 1, 0x1FF, 0)
            ap.conn.mav.mission_ack_send(1, 191, 0)
            ack = acks.get(timeout_s=3.0)
        assert ack is not None and ack.type == 0
        with pytest.raises(Exception, match="background"):
            link.poll(0.0)
        deadline = time.monotonic() + 3.0
        while len(traffic) < 50 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(traffic) == 50
    finally:
        link.close()
        ap.close()
    assert not link.running


def test_signing_drops_and_counts_unsigned_and_wrongly_signed(tmp_path):
    key_file = tmp_path / "link.key"
    key_file.write_text(KEY.hex())
    link = MavLink(LinkConfig(connect="udpin:127.0.0.1:0", signing_key_file=str(key_file))).open()
    port = link.local_port
    good = Peer(f"udpout:127.0.0.1:{port}", sysid=1, key=KEY)
    unsigned = Peer(f"udpout:127.0.0.1:{port}", sysid=1)
    wrong = Peer(f"udpout:127.0.0.1:{port}", sysid=1, key=hashlib.sha256(b"other").digest())
    traffic = []
    try:
        link.subscribe("ADSB_VEHICLE", traffic.append)
        for peer, icao in ((good, 0xAAAAAA), (unsigned, 0xBBBBBB), (wrong, 0xCCCCCC)):
            peer.heartbeat()
            peer.conn.mav.adsb_vehicle_send(icao, 0, 0, 0, 0, 0, 0, 0, b"X", 14, 1, 0x1FF, 0)
        pump(
            link,
            None,
            lambda: link.counters.unsigned_rejected == 2 and link.counters.bad_signature == 2,
        )
        pump(link, None, lambda: len(traffic) == 1)
        assert traffic[0].ICAO_address == 0xAAAAAA
        assert link.autopilot is not None and link.autopilot.sysid == 1
        # Our own outgoing messages are signed: the good peer accepts them.
        pump(link, good, lambda: any(m.get_type() == "HEARTBEAT" for m in good.received))
        assert all(m.get_signed() for m in good.received)
        counters = link.counters
        assert counters.bad_data == 0
    finally:
        link.close()
        for peer in (good, unsigned, wrong):
            peer.close()


def test_tcp_client_connection():
    server = mavutil.mavlink_connection(
        "tcpin:127.0.0.1:0", source_system=3, source_component=1, dialect="ardupilotmega"
    )
    port = server.listen.getsockname()[1]
    link = MavLink(LinkConfig(connect=f"tcp:127.0.0.1:{port}")).open()
    try:
        deadline = time.monotonic() + 3.0
        got = []
        while link.autopilot is None:
            assert time.monotonic() < deadline, "no discovery over TCP"
            link.poll(0.01)
            while (msg := server.recv_msg()) is not None:
                got.append(msg)
            if got:  # connection accepted and our heartbeat arrived: answer as an autopilot
                server.mav.heartbeat_send(2, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3)
        assert link.autopilot.sysid == 3 and link.autopilot.flavor == "px4"
        assert any(m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191 for m in got)
    finally:
        link.close()
        server.close()


def test_one_list_of_non_vehicle_types_for_link_and_intake():
    """The generic multirotor (43) is a vehicle; Open Drone ID (34), ADS-B receivers and
    ground stations are not; the numbers are pymavlink's."""
    from companion.mavlink import link as link_module
    from companion.mavlink.mav_types import NON_VEHICLE_TYPES, is_vehicle
    from companion.traffic import intake

    assert is_vehicle(mavlink.MAV_TYPE_GENERIC_MULTIROTOR) and is_vehicle(43)
    assert is_vehicle(mavlink.MAV_TYPE_QUADROTOR) and is_vehicle(mavlink.MAV_TYPE_VTOL_TILTROTOR)
    for name in ("ODID", "ADSB", "GCS", "ONBOARD_CONTROLLER", "GIMBAL", "CAMERA", "FLARM"):
        assert not is_vehicle(getattr(mavlink, f"MAV_TYPE_{name}"))
    assert link_module.is_vehicle is is_vehicle and intake.is_vehicle is is_vehicle
    assert len(NON_VEHICLE_TYPES) >= 18
