"""Telemetry: message builders for the vehicle's state and the stream-rate table.

Rates are on the sim clock (as an autopilot's SITL under speed-up). Default streams (``--streams
default``): SYS_STATUS, GLOBAL_POSITION_INT, LOCAL_POSITION_NED and ATTITUDE at 4 Hz, VFR_HUD 2 Hz,
GPS_RAW_INT, SYSTEM_TIME, MISSION_CURRENT, EXTENDED_SYS_STATE at 1 Hz, HOME_POSITION at 0.5 Hz.
This differs from a real ArduCopter, whose rates on a new link are zero until a client asks
(mavlink-facts.md); ``--streams zero`` reproduces that (HEARTBEAT only until SET_MESSAGE_INTERVAL
or REQUEST_DATA_STREAM). Either way ADSB_VEHICLE follows the flavour: ArduPilot sends none until
SET_MESSAGE_INTERVAL for id 246, PX4 forwards it by default.
"""

from __future__ import annotations

import math
import os

os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_tests.sim.flavors import MAV_TYPE_QUADROTOR, Flavor
from sitl_tests.sim.vehicle import Vehicle

SYS_STATUS = 1
SYSTEM_TIME = 2
GPS_RAW_INT = 24
ATTITUDE = 30
LOCAL_POSITION_NED = 32
GLOBAL_POSITION_INT = 33
MISSION_CURRENT = 42
VFR_HUD = 74
AUTOPILOT_VERSION = 148
HOME_POSITION = 242
EXTENDED_SYS_STATE = 245
ADSB_VEHICLE = 246

DEFAULT_RATES_HZ: dict[int, float] = {
    SYS_STATUS: 4.0,
    GLOBAL_POSITION_INT: 4.0,
    LOCAL_POSITION_NED: 4.0,
    ATTITUDE: 4.0,
    VFR_HUD: 2.0,
    GPS_RAW_INT: 1.0,
    SYSTEM_TIME: 1.0,
    MISSION_CURRENT: 1.0,
    EXTENDED_SYS_STATE: 1.0,
    HOME_POSITION: 0.5,
}
STREAMABLE = frozenset(DEFAULT_RATES_HZ)
REQUESTABLE = STREAMABLE | {AUTOPILOT_VERSION}

#: REQUEST_DATA_STREAM groups (MAV_DATA_STREAM) -> messages, after ArduPilot's GCS_Common streams.
DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    1: (GPS_RAW_INT,),  # RAW_SENSORS
    2: (SYS_STATUS, MISSION_CURRENT, GPS_RAW_INT, EXTENDED_SYS_STATE),  # EXTENDED_STATUS
    6: (GLOBAL_POSITION_INT, LOCAL_POSITION_NED),  # POSITION
    10: (ATTITUDE,),  # EXTRA1
    11: (VFR_HUD,),  # EXTRA2
    12: (SYSTEM_TIME, HOME_POSITION),  # EXTRA3
}

# MAV_PROTOCOL_CAPABILITY
CAPABILITIES = (
    1 | 2 | 4 | 8 | 8192
)  # MISSION_FLOAT, PARAM_FLOAT, MISSION_INT, COMMAND_INT, MAVLINK2


class StreamTable:
    """Per-message intervals (sim seconds; None = off) and their next due times."""

    def __init__(self, defaults_on: bool) -> None:
        self.interval_s: dict[int, float | None] = {
            mid: (1.0 / hz if defaults_on else None) for mid, hz in DEFAULT_RATES_HZ.items()
        }
        self.next_s: dict[int, float] = {mid: 0.0 for mid in DEFAULT_RATES_HZ}

    def set_interval(self, msg_id: int, interval_us: float, t_s: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics: -1 off, 0 default rate, >0 interval in microseconds."""
        if msg_id not in STREAMABLE:
            return False
        if interval_us < 0:
            self.interval_s[msg_id] = None
        elif interval_us == 0:
            self.interval_s[msg_id] = 1.0 / DEFAULT_RATES_HZ[msg_id]
        else:
            self.interval_s[msg_id] = interval_us / 1e6
        self.next_s[msg_id] = t_s
        return True

    def set_rate_hz(self, msg_id: int, rate_hz: float, t_s: float) -> None:
        self.interval_s[msg_id] = 1.0 / rate_hz if rate_hz > 0 else None
        self.next_s[msg_id] = t_s

    def due(self, t_s: float) -> list[int]:
        out = []
        for mid, interval in self.interval_s.items():
            if interval is None or t_s < self.next_s[mid]:
                continue
            out.append(mid)
            nxt = self.next_s[mid] + interval
            self.next_s[mid] = nxt if nxt > t_s else t_s + interval
        return out


class Telemetry:
    """Builds the autopilot's messages from the vehicle state."""

    def __init__(self, flavor: Flavor, vehicle: Vehicle, start_unix_s: float) -> None:
        self.flavor = flavor
        self.vehicle = vehicle
        self.start_unix_s = start_unix_s
        self.yaw_rad = 0.0

    @property
    def boot_ms(self) -> int:
        return int(self.vehicle.t_s * 1000)

    def heartbeat(self) -> mavlink2.MAVLink_message:
        v = self.vehicle
        status = 4 if v.armed else 3  # MAV_STATE_ACTIVE / MAV_STATE_STANDBY
        return mavlink2.MAVLink_heartbeat_message(
            MAV_TYPE_QUADROTOR,
            self.flavor.autopilot,
            self.flavor.base_mode(v.mode, v.armed),
            self.flavor.custom_mode(v.mode),
            status,
            3,
        )

    def build(self, msg_id: int) -> mavlink2.MAVLink_message | None:
        """The message ``msg_id`` now, or None if it cannot be sent yet (e.g. no home)."""
        v = self.vehicle
        if msg_id in (GLOBAL_POSITION_INT, VFR_HUD, GPS_RAW_INT):  # only these carry it
            lat, lon, alt = v.enu_to_lla(v.pos)
        if msg_id == SYS_STATUS:
            sensors = 0x1 | 0x2 | 0x4 | 0x8 | 0x20  # gyro, accel, mag, baro, GPS
            health = sensors if v.gps_ok else sensors & ~0x20
            return mavlink2.MAVLink_sys_status_message(
                sensors, sensors, health, 100, 12600, -1, 100, 0, 0, 0, 0, 0, 0
            )
        if msg_id == GLOBAL_POSITION_INT:
            return mavlink2.MAVLink_global_position_int_message(
                self.boot_ms,
                int(round(lat * 1e7)),
                int(round(lon * 1e7)),
                int(round(alt * 1000)),
                int(round((v.pos[2] - v.home[2]) * 1000)),
                int(round(v.vel[1] * 100)),
                int(round(v.vel[0] * 100)),
                int(round(-v.vel[2] * 100)),
                self._heading_cdeg(),
            )
        if msg_id == LOCAL_POSITION_NED:
            return mavlink2.MAVLink_local_position_ned_message(
                self.boot_ms, v.pos[1], v.pos[0], -v.pos[2], v.vel[1], v.vel[0], -v.vel[2]
            )
        if msg_id == ATTITUDE:
            self._heading_cdeg()
            yaw = math.atan2(math.sin(self.yaw_rad), math.cos(self.yaw_rad))
            return mavlink2.MAVLink_attitude_message(self.boot_ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.0)
        if msg_id == VFR_HUD:
            gs = math.hypot(v.vel[0], v.vel[1])
            return mavlink2.MAVLink_vfr_hud_message(
                gs, gs, self._heading_cdeg() // 100 % 360, 50 if v.armed else 0, alt, v.vel[2]
            )
        if msg_id == GPS_RAW_INT:
            fix = 3 if v.gps_ok else 1
            return mavlink2.MAVLink_gps_raw_int_message(
                int(v.t_s * 1e6),
                fix,
                int(round(lat * 1e7)),
                int(round(lon * 1e7)),
                int(round(alt * 1000)),
                80,
                120,
                int(round(math.hypot(v.vel[0], v.vel[1]) * 100)),
                self._heading_cdeg() % 36000,
                12 if v.gps_ok else 0,
            )
        if msg_id == SYSTEM_TIME:
            unix_us = int((self.start_unix_s + v.t_s) * 1e6)
            return mavlink2.MAVLink_system_time_message(unix_us, self.boot_ms)
        if msg_id == MISSION_CURRENT:
            return self.mission_current()
        if msg_id == EXTENDED_SYS_STATE:
            return mavlink2.MAVLink_extended_sys_state_message(0, v.landed_state())
        if msg_id == HOME_POSITION:
            if not v.gps_ok:
                return None
            hlat, hlon, halt = v.home_lla
            return mavlink2.MAVLink_home_position_message(
                int(round(hlat * 1e7)),
                int(round(hlon * 1e7)),
                int(round(halt * 1000)),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                int((self.start_unix_s + v.t_s) * 1e6),
            )
        if msg_id == AUTOPILOT_VERSION:
            return mavlink2.MAVLink_autopilot_version_message(
                CAPABILITIES,
                self.flavor.flight_sw_version(),
                0,
                0,
                0,
                [0] * 8,
                [0] * 8,
                [0] * 8,
                0,
                0,
                0x5349_4D00 + (1 if self.flavor.name == "ardupilot" else 2),
                [0] * 18,
            )
        return None

    def mission_current(self) -> mavlink2.MAVLink_message:
        v = self.vehicle
        n = v.mission_count()
        if self.flavor.home_at_seq0:
            total = n
        else:
            total = n if n > 0 else 65535
        return mavlink2.MAVLink_mission_current_message(
            v.current_seq, total, v.mission_state(), 1 if v.mode == "AUTO" else 2
        )

    def _heading_cdeg(self) -> int:
        v = self.vehicle
        if math.hypot(v.vel[0], v.vel[1]) > 0.3:
            self.yaw_rad = math.atan2(v.vel[0], v.vel[1])  # clockwise from north
        return int(round(math.degrees(self.yaw_rad) % 360.0 * 100)) % 36000

    @staticmethod
    def statustext(severity: int, text: str) -> mavlink2.MAVLink_message:
        return mavlink2.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0)
