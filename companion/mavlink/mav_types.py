"""Which HEARTBEAT types are vehicles: the one list the link and the traffic intake share.

A component that is not a vehicle (a ground station, an onboard computer, a gimbal, an ADS-B
receiver, an Open Drone ID transmitter, ...) is never an autopilot to talk to, nor an intruder
to track. The names are MAVLink's (``MAV_TYPE_*``); the numbers come from pymavlink's enum, so
they cannot drift from the dialect the link speaks. Every other type (multirotors, the generic
multirotor 43 among them, fixed wings, VTOLs, airships, balloons, ground and water vehicles) is
a vehicle.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import ardupilotmega as mavlink

NON_VEHICLE_NAMES = (
    "ANTENNA_TRACKER",
    "GCS",
    "ONBOARD_CONTROLLER",
    "GIMBAL",
    "ADSB",
    "CAMERA",
    "CHARGING_STATION",
    "FLARM",
    "SERVO",
    "ODID",
    "BATTERY",
    "PARACHUTE",
    "LOG",
    "OSD",
    "IMU",
    "GPS",
    "WINCH",
    "ILLUMINATOR",
    "SPACECRAFT_ORBITER",
    "GRIPPER",
)

_BY_NAME = {entry.name: value for value, entry in mavlink.enums["MAV_TYPE"].items()}
NON_VEHICLE_TYPES = frozenset(
    _BY_NAME[f"MAV_TYPE_{name}"] for name in NON_VEHICLE_NAMES if f"MAV_TYPE_{name}" in _BY_NAME
)


def is_vehicle(mav_type: int) -> bool:
    """True for a HEARTBEAT type that is a vehicle (not a peripheral or a station)."""
    return mav_type not in NON_VEHICLE_TYPES
