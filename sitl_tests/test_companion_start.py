"""The start against a minimal foreign autopilot (``ccrrt sim --minimal``: no answer to the
parameter protocol, nor to FENCE or RALLY mission transfers, no SYSTEM_TIME), over sockets, in
lock-step (every figure in sim seconds): the first checked upload comes within 10 s of
HOME_POSITION directly and within 30 s through a relay that drops 30 % of the datagrams each
way (``sitl_tests/relay.py``); what could not be read is reported, and the vehicle is not armed
before the reads' deadline. Before the reads went side by side the same start took 57 s to its
first plan."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from companion.config import CompanionConfig
from companion.guidance.runner import Companion
from companion.mavlink.link import MavLink
from sitl_tests.relay import Relay
from sitl_tests.sim.lockstep import LOCKSTEP_COMMAND, LockstepTimebase

PARKED = {
    "intruders": [{
        "kind": "adsb", "icao": "ABCDEF", "callsign": "PARKED", "emitter_type": 14,
        "start_enu_m": [0.0, 400.0, 30.0], "vel_enu_mps": [0.0, 0.0, 0.0], "start_s": 0.0,
        "rate_hz": 1.0, "pos_noise_m": 3.0, "alt_noise_m": 3.0, "vel_noise_mps": 0.2,
    }]
}  # fmt: skip


def _is_grant(msg) -> bool:
    return getattr(msg, "command", None) == LOCKSTEP_COMMAND


@pytest.mark.parametrize("loss, within_s", [(0.0, 10.0), (0.3, 30.0)])
def test_the_first_checked_upload_does_not_wait_on_the_optional_reads(
    tmp_path, start_sim, loss, within_s
):
    traffic = tmp_path / "parked.json"
    traffic.write_text(json.dumps(PARKED))
    sim = start_sim("--lockstep", "--minimal", "--traffic", str(traffic), "--seed", "1")
    relay = None
    port = sim.port
    if loss:
        relay = Relay(f"udpout:127.0.0.1:{sim.port}", loss, seed=5, spare=_is_grant).start()
        port = relay.port
    cfg = CompanionConfig()
    cfg = replace(
        cfg,
        link=replace(cfg.link, connect=f"udpout:127.0.0.1:{port}"),
        loop=replace(cfg.loop, fly=True, max_duration_s=40.0,
                     event_log=str(tmp_path / "events.jsonl")),
        planning=replace(cfg.planning, executor="inline", work_rate_hz=50_000.0),
    )  # fmt: skip
    timebase = LockstepTimebase()
    link = MavLink(cfg.link, timebase)
    timebase.bind(link)
    try:
        companion = Companion(cfg, None, link, goal_offset_enu_m=(0.0, 800.0))
        companion.run()
    finally:
        link.close()
        if relay is not None:
            relay.stop()
    events = companion.events.events
    home_t = next(e for e in events if e["event"] == "connected")["home_t_s"]
    upload = next(e for e in events if e["event"] == "upload")
    airspace = next(e for e in events if e["event"] == "airspace")
    took = upload["t_vehicle_s"] - home_t
    print(f"loss {loss:.0%}: first checked upload {took:.1f} s after HOME_POSITION; reads "
          f"ended after {airspace['read_s']:.1f} s; missing {airspace['missing']}")  # fmt: skip
    assert upload["checked"] and upload["verified"]
    assert took <= within_s, [(e["event"], round(e["t_vehicle_s"] - home_t, 1)) for e in events]
    # Nothing of the vehicle's fence was read: said so, one entry per thing not read.
    missing = " | ".join(airspace["missing"])
    assert "FENCE mission" in missing and "RALLY mission" in missing
    assert missing.count("parameter FENCE_") == 6
    assert airspace["read_s"] <= cfg.planning.start_reads_s + 0.5
    # Directly, the intruder is confirmed while settling: the first route goes round it (through
    # the loss its third report may come later). Arming waited for the reads either way.
    plan = next(e for e in events if e["event"] == "plan")
    assert plan["obstacles"] >= 1 or loss
    takeoff = [e["t_vehicle_s"] for e in events if e["event"] == "takeoff"]
    assert (takeoff or loss) and all(t >= airspace["t_vehicle_s"] for t in takeoff)
    if relay is not None:
        assert relay.dropped["up"] > 10 and relay.dropped["down"] > 50
