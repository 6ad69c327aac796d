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

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: MAVLink 2 (mission_type field)

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.geodesy import EnuFrame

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
    """A mission built from a path, with the path the risk check saw.

    ``items`` are in upload order; ``waypoint_seq[i]`` is the seq of the NAV_WAYPOINT that flies
    to ``path_enu_m[first_vertex + i]``.
    """

    items: tuple[MissionItem, ...]
    path_enu_m: np.ndarray
    waypoint_seq: tuple[int, ...]
    first_vertex: int
    speed_mps: float
    alt_rel_m: float
    mission_id: int = 0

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
        """Index of the path vertex the vehicle is flying to while item ``seq`` is current."""
        if seq < self.waypoint_seq[0]:
            return self.first_vertex
        if seq > self.waypoint_seq[-1]:
            return len(self.path_enu_m) - 1
        return self.first_vertex + self.waypoint_seq.index(seq)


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
) -> Mission:
    """Mission items for a planned horizontal path (ENU metres in ``frame``, flown at alt_rel_m).

    With ``takeoff`` the path's first vertex is where the vehicle takes off (NAV_TAKEOFF there);
    otherwise the vehicle is in the air and the first vertex is a waypoint too, so that every leg
    it flies is a leg of the checked path."""
    if final_action not in FINAL_ACTIONS:
        raise ValueError(
            f"final action must be one of {sorted(FINAL_ACTIONS)}, got {final_action!r}"
        )
    path = np.asarray(path_enu_m, dtype=float)
    if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2 or not np.all(np.isfinite(path)):
        raise ValueError(f"path must be (N >= 2, 2) finite ENU metres, got shape {path.shape}")
    items: list[MissionItem] = []

    def add(**kw: Any) -> int:
        items.append(MissionItem(seq=len(items), **kw))
        return len(items) - 1

    if flavor == "ardupilot":
        lat, lon, alt = home_lla
        add(frame=FRAME_GLOBAL_INT, command=NAV_WAYPOINT, x=_e7(lat), y=_e7(lon), z=float(alt))
    lla = frame.to_lla(np.column_stack([path, np.zeros(len(path))]))
    first_vertex = 1 if takeoff else 0
    if takeoff:
        add(
            frame=FRAME_REL_ALT_INT,
            command=NAV_TAKEOFF,
            x=_e7(lla[0, 0]),
            y=_e7(lla[0, 1]),
            z=float(alt_rel_m),
        )
    # DO_CHANGE_SPEED: param1 speed type (1 = ground speed), param2 m/s, param3 -1 = no throttle.
    # Frame MAV_FRAME_MISSION: PX4 refuses DO commands in a global frame (ArduPilot takes both).
    add(
        frame=FRAME_MISSION,
        command=DO_CHANGE_SPEED,
        param1=1.0,
        param2=float(speed_mps),
        param3=-1.0,
    )
    waypoints = tuple(
        add(
            frame=FRAME_REL_ALT_INT,
            command=NAV_WAYPOINT,
            param2=float(acceptance_m),
            x=_e7(p[0]),
            y=_e7(p[1]),
            z=float(alt_rel_m),
        )
        for p in lla[first_vertex:]
    )
    end = lla[-1]
    if final_action == "rtl":
        add(frame=FRAME_REL_ALT_INT, command=NAV_RTL)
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
        waypoints,
        first_vertex,
        float(speed_mps),
        float(alt_rel_m),
        mission_id,
    )


def _e7(deg: float) -> int:
    return int(round(float(deg) * 1e7))
