"""The values the loop's decisions take and keep: the phases, the run's fixed context, an
observation of the world, and the loop's state (``machine.decide(state, obs, ctx)``).

All frozen: a decision makes a new state, it never changes one. Frames: ENU metres around
home (U above home); times vehicle seconds (``Observation.t_s``) unless named for the timebase
(``mono_s``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from companion.airspace import Airspace
from companion.config import CompanionConfig
from companion.geodesy import EnuFrame
from companion.guidance.actions import IoAction, PlanKind, Result
from companion.mavlink.mission_items import Mission
from companion.traffic.picture import TrafficPicture


class Phase(Enum):
    """Where the loop is (``machine``'s module docstring says what each phase does)."""

    SETTLING = "settling"
    GROUND = "ground"
    TAKEOFF = "takeoff"
    CRUISE = "cruise"
    HOLD = "hold"
    DEPART = "depart"
    NO_ROUTE = "no_route"
    LANDING = "landing"
    DONE = "done"


class StepName(Enum):
    """What a command sequence (``Steps``) is for."""

    START = "start"  # arm and take off
    MISSION = "mission"  # enter the mission mode after a guided take-off
    RESUME = "resume"  # leave P: the new mission from its first waypoint
    STOP = "stop"  # the autopilot's other ways of stopping, or RTL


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

    kind: PlanKind
    mission: Mission
    depart_s: float  # vehicle time it leaves its first point
    attempts: int = 0
    retry_at_s: float = -math.inf


@dataclass(frozen=True)
class Steps:
    """A sequence of commands under way: ``name`` says what it is for; ``todo`` is what is
    left after the command awaited."""

    name: StepName
    todo: tuple[IoAction, ...]
    done: tuple[IoAction, ...] = ()


@dataclass(frozen=True)
class LoopState:
    """The loop's state between two decisions. ``phase`` changes only through
    ``DecisionBase.enter``, which records the change and why ("phase" events)."""

    phase: Phase
    mission: Mission | None = None  # verified on the vehicle
    depart_s: float | None = None  # DEPART: when the vehicle leaves P
    pending: IoAction | None = None  # the I/O action whose result is awaited
    steps: Steps | None = None
    replan: Replan | None = None
    candidate: Candidate | None = None
    hold_point: np.ndarray | None = None  # where the vehicle holds (accepted), if anywhere
    escaping: bool = False  # the hold point is an escape: no hold passed the check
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
    """Before the first decision: on the ground, settling."""
    return LoopState(Phase.SETTLING)
