"""A small parameter table per flavour, served over the MAVLink parameter protocol.

Enough for ground stations (QGroundControl and MAVProxy load the list on connect) and for clients
that read the values the vehicle model uses. Names and units are the autopilots' own: ArduCopter
speeds in cm/s and altitudes in cm; PX4 in m/s and m. Setting a parameter the vehicle model uses
changes the model (cruise speed, acceptance radius, takeoff and RTL altitude); the others are
stored and echoed only.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_tests.sim.vehicle import Vehicle

MAV_PARAM_TYPE_REAL32 = 9

ARDUPILOT_PARAMS = {
    "SYSID_THISMAV": 1.0,
    "WPNAV_SPEED": 1000.0,
    "WPNAV_RADIUS": 200.0,
    "WPNAV_ACCEL": 250.0,
    "WPNAV_SPEED_UP": 250.0,
    "WPNAV_SPEED_DN": 150.0,
    "LAND_SPEED": 50.0,
    "RTL_ALT": 1500.0,
    "ADSB_TYPE": 1.0,
    "AUTO_OPTIONS": 0.0,
    "ADSB_LIST_RADIUS": 2000.0,
    "MIS_TOTAL": 0.0,
}
PX4_PARAMS = {
    "MAV_SYS_ID": 1.0,
    "MPC_XY_CRUISE": 5.0,
    "NAV_ACC_RAD": 2.0,
    "MPC_ACC_HOR": 3.0,
    "MPC_Z_V_AUTO_UP": 3.0,
    "MPC_Z_V_AUTO_DN": 1.5,
    "MPC_LAND_SPEED": 0.7,
    "MIS_TAKEOFF_ALT": 2.5,
    "RTL_RETURN_ALT": 60.0,
    "NAV_TRAFF_AVOID": 1.0,
}


class Params:
    """Parameter table of the flavour; ``handle`` answers the parameter protocol messages."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        base = ARDUPILOT_PARAMS if vehicle.flavor.name == "ardupilot" else PX4_PARAMS
        self.values = dict(base)
        self.names = list(self.values)

    def _value_msg(self, name: str) -> mavlink2.MAVLink_message:
        return mavlink2.MAVLink_param_value_message(
            name.encode(), self.values[name], MAV_PARAM_TYPE_REAL32, len(self.names),
            self.names.index(name),
        )  # fmt: skip

    def _apply(self, name: str, value: float) -> None:
        v = self.vehicle
        if name in ("WPNAV_SPEED", "MPC_XY_CRUISE") and value > 0:
            v.cruise_mps = value / 100.0 if name == "WPNAV_SPEED" else value
            v.guided_speed_mps = v.cruise_mps
        elif name == "AUTO_OPTIONS":
            v.auto_takeoff = bool(int(value) & 2)
        elif name == "WPNAV_RADIUS" and value > 0:
            v.acceptance_radius_m = value / 100.0
        elif name == "NAV_ACC_RAD" and value > 0:
            v.acceptance_radius_m = value
        elif name == "MIS_TAKEOFF_ALT" and value > 0:
            v.takeoff_alt_m = value
        elif name in ("RTL_ALT", "RTL_RETURN_ALT") and value >= 0:
            v.rtl_alt_m = value / 100.0 if name == "RTL_ALT" else value

    def handle(self, msg) -> list[mavlink2.MAVLink_message]:
        """Replies to PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET (empty if unknown)."""
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            return [self._value_msg(n) for n in self.names]
        if kind == "PARAM_REQUEST_READ":
            name = msg.param_id if msg.param_index < 0 else None
            if name is None and 0 <= msg.param_index < len(self.names):
                name = self.names[msg.param_index]
            return [self._value_msg(name)] if name in self.values else []
        if kind == "PARAM_SET" and msg.param_id in self.values:
            self.values[msg.param_id] = float(msg.param_value)
            self._apply(msg.param_id, float(msg.param_value))
            return [self._value_msg(msg.param_id)]
        return []
