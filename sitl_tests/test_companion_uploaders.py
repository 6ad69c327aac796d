"""Both mission uploaders (pymavlink ``MissionClient``, MAVSDK ``MavsdkMissionClient``) held to
the same tests against the simulated autopilot, both flavors, over UDP (issue 5); and one
flight end to end with the MAVSDK uploader."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import re
import time
from dataclasses import replace

import numpy as np
import pytest

from companion.config import CompanionConfig, LinkConfig
from companion.geodesy import EnuFrame
from companion.mavlink.mission_client import MissionClient, MissionError, ProtocolTimeouts
from companion.mavlink.mission_items import build_mission
from companion.mavlink.verify import mission_differences
from sitl_tests.audit_checks import assert_audited
from sitl_tests.conftest import HOME

UPLOADERS = ["pymavlink", "mavsdk"]
FLAVORS = ["ardupilot", "px4"]
N_ITEMS = 30


def _mission(flavor: str) -> list:
    """A 30-item mission as the companion builds it: [home], takeoff, speed, waypoints, land."""
    n_vertices = N_ITEMS - (3 if flavor == "ardupilot" else 2)
    path = np.column_stack(
        [np.linspace(0.0, 1500.0, n_vertices), 40.0 * np.sin(np.arange(n_vertices))]
    )
    mission = build_mission(path, EnuFrame(*HOME), HOME, 30.0, 10.0, 3.0, "land", flavor, True)
    assert len(mission.items) == N_ITEMS
    return list(mission.items)


@pytest.fixture
def open_client():
    """``open_client(uploader, port)``: a connected mission client; closed afterwards."""
    closers = []

    def _open(uploader: str, port: int):
        if uploader == "pymavlink":
            from companion.mavlink.link import MavLink

            link = MavLink(LinkConfig(connect=f"udpout:127.0.0.1:{port}"))
            closers.append(link.close)
            link.open().start()
            link.wait_autopilot(10.0)
            return MissionClient(link, ProtocolTimeouts())
        pytest.importorskip("mavsdk")
        from companion.mavlink.mavsdk_uploader import MavsdkMissionClient

        client = MavsdkMissionClient(f"udpout://127.0.0.1:{port}", target_system=1)
        closers.append(client.close)
        return client

    try:
        yield _open
    finally:
        for close in reversed(closers):
            close()


@pytest.mark.parametrize("flavor", FLAVORS)
@pytest.mark.parametrize("uploader", UPLOADERS)
def test_upload_download_set_current_clear(start_sim, open_client, uploader, flavor):
    sim = start_sim("--flavor", flavor)
    client = open_client(uploader, sim.port)
    items = _mission(flavor)
    report = client.upload(items, deadline_s=10.0)
    assert report.ack_seen and report.requests >= N_ITEMS and report.duration_s < 1.0
    stored = client.download()
    assert len(stored) == N_ITEMS
    assert not mission_differences(items, stored, flavor)
    # Frames as the flavor stores them: ArduPilot answers in non-INT form (6 -> 3).
    assert {b.frame for a, b in zip(items, stored, strict=True) if a.frame == 6} == (
        {3} if flavor == "ardupilot" else {6}
    )
    client.set_current(7)
    with pytest.raises(MissionError):
        client.set_current(N_ITEMS + 10)
    client.clear()
    left = client.download()
    # MISSION_CLEAR_ALL leaves nothing, ArduCopter included (measured); MAVSDK instead uploads a
    # lone home item to an ArduPilot.
    assert len(left) == (1 if uploader == "mavsdk" and flavor == "ardupilot" else 0)
    sim.stop()
    log = sim.log_text()
    assert f"mission upload: {N_ITEMS} items accepted" in log


@pytest.mark.parametrize("flavor", FLAVORS)
@pytest.mark.parametrize("uploader", UPLOADERS)
def test_upload_completes_at_20_percent_loss(start_sim, open_client, uploader, flavor):
    """20 % loss each way: the upload completes within its deadline (MAVSDK's TIMEOUTs are
    retried whole by MavsdkMissionClient)."""
    sim = start_sim("--flavor", flavor, "--faults", "loss=0.2", "--seed", "7", "--speedup", "4")
    client = open_client(uploader, sim.port)
    report = client.upload(_mission(flavor), deadline_s=20.0)
    assert report.duration_s < 20.0 and report.requests >= N_ITEMS
    sim.stop()
    log = sim.log_text()
    assert f"mission upload: {N_ITEMS} items accepted" in log
    assert log.count("re-request seq") >= 1  # the loss did bite


@pytest.mark.parametrize("uploader", UPLOADERS)
def test_rejected_upload_is_a_mission_error_then_succeeds(start_sim, open_client, uploader):
    sim = start_sim("--faults", "reject_upload=1")
    client = open_client(uploader, sim.port)
    items = _mission("ardupilot")
    with pytest.raises(MissionError) as err:
        client.upload(items, deadline_s=10.0)
    if uploader == "pymavlink":
        assert "MAV_MISSION_ERROR" in str(err.value)
    else:
        # MAVSDK names its own result for the ACK MAV_MISSION_ERROR, not the ACK type
        assert "[MAVSDK PROTOCOL_ERROR]" in str(err.value)
    assert client.upload(items, deadline_s=10.0).ack_seen
    assert len(client.download()) == N_ITEMS


@pytest.mark.parametrize(
    ("uploader", "flavor"),
    [
        ("pymavlink", "ardupilot"),
        pytest.param("pymavlink", "px4"),
        ("mavsdk", "ardupilot"),
        ("mavsdk", "px4"),
    ],
)
def test_stalled_upload_ends_at_the_deadline_and_the_next_one_lands(
    start_sim, open_client, uploader, flavor
):
    """The vehicle stops requesting half way: the upload gives up at its deadline (and cancels
    the transfer, which PX4 honours), and the next upload replaces the half-written mission."""
    sim = start_sim("--flavor", flavor, "--faults", "stall_upload=1")
    client = open_client(uploader, sim.port)
    items = _mission(flavor)
    t0 = time.monotonic()
    with pytest.raises(MissionError, match="deadline"):
        client.upload(items, deadline_s=1.0)
    assert time.monotonic() - t0 == pytest.approx(1.0, abs=0.3)
    assert client.upload(items, deadline_s=10.0).ack_seen
    stored = client.download()
    assert len(stored) == N_ITEMS and not mission_differences(items, stored, flavor)
    sim.stop()
    cancelled = "mission upload: cancelled by the client" in sim.log_text()
    assert cancelled == (flavor == "px4")  # ArduPilot ignores a cancel and times out instead


def test_mavsdk_timeout_is_retried_whole_within_the_deadline(start_sim, open_client):
    """MAVSDK gives up on a silent vehicle with TIMEOUT (5 retries of 0.5 s, measured 2.5 s);
    MavsdkMissionClient starts the upload again, which the vehicle then completes."""
    sim = start_sim("--faults", "stall_upload=1")
    client = open_client("mavsdk", sim.port)
    items = _mission("ardupilot")
    report = client.upload(items, deadline_s=10.0)
    assert report.ack_seen and report.count_resends == 1 and report.duration_s < 10.0
    stored = client.download()
    assert len(stored) == N_ITEMS and not mission_differences(items, stored, "ardupilot")
    sim.stop()
    assert "new MISSION_COUNT from the same sender restarts it" in sim.log_text()


def test_crossing_flight_with_the_mavsdk_uploader(tmp_path):
    pytest.importorskip("mavsdk")
    from companion.apps.demo import run_demo

    cfg = CompanionConfig()
    cfg = replace(cfg, mission=replace(cfg.mission, uploader="mavsdk"))
    # MAVSDK runs on its own wall clock: this flight is real time (at 20x).
    summary, truth, events, _ = run_demo(
        "crossing", 20.0, 1, cfg, tmp_path, max_s=60.0, lockstep=False
    )
    assert summary["replans"] >= 1, summary
    assert summary["reached_goal"], summary
    radius = summary["protected_radius_m"]
    assert summary["min_separation_m"] and min(summary["min_separation_m"].values()) >= radius
    assert_audited(summary["audit"], summary["uploads"], events)
    uploads = [e for e in events if e["event"] == "upload"]
    assert uploads and all(e["checked"] and e["verified"] for e in uploads)
    # Every mission went up through MAVSDK: the sim's second client (the pymavlink link
    # connects first), never the companion's link.
    log = (tmp_path / "sim.log").read_text()
    clients = re.findall(r"new client (\(.*?\))", log)
    senders = set(re.findall(r"MISSION_COUNT \d+ from (\(.*?\))", log))
    assert len(clients) == 2 and senders == {clients[1]}, (clients, senders)


@pytest.mark.parametrize(
    ("connect", "url"),
    [
        ("udpout:127.0.0.1:14550", "udpout://127.0.0.1:14550"),
        ("udpin:0.0.0.0:14550", "udpin://0.0.0.0:14550"),
        ("udp:0.0.0.0:14550", "udpin://0.0.0.0:14550"),
        ("tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
        ("tcpin:0.0.0.0:5760", "tcpin://0.0.0.0:5760"),
        ("serial:///dev/ttyUSB0:57600", "serial:///dev/ttyUSB0:57600"),
    ],
)
def test_mavsdk_url_from_the_companions_connection_string(connect, url):
    from companion.mavlink.mavsdk_uploader import mavsdk_url

    assert mavsdk_url(connect) == url


@pytest.mark.parametrize("connect", ["/dev/ttyUSB0,57600", "udpout:127.0.0.1", "udpout:h:99999"])
def test_mavsdk_url_refuses_what_it_cannot_convert(connect):
    from companion.mavlink.mavsdk_uploader import mavsdk_url

    with pytest.raises(ValueError, match="mission.mavsdk_connect"):
        mavsdk_url(connect)


def test_mavsdk_uploader_on_a_udpin_port_the_link_holds_says_so():
    pytest.importorskip("mavsdk")
    import socket

    from companion.mavlink.mavsdk_uploader import MavsdkMissionClient

    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        held.bind(("127.0.0.1", 0))
        port = held.getsockname()[1]
        with pytest.raises(MissionError, match="BIND_ERROR.*mission.mavsdk_connect"):
            MavsdkMissionClient(f"udpin://127.0.0.1:{port}", connect_timeout_s=0.5)
    finally:
        held.close()


def test_mavsdk_uploader_without_mavsdk_names_the_extra(monkeypatch):
    import sys

    from companion.mavlink.mavsdk_uploader import MavsdkMissionClient

    monkeypatch.setitem(sys.modules, "mavsdk", None)
    with pytest.raises(ImportError, match=r"ccrrt\[mavsdk\]"):
        MavsdkMissionClient("udpout://127.0.0.1:9")
