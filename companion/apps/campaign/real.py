"""The same encounters against the real ArduCopter SITL, three ways (``bench/real_campaign.py``).

Each flight starts its own ArduCopter (``sitl_tests.sim.autopilots.start_ardupilot``, an
instance of its own: ``-I N``, ports 5760 + 10 N ...) at ``speedup``, the encounter's intruder
injected on its second link by ``sitl_tests.sim.inject`` (ADSB_VEHICLE with the same report
rate, noise and emitter category as on the sim: ``flights.write_traffic``), and the truth written
from the autopilot's own GLOBAL_POSITION_INT. The ways:

- ``unequipped``: the plain client flies the straight mission (``flights.fly_straight``);
- ``ap_avoidance``: the same, with ArduPilot's own ADS-B avoidance on: ``ADSB_TYPE 1`` and
  ``ADSB_LIST_RADIUS`` at boot, then over MAVLink ``AVD_ENABLE 1``, ``AVD_F_ACTION 3`` (move
  horizontally), ``AVD_W_ACTION 1`` (report), ``AVD_F_RCVRY 3`` (resume in AUTO),
  ``AVD_F_DIST_XY`` = the protected radius, ``AVD_F_DIST_Z 100``, ``AVD_F_TIME 30``
  (../shared/notes/mavlink-facts.md); it acts as mode AVOID_ADSB (19), counted in the truth;
- ``companion``: the companion (as ``ccrrt demo --autopilot ardupilot-sitl``).

The vehicle and the companion run on the wall clock (the autopilot lock-stepped with its own
physics at ``speedup``): unlike the sim's, these flights are not repeatable to the report.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from companion.apps.campaign.flights import (
    ADSB_LIST_RADIUS_M,
    GOAL_ENU_M,
    MISSION,
    Flight,
    fly_straight,
    write_traffic,
)
from companion.apps.campaign.pair import encounter_of, flight_fields
from companion.apps.demo import DEFAULT_HOME, ChildProgram, read_truth
from companion.config import CompanionConfig
from companion.guidance.audit import audit_file
from companion.guidance.runner import Companion
from companion.mavlink.link import MavLink, mavlink
from companion.mavlink.params import set_param
from sitl_tests.sim.autopilots import start_ardupilot
from sitl_tests.sim.encounters import sample_encounter

WAYS = ("unequipped", "ap_avoidance", "companion")
AVOIDANCE_MODE = "AVOID_ADSB"


def avoidance_params(radius_m: float) -> dict[str, float]:
    """AP_Avoidance's settings for a protected radius (module docstring), set over MAVLink."""
    return {"AVD_ENABLE": 1, "AVD_F_ACTION": 3, "AVD_W_ACTION": 1, "AVD_F_RCVRY": 3,
            "AVD_F_DIST_XY": radius_m, "AVD_F_DIST_Z": 100, "AVD_F_TIME": 30}  # fmt: skip


def _fly(way: str, traffic: Path, cfg: CompanionConfig, seed: int, wd: Path, speedup: float,
         instance: int | None, max_s: float) -> Flight:  # fmt: skip
    wall0 = time.monotonic()
    boot = {"ADSB_TYPE": 1, "ADSB_LIST_RADIUS": ADSB_LIST_RADIUS_M} if way == "ap_avoidance" else {}
    sitl = start_ardupilot(wd / "ardupilot", speedup, DEFAULT_HOME, boot, instance=instance)
    truth_path = wd / "truth.jsonl"
    injector = link = None
    events: list[dict] = []
    stats: dict[str, Any] = {}
    ready = None
    try:
        cmd = [sys.executable, "-m", "sitl_tests.sim.inject", "--connect", sitl.harness_url,
               "--truth", str(truth_path), "--seed", str(seed),
               "--traffic", str(traffic)]  # fmt: skip
        injector = ChildProgram(cmd, "the traffic injector", ready_timeout_s=60.0)
        if way == "companion":
            log_path = wd / "events.jsonl"
            ccfg = replace(
                cfg,
                link=replace(cfg.link, connect=sitl.companion_url),
                loop=replace(cfg.loop, fly=True, max_duration_s=max_s, event_log=str(log_path)),
            )
            companion = Companion(ccfg, None, goal_offset_enu_m=GOAL_ENU_M)
            st = companion.run()
            events = companion.events.events
            stats = {**vars(st), "audit": audit_file(log_path).summary()}
            ready = next((e["t_vehicle_s"] for e in events if e["event"] == "plan"), None)
        else:
            link = MavLink(replace(cfg.link, connect=sitl.companion_url)).start()
            if way == "ap_avoidance":
                link.wait_autopilot(60.0)
                for name, value in avoidance_params(cfg.planning.protected_radius_m).items():
                    set_param(link, name, float(value), mavlink.MAV_PARAM_TYPE_REAL32)
            ready = fly_straight(link, cfg, GOAL_ENU_M, link.timebase.sleep, max_s)
        time.sleep(2.0)  # the truth sees the last of the flight
    finally:
        if link is not None:
            link.close()
        if injector is not None:
            injector.stop()
        sitl.stop()
    return Flight(read_truth(truth_path), events, stats, ready, time.monotonic() - wall0, 0.0)


def fly_real(i: int, way: str, models: tuple[str, ...], cfg: CompanionConfig | None = None,
             speedup: float = 5.0, instance: int | None = None, max_s: float = 600.0,
             keep: Path | None = None) -> dict[str, Any]:  # fmt: skip
    """Encounter ``i`` of the campaign flown one way against ArduCopter: its record (the same
    fields as the sim campaign's, prefixed ``real_``), AP_Avoidance's time in AVOID_ADSB.
    ``keep``: a folder for the flight's truth (``<i>-<way>.jsonl``) and the companion's event
    log (``<i>-<way>.events.jsonl``), to look at or measure again."""
    if way not in WAYS:
        raise ValueError(f"way must be one of {', '.join(WAYS)}, got {way!r}")
    cfg = cfg or CompanionConfig()
    eid, model = encounter_of(i, models)
    enc = sample_encounter(eid, model, MISSION)
    with tempfile.TemporaryDirectory(prefix=f"ccrrt-real{i}-{way}-") as tmp:
        wd = Path(tmp)
        fl = _fly(way, write_traffic(enc, wd), cfg, eid, wd, speedup, instance, max_s)
        if keep is not None:
            keep.mkdir(parents=True, exist_ok=True)
            shutil.copy(wd / "truth.jsonl", keep / f"{i}-{way}.jsonl")
            if (wd / "events.jsonl").exists():
                shutil.copy(wd / "events.jsonl", keep / f"{i}-{way}.events.jsonl")
    rec = {"i": i, "model": model, "way": way, "weight": enc.weight,
           "target_hmd_m": enc.target.hmd_m, "target_vmd_m": enc.target.vmd_m}  # fmt: skip
    rec |= flight_fields("real", fl, cfg)
    modes = [r["ownship"].get("mode") for r in fl.truth]
    rec["avoid_entries"] = sum(
        1 for a, b in zip(modes, modes[1:], strict=False) if b == AVOIDANCE_MODE != a
    )
    rec["avoid_s"] = 0.1 * sum(m == AVOIDANCE_MODE for m in modes)
    if way == "companion":
        st = fl.stats
        rec |= {"replans": st["replans"], "uploads": st["uploads"], "no_path": st["no_path"],
                "audit_passed": st["audit"]["passed"],
                "audit_failed": st["audit"]["failed"]}  # fmt: skip
    return rec
