"""The command protocol (COMMAND_LONG / COMMAND_INT -> COMMAND_ACK), SET_MODE and GUIDED targets.

Each handler returns a MAV_RESULT; ``Commands.handle`` sends the COMMAND_ACK (and, for message
requests, the message after the ACK, as ArduPilot does).
"""

from __future__ import annotations

import math
import os

os.environ["MAVLINK20"] = "1"

import logging
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_tests.sim import mission_items as mi
from sitl_tests.sim.flavors import Flavor, px4_custom_mode
from sitl_tests.sim.link import ClientKey
from sitl_tests.sim.mission_server import MissionServer
from sitl_tests.sim.telemetry import DATA_STREAM_GROUPS, REQUESTABLE, StreamTable, Telemetry
from sitl_tests.sim.vehicle import ACCEPTED, DENIED, FAILED, UNSUPPORTED, Vehicle

log = logging.getLogger("sitl.commands")

MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_REPOSITION = 192
MAV_CMD_DO_SET_MISSION_CURRENT = 224
MAV_CMD_MISSION_START = 300
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_GET_HOME_POSITION = 410
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
ADSB_VEHICLE_ID = 246
FORCE_MAGIC = 21196

Send = Callable[[mavlink2.MAVLink_message, ClientKey | None], None]


class Commands:
    """Dispatches commands to the vehicle, the mission server and the stream table."""

    def __init__(
        self,
        flavor: Flavor,
        vehicle: Vehicle,
        server: MissionServer,
        streams: StreamTable,
        telemetry: Telemetry,
        send: Send,
    ) -> None:
        self.flavor = flavor
        self.vehicle = vehicle
        self.server = server
        self.streams = streams
        self.telemetry = telemetry
        self.send = send
        self.adsb_enabled = not flavor.adsb_needs_request

    def _mode_result(self, mode: str | None) -> int:
        if mode is None:
            return UNSUPPORTED
        result = self.vehicle.set_mode(mode)
        return self.flavor.arming_refused_result if result == FAILED else result

    def _custom_to_mode(self, base_mode: float, p2: float, p3: float) -> str | None:
        if not int(base_mode) & 1:  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            return None
        if self.flavor.name == "px4":
            custom = px4_custom_mode(int(p2), int(p3))
        else:
            custom = int(p2)
        return self.flavor.mode_from_custom(custom)

    def handle_set_mode(self, key: ClientKey, msg) -> None:
        """SET_MODE message: custom_mode as in HEARTBEAT; ArduPilot ACKs it as command 11."""
        mode = self.flavor.mode_from_custom(msg.custom_mode) if msg.base_mode & 1 else None
        result = self._mode_result(mode)
        self._ack(key, msg, 11, result)

    def handle_position_target(self, msg) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT: a GUIDED position target (velocity bits ignored)."""
        alt_amsl = msg.alt
        if msg.coordinate_frame in mi.RELATIVE_FRAMES:
            alt_amsl += self.vehicle.home_lla[2]
        target = self.vehicle.lla_to_enu(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt_amsl)
        self.vehicle.goto(target)

    def _ack(self, key: ClientKey, msg, command: int, result: int) -> None:
        ack = mavlink2.MAVLink_command_ack_message(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self.send(ack, key)
        log.info("COMMAND_ACK %d result %d", command, result)

    def handle(self, key: ClientKey, msg) -> None:
        """COMMAND_LONG or COMMAND_INT addressed to us."""
        if getattr(msg, "target_component", 0) not in (0, 1):
            return
        is_int = msg.get_type() == "COMMAND_INT"
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if is_int:
            p += [msg.x * 1e-7, msg.y * 1e-7, msg.z]
            frame = msg.frame
        else:
            p += [msg.param5, msg.param6, msg.param7]
            frame = mi.FRAME_GLOBAL if self.flavor.name == "px4" else mi.FRAME_GLOBAL_RELATIVE_ALT
        after: mavlink2.MAVLink_message | None = None
        cmd = msg.command
        log.debug("%s %d params %s frame %d", msg.get_type(), cmd, p, frame)
        v = self.vehicle
        if cmd == MAV_CMD_COMPONENT_ARM_DISARM:
            force = abs(p[1] - FORCE_MAGIC) < 0.5
            result = v.arm(force) if p[0] > 0.5 else v.disarm(force)
        elif cmd == MAV_CMD_DO_SET_MODE:
            result = self._mode_result(self._custom_to_mode(p[0], p[1], p[2]))
        elif cmd == MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            if math.isnan(alt):
                alt_rel = None
            elif frame in mi.RELATIVE_FRAMES or self.flavor.name == "ardupilot":
                alt_rel = alt
            else:
                alt_rel = alt - v.home_lla[2]
            result = v.takeoff(alt_rel)
        elif cmd == MAV_CMD_NAV_LAND:
            result = self._mode_result("LAND")
        elif cmd == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = self._mode_result("RTL")
        elif cmd == MAV_CMD_MISSION_START:
            if p[0] > 0 and not self.server.set_current_command(int(p[0]), reset=True):
                result = DENIED
            else:
                result = self._mode_result("AUTO")
        elif cmd == MAV_CMD_DO_CHANGE_SPEED:
            result = v.set_speed(p[1])
        elif cmd == MAV_CMD_DO_SET_MISSION_CURRENT:
            if not self.flavor.set_current_command:
                result = UNSUPPORTED  # PX4 1.15 (measured): MISSION_SET_CURRENT only
            else:
                ok = self.server.set_current_command(int(p[0]), reset=p[1] > 0.5)
                result = ACCEPTED if ok else DENIED
        elif cmd == MAV_CMD_DO_REPOSITION:
            result = self._reposition(p, frame)
        elif cmd == MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(int(p[0]), p[1])
        elif cmd == MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0])
            after = self.telemetry.build(mid) if mid in REQUESTABLE else None
            result = ACCEPTED if after is not None else FAILED
        elif cmd == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            after = self.telemetry.build(148)
            result = ACCEPTED
        elif cmd == MAV_CMD_GET_HOME_POSITION:
            after = self.telemetry.build(242)
            result = ACCEPTED if after is not None else FAILED
        else:
            result = UNSUPPORTED
        self._ack(key, msg, cmd, result)
        if after is not None:
            self.send(after, key)

    def _reposition(self, p: list[float], frame: int) -> int:
        """MAV_CMD_DO_REPOSITION as the real autopilots answer it (measured): ArduCopter
        switches to GUIDED when asked to (param2 bit 0) and refuses it in AUTO otherwise,
        honouring the frame's altitude; PX4 flies there in Hold at param1 m/s (its cruise speed
        for -1), reading the altitude as AMSL whatever the frame."""
        v = self.vehicle
        if any(math.isnan(x) for x in p[4:6]):
            return DENIED
        change_mode = int(p[1]) & 1
        alt = p[6]
        if math.isnan(alt):
            alt_amsl = v.origin_lla[2] + v.pos[2]
        elif frame in mi.RELATIVE_FRAMES and self.flavor.name != "px4":
            alt_amsl = v.home_lla[2] + alt
        else:
            alt_amsl = alt
        if self.flavor.name == "ardupilot" and v.mode != "GUIDED":
            if not change_mode:
                return DENIED
            if v.set_mode("GUIDED") != ACCEPTED:
                return FAILED
        speed = p[0] if p[0] > 0 else None
        return v.goto(v.lla_to_enu(p[4], p[5], alt_amsl), speed)

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id == ADSB_VEHICLE_ID:
            self.adsb_enabled = interval_us >= 0
            return ACCEPTED
        if self.streams.set_interval(msg_id, interval_us, self.vehicle.t_s):
            return ACCEPTED
        return FAILED

    def handle_request_data_stream(self, msg) -> None:
        """REQUEST_DATA_STREAM: set every message of the group to req_message_rate Hz."""
        groups = DATA_STREAM_GROUPS if msg.req_stream_id == 0 else {}
        if msg.req_stream_id in DATA_STREAM_GROUPS:
            groups = {msg.req_stream_id: DATA_STREAM_GROUPS[msg.req_stream_id]}
        rate = msg.req_message_rate if msg.start_stop else 0
        for ids in groups.values():
            for mid in ids:
                self.streams.set_rate_hz(mid, rate, self.vehicle.t_s)
