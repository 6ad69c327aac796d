"""Mission items, and the planner's ENU path turned into a waypoint mission.

A mission for a planned route (WGS84 degrees, altitude relative to home in metres):
    [home (ArduPilot only, seq 0)], [NAV_TAKEOFF (on the ground)], DO_CHANGE_SPEED (cruise),
    NAV_WAYPOINT for each path vertex after the start (acceptance radius in param2),
    final item: NAV_LAND at the last vertex, NAV_LOITER_UNLIM there, or NAV_RETURN_TO_LAUNCH.
ArduPilot keeps seq 0 for home and flies from seq 1; PX4 has no home slot and flies from seq 0
(shared/notes/mavlink-facts.md). Items are MISSION_ITEM_INT: lat/lon in degE7, navigation items in
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (6), DO_CHANGE_SPEED in MAV_FRAME_MISSION (2).
"""

from __future__ import annotations

import bisect
import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: MAVLink 2 (mission_type field)

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.geodesy import EnuFrame
from planner.timing import timed_path

FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL
FRAME_GLOBAL_INT = mavlink.MAV_FRAME_GLOBAL_INT
FRAME_REL_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
FRAME_REL_ALT_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FRAME_MISSION = mavlink.MAV_FRAME_MISSION
NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
NAV_LAND = mavlink.MAV_CMD_NAV_LAND
NAV_LOITER_UNLIM = mavlink.MAV_CMD_NAV_LOITER_UNLIM
NAV_RTL = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME
NAV_DELAY = mavlink.MAV_CMD_NAV_DELAY
DO_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
NAV_COMMANDS = frozenset(
    {NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL}
)
FINAL_ACTIONS = {"land": NAV_LAND, "loiter": NAV_LOITER_UNLIM, "rtl": NAV_RTL}


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT: x/y are latitude/longitude in degE7, z altitude in metres."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    current: int = 0
    autocontinue: int = 1
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION

    def encode(self, mav: Any, target_system: int, target_component: int) -> Any:
        """The MISSION_ITEM_INT message for this item."""
        return mav.mission_item_int_encode(
            target_system,
            target_component,
            self.seq,
            self.frame,
            self.command,
            self.current,
            self.autocontinue,
            self.param1,
            self.param2,
            self.param3,
            self.param4,
            self.x,
            self.y,
            self.z,
            self.mission_type,
        )

    @classmethod
    def from_message(cls, msg: Any) -> MissionItem:
        """From MISSION_ITEM_INT, or legacy MISSION_ITEM (float degrees)."""
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        x = int(msg.x) if is_int else int(round(msg.x * 1e7))
        y = int(msg.y) if is_int else int(round(msg.y * 1e7))
        return cls(
            int(msg.seq),
            int(msg.frame),
            int(msg.command),
            float(msg.param1),
            float(msg.param2),
            float(msg.param3),
            float(msg.param4),
            x,
            y,
            float(msg.z),
            int(msg.current),
            int(msg.autocontinue),
            int(getattr(msg, "mission_type", 0)),
        )

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS


@dataclass(frozen=True)
class Mission:
    """A mission built from a timed path, with what the risk check saw.

    ``items`` are in upload order; ``waypoint_seq[i]`` is the seq of the NAV_WAYPOINT that flies
    to ``path_enu_m[first_vertex + i]``. ``holds_s[k]`` is the hover at vertex k before the
    vehicle leaves it (NAV_WAYPOINT param 1, whole seconds), ``leg_speeds_mps[k]`` the speed of
    the leg from vertex k to k + 1 (DO_CHANGE_SPEED), both as uploaded: ``timed_path`` is what
    the vehicle will fly.
    """

    items: tuple[MissionItem, ...]
    path_enu_m: np.ndarray
    waypoint_seq: tuple[int, ...]
    first_vertex: int
    speed_mps: float
    alt_rel_m: float
    mission_id: int = 0
    holds_s: np.ndarray | None = None
    leg_speeds_mps: np.ndarray | None = None

    @property
    def first_waypoint_seq(self) -> int:
        return self.waypoint_seq[0]

    @property
    def resume_seq(self) -> int:
        """Where to resume the mission at its first waypoint: the speed item just before it, so
        that resuming sets the mission's speed again (a GUIDED hold flies at the autopilot's own
        speed, and ArduCopter keeps that speed when AUTO resumes at a waypoint)."""
        first = self.waypoint_seq[0]
        before = self.items[first - 1] if first > 0 else None
        return first - 1 if before is not None and before.command == DO_CHANGE_SPEED else first

    def target_vertex(self, seq: int) -> int:
        """Index of the path vertex the vehicle is flying to while item ``seq`` is current (a
        speed item between waypoints counts toward the next waypoint)."""
        if seq <= self.waypoint_seq[0]:
            return self.first_vertex
        if seq > self.waypoint_seq[-1]:
            return len(self.path_enu_m) - 1
        return self.first_vertex + bisect.bisect_left(self.waypoint_seq, seq)

    def hold_at(self, k: int) -> float:
        return 0.0 if self.holds_s is None else float(self.holds_s[k])

    def speed_into(self, k: int) -> float:
        """Speed (m/s) of the leg that ends at vertex k (the mission's speed for vertex 0)."""
        if k == 0 or self.leg_speeds_mps is None:
            return self.speed_mps
        return float(self.leg_speeds_mps[k - 1])

    def timed_path(self, k: int = 0, t0_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(points, times) of the mission from vertex k (there at ``t0_s``, its hold to come)."""
        n = len(self.path_enu_m)
        holds = np.zeros(n) if self.holds_s is None else self.holds_s
        speeds = self.leg_speeds_mps
        if speeds is None:
            speeds = np.full(n - 1, self.speed_mps)
        return timed_path(self.path_enu_m[k:], holds[k:], speeds[k:], t0_s)


def mission_timing(
    holds_s: np.ndarray, leg_speeds_mps: np.ndarray, cruise_mps: float
) -> tuple[np.ndarray, np.ndarray]:
    """Holds and leg speeds as a mission carries them: holds in whole seconds, rounded up
    (ArduPilot stores NAV_WAYPOINT's hold as an integer), speeds to 0.1 m/s and never above
    cruise (within 2 % of it: cruise). The risk check is made on these, not on the plan's."""
    holds = np.ceil(np.asarray(holds_s, float) - 1e-6).clip(min=0.0)
    speeds = np.minimum(np.round(np.asarray(leg_speeds_mps, float), 1), cruise_mps)
    speeds[speeds >= 0.98 * cruise_mps] = cruise_mps
    return holds, np.maximum(speeds, 0.1)


def build_mission(
    path_enu_m: np.ndarray,
    frame: EnuFrame,
    home_lla: tuple[float, float, float],
    alt_rel_m: float,
    speed_mps: float,
    acceptance_m: float,
    final_action: str,
    flavor: str,
    takeoff: bool,
    mission_id: int = 0,
    holds_s: np.ndarray | None = None,
    leg_speeds_mps: np.ndarray | None = None,
) -> Mission:
    """Mission items for a planned horizontal path (ENU metres in ``frame``, flown at alt_rel_m):
    vertices, the hold at each (s) and each leg's speed (m/s; default: all at ``speed_mps``,
    no holds), rounded by ``mission_timing``.

    With ``takeoff`` the path's first vertex is where the vehicle takes off (NAV_TAKEOFF there;
    a hold there is a hover over it after the climb); otherwise the vehicle is in the air and
    the first vertex is a waypoint too, so that every leg it flies is a leg of the checked path.

    Speeds: a DO_CHANGE_SPEED before the first waypoint, and one before each waypoint whose
    leg in has a speed other than the leg before. Both autopilots run the DO items between two
    waypoints when the first is reached and the second starts (ArduPilot:
    AP_Mission::advance_current_nav_cmd starts the DO items it passes on its way to the next
    NAV item; PX4 runs the items in order), so it sets the speed of the leg into the second."""
    if final_action not in FINAL_ACTIONS:
        raise ValueError(
            f"final action must be one of {sorted(FINAL_ACTIONS)}, got {final_action!r}"
        )
    path = np.asarray(path_enu_m, dtype=float)
    if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2 or not np.all(np.isfinite(path)):
        raise ValueError(f"path must be (N >= 2, 2) finite ENU metres, got shape {path.shape}")
    n = len(path)
    holds = np.zeros(n) if holds_s is None else np.asarray(holds_s, float)
    speeds = np.full(n - 1, float(speed_mps)) if leg_speeds_mps is None else leg_speeds_mps
    if holds.shape != (n,) or np.shape(speeds) != (n - 1,):
        raise ValueError(f"need {n} holds and {n - 1} leg speeds for {n} vertices")
    holds, speeds = mission_timing(holds, speeds, float(speed_mps))
    items: list[MissionItem] = []

    def add(**kw: Any) -> int:
        items.append(MissionItem(seq=len(items), **kw))
        return len(items) - 1

    def add_speed(v: float) -> None:
        # DO_CHANGE_SPEED: param1 speed type (1 = ground speed), param2 m/s, param3 -1 = no
        # throttle change. Frame MAV_FRAME_MISSION: PX4 refuses DO commands in a global frame.
        add(frame=FRAME_MISSION, command=DO_CHANGE_SPEED, param1=1.0, param2=float(v), param3=-1.0)

    if flavor == "ardupilot":
        lat, lon, alt = home_lla
        add(frame=FRAME_GLOBAL_INT, command=NAV_WAYPOINT, x=_e7(lat), y=_e7(lon), z=float(alt))
    lla = frame.to_lla(np.column_stack([path, np.zeros(n)]))
    first_vertex = 1 if takeoff and holds[0] <= 0.0 else 0
    if takeoff:
        add(
            frame=FRAME_REL_ALT_INT,
            command=NAV_TAKEOFF,
            x=_e7(lla[0, 0]),
            y=_e7(lla[0, 1]),
            z=float(alt_rel_m),
        )
    into = [float(speed_mps)] + [float(v) for v in speeds]  # speed of the leg into vertex k
    current = into[first_vertex]
    add_speed(current)
    waypoints = []
    for k in range(first_vertex, n):
        if k > first_vertex and into[k] != current:
            add_speed(into[k])
        waypoints.append(
            add(
                frame=FRAME_REL_ALT_INT,
                command=NAV_WAYPOINT,
                param1=float(holds[k]),
                param2=float(acceptance_m),
                x=_e7(lla[k, 0]),
                y=_e7(lla[k, 1]),
                z=float(alt_rel_m),
            )
        )
        current = into[k]
    end = lla[-1]
    if final_action == "rtl":
        # No position: MAV_FRAME_MISSION. ArduCopter gives any frame back as 0 for it, so a
        # relative frame sent here failed verification on the real one (measured).
        add(frame=FRAME_MISSION, command=NAV_RTL)
    else:
        add(
            frame=FRAME_REL_ALT_INT,
            command=FINAL_ACTIONS[final_action],
            x=_e7(end[0]),
            y=_e7(end[1]),
            z=0.0 if final_action == "land" else float(alt_rel_m),
        )
    first = 1 if flavor == "ardupilot" else 0
    items[first] = replace(items[first], current=1)
    return Mission(
        tuple(items),
        path.copy(),
        tuple(waypoints),
        first_vertex,
        float(speed_mps),
        float(alt_rel_m),
        mission_id,
        holds,
        speeds,
    )


def _e7(deg: float) -> int:
    return int(round(float(deg) * 1e7))
