"""Traffic intake: MAVLink traffic messages -> validated, time-stamped ENU measurements.

Sources (MAVLink common message set):

* ADSB_VEHICLE (id 246): lat/lon degE7, altitude mm, heading cdeg (course over ground),
  hor_velocity / ver_velocity cm/s (up positive), tslc s. Fields are used only when their
  ADSB_FLAGS bit says valid (VALID_COORDS, VALID_ALTITUDE, VALID_HEADING + VALID_VELOCITY,
  VERTICAL_VELOCITY_VALID); SIMULATED reports are accepted unless configured otherwise. It has no
  accuracy fields, so its noise comes from ``IntakeConfig.adsb_noise`` per emitter type, the
  position sigma growing with tslc, the altitude sigma growing for pressure (QNH) altitude.
  A fresh report (tslc <= tslc_fresh_s) is stamped with its receive time on the vehicle clock, an
  older one that many seconds earlier; a stale repeat of the last report is a duplicate.
* UTM_GLOBAL_POSITION (id 340): h_acc, v_acc (mm) and vel_acc (cm/s) are its 1-sigma noise;
  fields used per UTM_DATA_AVAIL_FLAGS; its Unix ``time`` stamps it when TIME_VALID.
* Other MAVLink vehicles: GLOBAL_POSITION_INT from a system id whose vehicle HEARTBEAT was seen;
  stamped with its own time_boot_ms mapped onto the vehicle clock (least-delay offset).

The ownship's own messages (its system id) are never traffic; ADS-B reports of the ownship's ICAO
address, or that coincide with the ownship in position, altitude and velocity, are its echo,
unless their address was heard clearly away from the ownship before (beyond twice each echo
bound): an aircraft that flies through the ownship's echo volume, or whose report carries no
velocity to tell it from the ownship's, is traffic at the moment it matters most. (An echo never
starts far from the ownship; ``ownship_icao`` is the surest filter.)

Every traffic message counts as received and ends as accepted or dropped under one reason, so
``accepted + sum(dropped.values()) == received`` always holds. Nothing a message carries makes
intake raise: a field of the wrong type or out of range is a counted drop.
"""

from __future__ import annotations

import logging
import math
from collections import Counter, OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.config import IntakeConfig
from companion.geodesy import EnuFrame
from companion.mavlink.clock import VehicleClock
from companion.mavlink.mav_types import is_vehicle
from companion.traffic.measurement import Measurement
from companion.traffic.track_manager import TrackManager

log = logging.getLogger(__name__)

# ADSB_FLAGS bits (MAVLink common.xml).
ADSB_VALID_COORDS = 1
ADSB_VALID_ALTITUDE = 2
ADSB_VALID_HEADING = 4
ADSB_VALID_VELOCITY = 8
ADSB_SIMULATED = 64
ADSB_VERTICAL_VELOCITY_VALID = 128
ADSB_ALTITUDE_PRESSURE_QNH = 0
# UTM_DATA_AVAIL_FLAGS bits.
UTM_TIME_VALID = 1
UTM_UAS_ID_AVAILABLE = 2
UTM_POSITION_AVAILABLE = 4
UTM_ALTITUDE_AVAILABLE = 8
UTM_HORIZONTAL_VELO_AVAILABLE = 32
UTM_VERTICAL_VELO_AVAILABLE = 64

TRAFFIC_TYPES = frozenset({"ADSB_VEHICLE", "UTM_GLOBAL_POSITION", "GLOBAL_POSITION_INT"})
_SOURCE_REBOOT_S = 10.0
_SOURCE_RESYNC_S = 1.0


class Drop(Exception):
    """A traffic message is dropped for ``reason`` (a short snake_case word)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass
class IntakeCounters:
    """Traffic messages received, accepted, and dropped per reason."""

    received: int = 0
    accepted: int = 0
    dropped: Counter[str] = field(default_factory=Counter)

    def as_dict(self) -> dict[str, Any]:
        """The form the track CLI writes: {"accepted": n, "dropped": {reason: n}} (+ received)."""
        return {
            "received": self.received,
            "accepted": self.accepted,
            "dropped": dict(sorted(self.dropped.items())),
        }


@dataclass(frozen=True)
class OwnshipState:
    """The ownship from its GLOBAL_POSITION_INT: WGS84 degrees, metres AMSL, ENU m and m/s."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray


class _SourceClock:
    """Maps a traffic source's own time stamps (s) onto the vehicle clock: offset = the least
    (receive time - source time) seen, so receive delay does not shift the stamps; re-synced
    when the source's clock falls behind by more than _SOURCE_RESYNC_S (clock drift) and reset
    when it jumps back by more than _SOURCE_REBOOT_S (the source rebooted)."""

    __slots__ = ("offset_s", "last_src_s")

    def __init__(self) -> None:
        self.offset_s: float | None = None
        self.last_src_s: float | None = None

    def map(self, src_s: float, rx_s: float) -> float:
        last = self.last_src_s
        if last is not None:
            if src_s == last:
                raise Drop("duplicate")
            if src_s < last:
                if last - src_s < _SOURCE_REBOOT_S:
                    raise Drop("time_backwards")
                self.offset_s = None
        off = rx_s - src_s
        if self.offset_s is None or off < self.offset_s or off - self.offset_s > _SOURCE_RESYNC_S:
            self.offset_s = off
        self.last_src_s = src_s
        return min(src_s + self.offset_s, rx_s)


@dataclass
class _LastReport:
    key: tuple
    tslc: int
    rx_s: float
    heard_away: bool  # a report of the address was clearly no echo (module docstring)


def _int(msg: Any, name: str) -> int:
    """An integer field, refusing non-integers (a float, NaN, None or text is malformed)."""
    value = getattr(msg, name)
    if type(value) is int:  # the common case, checked first (12 fields per report)
        return value
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise Drop("malformed")
    return int(value)


def _lat_lon(lat_e7: int, lon_e7: int) -> tuple[float, float]:
    lat, lon = lat_e7 * 1e-7, lon_e7 * 1e-7
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or (lat_e7 == 0 and lon_e7 == 0):
        raise Drop("bad_lat_lon")
    return lat, lon


class TrafficIntake:
    """Turns traffic messages into measurements and hands them to a ``TrackManager``."""

    def __init__(
        self,
        config: IntakeConfig,
        manager: TrackManager,
        clock: VehicleClock,
        ownship_sysid: int | None = None,
    ) -> None:
        self.config = config
        self.manager = manager
        self.clock = clock
        self.ownship_sysid = ownship_sysid
        self.counters = IntakeCounters()
        self.frame: EnuFrame | None = None
        self._reference_mode = config.reference.strip().lower()
        if self._reference_mode not in ("first_fix", "home"):
            self.frame = _parse_reference(config.reference)
            self._reference_mode = "fixed"
        self.ownship: OwnshipState | None = None
        self._vehicles: dict[int, float] = {}  # MAVLink intruder sysid -> last heartbeat (s)
        self._source_clocks: dict[str, _SourceClock] = {}
        self._last_adsb: OrderedDict[int, _LastReport] = OrderedDict()
        self._remember = 4 * manager.config.max_tracks
        self._epoch = clock.epoch

    def attach(self, link: Any) -> None:
        """Subscribe to a ``MavLink``; the ownship is its autopilot's sysid."""
        from companion.mavlink.link import LinkEvent

        def on_event(event: LinkEvent, autopilot: Any) -> None:
            if event is LinkEvent.AUTOPILOT_FOUND:
                self.ownship_sysid = autopilot.sysid

        if link.autopilot is not None:
            self.ownship_sysid = link.autopilot.sysid
        link.subscribe_events(on_event)
        link.subscribe(
            [
                "ADSB_VEHICLE",
                "UTM_GLOBAL_POSITION",
                "GLOBAL_POSITION_INT",
                "HEARTBEAT",
                "HOME_POSITION",
            ],
            self.handle,
        )

    # ----------------------------------------------------------------- entry point

    def handle(self, msg: Any, rx_t_s: float | None = None) -> str:
        """Process one message received at vehicle time ``rx_t_s`` (default: now).

        Returns "accepted", a drop reason, "ownship" (the ownship's own position) or "ignored"
        (not traffic). Never raises.
        """
        try:
            mtype = msg.get_type()
            src = int(msg.get_srcSystem())
        except Exception:
            mtype, src = None, None
        if mtype not in TRAFFIC_TYPES:
            try:
                if mtype == "HEARTBEAT":
                    self._on_heartbeat(msg, src, rx_t_s)
                elif mtype == "HOME_POSITION" and src == self.ownship_sysid:
                    self._on_home(msg)
            except (Drop, TypeError, ValueError, AttributeError, OverflowError):
                pass  # a broken heartbeat/home message only fails to register anything
            return "ignored"
        if mtype == "GLOBAL_POSITION_INT" and src is not None and src == self.ownship_sysid:
            try:
                self._on_ownship(msg, rx_t_s)
            except (Drop, TypeError, ValueError, AttributeError, OverflowError):
                pass
            return "ownship"
        self.counters.received += 1
        try:
            if rx_t_s is None:
                rx_t_s = self.clock.now_s()
            if self.clock.epoch != self._epoch:
                self._new_time_base()
            if mtype == "ADSB_VEHICLE":
                meas, last = self._adsb(msg, rx_t_s)
            elif mtype == "UTM_GLOBAL_POSITION":
                meas, last = self._utm(msg, src, rx_t_s), None
            else:
                meas, last = self._mavlink_vehicle(msg, src, rx_t_s), None
            reason = self.manager.ingest(meas)
            if reason is not None:
                raise Drop(reason)
            if last is not None:
                self._remember_adsb(*last)
        except Drop as drop:
            self.counters.dropped[drop.reason] += 1
            return drop.reason
        except (TypeError, ValueError, AttributeError, OverflowError, IndexError, KeyError):
            self.counters.dropped["malformed"] += 1
            return "malformed"
        except Exception:
            log.exception("intake failed on %r", msg)
            self.counters.dropped["internal_error"] += 1
            return "internal_error"
        self.counters.accepted += 1
        return "accepted"

    def _new_time_base(self) -> None:
        self._epoch = self.clock.epoch
        self.manager.reset()
        self._source_clocks.clear()
        self._last_adsb.clear()

    # ----------------------------------------------------------------- ownship, reference

    def _on_heartbeat(self, msg: Any, src: int | None, rx_t_s: float | None) -> None:
        if src is None or src == self.ownship_sysid:
            return
        if not is_vehicle(_int(msg, "type")) or _int(msg, "autopilot") == 8:
            return
        if src not in self._vehicles and len(self._vehicles) >= 256:
            return
        self._vehicles[src] = self.clock.now_s() if rx_t_s is None else rx_t_s

    def _on_home(self, msg: Any) -> None:
        if self._reference_mode == "home" and self.frame is None:
            lat, lon = _lat_lon(_int(msg, "latitude"), _int(msg, "longitude"))
            self.frame = EnuFrame(lat, lon, _int(msg, "altitude") * 1e-3)
            log.info("ENU reference from HOME_POSITION: %s", self.frame)

    def _on_ownship(self, msg: Any, rx_t_s: float | None) -> None:
        lat, lon = _lat_lon(_int(msg, "lat"), _int(msg, "lon"))
        alt_m = _int(msg, "alt") * 1e-3
        if self._reference_mode == "first_fix" and self.frame is None:
            self.frame = EnuFrame(lat, lon, alt_m)
            log.info("ENU reference from the first ownship fix: %s", self.frame)
        if self.frame is None:
            return
        pos = self.frame.to_enu(lat, lon, alt_m)
        # GLOBAL_POSITION_INT velocity is NED cm/s.
        vel = np.array([_int(msg, "vy"), _int(msg, "vx"), -_int(msg, "vz")]) * 0.01
        t_s = self.clock.now_s() if rx_t_s is None else rx_t_s
        self.ownship = OwnshipState(t_s, lat, lon, alt_m, pos, vel)
        self.manager.set_ownship(pos)

    def _require_frame(self) -> EnuFrame:
        if self.frame is None:
            raise Drop("no_reference")
        return self.frame

    # ----------------------------------------------------------------- ADS-B

    def _adsb(self, msg: Any, rx_t_s: float) -> tuple[Measurement, tuple]:
        cfg = self.config
        icao = _int(msg, "ICAO_address")
        if not 0 < icao <= 0xFFFFFF:
            raise Drop("bad_icao")
        flags = _int(msg, "flags")
        if not flags & ADSB_VALID_COORDS:
            raise Drop("no_position")
        lat_e7, lon_e7 = _int(msg, "lat"), _int(msg, "lon")
        lat, lon = _lat_lon(lat_e7, lon_e7)
        if flags & ADSB_SIMULATED and not cfg.accept_simulated:
            raise Drop("simulated")
        tslc = _int(msg, "tslc")
        if not 0 <= tslc <= cfg.max_tslc_s:
            raise Drop("stale")
        alt_raw = _int(msg, "altitude") if flags & ADSB_VALID_ALTITUDE else None
        alt_m = None if alt_raw is None else alt_raw * 1e-3
        if alt_m is not None and not cfg.min_alt_m <= alt_m <= cfg.max_alt_m:
            raise Drop("bad_altitude")
        has_vel = bool(flags & ADSB_VALID_VELOCITY and flags & ADSB_VALID_HEADING)
        heading = _int(msg, "heading") if has_vel else 0
        speed_cms = _int(msg, "hor_velocity") if has_vel else 0
        if has_vel and not 0 <= heading < 36000:
            raise Drop("bad_heading")
        if speed_cms * 0.01 > cfg.max_speed_mps:
            raise Drop("impossible_speed")
        has_vz = bool(flags & ADSB_VERTICAL_VELOCITY_VALID)
        vz_cms = _int(msg, "ver_velocity") if has_vz else 0
        if abs(vz_cms) * 0.01 > cfg.max_vspeed_mps:
            raise Drop("impossible_speed")
        emitter = _int(msg, "emitter_type")
        altitude_type = _int(msg, "altitude_type")
        if cfg.ownship_icao is not None and icao == cfg.ownship_icao:
            raise Drop("ownship_echo")
        frame = self._require_frame()
        own = self.ownship
        if own is None:
            raise Drop("no_ownship")

        key = (lat_e7, lon_e7, alt_raw, heading, speed_cms, vz_cms, flags)
        last = self._last_adsb.get(icao)
        if last is not None:
            if last.key == key and (
                tslc > last.tslc or rx_t_s - last.rx_s < cfg.duplicate_window_s
            ):
                raise Drop("duplicate")
            if 0.0 <= rx_t_s - last.rx_s < cfg.min_report_interval_s:
                raise Drop("rate_limited")

        pos = frame.to_enu(lat, lon, frame.alt0_m if alt_m is None else alt_m)
        if alt_m is None:
            pos[2] = np.nan
        vel = None
        if has_vel:
            hdg = math.radians(heading * 0.01)
            speed = speed_cms * 0.01
            vel = np.array([speed * math.sin(hdg), speed * math.cos(hdg), np.nan])
            if has_vz:
                vel[2] = vz_cms * 0.01
        heard_away = last is not None and last.heard_away
        if not heard_away and self._is_echo(own, pos, vel):
            raise Drop("ownship_echo")
        heard_away = heard_away or not self._is_echo(own, pos, vel, scale=2.0)

        noise = cfg.noise_for_emitter(emitter)
        age_s = max(tslc - cfg.tslc_fresh_s, 0.0)
        pos_sd = math.hypot(noise.pos_sigma_m, cfg.tslc_growth_mps * age_s)
        alt_sd = noise.alt_sigma_m
        if altitude_type == ADSB_ALTITUDE_PRESSURE_QNH:
            alt_sd = math.hypot(alt_sd, cfg.pressure_alt_extra_sigma_m)
        callsign = _callsign(getattr(msg, "callsign", ""))
        return Measurement(
            track_id=f"icao:{icao:06X}",
            source="adsb",
            t_s=rx_t_s - age_s,
            pos_enu_m=pos,
            pos_cov_m2=np.diag([pos_sd**2, pos_sd**2, alt_sd**2]),
            vel_enu_mps=vel,
            vel_cov_m2ps2=None if vel is None else np.eye(3) * noise.vel_sigma_mps**2,
            alt_m=alt_m,
            emitter_type=emitter,
            callsign=callsign,
            time_sigma_s=cfg.adsb_time_sigma_s,
        ), (icao, _LastReport(key, tslc, rx_t_s, heard_away))

    def _is_echo(
        self, own: OwnshipState, pos: np.ndarray, vel: np.ndarray | None, scale: float = 1.0
    ) -> bool:
        """The report (ENU m, m/s) is within ``scale`` times the echo bounds of the ownship."""
        cfg = self.config
        own_pos, own_vel = own.pos_enu_m, own.vel_enu_mps
        if math.hypot(pos[0] - own_pos[0], pos[1] - own_pos[1]) > scale * cfg.echo_radius_m:
            return False
        if math.isfinite(pos[2]) and abs(pos[2] - own_pos[2]) > scale * cfg.echo_alt_m:
            return False
        if vel is not None and math.hypot(vel[0] - own_vel[0], vel[1] - own_vel[1]) > (
            scale * cfg.echo_speed_mps
        ):
            return False
        return True

    def _remember_adsb(self, icao: int, report: _LastReport) -> None:
        # Bounded: a flood of invented addresses must not grow memory.
        self._last_adsb[icao] = report
        self._last_adsb.move_to_end(icao)
        if len(self._last_adsb) > self._remember:
            self._last_adsb.popitem(last=False)

    def _source_clock(self, key: str) -> _SourceClock:
        clock = self._source_clocks.get(key)
        if clock is None:
            if len(self._source_clocks) >= self._remember:
                self._source_clocks.pop(next(iter(self._source_clocks)))
            clock = self._source_clocks[key] = _SourceClock()
        return clock

    # ----------------------------------------------------------------- UTM

    def _utm(self, msg: Any, src: int | None, rx_t_s: float) -> Measurement:
        cfg = self.config
        if src is not None and src == self.ownship_sysid:
            raise Drop("ownship")
        flags = _int(msg, "flags")
        if not flags & UTM_POSITION_AVAILABLE:
            raise Drop("no_position")
        lat, lon = _lat_lon(_int(msg, "lat"), _int(msg, "lon"))
        if flags & UTM_UAS_ID_AVAILABLE:
            uas = bytes(int(b) & 0xFF for b in msg.uas_id).rstrip(b"\0")
            if not uas:
                raise Drop("bad_uas_id")
            track_id = "uas:" + uas.hex().upper()
        elif src is not None:
            track_id = f"sysid:{src}"
        else:
            raise Drop("malformed")
        alt_m = _int(msg, "alt") * 1e-3 if flags & UTM_ALTITUDE_AVAILABLE else None
        if alt_m is not None and not cfg.min_alt_m <= alt_m <= cfg.max_alt_m:
            raise Drop("bad_altitude")
        vel = None
        if flags & UTM_HORIZONTAL_VELO_AVAILABLE:
            vel = np.array([_int(msg, "vy"), _int(msg, "vx"), np.nan]) * 0.01  # NED -> ENU
            if np.hypot(vel[0], vel[1]) > cfg.max_speed_mps:
                raise Drop("impossible_speed")
            if flags & UTM_VERTICAL_VELO_AVAILABLE:
                vel[2] = -_int(msg, "vz") * 0.01
                if abs(vel[2]) > cfg.max_vspeed_mps:
                    raise Drop("impossible_speed")
        h_acc, v_acc, vel_acc = _int(msg, "h_acc"), _int(msg, "v_acc"), _int(msg, "vel_acc")
        if min(h_acc, v_acc, vel_acc) < 0:
            raise Drop("malformed")
        fallback = cfg.mavlink_noise
        pos_sd = max(h_acc * 1e-3, cfg.utm_min_sigma_m) if h_acc > 0 else fallback.pos_sigma_m
        alt_sd = max(v_acc * 1e-3, cfg.utm_min_sigma_m) if v_acc > 0 else fallback.alt_sigma_m
        vel_sd = max(vel_acc * 0.01, 0.05) if vel_acc > 0 else fallback.vel_sigma_mps
        t_s, time_sd = rx_t_s, cfg.adsb_time_sigma_s
        if flags & UTM_TIME_VALID:
            t_s = self._source_clock(track_id).map(_int(msg, "time") * 1e-6, rx_t_s)
            time_sd = cfg.utm_time_sigma_s
        if self.ownship is None:
            raise Drop("no_ownship")
        frame = self._require_frame()
        pos = frame.to_enu(lat, lon, frame.alt0_m if alt_m is None else alt_m)
        if alt_m is None:
            pos[2] = np.nan
        return Measurement(
            track_id=track_id,
            source="utm",
            t_s=t_s,
            pos_enu_m=pos,
            pos_cov_m2=np.diag([pos_sd**2, pos_sd**2, alt_sd**2]),
            vel_enu_mps=vel,
            vel_cov_m2ps2=None if vel is None else np.eye(3) * vel_sd**2,
            alt_m=alt_m,
            time_sigma_s=time_sd,
        )

    # ----------------------------------------------------------------- MAVLink vehicles

    def _mavlink_vehicle(self, msg: Any, src: int | None, rx_t_s: float) -> Measurement:
        cfg = self.config
        if self.ownship_sysid is None:
            raise Drop("no_ownship")
        if src is None or src not in self._vehicles:
            raise Drop("no_heartbeat")
        lat, lon = _lat_lon(_int(msg, "lat"), _int(msg, "lon"))
        alt_m = _int(msg, "alt") * 1e-3
        if not cfg.min_alt_m <= alt_m <= cfg.max_alt_m:
            raise Drop("bad_altitude")
        vel = np.array([_int(msg, "vy"), _int(msg, "vx"), -_int(msg, "vz")]) * 0.01
        if np.hypot(vel[0], vel[1]) > cfg.max_speed_mps or abs(vel[2]) > cfg.max_vspeed_mps:
            raise Drop("impossible_speed")
        track_id = f"sysid:{src}"
        t_s = self._source_clock(track_id).map(_int(msg, "time_boot_ms") * 1e-3, rx_t_s)
        if self.ownship is None:
            raise Drop("no_ownship")
        frame = self._require_frame()
        noise = cfg.mavlink_noise
        return Measurement(
            track_id=track_id,
            source="mavlink",
            t_s=t_s,
            pos_enu_m=frame.to_enu(lat, lon, alt_m),
            pos_cov_m2=np.diag([noise.pos_sigma_m**2] * 2 + [noise.alt_sigma_m**2]),
            vel_enu_mps=vel,
            vel_cov_m2ps2=np.eye(3) * noise.vel_sigma_mps**2,
            alt_m=alt_m,
        )


def _callsign(raw: Any) -> str:
    if isinstance(raw, str) and raw.isprintable():  # pymavlink gives char[9] as str
        return raw.strip()[:8]
    if isinstance(raw, bytes | bytearray):
        raw = raw.decode("ascii", errors="replace")
    if not isinstance(raw, str):
        return ""
    return "".join(ch for ch in raw if ch.isprintable()).strip()[:8]


def _parse_reference(text: str) -> EnuFrame:
    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise ValueError(
            f'intake.reference must be "first_fix", "home" or "LAT,LON,ALT", got {text!r}'
        ) from None
    return EnuFrame(lat, lon, alt)
