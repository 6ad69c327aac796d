"""One encounter flown twice on the simulated autopilot: unequipped and equipped.

Both flights are the same mission, from home to a goal ``StraightMission().north_m`` north at
30 m and 10 m/s, landing there, against the same intruder: an encounter drawn from an MIT LL
model (``sitl_tests.sim.encounters``), written as a recording of its truth at the track's 0.1 s
and played by the sim's ``replay`` traffic, which reports it as ADSB_VEHICLE with the sim's
report rate and noise (``ADSB``: 1 Hz, 5 m, 5 m, 0.5 m/s, as bench/campaign.py's intruders) and
the model's emitter category. Its times count from the ownship's take-off, as the pairing's.

- **Unequipped**: the mission flown straight, no companion: a plain client (``fly_straight``)
  uploads the straight mission the companion would build without traffic
  (``build_mission`` from home to the goal), arms in GUIDED, takes off, and starts it in AUTO
  at ``mission.takeoff_mission_alt_m`` as the companion does; then it only waits.
- **Equipped**: the companion (``Companion``, as ``ccrrt demo``), planning, uploading, checking
  and replanning around what it hears.

Each flight runs the sim in a thread of this process (``SimThread``), in lock-step: the same
encounter id flies the same flight on any machine and at any load. Everything measured comes
from the sim's truth file (``metrics``).
"""

from __future__ import annotations

import json
import resource
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.apps.demo import DEFAULT_HOME, NOMINAL_WORK_RATE_HZ, read_truth
from companion.config import CompanionConfig
from companion.geodesy import EnuFrame
from companion.guidance.audit import audit_file
from companion.guidance.machine import AUTOPILOTS
from companion.guidance.runner import Companion
from companion.mavlink.link import MavLink, mavlink
from companion.mavlink.mission_client import MissionClient
from companion.mavlink.mission_items import build_mission
from companion.mavlink.vehicle import Vehicle, VehicleCommandError
from sitl_tests.sim.encounters import Encounter, StraightMission
from sitl_tests.sim.lockstep import LockstepTimebase
from sitl_tests.sim.server import SimThread

MISSION = StraightMission()
GOAL_ENU_M = (0.0, MISSION.north_m)
ADSB = {"rate_hz": 1.0, "pos_noise_m": 5.0, "alt_noise_m": 5.0, "vel_noise_mps": 0.5}
ADSB_LIST_RADIUS_M = 10_000.0  # the autopilot forwards traffic this far (ArduPilot's default: 2 km)
STRAIGHT_STEP_S = 1.0  # the plain client's lock-step grants: it reacts to nothing


@dataclass(frozen=True)
class Flight:
    """What one flight left: the sim's truth records, the companion's events (none for the plain
    client), its counters, the time it was ready to go (sim s: the first plan, or the plain
    client's upload), and its cost (wall and CPU seconds of this process)."""

    truth: list[dict]
    events: list[dict]
    stats: dict[str, Any]
    ready_s: float | None
    wall_s: float
    cpu_s: float


def write_traffic(enc: Encounter, folder: Path, adsb: dict | None = None) -> Path:
    """The encounter's intruder as a traffic file for the sim (its recording beside it)."""
    doc, entry = enc.recording(DEFAULT_HOME, period_s=0.1)
    rec = folder / f"enc{enc.encounter_id}.json"
    rec.write_text(json.dumps(doc, separators=(",", ":")))
    entry = {**entry, "recording": rec.name, **(ADSB if adsb is None else adsb),
             "seed": enc.encounter_id}  # fmt: skip
    path = folder / "traffic.json"
    path.write_text(json.dumps({"times_from": "takeoff", "intruders": [entry]}))
    return path


def sim_args(traffic: Path | None, truth: Path, seed: int) -> list[str]:
    home = ",".join(str(x) for x in DEFAULT_HOME)
    args = ["--flavor", "ardupilot", f"--home={home}", "--seed", str(seed), "--truth", str(truth),
            "--lockstep", "--param", f"ADSB_LIST_RADIUS={ADSB_LIST_RADIUS_M:g}"]  # fmt: skip
    return args + (["--traffic", str(traffic)] if traffic is not None else [])


def _cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def fly_equipped(traffic: Path | None, cfg: CompanionConfig, seed: int, workdir: Path,
                 max_s: float) -> Flight:  # fmt: skip
    """The companion against the simulated autopilot in lock-step (``_fly_sim`` of ``ccrrt
    demo``, the sim in this process); its uploads audited from its event log."""
    wall0, cpu0 = time.monotonic(), _cpu_s()
    truth_path, log_path = workdir / "truth-equipped.jsonl", workdir / "events.jsonl"
    sim = SimThread(sim_args(traffic, truth_path, seed))
    link = None
    try:
        work = cfg.planning.work_rate_hz or NOMINAL_WORK_RATE_HZ
        cfg = replace(
            cfg,
            link=replace(cfg.link, connect=f"udpout:127.0.0.1:{sim.port}"),
            planning=replace(cfg.planning, work_rate_hz=work, executor="inline"),
            loop=replace(cfg.loop, fly=True, max_duration_s=max_s, event_log=str(log_path)),
        )
        timebase = LockstepTimebase()
        link = MavLink(cfg.link, timebase)
        timebase.bind(link)
        companion = Companion(cfg, None, link, goal_offset_enu_m=GOAL_ENU_M)
        stats = companion.run()
    finally:
        if link is not None:
            link.close()
        sim.stop()
    events = companion.events.events
    audit = audit_file(log_path).summary()
    ready = next((e["t_vehicle_s"] for e in events if e["event"] == "plan"), None)
    out = {**vars(stats), "audit": audit, "grants": timebase.grants}
    return Flight(read_truth(truth_path), events, out, ready, time.monotonic() - wall0,
                  _cpu_s() - cpu0)  # fmt: skip


def fly_straight(link: MavLink, cfg: CompanionConfig, goal_enu_m: tuple[float, float],
                 sleep, max_s: float) -> float:  # fmt: skip
    """Fly the straight mission without a companion (module docstring) on a connected ``link``
    (an ArduPilot autopilot, simulated or real); ``sleep(s)`` waits on the link's clock. Returns
    the vehicle time (s) the mission's upload started: when it was ready to go."""
    ap = AUTOPILOTS["ardupilot"]
    tb = link.timebase
    link.wait_autopilot(60.0)
    vehicle = Vehicle(link)
    link.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    state = vehicle.wait_for(lambda s: s.home is not None and s.has_position, 60.0, "home")
    home = state.home
    p, m = cfg.planning, cfg.mission
    mission = build_mission(np.array([[0.0, 0.0], goal_enu_m]), EnuFrame(*home), home,
                            p.alt_rel_m, p.cruise_speed_mps, m.acceptance_radius_m,
                            m.final_action, "ardupilot", takeoff=True)  # fmt: skip
    ready_s = link.clock.now_s()
    MissionClient(link).upload(mission.items, deadline_s=m.upload_deadline_s)
    start = tb.monotonic()
    while True:  # arming is refused until the autopilot's position estimate is good
        try:
            vehicle.set_mode(ap.arm_mode)
            vehicle.arm()
            break
        except VehicleCommandError:
            if tb.monotonic() - start > 60.0:
                raise
            sleep(cfg.loop.retry_pause_s)
    vehicle.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, p.alt_rel_m, name="takeoff")
    vehicle.wait_for(lambda s: (s.alt_rel_m or 0.0) > m.takeoff_mission_alt_m, 60.0, "climb")
    MissionClient(link).set_current(mission.items[ap.first_seq].seq)
    vehicle.set_mode(ap.auto_mode)
    while tb.monotonic() - start < max_s:
        sleep(STRAIGHT_STEP_S)
        if not vehicle.state.armed:
            break  # landed at the goal and disarmed
    return ready_s


def fly_unequipped(traffic: Path | None, cfg: CompanionConfig, seed: int, workdir: Path,
                   max_s: float) -> Flight:  # fmt: skip
    """The straight mission flown by the plain client against the simulated autopilot."""
    wall0, cpu0 = time.monotonic(), _cpu_s()
    truth_path = workdir / "truth-unequipped.jsonl"
    sim = SimThread(sim_args(traffic, truth_path, seed))
    link = None
    try:
        lcfg = replace(cfg.link, connect=f"udpout:127.0.0.1:{sim.port}")
        timebase = LockstepTimebase(max_step_s=STRAIGHT_STEP_S)
        link = MavLink(lcfg, timebase)
        timebase.bind(link)
        link.start()
        ready = fly_straight(link, cfg, GOAL_ENU_M, timebase.sleep, max_s)
    finally:
        if link is not None:
            link.close()
        sim.stop()
    return Flight(read_truth(truth_path), [], {"grants": timebase.grants}, ready,
                  time.monotonic() - wall0, _cpu_s() - cpu0)  # fmt: skip
