"""What the loop's decisions ask for (``Action``) and what became of it (``Result``).

``machine.decide`` returns actions; the runner (``companion.guidance.runner``) carries them
out: an ``IoAction`` becomes planning or MAVLink, and its ``Result`` comes back in the next
observation; a ``Notify`` becomes a STATUSTEXT and a log line, a ``Record`` an event-log entry
(nothing comes back of either). Frames: ENU metres around home; times vehicle seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, TypeAlias

import numpy as np

from companion.guidance.route_planning import RouteCheck, RoutePlan
from companion.mavlink.mission_items import Mission

PlanKind: TypeAlias = Literal["initial", "replan"]
"""A route from the ground, with a take-off ("initial"), or from P in the air ("replan")."""


@dataclass(frozen=True)
class Plan:
    """Plan from ``start`` leaving at one of the epochs (vehicle s; the later ones wait at the
    start), each against the obstacles predicted from it."""

    kind: PlanKind
    start_enu_m: np.ndarray
    options: tuple[tuple[float, tuple], ...]  # (epoch_s, obstacles at that epoch)
    seed: int


@dataclass(frozen=True)
class Upload:
    """Upload ``mission``, verify it by download; ``check`` passed in the same decision, on
    the planner clock whose t = 0 is vehicle time ``epoch_s``."""

    kind: PlanKind
    mission: Mission
    check: RouteCheck
    epoch_s: float


@dataclass(frozen=True)
class Hold:
    """Fly to ``point_enu_m`` and hold there (ArduPilot GUIDED target, PX4 DO_REPOSITION)."""

    point_enu_m: np.ndarray


@dataclass(frozen=True)
class SetMode:
    mode: str  # pymavlink's mode name


@dataclass(frozen=True)
class SetCurrent:
    seq: int  # the mission item to fly to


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
    fields: dict[str, Any] = field(default_factory=dict)


IoAction: TypeAlias = Plan | Upload | Hold | SetMode | SetCurrent | Arm | Disarm | Takeoff
"""An action whose ``Result`` comes back in the next observation."""

Action: TypeAlias = IoAction | Notify | Record
"""Anything ``decide`` asks for."""


@dataclass(frozen=True)
class Result:
    """What became of an I/O action: ``ok``, the error, the route for a plan (``value``), and
    the timebase time it ended (``mono_s``)."""

    action: IoAction
    ok: bool
    error: str | None = None
    value: RoutePlan | None = None
    mono_s: float = 0.0
