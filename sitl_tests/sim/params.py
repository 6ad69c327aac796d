"""A small parameter table per flavour, served over the MAVLink parameter protocol.

Enough for ground stations (QGroundControl and MAVProxy load the list on connect) and for clients
that read the values the vehicle model uses. Names and units are the autopilots' own: ArduCopter
speeds in cm/s and altitudes in cm; PX4 in m/s and m. Setting a parameter the vehicle model uses
changes the model (cruise speed, acceptance radius, takeoff and RTL altitude); the others are
stored and echoed only. Each parameter has the autopilot's own type, and integer values travel
as each autopilot sends them (``wire_value``). The fence parameters tell how the sim's fence
(``--fence``) is set: enabled, polygons only, no altitude limit.
"""

from __future__ import annotations

import os
import struct

os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_tests.sim.vehicle import Vehicle

REAL32, INT8, INT16, INT32 = 9, 2, 4, 6  # MAV_PARAM_TYPE

# name: (default, MAV_PARAM_TYPE), the autopilots' own types.
ARDUPILOT_PARAMS = {
    "SYSID_THISMAV": (1.0, INT16),
    "WPNAV_SPEED": (1000.0, REAL32),
    "WPNAV_RADIUS": (200.0, REAL32),
    "WPNAV_ACCEL": (250.0, REAL32),
    "WPNAV_SPEED_UP": (250.0, REAL32),
    "WPNAV_SPEED_DN": (150.0, REAL32),
    "LAND_SPEED": (50.0, INT16),
    "RTL_ALT": (1500.0, INT32),
    "ADSB_TYPE": (1.0, INT8),
    "AUTO_OPTIONS": (0.0, INT32),
    "ADSB_LIST_RADIUS": (2000.0, INT32),  # traffic beyond (m) is not forwarded, as ArduPilot
    "MIS_TOTAL": (0.0, INT16),
    "FENCE_ENABLE": (0.0, INT8),  # 1 when started with --fence
    "FENCE_AUTOENABLE": (0.0, INT8),
    "FENCE_TYPE": (7.0, INT8),  # bits: 1 max altitude, 2 circle round home, 4 polygons
    "FENCE_ACTION": (1.0, INT8),
    "FENCE_ALT_MAX": (100.0, REAL32),
    "FENCE_RADIUS": (150.0, REAL32),  # measured on ArduCopter 4.7 SITL
    "FENCE_MARGIN": (2.0, REAL32),
}
PX4_PARAMS = {
    "MAV_SYS_ID": (1.0, INT32),
    "MPC_XY_CRUISE": (5.0, REAL32),
    "NAV_ACC_RAD": (2.0, REAL32),
    "MPC_ACC_HOR": (3.0, REAL32),
    "MPC_Z_V_AUTO_UP": (3.0, REAL32),
    "MPC_Z_V_AUTO_DN": (1.5, REAL32),
    "MPC_LAND_SPEED": (0.7, REAL32),
    "MIS_TAKEOFF_ALT": (2.5, REAL32),
    "RTL_RETURN_ALT": (60.0, REAL32),
    "NAV_TRAFF_AVOID": (1.0, INT32),
    "GF_ACTION": (2.0, INT32),
    "GF_MAX_VER_DIST": (0.0, REAL32),  # 0: no limit
    "GF_MAX_HOR_DIST": (0.0, REAL32),
}


def wire_value(value: float, param_type: int, bytewise: bool) -> float:
    """The float field of PARAM_VALUE for ``value``: integers C-cast (ArduPilot) or their bytes
    (PX4: MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, as measured on its SITL)."""
    if param_type == REAL32 or not bytewise:
        return float(value)
    return struct.unpack("<f", struct.pack("<i", int(round(value))))[0]


def from_wire(field: float, param_type: int, bytewise: bool) -> float:
    if param_type == REAL32 or not bytewise:
        return float(field)
    return float(struct.unpack("<i", struct.pack("<f", field))[0])


class Params:
    """Parameter table of the flavour; ``handle`` answers the parameter protocol messages."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        base = ARDUPILOT_PARAMS if vehicle.flavor.name == "ardupilot" else PX4_PARAMS
        self.values = {name: value for name, (value, _) in base.items()}
        self.types = {name: kind for name, (_, kind) in base.items()}
        self.names = list(self.values)
        self.bytewise = vehicle.flavor.name == "px4"

    def _value_msg(self, name: str) -> mavlink2.MAVLink_message:
        return mavlink2.MAVLink_param_value_message(
            name.encode(), wire_value(self.values[name], self.types[name], self.bytewise),
            self.types[name], len(self.names), self.names.index(name),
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
            name = msg.param_id
            self.set(name, from_wire(msg.param_value, self.types[name], self.bytewise))
            return [self._value_msg(name)]
        return []

    def set(self, name: str, value: float) -> None:
        """Set a parameter of the table (and the vehicle model's value it stands for)."""
        self.values[name] = value
        self._apply(name, value)
