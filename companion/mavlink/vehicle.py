"""The ownship as the companion sees and commands it: telemetry snapshot, modes, arming, moves.

Telemetry comes from the autopilot's HEARTBEAT (mode, armed), GLOBAL_POSITION_INT (WGS84
degrees, altitude AMSL and relative to home, NED velocity in cm/s), HOME_POSITION,
MISSION_CURRENT, MISSION_ITEM_REACHED and EXTENDED_SYS_STATE. Mode names are pymavlink's
(``mavutil.mode_string_v10``): ArduCopter's AUTO / GUIDED / LOITER / RTL / LAND, PX4's MISSION /
LOITER (Hold) / RTL / LAND / TAKEOFF. Commands wait for their COMMAND_ACK and report the
MAV_RESULT; ``VehicleCommandError`` names the command and result.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from pymavlink import mavutil

from companion.mavlink.link import MavLink, mavlink

log = logging.getLogger(__name__)

# What the companion asks for, per flavor: its mission mode, a mode that holds position and
# accepts reposition targets, and the safe actions.
MODES = {
    "ardupilot": {
        "auto": "AUTO",
        "hold": "GUIDED",
        "rtl": "RTL",
        "land": "LAND",
        "loiter": "LOITER",
    },
    "px4": {"auto": "MISSION", "hold": "LOITER", "rtl": "RTL", "land": "LAND", "loiter": "LOITER"},
}
_ARDUCOPTER_MODES = {name: num for num, name in mavutil.mode_mapping_acm.items()}


class VehicleCommandError(RuntimeError):
    """A command the autopilot refused or did not acknowledge."""


@dataclass(frozen=True)
class VehicleState:
    """Snapshot of the ownship. Positions WGS84 degrees / metres; velocity NED m/s."""

    mode: str = ""
    armed: bool = False
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_amsl_m: float | None = None
    alt_rel_m: float | None = None
    vel_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    home: tuple[float, float, float] | None = None  # lat, lon, alt AMSL
    mission_seq: int = -1
    mission_total: int = 0
    mission_state: int = 0  # MISSION_CURRENT.mission_state (5 = complete)
    landed_state: int = 0  # EXTENDED_SYS_STATE (1 on ground, 2 in air)
    reached: tuple[int, ...] = ()
    position_time_mono: float = -1.0
    mode_time_mono: float = -1.0  # timebase time of the HEARTBEAT that gave ``mode``
    statustext: tuple[str, ...] = field(default=())

    @property
    def has_position(self) -> bool:
        return self.lat_deg is not None

    @property
    def on_ground(self) -> bool:
        if self.landed_state:
            return self.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        return not self.armed or (self.alt_rel_m is not None and self.alt_rel_m < 0.5)


class Vehicle:
    """Telemetry and commands for the link's autopilot."""

    def __init__(self, link: MavLink) -> None:
        self.link = link
        self._lock = threading.Lock()
        self._state = VehicleState()
        self._changed = threading.Condition(self._lock)
        link.subscribe(
            [
                "HEARTBEAT",
                "GLOBAL_POSITION_INT",
                "HOME_POSITION",
                "MISSION_CURRENT",
                "MISSION_ITEM_REACHED",
                "EXTENDED_SYS_STATE",
                "STATUSTEXT",
            ],
            self._on_message,
        )

    @property
    def flavor(self) -> str:
        ap = self.link.autopilot
        return ap.flavor if ap is not None and ap.flavor in MODES else "ardupilot"

    def mode_name(self, action: str) -> str:
        """The flavor's mode for ``action`` (auto / hold / rtl / land / loiter)."""
        return MODES[self.flavor][action]

    @property
    def state(self) -> VehicleState:
        with self._lock:
            return self._state

    def _from_autopilot(self, msg: Any) -> bool:
        ap = self.link.autopilot
        return (
            ap is not None
            and msg.get_srcSystem() == ap.sysid
            and (msg.get_srcComponent() == ap.compid)
        )

    def _on_message(self, msg: Any) -> None:
        if not self._from_autopilot(msg):
            return
        kind = msg.get_type()
        with self._lock:
            s = self._state
            if kind == "HEARTBEAT":
                s = replace(
                    s,
                    mode=mavutil.mode_string_v10(msg),
                    armed=bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
                    mode_time_mono=self.link.timebase.monotonic(),
                )
            elif kind == "GLOBAL_POSITION_INT":
                s = replace(
                    s,
                    lat_deg=msg.lat * 1e-7,
                    lon_deg=msg.lon * 1e-7,
                    alt_amsl_m=msg.alt * 1e-3,
                    alt_rel_m=msg.relative_alt * 1e-3,
                    vel_ned_mps=(msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01),
                    position_time_mono=self.link.timebase.monotonic(),
                )
            elif kind == "HOME_POSITION":
                s = replace(
                    s, home=(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
                )
            elif kind == "MISSION_CURRENT":
                s = replace(
                    s,
                    mission_seq=int(msg.seq),
                    mission_total=int(getattr(msg, "total", 0)),
                    mission_state=int(getattr(msg, "mission_state", 0)),
                )
            elif kind == "MISSION_ITEM_REACHED":
                s = replace(s, reached=(*s.reached[-31:], int(msg.seq)))
            elif kind == "EXTENDED_SYS_STATE":
                s = replace(s, landed_state=int(msg.landed_state))
            elif kind == "STATUSTEXT":
                text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
                s = replace(s, statustext=(*s.statustext[-15:], text.rstrip("\x00")))
                log.info("autopilot: %s", text.rstrip("\x00"))
            self._state = s
            self._changed.notify_all()

    def set_home(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> None:
        """Take home from elsewhere than HOME_POSITION (ArduPilot's mission seq 0)."""
        with self._lock:
            if self._state.home is None:
                self._state = replace(self._state, home=(lat_deg, lon_deg, alt_amsl_m))
                self._changed.notify_all()

    def wait_for(self, predicate, timeout_s: float, what: str) -> VehicleState:
        """Wait until ``predicate(state)`` holds; VehicleCommandError naming ``what`` on timeout."""
        tb = self.link.timebase
        start = tb.monotonic()
        with self._changed:
            while not predicate(self._state):
                self.link.check_interrupt()
                left = start + timeout_s - tb.monotonic()
                if left <= 0:
                    raise VehicleCommandError(f"timed out after {timeout_s:g} s waiting for {what}")
                if self.link.running:
                    tb.wait(self._changed, min(left, 0.1), tb.monotonic() - start)
                else:
                    self._changed.release()
                    try:
                        self.link.poll(min(left, 0.05))
                    finally:
                        self._changed.acquire()
            return self._state

    # ----------------------------------------------------------------- commands

    def command(
        self, command: int, *params: float, timeout_s: float = 1.0, retries: int = 3, name: str = ""
    ) -> int:
        """COMMAND_LONG until its COMMAND_ACK arrives; returns MAV_RESULT, raises on refusal."""

        def send(attempt: int) -> None:
            self.link.command_long(command, *params, confirmation=min(attempt, 255))

        return self._acknowledged(command, send, timeout_s, retries, name)

    def command_int(
        self,
        command: int,
        frame: int,
        params: tuple[float, float, float, float],
        lat_deg: float,
        lon_deg: float,
        z: float,
        timeout_s: float = 1.0,
        retries: int = 3,
        name: str = "",
    ) -> int:
        """COMMAND_INT (position in degE7) until its COMMAND_ACK arrives, as ``command``."""
        ap = self.link.autopilot
        msg = self.link.mav.command_int_encode(
            ap.sysid, ap.compid, frame, command, 0, 0, *params,
            int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), z,
        )  # fmt: skip
        return self._acknowledged(command, lambda _: self.link.send(msg), timeout_s, retries, name)

    def _acknowledged(self, command: int, send, timeout_s: float, retries: int, name: str) -> int:
        label = name or mavlink.enums["MAV_CMD"][command].name
        with self.link.queue(
            {"COMMAND_ACK"}, lambda m: self._from_autopilot(m) and m.command == command
        ) as acks:
            for attempt in range(retries + 1):
                send(attempt)
                ack = acks.get(timeout_s)
                while ack is not None and ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    ack = acks.get(timeout_s)
                if ack is None:
                    continue
                if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                    result = mavlink.enums["MAV_RESULT"][ack.result].name
                    raise VehicleCommandError(f"{label} refused: {result}")
                return int(ack.result)
        raise VehicleCommandError(f"{label}: no COMMAND_ACK after {retries + 1} tries")

    def set_mode(self, mode: str, timeout_s: float = 5.0, wait: bool = True) -> None:
        """Switch to ``mode`` (pymavlink name); with ``wait``, until the heartbeat shows it
        (heartbeats come at 1 Hz, so the time-critical replan path relies on the ACK alone)."""
        # Always send: the heartbeat's mode may be up to a second stale (an earlier command
        # may not show yet), and autopilots accept a change to the mode they are in.
        if self.flavor == "px4":
            base, main, sub = mavutil.px4_map[mode]
            self.command(mavlink.MAV_CMD_DO_SET_MODE, base, main, sub, name=f"mode {mode}")
        else:
            self.command(
                mavlink.MAV_CMD_DO_SET_MODE,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                _ARDUCOPTER_MODES[mode],
                name=f"mode {mode}",
            )
        if wait:
            self.wait_for(lambda s: s.mode == mode, timeout_s, f"mode {mode}")

    def arm(self, timeout_s: float = 5.0) -> None:
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, name="arm")
        self.wait_for(lambda s: s.armed, timeout_s, "armed")

    def reposition(
        self,
        lat_deg: float,
        lon_deg: float,
        alt_rel_m: float,
        speed_mps: float = -1.0,
        timeout_s: float = 1.0,
        retries: int = 3,
    ) -> None:
        """Fly to a point and hold there: MAV_CMD_DO_REPOSITION with "change mode" (ArduCopter
        switches to GUIDED, PX4 to Hold), acknowledged. The altitude goes as metres above sea
        level in MAV_FRAME_GLOBAL_INT: PX4 1.15 reads DO_REPOSITION's altitude as AMSL whatever
        the frame (measured: a relative 30 m flew it into the ground), ArduCopter honours the
        frame. ``speed_mps`` is the ground speed to fly there at (-1: the autopilot's own)."""
        home = self.state.home
        if home is None:
            raise VehicleCommandError("DO_REPOSITION: the vehicle's home is not known yet")
        self.command_int(
            mavlink.MAV_CMD_DO_REPOSITION,
            mavlink.MAV_FRAME_GLOBAL_INT,
            (speed_mps, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0.0, float("nan")),
            lat_deg,
            lon_deg,
            home[2] + alt_rel_m,
            timeout_s=timeout_s,
            retries=retries,
            name="DO_REPOSITION",
        )

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        """Tell the ground station (STATUSTEXT, at most 50 characters)."""
        self.link.send(self.link.mav.statustext_encode(severity, text[:50].encode()))


def ned_to_enu(v: tuple[float, float, float]) -> np.ndarray:
    return np.array([v[1], v[0], -v[2]], dtype=float)
