"""The replanning loop's decisions, as a pure state machine: ``decide(state, obs, ctx)``.

``decide`` takes the loop's state, an observation (vehicle time, telemetry, the traffic picture,
the results of the actions it asked for last) and the run's fixed context, and returns the new
state and the actions to take. It does no I/O and reads no clock: the runner
(``companion.guidance.runner``) turns actions into MAVLink, planning and log lines, and feeds
their results back in the next observation, at once. Times are vehicle seconds (``obs.t_s``);
positions ENU metres around home.

Phases:

* ``SETTLING``: on the ground, waiting ``loop.settle_s`` after the traffic streams were asked
  for, so that the first route sees the traffic that is there.
* ``GROUND``: on the ground. Plan, check, upload directly (nothing flies the mission, so nothing
  needs holding), verify. With ``fly``: check the route again as if taking off now and arm only
  if it passes; any refusal after arming disarms at once (the vehicle is never left armed on
  the ground waiting). Without a route: report, stay disarmed, retry with growing pauses.
* ``TAKEOFF``: armed and climbing (ArduCopter: a GUIDED take-off, then the mission mode once
  off the ground; PX4: the mission's own take-off). The route, climb-out included, is checked
  every tick as in a cruise.
* ``CRUISE``: flying a verified mission. Every tick the route ahead is checked against the
  fresh picture; a failure, or a new intruder predicted near the route, starts a replan.
* ``HOLD``: replanning in flight. Where a half-written mission could steer the vehicle (in the
  air, in the mission mode, on an autopilot that writes uploads in place: ArduPilot) the
  vehicle is first sent to hold at P, a point ahead on its route reached after the replan
  latency and its braking distance, and no upload starts before the hold is accepted. A
  refused hold falls back to the autopilot's other ways of stopping (``Autopilot.stop_modes``),
  and is reported when none works. PX4 replaces a mission only once the whole new one has
  arrived, so there the vehicle flies on toward P while the new mission uploads.
* ``DEPART``: a verified new mission waits at P until its checked departure time (the route
  is re-checked every tick meanwhile); then the mission resumes at P.
* ``NO_ROUTE``: no checked route: the safe action (hold at a point whose approach and a hover
  pass the check, or RTL), reported once, and a new plan every tick.
* ``LANDING``: at the goal, the final action under way; ``DONE`` once landed (at once for
  loiter and RTL), or when the vehicle landed or was disarmed elsewhere.

Every upload carries the check that passed in the same decision. A failed upload is retried
after growing pauses, ``mission.upload_retries`` times, and then the safe action follows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any

import numpy as np

from companion.airspace import Airspace
from companion.config import CompanionConfig
from companion.geodesy import EnuFrame
from companion.guidance.route_planning import (
    RouteCheck,
    RoutePlan,
    along_route,
    check_route,
)
from companion.mavlink.mission_items import Mission, build_mission
from companion.traffic.picture import TrafficPicture
from planner.timing import timed_legs


class Phase(Enum):
    SETTLING = "settling"
    GROUND = "ground"
    TAKEOFF = "takeoff"
    CRUISE = "cruise"
    HOLD = "hold"
    DEPART = "depart"
    NO_ROUTE = "no_route"
    LANDING = "landing"
    DONE = "done"


# ------------------------------------------------------------------------------- the context


@dataclass(frozen=True)
class Autopilot:
    """What the decisions need to know of the autopilot's kind (pymavlink mode names)."""

    flavor: str
    auto_mode: str  # the mission mode
    rtl_mode: str
    arm_mode: str | None  # the mode to arm in, when the mission mode cannot be armed in
    guided_takeoff: bool  # take off with MAV_CMD_NAV_TAKEOFF, then switch to the mission mode
    uploads_in_place: bool  # uploaded items overwrite the stored mission as they arrive
    stop_modes: tuple[str, ...]  # tried in turn when a hold (reposition) is refused
    first_seq: int  # the first item of a mission (ArduPilot: 1, seq 0 is home)


AUTOPILOTS = {
    # ArduCopter does not start an AUTO take-off on the ground without throttle or AUTO_OPTIONS
    # (shared/ardupilot measurements): it takes off in GUIDED, then flies the mission in AUTO.
    # BRAKE stops it in place; LOITER without RC input descends, so it is not a stop mode.
    "ardupilot": Autopilot("ardupilot", "AUTO", "RTL", "GUIDED", True, True, ("BRAKE", "RTL"), 1),
    "px4": Autopilot("px4", "MISSION", "RTL", None, False, False, ("LOITER", "RTL"), 0),
}


@dataclass(frozen=True)
class Context:
    """What the decisions take as given: configuration, autopilot, frames, goal, and the
    airspace (the runner swaps in a new one when the vehicle's fence changes)."""

    cfg: CompanionConfig
    autopilot: Autopilot
    frame: EnuFrame
    home_lla: tuple[float, float, float]
    goal_enu_m: np.ndarray
    fly: bool
    streams_requested_s: float  # vehicle time the traffic intake started listening
    airspace: Airspace = field(default_factory=Airspace)  # the fence: zones routes keep to
    # The start's reads of the vehicle's fence and rally points are under way: plans and
    # ground uploads go ahead with the airspace known so far, arming waits.
    airspace_pending: bool = False


# ---------------------------------------------------------------------------- observations


@dataclass(frozen=True)
class VehicleView:
    """The ownship as the decisions see it (ENU metres, U above home; m/s)."""

    mode: str
    armed: bool
    on_ground: bool
    pos_enu_m: np.ndarray
    speed_mps: float
    mission_seq: int
    alive: bool = True
    mode_mono_s: float = -math.inf  # timebase time of the heartbeat that gave ``mode``


@dataclass(frozen=True)
class Result:
    """What became of an action: ``ok``, the error, a value (a ``RoutePlan`` for a plan), and
    the timebase time it ended (``mono_s``)."""

    action: Any
    ok: bool
    error: str | None = None
    value: Any = None
    mono_s: float = 0.0


@dataclass(frozen=True)
class Observation:
    """One look at the world: vehicle time, the timebase's time, the vehicle clock's rate
    (vehicle s per timebase s), telemetry, traffic, the results of the last actions, and the
    timebase time of the first traffic report since the previous observation."""

    t_s: float
    mono_s: float
    rate: float
    vehicle: VehicleView
    picture: TrafficPicture
    results: tuple[Result, ...] = ()
    report_mono_s: float | None = None


# --------------------------------------------------------------------------------- actions


@dataclass(frozen=True)
class Plan:
    """Plan from ``start`` leaving at one of the epochs (vehicle s; the later ones wait at the
    start), each against the obstacles predicted from it."""

    kind: str
    start_enu_m: np.ndarray
    options: tuple[tuple[float, tuple], ...]  # (epoch_s, obstacles at that epoch)
    seed: int


@dataclass(frozen=True)
class Upload:
    """Upload ``mission``, verify it by download; ``check`` passed in the same decision, on
    the planner clock whose t = 0 is vehicle time ``epoch_s``."""

    kind: str
    mission: Mission
    check: RouteCheck
    epoch_s: float


@dataclass(frozen=True)
class Hold:
    """Fly to ``point_enu_m`` and hold there (ArduPilot GUIDED target, PX4 DO_REPOSITION)."""

    point_enu_m: np.ndarray


@dataclass(frozen=True)
class SetMode:
    mode: str


@dataclass(frozen=True)
class SetCurrent:
    seq: int


@dataclass(frozen=True)
class Arm:
    pass


@dataclass(frozen=True)
class Disarm:
    pass


@dataclass(frozen=True)
class Takeoff:
    """MAV_CMD_NAV_TAKEOFF to ``alt_rel_m`` above home (ArduCopter, in GUIDED)."""

    alt_rel_m: float


@dataclass(frozen=True)
class Notify:
    """Tell the ground station (STATUSTEXT) and the log."""

    text: str


@dataclass(frozen=True)
class Record:
    """An entry of the event log."""

    event: str
    fields: dict = field(default_factory=dict)


IO_ACTIONS = (Plan, Upload, Hold, SetMode, SetCurrent, Arm, Disarm, Takeoff)


# ----------------------------------------------------------------------------------- state


@dataclass(frozen=True)
class Stats:
    """What the loop did: counts, latencies (timebase ms), outcome."""

    plans: int = 0
    replans: int = 0
    uploads: int = 0
    upload_failures: int = 0
    no_path: int = 0
    replan_latency_ms: tuple[float, ...] = ()
    """Per replan: from the plan of the attempt that found the route to its MISSION_ACK and
    verification (timebase ms)."""
    report_to_ack_ms: tuple[float, ...] = ()
    """Per replan set off by traffic: from the first report since the look that started it to
    the MISSION_ACK, over every attempt (timebase ms)."""
    report_to_ack_attempts: tuple[int, ...] = ()
    reached_goal: bool = False
    mission_id: int = 0


@dataclass(frozen=True)
class Replan:
    """A replan under way: why, from where (P), when the vehicle can leave P at the earliest."""

    reason: str
    trigger_t_s: float
    trigger_mono_s: float
    report_mono_s: float | None
    point_enu_m: np.ndarray
    earliest_s: float  # vehicle time
    attempts: int = 1
    held: bool = False  # the vehicle holds (or is going to hold) at P: it may wait there
    attempt_mono_s: float = 0.0  # timebase time the current attempt's plan was asked for


@dataclass(frozen=True)
class Candidate:
    """A planned, checked mission being uploaded (and retried after a failure)."""

    kind: str  # "initial": from the ground, with a take-off; "replan": from P in the air
    mission: Mission
    depart_s: float  # vehicle time it leaves its first point
    attempts: int = 0
    retry_at_s: float = -math.inf


@dataclass(frozen=True)
class Steps:
    """A sequence of commands under way: ``name`` says what it is for; ``todo`` is what is
    left after the command awaited."""

    name: str  # "start", "mission", "resume", "stop"
    todo: tuple[Any, ...]
    done: tuple[Any, ...] = ()


@dataclass(frozen=True)
class LoopState:
    phase: Phase
    mission: Mission | None = None  # verified on the vehicle
    depart_s: float | None = None  # DEPART: when the vehicle leaves P
    pending: Any = None  # the I/O action whose result is awaited
    steps: Steps | None = None
    replan: Replan | None = None
    candidate: Candidate | None = None
    hold_point: np.ndarray | None = None  # where the vehicle holds (accepted), if anywhere
    stopped: bool = False  # the companion took the vehicle off its mission (hold, stop, RTL)
    retry_at_s: float = -math.inf  # earliest vehicle time for the next attempt
    failures: int = 0  # failed attempts in a row (growing pauses)
    takeoff_t_s: float | None = None  # when the take-off was commanded
    mission_started: bool = False  # the mission mode was entered for this flight
    known_tracks: frozenset[str] = frozenset()
    no_path_reported: bool = False
    latency_s: float | None = None  # measured replan latency, vehicle s (EWMA)
    last_risk: float = 0.0
    # (mission id, vertex, vehicle time) of the vehicle's arrival at a vertex it holds at.
    at_vertex: tuple[int, int, float] | None = None
    # (mode, timebase time of its ACK) of the last mode change the autopilot accepted: the
    # vehicle's mode until a heartbeat newer than the ACK says otherwise.
    mode_set: tuple[str, float] | None = None
    armed_by_us: bool = False  # the last arming of the vehicle was the companion's
    stats: Stats = field(default_factory=Stats)


def initial_state() -> LoopState:
    return LoopState(Phase.SETTLING)


def wake_at_s(state: LoopState, obs: Observation, ctx: Context) -> float | None:
    """Vehicle time of the next decision that is due by time alone (a departure, a retry)."""
    times = [state.retry_at_s]
    if state.candidate is not None:
        times.append(state.candidate.retry_at_s)
    if state.phase is Phase.DEPART and state.mission is not None and state.depart_s is not None:
        times.append(_Decision(state, obs, ctx).departure_due_s())
    if state.phase is Phase.SETTLING:
        times.append(ctx.streams_requested_s + ctx.cfg.loop.settle_s)
    future = [t for t in times if t > obs.t_s]
    return min(future) if future else None


def leave_actions(state: LoopState, obs: Observation) -> tuple[list[Any], str]:
    """What the companion does to the vehicle when it is stopped (SIGINT, SIGTERM), and what
    that leaves it doing (README, "Stopping the companion"): armed by the companion and still
    on the ground, it is disarmed; in flight on a mission of ours, it holds where it is (the
    route ahead is checked no more); held, stopped or landing by our doing, or the pilot's,
    it is left as it is. One try each: the process ends within 2 s."""
    v = obs.vehicle
    if not v.armed:
        return [], "disarmed (mission on the vehicle kept)"
    if v.on_ground:
        if state.armed_by_us:
            return [Disarm()], "disarmed on the ground (armed by the companion)"
        return [], "armed on the ground, as it was armed by someone else"
    if state.phase in (Phase.LANDING, Phase.DONE):
        return [], "flying its final action at the goal"
    if state.stopped:
        return [], "holding (or returning) where the companion had sent it"
    return [Hold(v.pos_enu_m[:2].copy())], "holding where it was"


# ---------------------------------------------------------------------------- the decision


def decide(state: LoopState, obs: Observation, ctx: Context) -> tuple[LoopState, list[Any]]:
    """The loop's next state and actions (module docstring)."""
    d = _Decision(state, obs, ctx)
    d.note_vertex()
    for result in obs.results:
        d.on_result(result)
    if not obs.results:  # a tick: the periodic look (results continue their own flow)
        d.on_tick()
    return d.state, d.actions


class _Decision:
    """One call of ``decide``: the state as it evolves and the actions gathered."""

    def __init__(self, state: LoopState, obs: Observation, ctx: Context) -> None:
        self.state = state
        self.obs = obs
        self.ctx = ctx
        self.cfg = ctx.cfg
        self.ap = ctx.autopilot
        self.actions: list[Any] = []
        self.acted = False

    # ---- helpers ---------------------------------------------------------------------------
    def note_vertex(self) -> None:
        """Remember when the vehicle arrived at the vertex of the mission it flies to, if it
        holds there (what is left of a hold is what the rest of the route depends on)."""
        m, v = self.state.mission, self.obs.vehicle
        if m is None or v.mission_seq < 0 or not self.flying_mission():
            return
        k = m.target_vertex(v.mission_seq)
        if m.hold_at(k) <= 0.0:
            return
        near = float(np.hypot(*(m.path_enu_m[k] - self.pos))) <= (
            self.cfg.mission.acceptance_radius_m + 1.0
        )
        held = self.state.at_vertex
        if near and (held is None or held[:2] != (m.mission_id, k)):
            self.set(at_vertex=(m.mission_id, k, self.obs.t_s))

    def set(self, **changes: Any) -> None:
        self.state = replace(self.state, **changes)

    def stat(self, **changes: Any) -> None:
        self.set(stats=replace(self.state.stats, **changes))

    def record(self, event: str, **fields: Any) -> None:
        self.actions.append(Record(event, fields))

    def act(self, action: Any) -> None:
        """Ask for one I/O action; its result comes in the next observation."""
        self.actions.append(action)
        self.set(pending=action)
        self.acted = True

    def run_steps(self, name: str, steps: list[Any]) -> None:
        """Start a command sequence; each next one is sent when the previous succeeded."""
        self.set(steps=Steps(name, tuple(steps[1:])))
        self.act(steps[0])

    def fail_later(self) -> None:
        """A step failed: the next attempt after a growing pause."""
        n = self.state.failures + 1
        self.set(failures=n, retry_at_s=self.obs.t_s + self.backoff_s(n))

    @property
    def pos(self) -> np.ndarray:
        return self.obs.vehicle.pos_enu_m[:2]

    @property
    def speed(self) -> float:
        return self.cfg.planning.cruise_speed_mps

    def check(self, points: np.ndarray, times_rel_s: np.ndarray) -> RouteCheck:
        """Check a route flown from now (``times_rel_s``: vehicle s from now)."""
        obstacles = self.obs.picture.at(self.obs.t_s)
        return check_route(points, times_rel_s, obstacles, self.cfg.planning, self.ctx.airspace)

    def latency_s(self) -> float:
        """Vehicle seconds from a trigger until a new mission can steer (as measured)."""
        if self.state.latency_s is not None:
            return self.state.latency_s
        return self.cfg.loop.initial_latency_s * self.obs.rate

    def backoff_s(self, attempt: int) -> float:
        """Pause (vehicle s) after the ``attempt``-th failure in a row: 1, 2, 4 ... 16 x the
        configured first pause, at most 16 s."""
        return min(self.cfg.loop.retry_pause_s * 2.0 ** max(attempt - 1, 0), 16.0)

    def in_flight(self) -> bool:
        v = self.obs.vehicle
        return v.armed and not v.on_ground

    def flying_mission(self) -> bool:
        return self.in_flight() and self.mode == self.ap.auto_mode

    @property
    def mode(self) -> str:
        """The vehicle's mode: the last accepted mode change until a newer heartbeat (the
        telemetry in hand may predate a change this loop made a moment ago)."""
        set_ = self.state.mode_set
        if set_ is not None and set_[1] > self.obs.vehicle.mode_mono_s:
            return set_[0]
        return self.obs.vehicle.mode

    def hold_needed(self) -> bool:
        """A half-written mission could steer the vehicle (in flight, mission mode, in place)."""
        return self.flying_mission() and self.ap.uploads_in_place

    def at_goal(self) -> bool:
        reach = self.cfg.planning.goal_radius_m + self.cfg.mission.acceptance_radius_m + 1.0
        return float(np.hypot(*(self.pos - self.ctx.goal_enu_m))) <= reach

    def build(self, legs: tuple[np.ndarray, np.ndarray, np.ndarray], takeoff: bool) -> Mission:
        """The mission of a planned route's ``timed_legs`` (vertices, holds, leg speeds). A
        replan's hold at its first point (P) is not in the mission: the vehicle waits at P in
        the DEPART phase (``Candidate.depart_s``)."""
        p, m = self.cfg.planning, self.cfg.mission
        vertices, holds, speeds = legs[0], legs[1].copy(), legs[2]
        if not takeoff:
            holds[0] = 0.0
        return build_mission(
            vertices,
            self.ctx.frame,
            self.ctx.home_lla,
            p.alt_rel_m,
            p.cruise_speed_mps,
            m.acceptance_radius_m,
            m.final_action,
            self.ap.flavor,
            takeoff,
            mission_id=self.state.stats.mission_id + 1,
            holds_s=holds,
            leg_speeds_mps=speeds,
        )

    # ---- routes as flown from now -----------------------------------------------------------
    def climb_s(self) -> float:
        """Vehicle seconds until a vehicle on the ground (or climbing) is at route altitude."""
        alt = float(self.obs.vehicle.pos_enu_m[2])
        target = self.cfg.planning.alt_rel_m
        return max(target - max(alt, 0.0), 0.0) / self.cfg.mission.takeoff_climb_mps

    def mission_route(self, mission: Mission, first_leg_s: float | None = None):
        """The rest of the mission as the vehicle will fly it from now: to the vertex it flies
        to (at that leg's speed; ``first_leg_s`` when given: a climb at the first point), what
        is left of its hold there, then the mission's own timing. Times are s from now."""
        seq = self.obs.vehicle.mission_seq
        k = mission.target_vertex(seq) if seq >= 0 else mission.first_vertex
        target = mission.path_enu_m[k]
        t_k = float(np.hypot(*(target - self.pos))) / mission.speed_into(k)
        if first_leg_s is not None:
            t_k = first_leg_s
        pts, times = mission.timed_path(k, t_k)
        held = self.state.at_vertex
        if held is not None and held[:2] == (mission.mission_id, k) and mission.hold_at(k) > 0:
            # Holding at k since held[2]: the hover left is shorter than the whole hold.
            spent = min(self.obs.t_s - held[2], mission.hold_at(k))
            times = np.concatenate([times[:1], times[1:] - spent])
        return np.vstack([self.pos, pts]), np.concatenate([[0.0], times])

    def ground_route(self, mission: Mission):
        """A ground mission's route if it took off now: the climb at home, then the mission."""
        lead = self.cfg.loop.initial_latency_s * self.obs.rate + self.climb_s()
        pts, times = mission.timed_path(0, lead)
        return np.vstack([self.pos, pts]), np.concatenate([[0.0], times])

    def hold_route(self, point: np.ndarray, depart_s: float, mission: Mission | None):
        """To ``point``, hover there until ``depart_s`` (vehicle time), then the mission (if
        any: else the hover ends the route)."""
        t_arr = float(np.hypot(*(point - self.pos))) / self.speed
        t_dep = max(t_arr, depart_s - self.obs.t_s)
        if mission is None:
            return np.vstack([self.pos, point, point]), np.array([0.0, t_arr, t_dep])
        pts, times = mission.timed_path(0, t_dep)
        return (
            np.vstack([self.pos, point, pts]),
            np.concatenate([[0.0, t_arr], times]),
        )

    def hover_check(self, point: np.ndarray) -> RouteCheck:
        """The straight approach from here to ``point`` at cruise speed and a hover of
        ``loop.hold_check_s`` there, checked (a hold point's or a rally point's)."""
        t_arr = float(np.hypot(*(point - self.pos))) / self.speed
        route = np.vstack([self.pos, point, point])
        times = np.array([0.0, max(t_arr, 1e-3), t_arr + self.cfg.loop.hold_check_s])
        return self.check(route, times)

    def candidate_check(self, cand: Candidate) -> RouteCheck:
        mission = cand.mission
        if cand.kind == "initial":
            return self.check(*self.ground_route(mission))
        return self.check(*self.hold_route(mission.path_enu_m[0], cand.depart_s, mission))

    # ---- results ---------------------------------------------------------------------------
    def on_result(self, r: Result) -> None:
        self.set(pending=None)
        a = r.action
        if isinstance(a, SetMode) and r.ok:
            self.set(mode_set=(a.mode, r.mono_s))
        if isinstance(a, Arm | Disarm) and r.ok:
            self.set(armed_by_us=isinstance(a, Arm))
        if isinstance(a, Plan):
            self.on_plan(a, r)
        elif isinstance(a, Upload):
            self.on_upload(a, r)
        elif isinstance(a, Hold):
            self.on_hold(a, r)
        elif self.state.steps is not None:
            self.on_step(a, r)
        elif isinstance(a, Disarm):
            self.record("disarm", ok=r.ok, error=r.error)

    def on_plan(self, a: Plan, r: Result) -> None:
        self.stat(plans=self.state.stats.plans + 1)
        route: RoutePlan | None = r.value
        if route is None or not route.feasible:
            self.no_route(route.reason if route is not None else (r.error or "planner failed"))
            return
        self.set(failures=0)
        legs = timed_legs(route.path_enu_m, route.times_s)
        if a.kind == "initial":
            cand = Candidate("initial", self.build(legs, takeoff=True), route.epoch_s)
        else:
            # The route's hover at P (if any) is a later departure from P.
            depart = route.epoch_s + float(np.ceil(legs[1][0] - 1e-6))
            cand = Candidate("replan", self.build(legs, takeoff=False), depart)
        check = self.candidate_check(cand)
        self.record("check", kind=a.kind, free=check.free, risk=check.risk)
        if not check.free:
            # The picture moved while planning: try again (the vehicle holds or stays down).
            self.set(retry_at_s=self.obs.t_s + self.backoff_s(1))
            return
        self.upload(cand, check)

    def upload(self, cand: Candidate, check: RouteCheck | None = None) -> None:
        """Upload a candidate; ``check`` is its check in this decision, else it is checked now
        (a retry comes later, and the picture has moved)."""
        check = check or self.candidate_check(cand)
        if not check.free:
            self.set(candidate=None)
            self.record("check", kind=f"{cand.kind} retry", free=False, risk=check.risk)
            return
        self.set(candidate=replace(cand, attempts=cand.attempts + 1))
        self.act(Upload(cand.kind, cand.mission, check, self.obs.t_s))

    def on_upload(self, a: Upload, r: Result) -> None:
        cand = self.state.candidate
        if not r.ok:
            self.stat(upload_failures=self.state.stats.upload_failures + 1)
            attempts = cand.attempts if cand is not None else 1
            if cand is None or attempts > self.cfg.mission.upload_retries:
                self.set(candidate=None)
                self.record("upload_gave_up", mission_id=a.mission.mission_id, error=r.error)
                self.no_route(f"mission upload failed {attempts} times: {r.error}")
                return
            pause = self.backoff_s(attempts)
            self.set(candidate=replace(cand, retry_at_s=self.obs.t_s + pause))
            self.record("upload_retry", mission_id=a.mission.mission_id, in_s=pause)
            if not self.ap.uploads_in_place and self.flying_mission():
                # An atomic upload may have replaced the mission before its verification failed.
                self.act(Hold(self.pos.copy()))
            return
        mission = a.mission
        self.set(mission=mission, candidate=None, no_path_reported=False, failures=0)
        self.stat(uploads=self.state.stats.uploads + 1, mission_id=mission.mission_id)
        if a.kind == "initial":
            self.set(phase=Phase.GROUND)
            return
        self.replan_done(mission, cand.depart_s if cand is not None else self.obs.t_s, r)
        if self.obs.vehicle.on_ground:
            self.set(phase=Phase.GROUND)
        elif not self.state.stopped and self.state.mission_started:
            # Nothing of ours took the vehicle off its mission: in the mission mode an atomic
            # upload flies the new mission already (PX4); any other mode is the pilot's.
            self.set(phase=Phase.CRUISE, depart_s=None)
        else:
            # Held by us, or still in a guided take-off (the mission never started): it
            # leaves P by entering the mission mode when its departure is due.
            self.set(phase=Phase.DEPART, depart_s=cand.depart_s if cand else self.obs.t_s)
            self.depart_if_due()

    def replan_done(self, mission: Mission, depart_s: float, r: Result) -> None:
        rp = self.state.replan
        self.set(replan=None)
        if rp is None:
            return
        stats = self.state.stats
        latency_ms = 1e3 * (r.mono_s - rp.attempt_mono_s)  # plan + upload of this attempt
        since_trigger_ms = 1e3 * (r.mono_s - rp.trigger_mono_s)  # all attempts
        changes: dict[str, Any] = {
            "replans": stats.replans + 1,
            "replan_latency_ms": (*stats.replan_latency_ms, latency_ms),
        }
        report_ms = None
        if rp.report_mono_s is not None:
            report_ms = 1e3 * (r.mono_s - rp.report_mono_s)
            changes["report_to_ack_ms"] = (*stats.report_to_ack_ms, report_ms)
            changes["report_to_ack_attempts"] = (*stats.report_to_ack_attempts, rp.attempts)
        self.stat(**changes)
        measured = (r.mono_s - rp.attempt_mono_s) * self.obs.rate  # vehicle s
        old = self.state.latency_s
        self.set(latency_s=measured if old is None else 0.7 * old + 0.3 * measured)
        self.record(
            "replan",
            reason=rp.reason,
            mission_id=mission.mission_id,
            latency_ms=latency_ms,
            since_trigger_ms=since_trigger_ms,
            report_to_ack_ms=report_ms,
            attempts=rp.attempts,
            replan_point_enu_m=mission.path_enu_m[0],
            depart_s=depart_s,
            wait_s=max(depart_s - rp.earliest_s, 0.0),
        )

    def on_hold(self, a: Hold, r: Result) -> None:
        if not r.ok:
            self.set(hold_point=None)
            self.record("hold_failed", error=r.error, point_enu_m=a.point_enu_m)
            self.stop_in_place(r.error or "refused")
            return
        point = np.asarray(a.point_enu_m, float).copy()
        self.set(hold_point=point, stopped=True)
        rp = self.state.replan
        if rp is not None:
            self.set(replan=replace(rp, point_enu_m=point, held=True))
            if self.state.phase is Phase.HOLD and self.state.candidate is None:
                self.plan_replan()

    def stop_in_place(self, why: str) -> None:
        """The hold was refused: the autopilot's other ways of stopping, in turn."""
        modes = [SetMode(m) for m in self.ap.stop_modes]
        self.run_steps("stop", modes)

    def on_step(self, a: Any, r: Result) -> None:
        steps = replace(self.state.steps, done=(*self.state.steps.done, a))
        self.set(steps=steps)
        if steps.name == "stop":
            self.on_stop_step(a, r)
            return
        if not r.ok:
            self.set(steps=None)
            self.record(f"{steps.name}_refused", step=type(a).__name__, error=r.error)
            self.fail_later()
            armed_by_us = any(isinstance(x, Arm) for x in steps.done[:-1])
            if steps.name == "start" and (armed_by_us or self.obs.vehicle.armed):
                self.act(Disarm())  # never left armed on the ground, waiting
            elif steps.name != "start" and self.state.failures > self.cfg.mission.upload_retries:
                self.no_route(f"{steps.name} refused {self.state.failures} times: {r.error}")
            return
        if steps.todo:
            self.set(steps=replace(steps, todo=steps.todo[1:]))
            self.act(steps.todo[0])
            return
        self.set(steps=None, failures=0)
        if steps.name == "start":
            self.set(phase=Phase.TAKEOFF, takeoff_t_s=self.obs.t_s,
                     mission_started=not self.ap.guided_takeoff)  # fmt: skip
            self.record("takeoff", guided=self.ap.guided_takeoff)
        elif steps.name == "mission":
            self.set(mission_started=True)
            self.record("mission_started", mission_id=self.state.stats.mission_id)
        elif steps.name == "resume":
            self.set(phase=Phase.CRUISE, depart_s=None, hold_point=None, stopped=False,
                     mission_started=True)  # fmt: skip
            self.record("depart", mission_id=self.state.stats.mission_id)

    def on_stop_step(self, a: SetMode, r: Result) -> None:
        steps = self.state.steps
        if not r.ok:
            self.record("stop_mode_refused", mode=a.mode, error=r.error)
            if steps.todo:
                self.set(steps=replace(steps, todo=steps.todo[1:]))
                self.act(steps.todo[0])
                return
            self.set(steps=None)
            self.actions.append(Notify("ccrrt: cannot stop the vehicle; route ahead unsafe"))
            self.record("stop_failed", error=r.error)
            self.fail_later()
            return
        self.set(steps=None, stopped=True)
        self.record("stopped", mode=a.mode)
        if a.mode == self.ap.rtl_mode:
            self.actions.append(Notify("ccrrt: route unsafe, cannot hold: RTL"))
            self.set(phase=Phase.NO_ROUTE, hold_point=None)
            return
        # Stopped where it is, after its braking distance: replan from there.
        point = self.pos + self.brake_distance() * self.heading()
        self.set(hold_point=point)
        rp = self.state.replan
        if rp is not None:
            self.set(replan=replace(rp, point_enu_m=point, held=True))
            self.plan_replan()

    def brake_distance(self) -> float:
        v = self.obs.vehicle.speed_mps
        return v * v / (2.0 * self.cfg.planning.brake_decel_mps2)

    def heading(self) -> np.ndarray:
        mission = self.state.mission
        if mission is None:
            return np.zeros(2)
        points, _ = self.mission_route(mission)
        d = points[1] - points[0] if len(points) > 1 else np.zeros(2)
        n = float(np.hypot(*d))
        return d / n if n > 0 else np.zeros(2)

    # ---- ticks -------------------------------------------------------------------------------
    def on_tick(self) -> None:
        s, v = self.state, self.obs.vehicle
        if not v.alive:
            return
        phase = s.phase
        if phase is Phase.TAKEOFF and v.on_ground:
            started = s.takeoff_t_s if s.takeoff_t_s is not None else self.obs.t_s
            since = self.obs.t_s - started
            # (HEARTBEAT, which says "armed", comes at 1 Hz: allow it 3 s to show it.)
            if (not v.armed and since > 3.0) or since > self.cfg.loop.takeoff_timeout_s:
                # It did not leave the ground (refused, or disarmed itself): retry later.
                self.record("takeoff_failed", armed=v.armed)
                self.set(phase=Phase.GROUND, mission_started=False)
                self.fail_later()
                if v.armed:
                    self.act(Disarm())
                return
        elif phase in (Phase.CRUISE, Phase.HOLD, Phase.DEPART, Phase.NO_ROUTE):
            if not v.armed or v.on_ground:
                # Landed or disarmed away from the goal, not by the companion: the flight ends.
                self.record("landed_before_goal", phase=phase.value, position_enu_m=self.pos)
                self.set(phase=Phase.DONE)
                return
        if phase in (Phase.TAKEOFF, Phase.CRUISE, Phase.DEPART, Phase.NO_ROUTE):
            if s.mission is not None and s.mission_started and self.at_goal():
                self.reached_goal()
                return
        getattr(self, f"tick_{phase.value}")()

    def reached_goal(self) -> None:
        if not self.state.stats.reached_goal:
            self.record("goal_reached", position_enu_m=self.pos)
        self.stat(reached_goal=True)
        land = self.cfg.mission.final_action == "land"
        self.set(phase=Phase.LANDING if land else Phase.DONE, replan=None, candidate=None)

    def tick_settling(self) -> None:
        if self.in_flight():
            self.set(phase=Phase.CRUISE, mission_started=True)  # started in flight: plan now
            self.start_replan("first plan, in flight")
            return
        if self.obs.t_s >= self.ctx.streams_requested_s + self.cfg.loop.settle_s:
            self.set(phase=Phase.GROUND)
            self.tick_ground()

    def tick_ground(self) -> None:
        s, v = self.state, self.obs.vehicle
        if self.in_flight():  # the pilot took off
            self.set(phase=Phase.TAKEOFF if s.mission is not None else Phase.CRUISE,
                     mission_started=v.mode == self.ap.auto_mode)  # fmt: skip
            return
        if self.obs.t_s < s.retry_at_s:
            return
        if s.candidate is not None:
            if self.obs.t_s >= s.candidate.retry_at_s:
                self.upload(s.candidate)
            return
        if s.mission is not None:
            check = self.check(*self.ground_route(s.mission))
            self.set(last_risk=check.risk)
            if check.free:
                if self.ctx.fly and not v.armed and not self.ctx.airspace_pending:
                    self.start_flight()
                return
            self.record("trigger", free=False, bad_leg=check.bad_leg, risk=check.risk,
                        ground=True)  # fmt: skip
        if v.armed and self.ctx.fly:  # armed without a checked route: never wait armed
            self.act(Disarm())
            return
        lead = self.cfg.loop.initial_latency_s * self.obs.rate + self.climb_s()
        self.act(self.plan_action("initial", self.pos.copy(), [self.obs.t_s + lead]))

    def start_flight(self) -> None:
        """Arm in an armable mode, then take off (module docstring)."""
        steps: list[Any] = []
        if self.ap.arm_mode and self.mode != self.ap.arm_mode:
            steps.append(SetMode(self.ap.arm_mode))
        steps.append(Arm())
        if self.ap.guided_takeoff:
            steps.append(Takeoff(self.cfg.planning.alt_rel_m))
        else:
            steps += [SetCurrent(self.state.mission.items[self.ap.first_seq].seq),
                      SetMode(self.ap.auto_mode)]  # fmt: skip
        self.run_steps("start", steps)

    def tick_takeoff(self) -> None:
        s, v = self.state, self.obs.vehicle
        if not s.mission_started:
            if v.pos_enu_m[2] > self.cfg.mission.takeoff_mission_alt_m:
                if self.obs.t_s >= s.retry_at_s:
                    seq = s.mission.items[self.ap.first_seq].seq
                    self.run_steps("mission", [SetCurrent(seq), SetMode(self.ap.auto_mode)])
                    return
        if v.pos_enu_m[2] >= 0.9 * self.cfg.planning.alt_rel_m and s.mission_started:
            self.set(phase=Phase.CRUISE)
            self.monitor()
            return
        self.monitor(first_leg_s=self.climb_s())

    def tick_cruise(self) -> None:
        self.monitor()

    def monitor(self, first_leg_s: float | None = None) -> None:
        s = self.state
        if s.candidate is not None:
            self.retry_candidate()
            return
        if s.mission is None:
            self.start_replan("no mission")
            return
        points, times = self.mission_route(s.mission, first_leg_s)
        check = self.check(points, times)
        self.set(last_risk=check.risk)
        newcomer = self.newcomer_near(points, times)
        if check.free and newcomer is None:
            return
        self.record(
            "trigger",
            free=check.free,
            bad_leg=check.bad_leg,
            risk=check.risk,
            newcomer=newcomer,
            route_enu_m=points,
            mission_seq=self.obs.vehicle.mission_seq,
            mode=self.mode,
            mission_id=s.stats.mission_id,
        )
        if not check.free:
            self.start_replan(f"route risk check failed on leg {check.bad_leg}")
        else:
            self.start_replan(f"new intruder {newcomer} near the route")

    def newcomer_near(self, points: np.ndarray, times: np.ndarray) -> str | None:
        """A track new since the last look whose prediction passes near the route."""
        pic = self.obs.picture
        new = pic.track_ids - self.state.known_tracks
        self.set(known_tracks=pic.track_ids)
        if not new or len(points) < 2:
            return None
        ts = np.linspace(times[0], times[-1], 50)
        xs = np.column_stack(
            [np.interp(ts, times, points[:, 0]), np.interp(ts, times, points[:, 1])]
        )
        for tid in sorted(new):
            means = pic.predicted_means(tid, self.obs.t_s + ts)
            if means is None:
                continue
            if np.min(np.hypot(*(means - xs).T)) < self.cfg.planning.near_route_m:
                return tid
        return None

    def retry_candidate(self) -> None:
        if self.obs.t_s >= self.state.candidate.retry_at_s:
            self.upload(self.state.candidate)

    def tick_hold(self) -> None:
        s = self.state
        if s.candidate is not None:
            self.retry_candidate()
        elif s.replan is None:
            self.start_replan("holding")
        elif self.obs.t_s >= s.retry_at_s:
            if s.replan.held or not self.hold_needed():
                self.set(replan=replace(s.replan, attempts=s.replan.attempts + 1))
                self.plan_replan()
            else:
                self.act(Hold(s.replan.point_enu_m))

    def tick_depart(self) -> None:
        s = self.state
        point = s.mission.path_enu_m[0]
        check = self.check(*self.hold_route(point, s.depart_s, s.mission))
        self.set(last_risk=check.risk, known_tracks=self.obs.picture.track_ids)
        if not check.free:
            self.record("trigger", free=False, bad_leg=check.bad_leg, risk=check.risk,
                        waiting=True, mission_id=s.stats.mission_id)  # fmt: skip
            self.set(phase=Phase.HOLD, depart_s=None)
            self.start_replan(f"route waiting at the replan point failed on leg {check.bad_leg}")
        elif self.obs.t_s >= s.retry_at_s:
            self.depart_if_due()

    def departure_due_s(self) -> float:
        """Vehicle time to resume so that, flying to P (the first waypoint) at cruise speed,
        the vehicle leaves P at the checked departure time."""
        p = self.state.mission.path_enu_m[0]
        return self.state.depart_s - float(np.hypot(*(p - self.pos))) / self.speed

    def depart_if_due(self) -> None:
        if self.obs.t_s >= self.departure_due_s():
            mission = self.state.mission
            # From the speed item before P's waypoint, so the mission's speed is set again.
            seq = mission.resume_seq
            self.run_steps("resume", [SetCurrent(seq), SetMode(self.ap.auto_mode)])

    def tick_no_route(self) -> None:
        s = self.state
        if s.candidate is not None:
            self.retry_candidate()
            return
        if self.obs.t_s < s.retry_at_s:
            return
        if s.replan is None:
            point = s.hold_point if s.hold_point is not None else self.pos.copy()
            held = s.hold_point is not None
            self.set(replan=Replan("no route", self.obs.t_s, self.obs.mono_s, None, point,
                                   self.obs.t_s + self.latency_s(), held=held))  # fmt: skip
        else:
            self.set(replan=replace(s.replan, attempts=s.replan.attempts + 1))
        self.plan_replan()

    def tick_landing(self) -> None:
        if self.obs.vehicle.on_ground:
            self.set(phase=Phase.DONE)

    def tick_done(self) -> None:
        pass

    # ---- replanning -----------------------------------------------------------------------
    def start_replan(self, reason: str) -> None:
        s = self.state
        if s.replan is not None:  # already replanning: another attempt of the same one
            self.set(replan=replace(s.replan, attempts=s.replan.attempts + 1))
            self.plan_replan()
            return
        if s.hold_point is not None:
            point = s.hold_point.copy()
            earliest = self.obs.t_s + float(np.hypot(*(point - self.pos))) / self.speed
        else:
            point, earliest = self.replan_point()
        hold = self.hold_needed() and s.hold_point is None
        rp = Replan(reason, self.obs.t_s, self.obs.mono_s, self.obs.report_mono_s, point,
                    earliest, held=hold or s.hold_point is not None)  # fmt: skip
        self.set(replan=rp, phase=Phase.GROUND if s.phase is Phase.GROUND else Phase.HOLD)
        if hold:
            self.act(Hold(point))
        else:
            self.plan_replan()

    def replan_point(self) -> tuple[np.ndarray, float]:
        """P, and the vehicle time it can leave P at the earliest: far enough ahead that the
        vehicle, sent there, is still cruising when the new mission takes over (the measured
        latency plus the braking distance); its own position when the approach or a hover at
        P fails the check (it stops)."""
        s = self.state
        now = self.obs.t_s
        if s.mission is None or not self.in_flight():
            return self.pos.copy(), now + self.latency_s()
        brake = self.speed**2 / (2.0 * self.cfg.planning.brake_decel_mps2)
        points, _ = self.mission_route(s.mission)
        point, _ = along_route(points, self.speed * self.latency_s() + brake + 5.0)
        earliest = now + float(np.hypot(*(point - self.pos))) / self.speed
        # The contingency: the approach to P and a hover there (loop.hold_check_s) pass.
        hover = self.hold_route(point, earliest + self.cfg.loop.hold_check_s, None)
        if not self.check(*hover).free:
            return self.pos.copy(), now + self.latency_s()
        return point, earliest

    def plan_replan(self) -> None:
        rp = self.state.replan
        t = self.obs.t_s
        arrive = t + float(np.hypot(*(rp.point_enu_m - self.pos))) / self.speed
        first = max(rp.earliest_s, arrive, t + self.cfg.loop.initial_latency_s * self.obs.rate)
        # Departures later than the earliest only where the vehicle waits at P (held).
        waits = self.cfg.loop.wait_options_s if rp.held else []
        epochs = [first] + [first + w for w in waits]
        self.set(replan=replace(rp, attempt_mono_s=self.obs.mono_s))
        self.act(self.plan_action("replan", rp.point_enu_m, epochs))

    def plan_action(self, kind: str, start: np.ndarray, epochs: list[float]) -> Plan:
        pic = self.obs.picture
        self.set(known_tracks=pic.track_ids)  # the plan sees them: none is "new" after it
        options = tuple((e, tuple(pic.at(e))) for e in epochs)
        seed = self.cfg.planning.seed + self.state.stats.plans
        return Plan(kind, np.asarray(start, float)[:2].copy(), options, seed)

    def no_route(self, reason: str) -> None:
        """No checked route: the safe action, reported once; another plan next tick."""
        s = self.state
        self.stat(no_path=s.stats.no_path + 1)
        action = self.cfg.loop.no_path_action
        if not s.no_path_reported:
            self.actions.append(Notify(f"ccrrt: no safe route, {action}"))
        self.set(no_path_reported=True)
        if not self.in_flight():
            self.record("no_path", reason=reason, action="stay on the ground")
            self.set(replan=None)
            self.fail_later()
            return
        self.set(phase=Phase.NO_ROUTE)
        if action == "rtl":
            self.record("no_path", reason=reason, action=action)
            if self.mode != self.ap.rtl_mode:
                self.set(hold_point=None, replan=None)
                self.run_steps("stop", [SetMode(self.ap.rtl_mode)])
            return
        point = rally_point(self, s.hold_point) if action == "rally" else None
        if point is not None:
            safe = True
        else:
            point, safe = hold_point(self, s.hold_point)
            action = "hold"
        self.record("no_path", reason=reason, action=action, hold_point_enu_m=point,
                    hold_checked=safe)  # fmt: skip
        if s.hold_point is None or not np.allclose(point, s.hold_point):
            if self.state.replan is not None:
                self.set(replan=replace(self.state.replan, point_enu_m=point, held=False))
            self.act(Hold(point))


def rally_point(d: _Decision, current: np.ndarray | None) -> np.ndarray | None:
    """The nearest rally point (the airspace's, ENU m) whose straight approach from here at
    cruise speed and a hover of ``loop.hold_check_s`` there pass the check (risk and fence);
    the current hold point first when it is one; None when none passes."""
    pos = d.pos

    def order(p: np.ndarray) -> tuple[bool, float]:
        return current is None or not np.allclose(p, current), float(np.hypot(*(p - pos)))

    for p in sorted((np.array(r, float) for r in d.ctx.airspace.rally_enu_m), key=order):
        if d.hover_check(p).free:
            return p
    return None


def hold_point(d: _Decision, current: np.ndarray | None) -> tuple[np.ndarray, bool]:
    """Where to hold while no route to the goal exists: the current hold point if flying there
    and hovering stays clear of every risk domain for ``loop.hold_check_s``; else here, if
    hovering here does; else the nearest such point, toward the goal first. When none passes,
    the candidate with the smallest risk bound (returned with False)."""
    pos = d.pos
    to_goal = math.atan2(*(d.ctx.goal_enu_m - pos)[::-1])
    candidates = [] if current is None else [current]
    candidates.append(pos.copy())
    turns = sorted(range(16), key=lambda k: abs(((k * math.pi / 8) + math.pi) % (2 * math.pi)
                                                  - math.pi))  # fmt: skip
    for dist in (10.0 * d.speed, 20.0 * d.speed, 40.0 * d.speed):
        for k in turns:
            ang = to_goal + k * math.pi / 8
            candidates.append(pos + dist * np.array([math.cos(ang), math.sin(ang)]))
    best, best_risk = pos.copy(), math.inf
    for c in candidates:
        check = d.hover_check(c)
        if check.free:
            return c, True
        if check.risk < best_risk:
            best, best_risk = c, check.risk
    return best, False
