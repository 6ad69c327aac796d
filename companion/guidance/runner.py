"""The companion's main job, end to end: the runner around the decisions of ``machine``.

``Companion.run()``:

1. Makes the planner's and the tracker's compiled kernels ready before the link starts (so
   compiling never starves the receive thread, nor eats a planning budget), and starts the plan
   executor (``planning.executor``).
2. Connects: finds the autopilot, waits for a position fix and the vehicle's home. HOME_POSITION
   is asked for again and again with growing pauses (MAV_CMD_REQUEST_MESSAGE, then
   MAV_CMD_GET_HOME_POSITION, and on ArduPilot the home at mission seq 0), until
   ``loop.connect_timeout_s``.
3. Loops: observe (telemetry, a traffic picture taken under the track manager's lock, the
   results of the last actions), ``machine.decide``, execute the actions (plans through the
   executor; uploads verified by download against the flavor's table in ``mavlink.verify``;
   holds, modes, arming; STATUSTEXT and the event log). After actions it decides again at once;
   otherwise it waits for the monitor period (``loop.monitor_hz`` per vehicle second), a traffic
   report (a new track at once, updates at most every ``loop.report_check_interval_s``) or the
   next time-due decision (a departure, a retry), whichever is first.

Every wait is on the link's timebase (``mavlink.timebase``): the wall clock against a real
autopilot, sim time against the simulated one in lock-step.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np

from companion.airspace import (
    FENCE_PARAMS,
    Airspace,
    AirspaceError,
    FenceParams,
    fence_from_params,
    from_fence_items,
    from_geojson,
    from_rally_items,
    home_circle,
    zone_record,
)
from companion.config import CompanionConfig
from companion.geodesy import EnuFrame
from companion.guidance.audit import upload_record
from companion.guidance.events import EventLog, obstacle_records
from companion.guidance.executor import PlanExecutor, make_executor
from companion.guidance.machine import (
    AUTOPILOTS,
    Action,
    Arm,
    Context,
    Disarm,
    Hold,
    IoAction,
    LoopState,
    Notify,
    Observation,
    Phase,
    Plan,
    Record,
    Result,
    SetCurrent,
    SetMode,
    Stats,
    Takeoff,
    Upload,
    VehicleView,
    decide,
    initial_state,
    leave_actions,
    wake_at_s,
)
from companion.guidance.start_reads import StartReader, StartReads
from companion.mavlink.link import AutopilotInfo, LinkInterrupted, MavLink, mavlink
from companion.mavlink.mission_client import (
    MissionClient,
    MissionError,
    MissionUploader,
    ProtocolTimeouts,
)
from companion.mavlink.vehicle import Vehicle, VehicleCommandError, ned_to_enu
from companion.mavlink.verify import mission_differences
from companion.traffic.intake import TrafficIntake
from companion.traffic.track_manager import TrackManager
from companion.traffic.tracking import exercise_kernels
from planner.zones import Zone

# Re-reading the fence in flight: short steps, one retry, 2 s in all (runner._refresh_airspace).
FENCE_REFRESH = ProtocolTimeouts(step_s=0.5, item_s=0.25, retries=1, deadline_s=2.0)

VERIFY_REREAD_S = 0.3  # before the second download of a mission that did not verify

log = logging.getLogger(__name__)


LEAVE_COMMAND_S = 0.6  # the COMMAND_ACK wait of each command that leaves the vehicle, stopping


class ConnectError(RuntimeError):
    """The autopilot, its position or its home could not be had in time."""


class StopRequested(BaseException):  # noqa: N818 - like KeyboardInterrupt, past `except Exception`
    """A signal asked the companion to stop while it connected (raised by the handler)."""


class Companion:
    """One companion run against one autopilot (see the module docstring)."""

    def __init__(
        self,
        cfg: CompanionConfig,
        goal_lla: tuple[float, float, float] | None,
        link: MavLink | None = None,
        executor: PlanExecutor | None = None,
        goal_offset_enu_m: tuple[float, float] | None = None,
    ) -> None:
        self.cfg = cfg
        self.goal_lla = goal_lla  # lat, lon (deg), alt relative to home (m)
        self.goal_offset_enu_m = goal_offset_enu_m  # or east, north of the vehicle's home (m)
        self._own_link = link is None  # a link handed in is closed by whoever opened it
        self.link = link or MavLink(cfg.link)
        self._own_executor = executor is None
        self.executor = executor
        self.tb = self.link.timebase
        self.clock = self.link.clock
        self.events = EventLog(cfg.loop.event_log, self.clock)
        self.manager = TrackManager(cfg.tracking)
        self.vehicle: Vehicle | None = None
        self.missions: MissionUploader | None = None
        self.side_missions: MissionClient | None = None
        self._fence_reader: MissionClient | None = None
        self.intake: TrafficIntake | None = None
        self.frame: EnuFrame | None = None
        self.ctx: Context | None = None
        self.state: LoopState = initial_state()
        self._stop = False
        self._wake = threading.Condition()
        self._woken = False
        self._n_tracks = 0
        self._confirmed_ids: frozenset[str] = frozenset()
        self._n_accepted = 0
        self._last_wake = -math.inf
        self._report_mono: float | None = None
        self._report_lock = threading.Lock()
        self._last_status = -math.inf
        self._fence_read_s = -math.inf  # vehicle time of the last FENCE read
        self._fixed_zones: tuple[Zone, ...] = ()  # zones from parameters and the fence file
        self._reader: StartReader | None = None  # the start's optional reads, while under way
        self.goal_enu_m: np.ndarray | None = None
        self._home_t_s: float | None = None
        self.connecting = True  # until connect() is done (a signal then ends it at once)
        self.left = ""  # what the vehicle was left doing when the companion was stopped

    @property
    def stats(self) -> Stats:
        return self.state.stats

    # ------------------------------------------------------------------------- connecting

    def connect(self) -> None:
        """Kernels and executor; the link and the autopilot; a position fix and home; the
        traffic intake; the start's optional reads (started, not awaited); the goal."""
        self._prepare()
        deadline = self.tb.monotonic() + self.cfg.loop.connect_timeout_s
        ap = self._find_autopilot(deadline)
        home = self._wait_home(deadline)
        self._listen(home, ap)
        listening_s = self.clock.now_s()  # the settling time counts from here
        self._start_reads()
        self._set_goal()
        airspace = self._known_airspace()
        self._refuse_if_forbidden(airspace)
        self.ctx = Context(
            self.cfg, AUTOPILOTS.get(ap.flavor, AUTOPILOTS["ardupilot"]), self.frame, home,
            self.goal_enu_m, self.cfg.loop.fly, listening_s, airspace,
            airspace_pending=self._reader is not None,
        )  # fmt: skip
        self.events.record(
            "connected", flavor=ap.flavor, home=list(home), home_t_s=self._home_t_s,
            goal=list(self.goal_lla), goal_enu_m=self.goal_enu_m,
            reading=self._reader is not None,
        )  # fmt: skip
        self.connecting = False

    def _prepare(self) -> None:
        """The compiled kernels, then the plan executor (before the link: compiling never
        starves the receive thread)."""
        from planner.warmup import warm_up

        warm_up(extra=exercise_kernels)
        if self.executor is None:
            self.executor = make_executor(self.cfg.planning.executor, lambda: self._stop)

    def _find_autopilot(self, deadline: float) -> AutopilotInfo:
        """Open the link, wait for the autopilot's heartbeat; the vehicle and the mission
        clients (the loop's uploader, and pymavlink's for FENCE and RALLY whatever it is)."""
        self.link.open().start()
        ap = self.link.wait_autopilot(max(deadline - self.tb.monotonic(), 0.0))
        self.vehicle = Vehicle(self.link)
        mc = self.cfg.mission
        timeouts = ProtocolTimeouts(
            mc.step_timeout_s, mc.item_timeout_s, mc.retries, mc.upload_deadline_s
        )
        if mc.uploader == "mavsdk":
            from companion.mavlink.mavsdk_uploader import MavsdkMissionClient, mavsdk_url

            url = mc.mavsdk_connect or mavsdk_url(self.cfg.link.connect)
            self.missions = MavsdkMissionClient(url, timeouts, ap.sysid, link=self.link)
        else:
            self.missions = MissionClient(self.link, timeouts)
        self.side_missions = MissionClient(self.link, timeouts)
        self._fence_reader = MissionClient(self.link, FENCE_REFRESH)  # the in-flight re-read
        log.info("autopilot sysid %d compid %d (%s)", ap.sysid, ap.compid, ap.flavor)
        return ap

    def _listen(self, home: tuple[float, float, float], ap: AutopilotInfo) -> None:
        """The ENU frame at home; traffic intake into the track manager from now on."""
        lat, lon, alt = home
        self.frame = EnuFrame(lat, lon, alt)
        intake_cfg = replace(self.cfg.intake, reference=f"{lat},{lon},{alt}")
        self.intake = TrafficIntake(intake_cfg, self.manager, self.clock, ap.sysid)
        self.intake.attach(self.link)
        self.link.subscribe(
            ["ADSB_VEHICLE", "UTM_GLOBAL_POSITION", "GLOBAL_POSITION_INT"], self._on_traffic
        )

    def _set_goal(self) -> None:
        """The goal, from the command line, an offset from home, or the vehicle's mission."""
        if self.goal_offset_enu_m is not None:
            east, north = self.goal_offset_enu_m
            glat, glon, _ = self.frame.to_lla(np.array([east, north, 0.0]))
            self.goal_lla = (float(glat), float(glon), self.cfg.planning.alt_rel_m)
        if self.goal_lla is None:
            self.goal_lla = self._goal_from_vehicle_mission()
        glat, glon, _ = self.goal_lla
        self.goal_enu_m = self.frame.to_enu(glat, glon, self.frame.alt0_m)[:2]
        # Where the vehicle is low (take-off at home, landing at the goal): ground vehicles
        # near those are obstacles, elsewhere the route is at altitude above them.
        self.manager.set_ground_points(np.vstack([np.zeros(2), self.goal_enu_m]),
                                       self.cfg.planning.near_route_m)  # fmt: skip

    def _wait_home(self, deadline: float) -> tuple[float, float, float]:
        """Position fix and HOME_POSITION, asked for with growing pauses (module docstring)."""
        v = self.vehicle
        pause, attempt = 1.0, 0
        while True:
            s = v.state
            if s.home is not None and self._home_t_s is None:
                self._home_t_s = self.clock.now_s()  # vehicle time home was first known
            if s.has_position and s.home is not None:
                return s.home
            left = deadline - self.tb.monotonic()
            if left <= 0:
                missing = [] if s.has_position else ["a position fix (GLOBAL_POSITION_INT)"]
                if s.home is None:
                    missing.append("HOME_POSITION")
                raise ConnectError(f"no {' and '.join(missing)} from the autopilot in time")
            if s.home is None:
                self._ask_home(attempt)
            attempt += 1
            try:
                v.wait_for(lambda st: st.has_position and st.home is not None, min(pause, left),
                           "a position fix and HOME_POSITION")  # fmt: skip
            except VehicleCommandError:
                pause = min(pause * 2.0, 8.0)

    def _ask_home(self, attempt: int) -> None:
        if attempt % 2 == 0:
            self.link.command_long(
                mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION
            )
        else:
            self.link.command_long(mavlink.MAV_CMD_GET_HOME_POSITION)
        if attempt >= 3 and attempt % 2 == 1 and self.vehicle.flavor == "ardupilot":
            try:  # ArduPilot keeps its home at mission seq 0
                items = self.missions.download()
            except MissionError:
                return
            if items and (items[0].x or items[0].y):
                self.vehicle.set_home(items[0].x * 1e-7, items[0].y * 1e-7, items[0].z)

    # ---------------------------------------------------------------------- airspace

    def _start_reads(self) -> None:
        """The start's optional reads (``start_reads``), side by side, one deadline."""
        if not self.cfg.planning.read_fence:
            return
        names = FENCE_PARAMS.get(self.vehicle.flavor, ())
        if self.vehicle.flavor == "ardupilot":
            names = (*names, "ADSB_LIST_RADIUS")  # it forwards no traffic beyond (m)
        self._reader = StartReader(self.link, self.side_missions, names,
                                   self.cfg.planning.start_reads_s).start()  # fmt: skip

    def _known_airspace(self, reads: StartReads | None = None) -> Airspace:
        """The airspace from what is known: the fence file, and the start's reads once done
        (the vehicle's FENCE zones, its fence parameters, its rally points that keep to it)."""
        p = self.cfg.planning
        items = reads.fence_items if reads is not None and reads.fence_items else ()
        zones: list = []
        try:
            zones += from_fence_items(items, self.frame)
        except AirspaceError as exc:
            log.warning("the vehicle's fence is not used: %s", exc)
        limits = FenceParams()
        if reads is not None:
            limits = fence_from_params(self.vehicle.flavor, reads.params)
        fixed = home_circle(limits)
        if p.fence_file:
            fixed += from_geojson(p.fence_file, self.frame)
        self._fixed_zones = fixed  # what a re-read of the FENCE mission does not change
        zones += fixed
        # The check margin (half the planning one) keeps at least the autopilot's own margin.
        margin = max(p.fence_margin_m, 2.0 * limits.margin_m)
        if zones:
            log.info("airspace: %d zones (%s), margin %.0f m", len(zones),
                     ", ".join(f"{z.kind} {z.name}" for z in zones), margin)  # fmt: skip
        if limits.alt_max_rel_m is not None:
            log.info("airspace: maximum altitude %.0f m above home (%s)", limits.alt_max_rel_m,
                     limits.alt_source)  # fmt: skip
        airspace = Airspace(tuple(zones), margin, alt_max_rel_m=limits.alt_max_rel_m,
                            alt_source=limits.alt_source)  # fmt: skip
        rally = reads.rally_items if reads is not None and reads.rally_items else ()
        return replace(airspace, rally_enu_m=tuple(self._rally_points(rally, airspace)))

    def _refuse_if_forbidden(self, airspace: Airspace) -> None:
        """AirspaceError when the goal or the route altitude breaks the airspace."""
        why = airspace.violation(self.goal_enu_m)
        if why is not None:
            raise AirspaceError(f"goal {list(self.goal_lla)} lies {why}: refusing to plan")
        alt = self.cfg.planning.alt_rel_m
        why = airspace.altitude_violation(alt)
        if why is not None:
            raise AirspaceError(f"route altitude {alt:g} m above home is {why}: refusing to plan")

    def _apply_start_reads(self) -> None:
        """Once the start's reads are done: the airspace they give replaces the one planned
        with so far (the route on the vehicle is checked against it at the next look, and
        replanned if it breaks it), the vehicle may be armed, and what could not be read is
        reported. AirspaceError when the goal or the altitude breaks it."""
        reads = self._reader.result() if self._reader is not None else None
        if reads is None:
            return
        self._reader = None
        airspace = self._known_airspace(reads)
        self._fence_read_s = self.clock.now_s()
        for what in reads.missing:
            log.warning("not read from the vehicle within %.1f s: %s; planning without it",
                        self.cfg.planning.start_reads_s, what)  # fmt: skip
        if reads.missing:
            self.vehicle.statustext(f"ccrrt: {len(reads.missing)} fence reads failed")
        radius = reads.params.get("ADSB_LIST_RADIUS")
        if radius is not None and radius < self.cfg.intake.min_list_radius_m:
            log.warning("ADSB_LIST_RADIUS is %.0f m: the autopilot forwards no traffic farther "
                        "away (a 90 m/s aircraft crosses %.0f m in %.0f s); set it to %.0f m or "
                        "more", radius, radius, radius / 90.0,
                        self.cfg.intake.min_list_radius_m)  # fmt: skip
            self.vehicle.statustext(f"ccrrt: ADSB_LIST_RADIUS {radius:.0f} m is short")
        self.events.record(
            "airspace", zones=[zone_record(z) for z in airspace.zones],
            rally_enu_m=[list(p) for p in airspace.rally_enu_m],
            alt_max_rel_m=airspace.alt_max_rel_m, fence_margin_m=airspace.margin_m,
            missing=list(reads.missing), read_s=reads.took_s, adsb_list_radius_m=radius,
        )  # fmt: skip
        self._refuse_if_forbidden(airspace)
        self.ctx = replace(self.ctx, airspace=airspace, airspace_pending=False)

    def _refresh_airspace(self, obs: Observation) -> None:
        """Re-read the vehicle's FENCE mission every ``planning.fence_refresh_s`` (vehicle s)
        while idle (no transfer of ours under way), with short timeouts so that the loop
        waits at most a few seconds; when it changed, the new zones apply from the next check
        (the monitor replans a route that no longer keeps to them). pymavlink's dialect here
        has no MISSION_CURRENT.fence_id to say when it changed, hence the period. It runs on
        the loop's thread so that it never overlaps one of the loop's own transfers (PX4 keeps
        one transfer at a time for every mission type); with lost messages that holds the loop
        up to about 2.5 s (FENCE_REFRESH), well inside the committed horizon."""
        p = self.cfg.planning
        if not p.read_fence or not p.fence_refresh_s or self.state.pending is not None:
            return
        if self._reader is not None:  # the start's reads are still under way
            return
        if obs.t_s - self._fence_read_s < p.fence_refresh_s:
            return
        self._fence_read_s = obs.t_s
        try:
            items = self._fence_reader.download(mavlink.MAV_MISSION_TYPE_FENCE)
            zones = from_fence_items(items, self.frame) + self._fixed_zones
        except (MissionError, AirspaceError) as exc:
            log.info("fence re-read failed (%s): trying again in %.0f s", exc, p.fence_refresh_s)
            return
        old = self.ctx.airspace
        records = [zone_record(z) for z in zones]
        if records == [zone_record(z) for z in old.zones]:
            return
        airspace = replace(old, zones=zones)
        rally = tuple(r for r in old.rally_enu_m if airspace.violation(np.array(r)) is None)
        self.ctx = replace(self.ctx, airspace=replace(airspace, rally_enu_m=rally))
        log.warning("the vehicle's fence changed: %d zones now; routes are checked against it",
                    len(zones))  # fmt: skip
        self.events.record("fence_changed", zones=records)

    def _rally_points(self, items, airspace: Airspace) -> list[tuple[float, float]]:
        """The rally points (a RALLY mission's items) that keep to the airspace (ENU m)."""
        try:
            points = from_rally_items(items, self.frame)
        except AirspaceError as exc:
            log.warning("the vehicle's rally points are not used: %s", exc)
            return []
        kept = []
        for k, point in enumerate(points):
            why = airspace.violation(np.array(point))
            if why is None:
                kept.append(point)
            else:
                log.warning("rally point %d at %s dropped: it lies %s", k, np.round(point), why)
        if kept:
            log.info("rally points: %s", ", ".join(f"({e:.0f}, {n:.0f})" for e, n in kept))
        return kept

    def _goal_from_vehicle_mission(self) -> tuple[float, float, float]:
        items = [i for i in self.missions.download() if i.is_nav and (i.x or i.y)]
        if self.vehicle.flavor == "ardupilot":
            items = [i for i in items if i.seq > 0]
        if not items:
            raise MissionError("goal", "no --goal given and the vehicle's mission has no position")
        last = items[-1]
        return last.x * 1e-7, last.y * 1e-7, self.cfg.planning.alt_rel_m

    # ---------------------------------------------------------------------------- observing

    def _position_enu(self) -> np.ndarray:
        s = self.vehicle.state
        return self.frame.to_enu(s.lat_deg, s.lon_deg, s.alt_amsl_m)

    def observe(self, results: tuple[Result, ...] = ()) -> Observation:
        s = self.vehicle.state
        pos = self._position_enu()
        now = self.clock.now_s()
        self.manager.set_ownship(pos)  # in the traffic's frame: U above the frame's origin
        # The vehicle's relative altitudes start at its home, which need not be the origin:
        # PX4 moves its home with its position estimate until arming (README, "Found on the
        # real PX4 (1.15 SITL) about home"), so this follows HOME_POSITION.
        home_up = float(self.frame.to_enu(*s.home)[2]) if s.home is not None else 0.0
        pos[2] = s.alt_rel_m if s.alt_rel_m is not None else pos[2] - home_up  # U above home
        self.manager.prune(now)
        p = self.cfg.planning
        dist = float(np.hypot(*(self.ctx.goal_enu_m - pos[:2])))
        horizon = 3.0 * dist / p.cruise_speed_mps + 60.0
        band_up_m = (home_up, home_up + p.alt_rel_m)  # from the ground to route altitude
        picture = self.manager.picture(
            now, horizon, band_up_m, p.protected_radius_m, p.committed_horizon_s
        )
        self._note_confirmed(picture.track_ids, now)
        with self._report_lock:
            report, self._report_mono = self._report_mono, None
        view = VehicleView(
            mode=s.mode,
            armed=s.armed,
            on_ground=s.on_ground,
            pos_enu_m=pos,
            speed_mps=float(np.hypot(*ned_to_enu(s.vel_ned_mps)[:2])),
            mission_seq=s.mission_seq,
            alive=self.link.autopilot_alive,
            mode_mono_s=s.mode_time_mono,
        )
        rate = max(self.clock.rate, 1e-3)
        return Observation(now, self.tb.monotonic(), rate, view, picture, results, report)

    def _note_confirmed(self, track_ids: frozenset[str], now_s: float) -> None:
        """Event-log each track newly confirmed (an obstacle from now on) with the vehicle
        time of the report that started it: how long the aircraft was out of the picture."""
        for tid in sorted(track_ids - self._confirmed_ids):
            snap = self.manager.get(tid)
            first = snap.first_t_s if snap is not None else None
            self.events.record("track_confirmed", track=tid, first_report_s=first,
                               after_s=None if first is None else now_s - first,
                               reports=None if snap is None else snap.n_updates)  # fmt: skip
        self._confirmed_ids = track_ids

    # ---------------------------------------------------------------------------- executing

    def execute(self, actions: list[Action], obs: Observation) -> tuple[Result, ...]:
        results = []
        for a in actions:
            if isinstance(a, Record):
                fields = dict(a.fields)
                if a.event == "trigger":
                    fields["obstacles"] = obstacle_records(obs.picture.at(obs.t_s))
                elif a.event == "phase":
                    log.info("phase %s -> %s: %s", fields["from"], fields["to"], fields["why"])
                self.events.record(a.event, **fields)
            elif isinstance(a, Notify):
                log.warning("%s", a.text)
                self.vehicle.statustext(a.text)
            else:
                results.append(self._io(a))
        return tuple(results)

    def _io(self, a: IoAction) -> Result:
        try:
            if isinstance(a, Plan):
                return self._plan(a)
            if isinstance(a, Upload):
                return self._upload(a)
            if isinstance(a, Hold):
                lat, lon, _ = self.frame.to_lla(np.array([*a.point_enu_m[:2], 0.0]))
                p = self.cfg.planning
                self.vehicle.reposition(lat, lon, p.alt_rel_m, p.cruise_speed_mps)
            elif isinstance(a, SetMode):
                self.vehicle.set_mode(a.mode, wait=False)
            elif isinstance(a, SetCurrent):
                self.missions.set_current(a.seq)
            elif isinstance(a, Arm):
                self.vehicle.arm()  # the COMMAND_ACK, then a HEARTBEAT that shows it armed
            elif isinstance(a, Disarm):
                self.vehicle.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, name="disarm")
            elif isinstance(a, Takeoff):
                self.vehicle.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, a.alt_rel_m,
                                     name="takeoff")  # fmt: skip
            else:
                raise TypeError(f"unknown action {a!r}")
        except (VehicleCommandError, MissionError) as exc:
            log.warning("%s failed: %s", type(a).__name__, exc)
            return Result(a, False, str(exc), mono_s=self.tb.monotonic())
        return Result(a, True, mono_s=self.tb.monotonic())

    def _plan(self, a: Plan) -> Result:
        options = [(epoch, list(obstacles)) for epoch, obstacles in a.options]
        route = self.executor.plan(
            a.start_enu_m, self.ctx.goal_enu_m, options, self.cfg.planning, a.seed,
            self.ctx.airspace,
        )  # fmt: skip
        self.tb.spent(route.clock_s)  # lock-step: the vehicle flew on while this was planned
        self.events.record(
            "plan",
            kind=a.kind,
            feasible=route.feasible,
            reason=route.reason,
            obstacles_used=obstacle_records(options[0][1]),
            risk_model=self.cfg.planning.risk_model,
            start_enu_m=a.start_enu_m,
            path_enu_m=route.path_enu_m,
            length_m=route.length_m,
            plan_ms=1e3 * route.plan_time_s,
            first_solution_ms=None
            if route.first_solution_s is None
            else 1e3 * route.first_solution_s,
            iterations=route.iterations,
            obstacles=route.obstacles,
            epoch_s=route.epoch_s,
            epochs_tried_s=[e for e, _ in options],
            wait_s=route.wait_s,
            tracks=sorted(self.manager.picture(self.clock.now_s(), 0.0).track_ids),
        )
        return Result(a, route.feasible, route.reason, route, self.tb.monotonic())

    def _upload(self, a: Upload) -> Result:
        """One upload attempt and its verification by download. The guard: a mission whose
        check did not pass is never sent (``decide`` asks for none; were it to, the refusal
        is an "upload_refused" event and a failed result, and the decisions go on from it)."""
        mission = a.mission
        if not a.check.free:
            why = f"its route failed the risk check on leg {a.check.bad_leg}"
            log.error("refusing to upload mission %d: %s", mission.mission_id, why)
            self.events.record("upload_refused", kind=a.kind, mission_id=mission.mission_id,
                               reason=why, risk=a.check.risk)  # fmt: skip
            return Result(a, False, f"refused: {why}", mono_s=self.tb.monotonic())
        # What the audit needs of what is sent (companion.guidance.audit), for either outcome.
        audit = upload_record(mission, a.check.route, a.epoch_s, self.vehicle.flavor,
                              self.ctx.home_lla)  # fmt: skip
        t0 = self.tb.monotonic()
        try:
            report = self.missions.upload(
                mission.items, deadline_s=self.cfg.mission.upload_deadline_s
            )
            stored = self.missions.download()
            diffs = mission_differences(mission.items, stored, self.vehicle.flavor)
            if diffs:
                # PX4 stores an upload after its ACK: a download at once can still give the
                # previous mission (seen on the real PX4 1.15). Read once more before failing.
                self.tb.sleep(VERIFY_REREAD_S)
                stored = self.missions.download()
                diffs = mission_differences(mission.items, stored, self.vehicle.flavor)
            if diffs:
                raise MissionError(
                    "verify", "the vehicle holds a different mission: " + "; ".join(diffs[:6])
                )
        except MissionError as exc:
            self.events.record("upload_failed", kind=a.kind, mission_id=mission.mission_id,
                               error=str(exc), **audit)  # fmt: skip
            log.warning("upload of mission %d failed: %s", mission.mission_id, exc)
            return Result(a, False, str(exc), mono_s=self.tb.monotonic())
        self.events.record(
            "upload",
            kind=a.kind,
            mission_id=mission.mission_id,
            items=len(mission.items),
            checked=a.check.free,
            risk=a.check.risk,
            upload_ms=1e3 * report.duration_s,
            ack_seen=report.ack_seen,
            resends=report.count_resends,
            rerequests=report.rerequests,
            verified=True,
            path_enu_m=mission.path_enu_m,
            **audit,
        )
        log.info(
            "vehicle holds mission %d (%d items, verified by download, %.0f ms)",
            mission.mission_id,
            len(mission.items),
            1e3 * (self.tb.monotonic() - t0),
        )
        return Result(a, True, mono_s=self.tb.monotonic())

    # ------------------------------------------------------------------------------ looping

    def run(self) -> Stats:
        """Connect (unless ``connect()`` was called), then decide and act until done, stopped
        (``stop()``: the vehicle is left as ``machine.leave_actions`` says), or
        ``loop.max_duration_s``."""
        try:
            if self.ctx is None:
                self.connect()
            self._loop()
        except (StopRequested, LinkInterrupted):
            self._stop = True
        finally:
            if self._stop:
                self._leave_vehicle()
            self.events.record("stop", phase=self.state.phase.value, **vars(self.stats))
            self.events.close()
            if self.missions is not None:
                self.missions.close()
            if self.executor is not None and self._own_executor:
                self.executor.close()
            if self._own_link:
                self.link.close()
        return self.stats

    def _loop(self) -> None:
        start = self.tb.monotonic()
        results: tuple[Result, ...] = ()
        while not self._stop:
            self._apply_start_reads()
            obs = self.observe(results)
            self.state, actions = decide(self.state, obs, self.ctx)
            results = self.execute(actions, obs)
            self._status(obs)
            if self.state.phase is Phase.DONE:
                break
            limit = self.cfg.loop.max_duration_s
            if limit is not None and self.tb.monotonic() - start > limit:
                log.warning("stopping after %.0f s (%s)", limit, self.state.phase.value)
                break
            if not results:
                self._refresh_airspace(obs)
                self._idle(obs)

    def _leave_vehicle(self) -> None:
        """Stopped: the vehicle is left as ``machine.leave_actions`` says (one short try of
        each command; a second signal gives up at once), and the log says how."""
        self.left = "untouched (the companion had not connected)"
        if self.ctx is not None and self.vehicle is not None:
            self.link.resume()
            obs = self.observe()
            actions, self.left = leave_actions(self.state, obs)
            for a in actions:
                try:
                    self._leave(a)
                except (VehicleCommandError, LinkInterrupted) as exc:
                    self.left = f"as it was: {type(a).__name__} failed ({exc})"
                    if not isinstance(a, Disarm) or isinstance(exc, LinkInterrupted):
                        continue
                    # Refused: it is leaving the ground already (its landed state lags).
                    try:
                        self._leave(Hold(obs.vehicle.pos_enu_m[:2].copy()))
                        self.left = "holding where it was (it had left the ground)"
                    except (VehicleCommandError, LinkInterrupted) as exc2:
                        self.left += f"; Hold failed ({exc2})"
        log.warning("stopped in phase %s; the vehicle: %s", self.state.phase.value, self.left)
        self.events.record("left", phase=self.state.phase.value, vehicle=self.left)

    def _leave(self, a: Hold | Disarm) -> None:
        quick = {"timeout_s": LEAVE_COMMAND_S, "retries": 0}
        if isinstance(a, Disarm):
            self.vehicle.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, name="disarm", **quick)
        else:
            lat, lon, _ = self.frame.to_lla(np.array([*a.point_enu_m[:2], 0.0]))
            self.vehicle.reposition(lat, lon, self.cfg.planning.alt_rel_m, **quick)

    def _idle(self, obs: Observation) -> None:
        """Wait for the monitor period, a traffic wake-up or the next time-due decision
        (timebase seconds; in lock-step no more than report_check_interval_s at a time)."""
        rate = obs.rate
        timeout = 1.0 / (self.cfg.loop.monitor_hz * rate)
        due = wake_at_s(self.state, obs, self.ctx)
        if due is not None:
            timeout = min(timeout, max(due - obs.t_s, 0.0) / rate)
        start = self.tb.monotonic()
        step = self.cfg.loop.report_check_interval_s
        with self._wake:
            while not self._woken and not self._stop:
                waited = self.tb.monotonic() - start
                if waited >= timeout:
                    break
                self.tb.wait(self._wake, min(timeout - waited, step), waited)
            self._woken = False

    def _status(self, obs: Observation) -> None:
        """The one-line status, once a wall second (it is for people watching)."""
        now = time.monotonic()
        if now - self._last_status < 1.0:
            return
        self._last_status = now
        st, v = self.stats, obs.vehicle
        last = f"{st.replan_latency_ms[-1]:.0f} ms" if st.replan_latency_ms else "-"
        log.info(
            "%-7s %-8s E%7.1f N%7.1f alt %5.1f m %4.1f m/s | tracks %d | risk %.2g | "
            "mission %d seq %d | replans %d, last %s",
            v.mode,
            self.state.phase.value,
            v.pos_enu_m[0],
            v.pos_enu_m[1],
            v.pos_enu_m[2],
            v.speed_mps,
            len(obs.picture.track_ids),
            self.state.last_risk,
            st.mission_id,
            v.mission_seq,
            st.replans,
            last,
        )

    def _on_traffic(self, msg: Any) -> None:
        """Receive thread, after intake: an accepted report wakes the loop for a check at once
        (a new track always; updates at most every ``loop.report_check_interval_s``)."""
        accepted = self.intake.counters.accepted
        if accepted == self._n_accepted:
            return  # dropped, or not traffic
        self._n_accepted = accepted
        now = self.tb.monotonic()
        with self._report_lock:
            if self._report_mono is None:
                self._report_mono = now
        n = len(self.manager)
        if n > self._n_tracks or now - self._last_wake >= self.cfg.loop.report_check_interval_s:
            self._last_wake = now
            with self._wake:
                self._woken = True
                self._wake.notify_all()
        self._n_tracks = n

    def stop(self) -> None:
        """End the run from another thread or a signal handler (it takes no lock): every wait
        on the link ends at once (``MavLink.interrupt``), the loop leaves the vehicle as
        ``machine.leave_actions`` says and closes. Before ``connect()`` is done a signal handler
        raises ``StopRequested`` instead (``apps/run.py``): warming up and starting the
        executor wait on no link."""
        self._stop = True
        self.link.interrupt()
