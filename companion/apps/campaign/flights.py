"""One encounter flown twice on the simulated autopilot: unequipped and equipped.

Both flights are the same mission, from home to a goal ``MISSION.north_m`` (800 m) north at 30 m
and 10 m/s, landing there, against the same intruder: an encounter drawn from an MIT LL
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
from the sim's truth (``metrics``), kept in memory. The sim starts with no telemetry until asked
(``--streams zero``, as a real ArduCopter link): the companion asks for its streams, the plain
client for its position at 2 Hz. A flight ends when the vehicle is at the goal once the
intruder's flight is over (``GoalWatch``; nothing can happen after it), else when it lands, or at
``max_s``.
"""

from __future__ import annotations

import json
import resource
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.apps.demo import DEFAULT_HOME, NOMINAL_WORK_RATE_HZ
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

# The straight flight as the sim flies it (measured on its truth, from the take-off command the
# intruder's times count from): climbing at 2.5 m/s to 30 m, AUTO, accelerating, and cruising
# north at 10 m/s from 15.15 s on. Encounters are placed against it, so that the unequipped
# flight meets the intruder as the pairing drew it (StraightMission's default 8 s climb-out puts
# it 72 m behind: the realised HMDs were off the target by up to that).
MISSION = StraightMission(climb_s=15.15)
GOAL_ENU_M = (0.0, MISSION.north_m)
ADSB = {"rate_hz": 1.0, "pos_noise_m": 5.0, "alt_noise_m": 5.0, "vel_noise_mps": 0.5}
ADSB_LIST_RADIUS_M = 10_000.0  # the autopilot forwards traffic this far (ArduPilot's default: 2 km)
STRAIGHT_STEP_S = 1.0  # the plain client's lock-step grants: it reacts to nothing
STRAIGHT_STREAMS_HZ = {"GLOBAL_POSITION_INT": 2.0}  # what the plain client reads (and HEARTBEAT)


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


def sim_args(traffic: Path | None, seed: int) -> list[str]:
    home = ",".join(str(x) for x in DEFAULT_HOME)
    args = ["--flavor", "ardupilot", f"--home={home}", "--seed", str(seed), "--lockstep",
            "--streams", "zero", "--param", f"ADSB_LIST_RADIUS={ADSB_LIST_RADIUS_M:g}"]  # fmt: skip
    return args + (["--traffic", str(traffic)] if traffic is not None else [])


class GoalWatch:
    """Calls ``done()`` once, when the vehicle (GLOBAL_POSITION_INT on ``link``) is within
    ``reach_m`` of the goal (ENU m from ``home``) at least ``after_s`` vehicle seconds after its
    take-off (the first report 0.5 m up); ``after_s`` None: never. The flights watch for the
    planner's goal radius, inside the 9 m at which the truth counts the goal reached
    (``reach_m``), so that the truth has seen it first."""

    def __init__(self, link: MavLink, home: tuple[float, float, float], goal_enu_m, reach_m: float,
                 after_s: float | None, done) -> None:  # fmt: skip
        self.frame = EnuFrame(*home)
        self.goal = np.asarray(goal_enu_m, float)
        self.reach_m, self.after_s, self.done = reach_m, after_s, done
        self.takeoff_s: float | None = None
        self.fired = False
        if after_s is not None:
            link.subscribe("GLOBAL_POSITION_INT", self._on_position)

    def _on_position(self, msg) -> None:
        t = msg.time_boot_ms * 1e-3
        if self.takeoff_s is None:
            if msg.relative_alt > 500:
                self.takeoff_s = t
            return
        if self.fired or t < self.takeoff_s + self.after_s:
            return
        enu = self.frame.to_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
        if np.hypot(*(enu[:2] - self.goal)) <= self.reach_m:
            self.fired = True
            self.done()


def reach_m(cfg: CompanionConfig) -> float:
    """How near the goal counts as there (m): the companion's own test, plus 1 m."""
    return cfg.planning.goal_radius_m + cfg.mission.acceptance_radius_m + 1.0


def _cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def fly_equipped(traffic: Path | None, cfg: CompanionConfig, seed: int, workdir: Path,
                 max_s: float, after_s: float | None = None) -> Flight:  # fmt: skip
    """The companion against the simulated autopilot in lock-step (``_fly_sim`` of ``ccrrt
    demo``, the sim in this process); its uploads audited from its event log. ``after_s``: the
    flight ends at the goal that long after take-off (``GoalWatch``)."""
    wall0, cpu0 = time.monotonic(), _cpu_s()
    log_path = workdir / "events.jsonl"
    sim = SimThread(sim_args(traffic, seed), keep_truth=True)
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
        GoalWatch(
            link, DEFAULT_HOME, GOAL_ENU_M, cfg.planning.goal_radius_m, after_s, companion.stop
        )
        stats = companion.run()
    finally:
        if link is not None:
            link.close()
        sim.stop()
    events = companion.events.events
    audit = audit_file(log_path).summary()
    ready = next((e["t_vehicle_s"] for e in events if e["event"] == "plan"), None)
    out = {**vars(stats), "audit": audit, "grants": timebase.grants}
    return Flight(sim.truth, events, out, ready, time.monotonic() - wall0, _cpu_s() - cpu0)


def fly_straight(link: MavLink, cfg: CompanionConfig, goal_enu_m: tuple[float, float],
                 sleep, max_s: float, done=lambda: False) -> float:  # fmt: skip
    """Fly the straight mission without a companion (module docstring) on a connected ``link``
    (an ArduPilot autopilot, simulated or real) until it lands, ``done()`` or ``max_s``;
    ``sleep(s)`` waits on the link's clock. Returns the vehicle time (s) the mission's upload
    started: when it was ready to go."""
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
    while tb.monotonic() - start < max_s and not done():
        sleep(STRAIGHT_STEP_S)
        if not vehicle.state.armed:
            break  # landed at the goal and disarmed
    return ready_s


def fly_unequipped(traffic: Path | None, cfg: CompanionConfig, seed: int, workdir: Path,
                   max_s: float, after_s: float | None = None) -> Flight:  # fmt: skip
    """The straight mission flown by the plain client against the simulated autopilot."""
    wall0, cpu0 = time.monotonic(), _cpu_s()
    sim = SimThread(sim_args(traffic, seed), keep_truth=True)
    link = None
    try:
        lcfg = replace(cfg.link, connect=f"udpout:127.0.0.1:{sim.port}",
                       streams_hz=dict(STRAIGHT_STREAMS_HZ))  # fmt: skip
        timebase = LockstepTimebase(max_step_s=STRAIGHT_STEP_S)
        link = MavLink(lcfg, timebase)
        timebase.bind(link)
        watch = GoalWatch(
            link, DEFAULT_HOME, GOAL_ENU_M, cfg.planning.goal_radius_m, after_s, lambda: None
        )
        link.start()
        ready = fly_straight(link, cfg, GOAL_ENU_M, timebase.sleep, max_s, lambda: watch.fired)
    finally:
        if link is not None:
            link.close()
        sim.stop()
    return Flight(sim.truth, [], {"grants": timebase.grants}, ready, time.monotonic() - wall0,
                  _cpu_s() - cpu0)  # fmt: skip
