"""The companion's main job: plan -> upload -> monitor -> replan, until the goal is reached.

Start: wait for the autopilot, a position fix and home; take the goal; plan with CC-RRT* against
every intruder's prediction at the time the ownship would be there; check; upload; verify by
download; with ``fly``, arm and start the mission.

Monitor (``monitor_hz``): re-check the remaining route (from the vehicle's position through the
waypoints still ahead) against fresh predictions, exactly as the planner checks. When it fails,
or a new intruder is predicted to pass near the route, replan:

1. P = where the vehicle will be on its current route after the measured plan + upload latency.
   If even the approach to P is unsafe, P is the vehicle's position (it stops).
2. Send the vehicle to P and hold there (ArduPilot GUIDED target, PX4 DO_REPOSITION / Hold), so
   no mission steers it while the replacement uploads: ArduPilot writes items in place as they
   arrive, and an aborted upload leaves a mix of old and new items (shared/notes/mavlink-facts.md).
3. Plan from P with epoch = now + latency, and with epochs that wait at P (``wait_options_s``),
   searched side by side; the earliest arrival wins. Check the whole route [vehicle, P, wait at
   P until the epoch, new waypoints] again against the freshest predictions, then upload it
   (retried whole until its deadline), download it and compare item for item.
4. Keep holding at P (re-checking the route at every tick meanwhile) until flying on at cruise
   speed would leave P at the epoch, then, after a passing check, set the current item to the
   waypoint at P and resume the mission mode. The vehicle flies the checked legs at the checked
   times (up to its acceleration from a hover, which the constant-speed model leaves out).

No feasible route: the configured safe action (hold position, or RTL), a log line and a
STATUSTEXT, and a new attempt at every monitor tick. No mission is uploaded without a passing
check immediately before (``unchecked_uploads`` counts any that were: it stays 0).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.config import CompanionConfig, PlanningConfig
from companion.geodesy import EnuFrame
from companion.intake import TrafficIntake
from companion.link import MavLink, mavlink
from companion.mission_client import MissionClient, MissionError, ProtocolTimeouts
from companion.mission_items import Mission, build_mission
from companion.route_planning import (
    RouteCheck,
    RoutePlan,
    along_route,
    check_route,
    plan_route,
    route_times,
)
from companion.track_manager import TrackManager
from companion.vehicle import Vehicle, VehicleCommandError, ned_to_enu

log = logging.getLogger(__name__)


def warm_up_planner() -> None:
    """Load the planner's compiled kernels now, not during the first (timed) plan."""
    from planner.obstacles import ConstantVelocityObstacle

    crosser = ConstantVelocityObstacle(
        np.array([5.0, 50.0, 0.0, -1.0]), np.eye(4), 0.0, 0.1, radius=1.0
    )
    cfg = PlanningConfig(time_budget_s=0.01, max_iterations=200, margin_m=20.0)
    plan_route(np.zeros(2), np.array([0.0, 100.0]), [(0.0, [crosser])], cfg)


class EventLog:
    """JSON-lines record of every plan, check, upload and replan (nothing when path is None)."""

    def __init__(self, path: str | Path | None, clock: Any) -> None:
        self._file = open(path, "a", buffering=1) if path else None  # noqa: SIM115
        self._clock = clock
        self.events: list[dict] = []

    def record(self, event_type: str, **fields: Any) -> dict:
        event = {
            "event": event_type,
            "time_unix": time.time(),
            "t_vehicle_s": self._clock.now_s(),
            **fields,
        }
        self.events.append(event)
        if self._file is not None:
            self._file.write(event_json(event) + "\n")
        return event

    def close(self) -> None:
        if self._file is not None:
            self._file.close()


def obstacle_records(obstacles: list) -> list[dict]:
    """The obstacles a decision used, for the event log (planner clock of that decision)."""
    return [
        {
            "name": o.name,
            "state": o.state,
            "state_cov": o.state_cov,
            "t0_s": o.t0_s,
            "accel_psd": o.accel_psd,
            "radius": o.radius,
        }
        for o in obstacles
    ]


def event_json(event: dict) -> str:
    """One event as a line of the JSON-lines log (arrays as lists, in full precision)."""
    return json.dumps(event, default=_jsonable)


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


@dataclass
class LoopStats:
    """What the loop did: counts, latencies (trigger -> verified MISSION_ACK, ms), outcome."""

    plans: int = 0
    replans: int = 0
    uploads: int = 0
    unchecked_uploads: int = 0
    upload_failures: int = 0
    no_path: int = 0
    replan_latency_ms: list[float] = field(default_factory=list)
    report_to_ack_ms: list[float] = field(default_factory=list)
    """Per replan set off by traffic: from the first report accepted since the last passing
    check, before the first attempt, to the MISSION_ACK (ms), however many attempts it took."""
    report_to_ack_attempts: list[int] = field(default_factory=list)
    """Replan attempts behind each report_to_ack_ms (more than 1: no route at first)."""
    upload_ms: list[float] = field(default_factory=list)
    reached_goal: bool = False
    mission_id: int = 0


class Companion:
    """One companion run against one autopilot (see the module docstring)."""

    def __init__(
        self,
        cfg: CompanionConfig,
        goal_lla: tuple[float, float, float] | None,
        link: MavLink | None = None,
    ) -> None:
        self.cfg = cfg
        self.goal_lla = goal_lla  # lat, lon (deg), alt relative to home (m)
        self.link = link or MavLink(cfg.link)
        self.clock = self.link.clock
        self.events = EventLog(cfg.loop.event_log, self.clock)
        self.stats = LoopStats()
        self.vehicle: Vehicle | None = None
        self.missions: MissionClient | None = None
        self.manager = TrackManager(cfg.tracking)
        self.intake: TrafficIntake | None = None
        self.frame: EnuFrame | None = None
        self.goal_enu = np.zeros(2)
        self.mission: Mission | None = None
        self.latency_s = cfg.loop.initial_latency_s
        self._known_tracks: set[str] = set()
        self._no_path_reported = False
        self._holding = False  # sent to hold (replan point / safe action), no mission flown
        # Where the vehicle was last sent to hold, as the autopilot accepted it (None: no such
        # point, e.g. after RTL); a replan while holding starts there.
        self._hold_target: np.ndarray | None = None
        # A verified mission whose route leaves the replan point P at a later vehicle time:
        # (departure time s, P ENU m). The vehicle holds at P until then.
        self._departure: tuple[float, np.ndarray] | None = None
        self._last_status = 0.0
        self._last_risk = 0.0
        self._stop = False
        self._wake = threading.Event()  # set by traffic: check at once
        self._n_tracks = 0
        self._n_accepted = 0
        self._last_wake = 0.0
        # Wall time (Unix s) of the first traffic report accepted since the last check began:
        # the earliest report that can have made the route fail that check.
        self._report_since_check: float | None = None
        self._report_lock = threading.Lock()  # the receive thread sets it, the monitor takes it
        # The report behind the first replan attempt since the last successful one, and the
        # attempts made since (a replan that finds no route is retried at later ticks).
        self._trigger_report_unix: float | None = None
        self._attempts = 0

    # ------------------------------------------------------------------ setup

    def connect(self, timeout_s: float = 30.0) -> None:
        """Open the link, find the autopilot, wait for a position fix and home."""
        self.link.open().start()
        ap = self.link.wait_autopilot(timeout_s)
        self.vehicle = Vehicle(self.link)
        mc = self.cfg.mission
        timeouts = ProtocolTimeouts(
            mc.step_timeout_s, mc.item_timeout_s, mc.retries, mc.upload_deadline_s
        )
        if mc.uploader == "mavsdk":
            from companion.mavsdk_uploader import MavsdkMissionClient, mavsdk_url

            url = mc.mavsdk_connect or mavsdk_url(self.cfg.link.connect)
            self.missions = MavsdkMissionClient(url, timeouts, target_system=ap.sysid)
        else:
            self.missions = MissionClient(self.link, timeouts)
        log.info("autopilot sysid %d compid %d (%s)", ap.sysid, ap.compid, ap.flavor)
        warm_up_planner()
        # HOME_POSITION is sent on request (and by ArduPilot once its EKF origin is set).
        self.link.command_long(
            mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION
        )
        state = self.vehicle.wait_for(
            lambda s: s.has_position and s.home is not None,
            timeout_s,
            "a position fix and HOME_POSITION",
        )
        lat, lon, alt = state.home
        self.frame = EnuFrame(lat, lon, alt)
        intake_cfg = replace(self.cfg.intake, reference=f"{lat},{lon},{alt}")
        self.intake = TrafficIntake(intake_cfg, self.manager, self.clock, ap.sysid)
        self.intake.attach(self.link)
        self.link.subscribe(
            ["ADSB_VEHICLE", "UTM_GLOBAL_POSITION", "GLOBAL_POSITION_INT"], self._on_traffic
        )
        if self.goal_lla is None:
            self.goal_lla = self._goal_from_vehicle_mission()
        glat, glon, _ = self.goal_lla
        self.goal_enu = self.frame.to_enu(glat, glon, alt)[:2]
        self.events.record(
            "connected",
            flavor=ap.flavor,
            home=[lat, lon, alt],
            goal=list(self.goal_lla),
            goal_enu_m=self.goal_enu,
        )

    def _goal_from_vehicle_mission(self) -> tuple[float, float, float]:
        items = [i for i in self.missions.download() if i.is_nav and (i.x or i.y)]
        if self.vehicle.flavor == "ardupilot":
            items = [i for i in items if i.seq > 0]
        if not items:
            raise MissionError("goal", "no --goal given and the vehicle's mission has no position")
        last = items[-1]
        return last.x * 1e-7, last.y * 1e-7, self.cfg.planning.alt_rel_m

    # --------------------------------------------------------------- geometry

    def _position_enu(self) -> np.ndarray:
        s = self.vehicle.state
        return self.frame.to_enu(s.lat_deg, s.lon_deg, s.alt_amsl_m)

    def _obstacles(self, epoch_s: float, horizon_s: float) -> list:
        alt = self.cfg.planning.alt_rel_m
        obstacles, _ = self.manager.obstacles(
            epoch_s, horizon_s, band_up_m=(0.0, alt), radius_m=self.cfg.planning.protected_radius_m
        )
        return obstacles

    def _horizon_s(self, start: np.ndarray) -> float:
        dist = float(np.hypot(*(self.goal_enu - start[:2])))
        return 3.0 * dist / self.cfg.planning.cruise_speed_mps + 60.0

    def _remaining_route(self, pos: np.ndarray) -> np.ndarray:
        """[vehicle position, the waypoints still ahead] of the current mission (ENU m)."""
        m = self.mission
        seq = self.vehicle.state.mission_seq
        k = m.target_vertex(seq) if seq >= 0 else m.first_vertex
        return np.vstack([pos[:2], m.path_enu_m[k:]])

    def goal_distance_m(self) -> float:
        return float(np.hypot(*(self._position_enu()[:2] - self.goal_enu)))

    # ------------------------------------------------------------- the route

    def _check(
        self, points: np.ndarray, obstacles: list, first_leg_s: float | None = None
    ) -> RouteCheck:
        """Check a route flown from now at cruise speed; the first leg takes ``first_leg_s``
        vehicle seconds when given (a take-off climb at the first point), else its length /
        speed."""
        speed = self.cfg.planning.cruise_speed_mps
        times = route_times(points, speed)
        if first_leg_s is not None:
            times = np.concatenate([[0.0], first_leg_s + times[1:] - times[1]])
        return check_route(points, times, obstacles, self.cfg.planning)

    def _plan(
        self, start: np.ndarray, lead_s: float, kind: str, waits_s: list[float] | None = None
    ) -> RoutePlan:
        """Plan from ``start``, leaving it ``lead_s`` vehicle seconds from now, or that plus one
        of ``waits_s`` (searched side by side; the earliest arrival wins)."""
        now = self.clock.now_s()
        horizon = self._horizon_s(start)
        epochs = [now + lead_s] + [now + lead_s + w for w in waits_s or []]
        options = [(epoch, self._obstacles(epoch, horizon)) for epoch in epochs]
        route = plan_route(
            start,
            self.goal_enu,
            options,
            self.cfg.planning,
            seed=self.cfg.planning.seed + self.stats.plans,
        )
        self.stats.plans += 1
        self.events.record(
            "plan",
            kind=kind,
            feasible=route.feasible,
            reason=route.reason,
            obstacles_used=obstacle_records(options[0][1]),
            start_enu_m=start[:2],
            path_enu_m=route.path_enu_m,
            length_m=route.length_m,
            plan_ms=1e3 * route.plan_time_s,
            first_solution_ms=None
            if route.first_solution_s is None
            else 1e3 * route.first_solution_s,
            iterations=route.iterations,
            obstacles=route.obstacles,
            epoch_s=route.epoch_s,
            epochs_tried_s=epochs,
            wait_s=route.wait_s,
            tracks=[t.track_id for t in self.manager.tracks()],
        )
        return route

    def _upload_checked(
        self, mission: Mission, check: RouteCheck, t_trigger: float
    ) -> float | None:
        """Upload a mission that passed its check just now; retry whole until the deadline;
        verify by download. Returns the wall seconds from ``t_trigger`` to the accepting
        MISSION_ACK once the vehicle holds exactly this mission, None when it could not."""
        if not check.free:
            self.stats.unchecked_uploads += 1  # never reached: callers check first
            raise RuntimeError("refusing to upload a mission that failed its risk check")
        deadline = time.monotonic() + self.cfg.mission.upload_deadline_s
        attempt = 0
        while time.monotonic() < deadline:
            attempt += 1
            t0 = time.monotonic()
            try:
                report = self.missions.upload(mission.items, deadline_s=deadline - t0)
                ack_ms = 1e3 * (time.monotonic() - t_trigger)
                ack_unix = time.time()
                stored = self.missions.download()
                if len(stored) != len(mission.items) or not all(
                    a.matches(b) for a, b in zip(mission.items, stored, strict=False)
                ):
                    raise MissionError(
                        "verify",
                        f"downloaded mission ({len(stored)} items) "
                        f"differs from the one uploaded ({len(mission.items)})",
                    )
            except MissionError as exc:
                self.stats.upload_failures += 1
                self.events.record(
                    "upload_failed", mission_id=mission.mission_id, attempt=attempt, error=str(exc)
                )
                log.warning(
                    "upload of mission %d failed (attempt %d): %s; vehicle is holding",
                    mission.mission_id,
                    attempt,
                    exc,
                )
                continue
            self.stats.uploads += 1
            self.stats.upload_ms.append(1e3 * report.duration_s)
            self.events.record(
                "upload",
                mission_id=mission.mission_id,
                attempt=attempt,
                items=len(mission.items),
                checked=check.free,
                risk=check.risk,
                upload_ms=1e3 * report.duration_s,
                ack_seen=report.ack_seen,
                resends=report.count_resends,
                rerequests=report.rerequests,
                trigger_to_ack_ms=ack_ms,
                ack_unix=ack_unix,
                verified=True,
                path_enu_m=mission.path_enu_m,
            )
            self.mission = mission
            self.stats.mission_id = mission.mission_id
            log.info(
                "vehicle holds mission %d (%d items, verified by download)",
                mission.mission_id,
                len(mission.items),
            )
            return ack_ms / 1e3
        self.events.record("upload_gave_up", mission_id=mission.mission_id, attempts=attempt)
        return None

    def _build(self, path: np.ndarray, takeoff: bool) -> Mission:
        p, m = self.cfg.planning, self.cfg.mission
        home = self.vehicle.state.home
        return build_mission(
            path,
            self.frame,
            home,
            p.alt_rel_m,
            p.cruise_speed_mps,
            m.acceptance_radius_m,
            m.final_action,
            self.vehicle.flavor,
            takeoff,
            mission_id=self.stats.mission_id + 1,
        )

    def _safe_action(self, reason: str) -> None:
        self.stats.no_path += 1
        action = self.cfg.loop.no_path_action
        if not self._no_path_reported:
            log.warning("no feasible route (%s): %s", reason, action)
            self.vehicle.statustext(f"ccrrt: no safe route, {action}")
        self._no_path_reported = True
        state = self.vehicle.state
        if not state.armed or state.on_ground:
            self.events.record("no_path", reason=reason, action="stay on the ground")
            return
        self._holding = True
        try:
            if action == "rtl":
                self._hold_target = None  # flying home: replans start from where it is
                self.vehicle.set_mode(self.vehicle.mode_name("rtl"))
                self.events.record("no_path", reason=reason, action=action)
                return
            point, safe = self._hold_point()
            self._hold_target = None  # until the autopilot has accepted it
            lat, lon, _ = self.frame.to_lla(np.array([point[0], point[1], 0.0]))
            self.vehicle.reposition(lat, lon, self.cfg.planning.alt_rel_m)
            self._hold_target = point
            self.events.record(
                "no_path", reason=reason, action=action, hold_point_enu_m=point, hold_checked=safe
            )
        except VehicleCommandError as exc:
            log.error("safe action %s failed: %s", action, exc)

    def _hold_point(self) -> tuple[np.ndarray, bool]:
        """Where to hold while no route to the goal exists: the current hold point if flying
        there and hovering stays clear of every risk domain for ``hold_check_s``; else here, if
        hovering here does; else the nearest such point, toward the goal first. When none
        passes, the candidate with the smallest risk bound (returned with False)."""
        pos = self._position_enu()[:2]
        speed = self.cfg.planning.cruise_speed_mps
        hold_s = self.cfg.loop.hold_check_s
        obstacles = self._obstacles(self.clock.now_s(), hold_s + 120.0)
        to_goal = np.arctan2(*(self.goal_enu - pos)[::-1])
        candidates = [] if self._hold_target is None else [self._hold_target]
        candidates.append(pos)
        for dist in (10.0 * speed, 20.0 * speed, 40.0 * speed):
            for k in sorted(
                range(16), key=lambda k: abs(((k * np.pi / 8) + np.pi) % (2 * np.pi) - np.pi)
            ):
                ang = to_goal + k * np.pi / 8
                candidates.append(pos + dist * np.array([np.cos(ang), np.sin(ang)]))
        best, best_risk = pos, np.inf
        for c in candidates:
            t_arr = float(np.hypot(*(c - pos))) / speed
            points = np.vstack([pos, c, c])
            times = np.array([0.0, max(t_arr, 1e-3), t_arr + hold_s])
            check = check_route(points, times, obstacles, self.cfg.planning)
            if check.free:
                return c, True
            if check.risk < best_risk:
                best, best_risk = c, check.risk
        log.warning("no hold point passes the risk check; the least risky (bound %.2g)", best_risk)
        return best, False

    # ---------------------------------------------------------------- phases

    def start(self) -> bool:
        """First plan and upload (and take-off with ``fly``). False while no route exists."""
        state = self.vehicle.state
        if state.armed and not state.on_ground:
            # Already flying (a ground station's mission, say): hold first, as every in-flight
            # upload does, so no half-written mission ever steers the vehicle.
            self.replan("first plan, in flight")
            return self.mission is not None
        start = self._position_enu()
        on_ground = state.on_ground
        climb = self.cfg.planning.alt_rel_m / self.cfg.mission.takeoff_climb_mps if on_ground else 0
        lead = self.latency_s * self.clock.rate + climb
        t_trigger = time.monotonic()
        route = self._plan(start, lead, "initial")
        if not route.feasible:
            self._safe_action(route.reason)
            return False
        points = np.vstack([start[:2], route.path_enu_m])
        check = self._check(
            points, self._obstacles(self.clock.now_s(), self._horizon_s(start)), first_leg_s=lead
        )
        self.events.record("check", kind="initial", free=check.free, risk=check.risk)
        if not check.free:
            return False
        if self._upload_checked(self._build(route.path_enu_m, on_ground), check, t_trigger) is None:
            return False
        self._no_path_reported = False
        if self.cfg.loop.fly:
            self._take_off()
        return True

    def _take_off(self) -> None:
        v = self.vehicle
        if v.flavor == "ardupilot":
            v.set_mode("GUIDED")
        v.wait_for(lambda s: s.has_position, 30.0, "position")
        deadline = time.monotonic() + 60.0
        while True:
            try:
                v.arm()
                break
            except VehicleCommandError as exc:  # e.g. no position estimate yet
                if time.monotonic() > deadline:
                    raise
                log.info("arming refused (%s); retrying", exc)
                time.sleep(1.0)
        self.missions.set_current(self.mission.items[0].seq if v.flavor == "px4" else 1)
        v.set_mode(v.mode_name("auto"))
        self.events.record("takeoff", mode=v.state.mode)

    def _hold_route(
        self, pos: np.ndarray, p_point: np.ndarray, depart_s: float, path: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The route the vehicle will fly from now: to the hold point P, wait there until
        ``depart_s`` (vehicle seconds from now) if it arrives earlier, then the new path."""
        speed = self.cfg.planning.cruise_speed_mps
        t_arr = float(np.hypot(*(p_point - pos[:2]))) / speed
        t_dep = max(t_arr, depart_s)
        points = np.vstack([pos[:2], p_point, p_point, path[1:]])
        times = np.concatenate([[0.0, t_arr, t_dep], t_dep + route_times(path, speed)[1:]])
        return points, times

    def replan(self, reason: str, report_unix: float | None = None) -> None:
        """Hold at a point ahead, plan from it, check, upload, verify, resume (module docstring).
        ``report_unix``: when the traffic report that triggered it arrived (wall clock)."""
        t_trigger, t_trigger_unix = time.monotonic(), time.time()
        self._attempts += 1
        if self._trigger_report_unix is None:
            self._trigger_report_unix = report_unix
        speed = self.cfg.planning.cruise_speed_mps
        pos = self._position_enu()
        now = self.clock.now_s()
        lead = self.latency_s * self.clock.rate
        if self._holding and self._hold_target is not None:
            p_point = self._hold_target.copy()  # where the vehicle is holding or going to hold
            lead = max(lead, float(np.hypot(*(p_point - pos[:2]))) / speed)
        elif self._holding or self.mission is None:
            p_point = pos[:2].copy()
        else:
            # Far enough ahead that the vehicle, sent there, is still cruising when the new
            # mission takes over (plan + upload latency, plus its braking distance).
            brake = speed**2 / (2.0 * self.cfg.planning.brake_decel_mps2)
            p_point, _ = along_route(self._remaining_route(pos), speed * lead + brake + 5.0)
            lead = float(np.hypot(*(p_point - pos[:2]))) / speed
        approach, times = self._hold_route(pos, p_point, lead, p_point[None, :])
        check = check_route(approach, times, self._obstacles(now, lead + 60.0), self.cfg.planning)
        if not check.free:
            p_point = pos[:2].copy()  # even the approach is unsafe: stop here
        lat, lon, _ = self.frame.to_lla(np.array([p_point[0], p_point[1], 0.0]))
        try:
            target = self._hold_target
            if not self._holding or target is None or not np.allclose(target, p_point):
                self.vehicle.reposition(lat, lon, self.cfg.planning.alt_rel_m)
            self._holding = True
            self._hold_target = p_point
        except VehicleCommandError as exc:
            # Without a confirmed hold no upload may start: ArduPilot would fly the items
            # as they are overwritten. The vehicle stays on its verified mission; retry.
            self._hold_target = None
            log.error("could not put the vehicle on hold (%s); not uploading, will retry", exc)
            self.events.record("hold_failed", reason=reason, error=str(exc))
            return
        # The planner flies at constant speed and cannot wait: routes leaving P later are
        # searched alongside (the wait at P is checked with the rest of the route below).
        route = self._plan(p_point, lead, "replan", self.cfg.loop.wait_options_s)
        if not route.feasible:
            self._safe_action(route.reason)
            return
        now = self.clock.now_s()
        pos = self._position_enu()
        points, times = self._hold_route(pos, p_point, route.epoch_s - now, route.path_enu_m)
        check = check_route(
            points, times, self._obstacles(now, self._horizon_s(p_point)), self.cfg.planning
        )
        self.events.record("check", kind="replan", free=check.free, risk=check.risk)
        if not check.free:
            log.info(
                "new route failed its final check (leg %d); holding, trying again", check.bad_leg
            )
            return
        mission = self._build(route.path_enu_m, takeoff=False)
        latency = self._upload_checked(mission, check, t_trigger)
        if latency is None:
            return
        self.latency_s = 0.7 * self.latency_s + 0.3 * latency
        self.stats.replans += 1
        self.stats.replan_latency_ms.append(1e3 * latency)
        report_ms = None
        if self._trigger_report_unix is not None:
            report_ms = 1e3 * (t_trigger_unix - self._trigger_report_unix + latency)
            self.stats.report_to_ack_ms.append(report_ms)
            self.stats.report_to_ack_attempts.append(self._attempts)
        self.events.record(
            "replan",
            reason=reason,
            mission_id=mission.mission_id,
            latency_ms=1e3 * latency,
            report_to_ack_ms=report_ms,
            attempts=self._attempts,
            replan_point_enu_m=p_point,
            depart_s=route.epoch_s,
            wait_s=route.wait_s,
        )
        log.info(
            "replanned (%s) in %.0f ms: mission %d, leaving the replan point in %.1f s",
            reason,
            1e3 * latency,
            mission.mission_id,
            route.epoch_s - self.clock.now_s(),
        )
        self._trigger_report_unix, self._attempts = None, 0
        self._departure = (route.epoch_s, p_point)
        self._depart_when_due(self._position_enu())  # checked just now

    def _departure_due_s(self, pos: np.ndarray) -> float:
        """Vehicle time at which to resume the mission so that, flying to P (its first
        waypoint) at cruise speed, the vehicle leaves P at the checked departure time."""
        depart_s, p_point = self._departure
        return depart_s - float(np.hypot(*(p_point - pos[:2]))) / self.cfg.planning.cruise_speed_mps

    def _depart_when_due(self, pos: np.ndarray) -> None:
        """Resume the mission (set current to the waypoint at P, mission mode) once its
        departure is due; until then the vehicle holds at P. Call only after a passing check."""
        if self.clock.now_s() < self._departure_due_s(pos):
            return
        self._departure = None
        try:
            self.missions.set_current(self.mission.first_waypoint_seq)
            self.vehicle.set_mode(self.vehicle.mode_name("auto"), wait=False)
        except (MissionError, VehicleCommandError) as exc:
            log.error("could not resume the new mission: %s; vehicle is holding", exc)
            return
        self._holding = False
        self._hold_target = None
        self._no_path_reported = False
        self.events.record("depart", mission_id=self.mission.mission_id)

    def _check_waiting_route(self, pos: np.ndarray) -> RouteCheck:
        """Check the route of a mission waiting to leave P: to P, hover there until the
        departure time, then the mission's waypoints."""
        depart_s, p_point = self._departure
        now = self.clock.now_s()
        points, times = self._hold_route(pos, p_point, depart_s - now, self.mission.path_enu_m)
        return check_route(
            points, times, self._obstacles(now, self._horizon_s(p_point)), self.cfg.planning
        )

    def _new_intruder_near_route(self, route: np.ndarray) -> str | None:
        tracks = self.manager.tracks()
        new = [t for t in tracks if t.track_id not in self._known_tracks]
        self._known_tracks = {t.track_id for t in tracks}
        if not new or len(route) < 2:
            return None
        speed = self.cfg.planning.cruise_speed_mps
        times = self.clock.now_s() + route_times(route, speed)
        ts = np.linspace(times[0], times[-1], 50)
        xs = np.column_stack([np.interp(ts, times, route[:, 0]), np.interp(ts, times, route[:, 1])])
        for t in new:
            means, _ = t.to_obstacle(0.0).predict(ts)  # planner clock = vehicle clock here
            if np.min(np.hypot(*(means - xs).T)) < self.cfg.planning.near_route_m:
                return t.track_id
        return None

    def monitor_once(self) -> bool:
        """One monitor tick. Returns True when the goal is reached (and the mission is done)."""
        state = self.vehicle.state
        pos = self._position_enu()
        self.manager.set_ownship(pos)
        self.manager.prune(self.clock.now_s())
        if self.mission is None:
            self.start()
            return False
        if (
            self.goal_distance_m()
            <= self.cfg.planning.goal_radius_m + self.cfg.mission.acceptance_radius_m + 1.0
        ):
            if not self.stats.reached_goal:
                self.events.record("goal_reached", position_enu_m=pos)
                log.info("goal reached")
            self.stats.reached_goal = True
            return state.on_ground or self.cfg.mission.final_action != "land"
        with self._report_lock:
            report_unix, self._report_since_check = self._report_since_check, None
        if self._departure is not None:
            check = self._check_waiting_route(pos)
            self._last_risk = check.risk
            # Intruders that appear during the wait are in this check; none is "new" after it.
            self._known_tracks = {t.track_id for t in self.manager.tracks()}
            if check.free:
                self._depart_when_due(pos)  # the mission's own check runs from the next tick
            else:
                self.events.record("trigger", free=False, bad_leg=check.bad_leg, risk=check.risk,
                                   waiting=True, mission_id=self.stats.mission_id)  # fmt: skip
                self._departure = None
                report_unix = report_unix or self._peek_report()
                self.replan(
                    f"route waiting at the replan point failed on leg {check.bad_leg}", report_unix
                )
            self._status(state, pos)
            return False
        route = self._remaining_route(pos)
        now = self.clock.now_s()
        obstacles = self._obstacles(now, self._horizon_s(pos))
        check = self._check(route, obstacles)
        self._last_risk = check.risk
        newcomer = self._new_intruder_near_route(route)
        if not check.free or newcomer is not None:
            self.events.record(
                "trigger",
                free=check.free,
                bad_leg=check.bad_leg,
                risk=check.risk,
                newcomer=newcomer,
                route_enu_m=route,
                mission_seq=state.mission_seq,
                mode=state.mode,
                mission_id=self.stats.mission_id,
                obstacles=obstacle_records(obstacles),
            )
        if report_unix is None:  # a report that came in during this check made it fail
            report_unix = self._peek_report()
        if not check.free:
            self.replan(f"route risk check failed on leg {check.bad_leg}", report_unix)
        elif newcomer is not None:
            self.replan(f"new intruder {newcomer} near the route", report_unix)
        elif self._holding:
            self.replan("resume after holding")
        self._status(state, pos)
        return False

    def _status(self, state: Any, pos: np.ndarray) -> None:
        now = time.monotonic()
        if now - self._last_status < 1.0:
            return
        self._last_status = now
        last = f"{self.stats.replan_latency_ms[-1]:.0f} ms" if self.stats.replan_latency_ms else "-"
        speed = float(np.hypot(*ned_to_enu(state.vel_ned_mps)[:2]))
        log.info(
            "%-7s E%7.1f N%7.1f alt %5.1f m %4.1f m/s | tracks %d | risk %.2g | mission %d "
            "seq %d | replans %d, last %s",
            state.mode,
            pos[0],
            pos[1],
            state.alt_rel_m or 0,
            speed,
            len(self.manager),
            self._last_risk,
            self.stats.mission_id,
            state.mission_seq,
            self.stats.replans,
            last,
        )

    def run(self) -> LoopStats:
        """Connect, plan, upload, (fly), monitor until the goal is reached or the time is up."""
        t0 = time.monotonic()
        try:
            self.connect()
            self.start()
            while not self._stop:
                tick = time.monotonic()
                # monitor_hz is per vehicle second: a sped-up simulation is checked as often
                # along its route as a real flight.
                period = 1.0 / (self.cfg.loop.monitor_hz * max(self.clock.rate, 1e-3))
                if self.monitor_once():
                    break
                limit = self.cfg.loop.max_duration_s
                if limit is not None and tick - t0 > limit:
                    log.warning("stopping after %.0f s without reaching the goal", limit)
                    break
                timeout = period - (time.monotonic() - tick)
                if self._departure is not None:  # leave the replan point on time
                    due_s = self._departure_due_s(self._position_enu())
                    wait_vehicle_s = due_s - self.clock.now_s()
                    timeout = min(timeout, wait_vehicle_s / max(self.clock.rate, 1e-3))
                self._wake.wait(max(0.0, timeout))
                self._wake.clear()
        finally:
            self.events.record("stop", **{k: v for k, v in vars(self.stats).items()})
            self.events.close()
            if self.cfg.mission.uploader == "mavsdk" and self.missions is not None:
                self.missions.close()
            self.link.close()
        return self.stats

    def _peek_report(self) -> float | None:
        with self._report_lock:
            return self._report_since_check

    def _on_traffic(self, msg: Any) -> None:
        """Receive thread, after intake: an accepted report wakes the monitor for a check at
        once (a new track always; updates at most every ``loop.report_check_interval_s``), so
        the replan latency from the report is not a monitor period."""
        accepted = self.intake.counters.accepted
        if accepted == self._n_accepted:
            return  # dropped, or not traffic
        self._n_accepted = accepted
        with self._report_lock:
            if self._report_since_check is None:
                self._report_since_check = time.time()
        n = len(self.manager)
        now = time.monotonic()
        if n > self._n_tracks or now - self._last_wake >= self.cfg.loop.report_check_interval_s:
            self._last_wake = now
            self._wake.set()
        self._n_tracks = n

    def stop(self) -> None:
        self._stop = True
