"""Stored mission items and the MAVLink commands and frames the simulated autopilots accept.

Positions of stored items are kept as the protocol carries them: ``x``/``y`` as degE7 integers,
``z`` in metres in the item's frame. A MISSION_ITEM (float) upload is converted to degE7 on
arrival, as both autopilots store integers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

# MAV_CMD values (common.xml)
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TURNS = 18
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_LOITER_TO_ALT = 31
NAV_SPLINE_WAYPOINT = 82
NAV_DELAY = 93
CONDITION_DELAY = 112
CONDITION_CHANGE_ALT = 113
CONDITION_DISTANCE = 114
CONDITION_YAW = 115
DO_JUMP = 177
DO_CHANGE_SPEED = 178
DO_SET_HOME = 179
DO_SET_RELAY = 181
DO_SET_SERVO = 183
DO_LAND_START = 189
DO_SET_ROI_LOCATION = 195
DO_SET_ROI_NONE = 197
DO_SET_ROI = 201
DO_DIGICAM_CONTROL = 203
DO_MOUNT_CONTROL = 205
DO_SET_CAM_TRIGG_DIST = 206

#: Commands accepted in a mission (both flavours store them). The vehicle flies NAV_WAYPOINT,
#: NAV_TAKEOFF, NAV_LAND, NAV_LOITER_TIME, NAV_LOITER_UNLIM (holds for ever), NAV_RETURN_TO_LAUNCH,
#: and DO_CHANGE_SPEED / DO_JUMP; LOITER_TURNS, LOITER_TO_ALT and SPLINE_WAYPOINT are flown as a
#: plain fly-to; NAV_DELAY and the CONDITION_/other DO_ items are passed over at once.
MISSION_COMMANDS = frozenset(
    {
        NAV_WAYPOINT,
        NAV_LOITER_UNLIM,
        NAV_LOITER_TURNS,
        NAV_LOITER_TIME,
        NAV_RETURN_TO_LAUNCH,
        NAV_LAND,
        NAV_TAKEOFF,
        NAV_LOITER_TO_ALT,
        NAV_SPLINE_WAYPOINT,
        NAV_DELAY,
        CONDITION_DELAY,
        CONDITION_CHANGE_ALT,
        CONDITION_DISTANCE,
        CONDITION_YAW,
        DO_JUMP,
        DO_CHANGE_SPEED,
        DO_SET_HOME,
        DO_SET_RELAY,
        DO_SET_SERVO,
        DO_LAND_START,
        DO_SET_ROI_LOCATION,
        DO_SET_ROI_NONE,
        DO_SET_ROI,
        DO_DIGICAM_CONTROL,
        DO_MOUNT_CONTROL,
        DO_SET_CAM_TRIGG_DIST,
    }
)

#: Commands that carry a position in x/y/z (checked for valid coordinates).
POSITION_COMMANDS = frozenset(
    {
        NAV_WAYPOINT,
        NAV_LOITER_UNLIM,
        NAV_LOITER_TURNS,
        NAV_LOITER_TIME,
        NAV_LAND,
        NAV_TAKEOFF,
        NAV_LOITER_TO_ALT,
        NAV_SPLINE_WAYPOINT,
        DO_SET_ROI_LOCATION,
    }
)

#: NAV commands: MISSION_ITEM_REACHED is sent for these.
NAV_COMMANDS = frozenset(c for c in MISSION_COMMANDS if c < 100)

# MAV_FRAME values
FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FRAME_GLOBAL_TERRAIN_ALT = 10
FRAME_GLOBAL_TERRAIN_ALT_INT = 11

RELATIVE_FRAMES = frozenset(
    {
        FRAME_GLOBAL_RELATIVE_ALT,
        FRAME_GLOBAL_RELATIVE_ALT_INT,
        FRAME_GLOBAL_TERRAIN_ALT,  # terrain is flat at home altitude in the sim
        FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)


@dataclass(frozen=True)
class MissionItem:
    """One stored mission item (MISSION_ITEM_INT fields; x, y in degE7, z in metres)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0

    def with_seq(self, seq: int) -> MissionItem:
        return replace(self, seq=seq)

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7


def item_from_message(msg) -> MissionItem:
    """MissionItem from a MISSION_ITEM_INT or MISSION_ITEM (float degrees) message."""
    if msg.get_type() == "MISSION_ITEM":
        x, y = round(msg.x * 1e7), round(msg.y * 1e7)
    else:
        x, y = int(msg.x), int(msg.y)
    return MissionItem(
        seq=msg.seq,
        frame=msg.frame,
        command=msg.command,
        current=msg.current,
        autocontinue=msg.autocontinue,
        param1=msg.param1,
        param2=msg.param2,
        param3=msg.param3,
        param4=msg.param4,
        x=x,
        y=y,
        z=msg.z,
        mission_type=getattr(msg, "mission_type", 0),
    )
