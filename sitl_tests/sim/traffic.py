"""Traffic: intruders from the ``--traffic`` JSON file, their true motion and their reports.

A traffic file is ``{"times_from": "boot" | "takeoff", "intruders": [...]}``; with "takeoff"
every time in it counts from the ownship's take-off (``Traffic``).

Motion (ENU metres, m/s, sim seconds, relative to home): constant velocity plus white-noise
acceleration of power spectral density ``accel_psd`` (m^2/s^3 per axis: over a step dt the
velocity changes by N(0, accel_psd * dt) per axis) and optional coordinated horizontal turns
(``rate_dps`` degrees per second, positive = counter-clockwise seen from above, i.e. a left turn).

Reports:

- ``adsb``: ADSB_VEHICLE from the autopilot's own sysid/compid, as ArduPilot forwards its traffic
  list: lat/lon degE7, altitude mm AMSL with altitude_type 1 (geometric), heading cdeg (course
  over ground, 0..35999 clockwise from north), hor_velocity cm/s, ver_velocity cm/s up, callsign,
  emitter_type, tslc 1 s, squawk 1200, flags VALID_COORDS|ALTITUDE|HEADING|VELOCITY|CALLSIGN|
  SQUAWK|SIMULATED|VERTICAL_VELOCITY_VALID|BARO_VALID (0x1ff). Each report adds Gaussian noise
  (``pos_noise_m`` horizontal per axis, ``alt_noise_m``, ``vel_noise_mps``). With probability
  ``flags_dropout`` a report lacks its velocity (VALID_HEADING, VALID_VELOCITY and
  VERTICAL_VELOCITY_VALID cleared, the fields zero); with probability ``stale_prob`` (default
  0.02) it repeats the previous report's position with tslc = its age in whole seconds.
- ``mavlink``: HEARTBEAT at 1 Hz and GLOBAL_POSITION_INT at ``rate_hz`` from the intruder's own
  ``sysid`` (compid 1), with ``pos_noise_m`` / ``alt_noise_m`` / ``vel_noise_mps`` noise.
- ``replay``: a recorded aircraft (``recording``: a file in tests/data/adsb/'s format, the path
  relative to the traffic file), its reports from ``from_s`` to ``to_s`` of the recording sent as
  ADSB_VEHICLE at their recorded times and with their recorded values (no noise added unless asked
  for, below: a real recording is real reports), the trajectory moved so that its first report is at
  ``start_enu_m`` / ``start_lla`` and ``start_s`` (``icao``, ``callsign``, ``emitter_type`` override
  the recording's). Its truth is the recorded positions, interpolated. Degraded as real feeds
  degrade (``replay_reports``): ``decimate_s`` (one report every that many seconds at most),
  ``dropouts`` ([[start_s, duration_s], ...]: no reports then), ``time_jitter_s`` (each report sent
  up to that many seconds before or after its position's time, uniformly), ``position_only`` (no
  velocity), ``freeze_velocity`` ([from_s, to_s]: the velocity field stuck at its value at from_s),
  ``barometric_offset_m`` (pressure altitude, altitude_type 0, that many metres above the geometric
  one); times in the replay's own seconds (0 = its first report); ``seed`` draws the jitter and the
  noise. A recording of the truth (an encounter's intruder, ``sitl_tests/sim/encounters``) reaches
  the companion as a receiver would give it with ``rate_hz`` (one report every 1/rate_hz s from the
  first, each the recorded state interpolated at its time, instead of one per recorded row) and
  ``pos_noise_m`` (horizontal, per axis), ``alt_noise_m`` and ``vel_noise_mps`` (per axis, on the
  velocities reported): Gaussian, drawn once per report from ``seed`` after the jitter; the truth
  stays the recording.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sitl_tests.sim.recording import load_recording

ADSB_FLAGS_ALL = 0x1FF
ADSB_VELOCITY_FLAGS = 0x04 | 0x08 | 0x80  # VALID_HEADING | VALID_VELOCITY | VERT_VELOCITY_VALID
ADSB_ALTITUDE_GEOMETRIC = 1

_MOTION_KEYS = {
    "start_enu_m",
    "start_lla",
    "vel_enu_mps",
    "accel_psd",
    "turns",
    "start_s",
    "stop_s",
    "rate_hz",
    "pos_noise_m",
    "alt_noise_m",
    "vel_noise_mps",
}
_KEYS = {
    "adsb": _MOTION_KEYS
    | {"icao", "callsign", "emitter_type", "flags_dropout", "stale_prob", "kind", "squawk"},
    "mavlink": _MOTION_KEYS | {"sysid", "kind"},
    "replay": {"kind", "recording", "from_s", "to_s", "start_enu_m", "start_lla", "start_s",
               "icao", "callsign", "emitter_type", "decimate_s", "dropouts", "time_jitter_s",
               "position_only", "freeze_velocity", "barometric_offset_m", "seed", "rate_hz",
               "pos_noise_m", "alt_noise_m", "vel_noise_mps"},
}  # fmt: skip


@dataclass
class ReplayTrack:
    """A recording placed near home: its truth, the recorded positions (ENU m from home) and
    velocities (ENU m/s, NaN where not recorded) at their times (traffic s), and the reports to
    send (``replay_reports``): when (traffic s), the position each carries (ENU m) and the
    velocity it claims (NaN: none)."""

    times_s: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    send_s: np.ndarray
    report_pos: np.ndarray
    report_vel: np.ndarray
    alt_offset_m: float | None = None  # pressure altitude this far above the geometric one
    next_k: int = 0

    def state_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity interpolated between the reports."""
        pos = np.array([np.interp(t_s, self.times_s, self.pos[:, i]) for i in range(3)])
        vel = np.array([np.interp(t_s, self.times_s, np.nan_to_num(self.vel[:, i]))
                        for i in range(3)])  # fmt: skip
        return pos, vel


@dataclass
class Turn:
    t_s: float
    rate_dps: float
    duration_s: float


@dataclass
class Intruder:
    """One intruder's configuration and true state (ENU m, m/s, relative to home)."""

    kind: str
    ident: str  # "icao:4840D6" or "sysid:7"
    pos: np.ndarray
    vel: np.ndarray
    accel_psd: float = 0.0
    turns: list[Turn] = field(default_factory=list)
    start_s: float = 0.0
    stop_s: float | None = None
    rate_hz: float = 1.0
    pos_noise_m: float = 0.0
    alt_noise_m: float = 0.0
    vel_noise_mps: float = 0.0
    flags_dropout: float = 0.0
    stale_prob: float = 0.0
    icao: int = 0
    callsign: str = ""
    emitter_type: int = 0
    squawk: int = 1200
    sysid: int = 0
    next_report_s: float = 0.0
    next_heartbeat_s: float = 0.0
    last_report: dict | None = None
    replay: ReplayTrack | None = None

    def active(self, t_s: float) -> bool:
        return t_s >= self.start_s and (self.stop_s is None or t_s < self.stop_s)

    def report_due(self, t_s: float) -> bool:
        """True (and the schedule moved on) when a report is due at traffic time ``t_s``."""
        if t_s < self.next_report_s:
            return False
        if self.replay is None:
            self.next_report_s += 1.0 / self.rate_hz
        else:
            self.replay.next_k += 1
            k = self.replay.next_k
            times = self.replay.send_s
            self.next_report_s = float(times[k]) if k < len(times) else math.inf
        return True

    def turn_rate_rps(self, t_s: float) -> float:
        for turn in self.turns:
            if turn.t_s <= t_s < turn.t_s + turn.duration_s:
                return math.radians(turn.rate_dps)
        return 0.0

    def step(self, t_s: float, dt: float, rng: np.random.Generator) -> None:
        """Advance the true state from ``t_s`` by ``dt`` sim seconds."""
        if self.replay is not None:
            self.pos, self.vel = self.replay.state_at(t_s + dt)
            return
        omega = self.turn_rate_rps(t_s)
        v_old = self.vel.copy()
        if omega:
            c, s = math.cos(omega * dt), math.sin(omega * dt)
            ve, vn = self.vel[0], self.vel[1]
            self.vel[0], self.vel[1] = c * ve - s * vn, s * ve + c * vn
        if self.accel_psd > 0:
            self.vel += rng.normal(0.0, math.sqrt(self.accel_psd * dt), 3)
        self.pos += 0.5 * (v_old + self.vel) * dt


def _vector(value, name: str, where: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}: {name!r} must be three finite numbers, got {value!r}")
    return arr


def _number(d: dict, key: str, default: float, where: str, lo: float = 0.0) -> float:
    value = d.get(key, default)
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {key!r} must be a number, got {value!r}") from None
    if not math.isfinite(value) or value < lo:
        raise ValueError(f"{where}: {key!r} must be a finite number >= {lo}, got {value!r}")
    return value


@dataclass
class Traffic:
    """The intruders of a traffic file and the clock their times (``start_s``, ``stop_s``,
    turns) are on: the autopilot's boot, or with ``"times_from": "takeoff"`` the ownship's
    take-off (the first instant it is armed and off the ground), so that an encounter happens
    the same way however long the autopilot took to be ready."""

    intruders: list[Intruder]
    from_takeoff: bool = False
    takeoff_s: float | None = None  # boot time of the take-off, once seen

    def time(self, boot_s: float) -> float | None:
        """Traffic time at autopilot boot time ``boot_s``; None before the take-off."""
        if not self.from_takeoff:
            return boot_s
        return None if self.takeoff_s is None else boot_s - self.takeoff_s

    def took_off(self, boot_s: float) -> None:
        if self.takeoff_s is None:
            self.takeoff_s = boot_s


def load_traffic(path: str | Path, lla_to_enu) -> Traffic:
    """Read a traffic file (keys in the module docstring and README); errors name the intruder.

    ``lla_to_enu(lat, lon, alt_amsl) -> np.ndarray`` converts ``start_lla`` to ENU from home.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"--traffic: cannot read {path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"--traffic: {path} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("intruders"), list):
        raise ValueError(f"--traffic: {path} needs an object with an 'intruders' list")
    unknown_top = set(doc) - {"intruders", "times_from"}
    if unknown_top:
        raise ValueError(f"--traffic: {path}: unknown key(s) {sorted(unknown_top)}")
    times_from = doc.get("times_from", "boot")
    if times_from not in ("boot", "takeoff"):
        raise ValueError(
            f"--traffic: {path}: 'times_from' must be 'boot' or 'takeoff', got {times_from!r}"
        )
    out: list[Intruder] = []
    seen: set[str] = set()
    for i, d in enumerate(doc["intruders"]):
        where = f"--traffic {path}: intruder {i}"
        if not isinstance(d, dict):
            raise ValueError(f"{where}: must be an object")
        kind = d.get("kind")
        if kind not in _KEYS:
            raise ValueError(f"{where}: 'kind' must be 'adsb', 'mavlink' or 'replay', got {kind!r}")
        unknown = set(d) - _KEYS[kind]
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}")
        if ("start_enu_m" in d) == ("start_lla" in d):
            raise ValueError(f"{where}: give exactly one of 'start_enu_m' and 'start_lla'")
        if "start_enu_m" in d:
            pos = _vector(d["start_enu_m"], "start_enu_m", where)
        else:
            lat, lon, alt = _vector(d["start_lla"], "start_lla", where)
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                raise ValueError(f"{where}: 'start_lla' latitude/longitude out of range")
            pos = lla_to_enu(lat, lon, alt)
        if kind == "replay":
            intruder = _replay_intruder(d, pos, path.parent, where)
            if intruder.ident in seen:
                raise ValueError(f"{where}: duplicate id {intruder.ident}")
            seen.add(intruder.ident)
            out.append(intruder)
            continue
        vel = _vector(d.get("vel_enu_mps", [0, 0, 0]), "vel_enu_mps", where)
        turns = []
        for j, t in enumerate(d.get("turns", []) or []):
            tw = f"{where} turn {j}"
            if not isinstance(t, dict) or set(t) - {"t_s", "rate_dps", "duration_s"}:
                raise ValueError(f"{tw}: needs keys t_s, rate_dps, duration_s")
            turns.append(
                Turn(
                    _number(t, "t_s", 0.0, tw),
                    _number(t, "rate_dps", 0.0, tw, lo=-360.0),
                    _number(t, "duration_s", 0.0, tw),
                )
            )
        stop = d.get("stop_s")
        intruder = Intruder(
            kind=kind,
            ident="",
            pos=pos,
            vel=vel,
            accel_psd=_number(d, "accel_psd", 0.0, where),
            turns=turns,
            start_s=_number(d, "start_s", 0.0, where),
            stop_s=None if stop is None else _number(d, "stop_s", 0.0, where),
            rate_hz=_number(d, "rate_hz", 1.0 if kind == "adsb" else 4.0, where),
            pos_noise_m=_number(d, "pos_noise_m", 0.0, where),
            alt_noise_m=_number(d, "alt_noise_m", 0.0, where),
            vel_noise_mps=_number(d, "vel_noise_mps", 0.0, where),
        )
        if intruder.rate_hz <= 0:
            raise ValueError(f"{where}: 'rate_hz' must be > 0")
        if kind == "adsb":
            icao_text = str(d.get("icao", ""))
            try:
                intruder.icao = int(icao_text, 16)
            except ValueError:
                raise ValueError(
                    f"{where}: 'icao' must be hex like '4840D6', got {icao_text!r}"
                ) from None
            if not 0 < intruder.icao <= 0xFFFFFF:
                raise ValueError(f"{where}: 'icao' must be 24-bit, got {icao_text!r}")
            intruder.ident = f"icao:{intruder.icao:06X}"
            intruder.callsign = str(d.get("callsign", ""))[:8]
            intruder.emitter_type = int(_number(d, "emitter_type", 0, where))
            intruder.squawk = int(_number(d, "squawk", 1200, where))
            intruder.flags_dropout = _number(d, "flags_dropout", 0.0, where)
            intruder.stale_prob = _number(d, "stale_prob", 0.02, where)
            if intruder.flags_dropout > 1 or intruder.stale_prob > 1:
                raise ValueError(f"{where}: 'flags_dropout'/'stale_prob' are probabilities")
        else:
            sysid = int(_number(d, "sysid", 0, where))
            if not 2 <= sysid <= 255:
                raise ValueError(f"{where}: 'sysid' must be 2..255 (1 is the autopilot)")
            intruder.sysid = sysid
            intruder.ident = f"sysid:{sysid}"
        if intruder.ident in seen:
            raise ValueError(f"{where}: duplicate id {intruder.ident}")
        seen.add(intruder.ident)
        intruder.next_report_s = intruder.start_s
        intruder.next_heartbeat_s = intruder.start_s
        out.append(intruder)
    return Traffic(out, from_takeoff=times_from == "takeoff")


def replay_reports(
    times_s: np.ndarray, vel: np.ndarray, spec: dict, rng: np.random.Generator, where: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reports of a replayed recording degraded as ``spec`` says (module docstring): send
    times (s, the recording's own), the index of the recorded position each carries, and the
    velocity each claims (NaN where it claims none). Raises ValueError naming the key."""
    t = np.asarray(times_s, float) - float(times_s[0])
    keep = np.ones(len(t), bool)
    step = _number(spec, "decimate_s", 0.0, where)
    if step > 0.0:
        last = -math.inf
        for k, tk in enumerate(t):
            keep[k] = tk - last >= step - 1e-9
            last = tk if keep[k] else last
    for j, gap in enumerate(spec.get("dropouts") or []):
        try:
            a, dur = (float(x) for x in gap)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: 'dropouts'[{j}] must be [start_s, duration_s]") from None
        keep &= ~((t >= a) & (t < a + dur))
    index = np.flatnonzero(keep)
    report_vel = np.array(vel, float)[index]
    if spec.get("position_only"):
        report_vel[:] = np.nan
    frozen = spec.get("freeze_velocity")
    if frozen is not None:
        try:
            a, b = (float(x) for x in frozen)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: 'freeze_velocity' must be [from_s, to_s]") from None
        stuck = (t[index] >= a) & (t[index] < b)
        if stuck.any():
            report_vel[stuck] = report_vel[np.argmax(stuck)]
    jitter = _number(spec, "time_jitter_s", 0.0, where)
    send = t[index] + (rng.uniform(-jitter, jitter, len(index)) if jitter > 0 else 0.0)
    order = np.argsort(send, kind="stable")
    return send[order], index[order], report_vel[order]


def _replay_intruder(d: dict, start: np.ndarray, folder: Path, where: str) -> Intruder:
    """A ``replay`` intruder (module docstring): the recording placed at ``start``."""
    if not isinstance(d.get("recording"), str):
        raise ValueError(f"{where}: 'recording' must be the path of a recording file")
    try:
        rec = load_recording(folder / d["recording"])
        rec = rec.window(
            _number(d, "from_s", 0.0, where),
            None if d.get("to_s") is None else _number(d, "to_s", 0.0, where),
        )
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    start_s = _number(d, "start_s", 0.0, where)
    # The replay's own seconds, 0 = its first report (at start_s), for the truth and the
    # reports alike: from_s need not be a report's time.
    own_t = rec.t_s - rec.t_s[0]
    times = start_s + own_t
    rng = np.random.default_rng(int(_number(d, "seed", 0, where)))
    pos, vel = start + rec.enu_m(), rec.vel_enu_mps()
    rep_t, rep_pos, rep_vel = own_t, pos, vel
    if "rate_hz" in d:
        rate = _number(d, "rate_hz", 1.0, where)
        if rate <= 0.0:
            raise ValueError(f"{where}: 'rate_hz' must be > 0")
        rep_t = np.arange(0.0, float(own_t[-1]) + 1e-9, 1.0 / rate)
        rep_pos = np.column_stack([np.interp(rep_t, own_t, pos[:, i]) for i in range(3)])
        rep_vel = np.column_stack([np.interp(rep_t, own_t, vel[:, i]) for i in range(3)])
    send, index, report_vel = replay_reports(rep_t, rep_vel, d, rng, where)
    report_pos = rep_pos[index]
    sigmas = [_number(d, k, 0.0, where) for k in ("pos_noise_m", "alt_noise_m", "vel_noise_mps")]
    if any(sigmas):
        n = len(index)
        report_pos = report_pos + rng.normal(0.0, 1.0, (n, 3)) * [sigmas[0], sigmas[0], sigmas[1]]
        report_vel = report_vel + rng.normal(0.0, sigmas[2], (n, 3))  # NaN (none) stays NaN
    offset = d.get("barometric_offset_m")
    replay = ReplayTrack(
        times, pos, vel, start_s + send, report_pos, report_vel,
        None if offset is None else _number(d, "barometric_offset_m", 0.0, where, lo=-1e4),
    )  # fmt: skip
    icao = rec.icao
    if "icao" in d:
        try:
            icao = int(str(d["icao"]), 16)
        except ValueError:
            raise ValueError(f"{where}: 'icao' must be hex like '4840D6'") from None
    if not 0 < icao <= 0xFFFFFF:
        raise ValueError(f"{where}: 'icao' must be 24-bit")
    intruder = Intruder(
        kind="adsb", ident=f"icao:{icao:06X}", pos=replay.pos[0].copy(),
        vel=np.nan_to_num(replay.vel[0]), start_s=start_s,
        stop_s=max(float(times[-1]), *replay.send_s[-1:]) + 1e-6,
        icao=icao, callsign=str(d.get("callsign", rec.callsign))[:8],
        emitter_type=int(_number(d, "emitter_type", rec.emitter_type, where)), replay=replay,
    )  # fmt: skip
    intruder.next_report_s = float(replay.send_s[0]) if len(send) else math.inf
    return intruder


def heading_cdeg(vel_enu: np.ndarray) -> int:
    """Course over ground in centidegrees, 0..35999, clockwise from north."""
    deg = math.degrees(math.atan2(vel_enu[0], vel_enu[1])) % 360.0
    return int(round(deg * 100)) % 36000


def adsb_fields(
    icao: int,
    lla: tuple[float, float, float],
    vel_enu_mps: np.ndarray,
    callsign: str,
    emitter_type: int,
    flags: int = ADSB_FLAGS_ALL,
    squawk: int = 1200,
) -> dict:
    """ADSB_VEHICLE field values (wire units) of a report at WGS84 ``lla`` (degrees, metres
    AMSL, geometric) with ENU velocity ``vel_enu_mps``; fields whose validity flag is clear
    are zero."""
    lat, lon, alt = lla
    vel = np.nan_to_num(np.asarray(vel_enu_mps, dtype=float))
    has_vel = flags & ADSB_VELOCITY_FLAGS & ~0x80
    return {
        "ICAO_address": icao,
        "lat": int(round(lat * 1e7)),
        "lon": int(round(lon * 1e7)),
        "altitude_type": ADSB_ALTITUDE_GEOMETRIC,
        "altitude": int(round(alt * 1000)),
        "heading": heading_cdeg(vel) if has_vel else 0,
        "hor_velocity": min(int(round(math.hypot(vel[0], vel[1]) * 100)), 65535) if has_vel else 0,
        "ver_velocity": max(-32768, min(32767, int(round(vel[2] * 100)))) if flags & 0x80 else 0,
        "callsign": callsign.encode("ascii", "replace"),
        "emitter_type": emitter_type,
        "tslc": 1,
        "flags": flags,
        "squawk": squawk,
    }


def adsb_report(intr: Intruder, t_s: float, rng: np.random.Generator, enu_to_lla) -> dict:
    """Field values of one ADSB_VEHICLE report of ``intr`` at ``t_s`` (see module docstring)."""
    if intr.replay is not None:
        # The report just due (``Intruder.report_due`` moved past it), as replay_reports made it.
        rp = intr.replay
        k = rp.next_k - 1
        vel = rp.report_vel[k]
        flags = ADSB_FLAGS_ALL
        if not np.all(np.isfinite(vel[:2])):
            flags &= ~(0x04 | 0x08)  # VALID_HEADING | VALID_VELOCITY
        if not np.isfinite(vel[2]):
            flags &= ~0x80  # VERTICAL_VELOCITY_VALID
        lat, lon, alt = enu_to_lla(rp.report_pos[k])
        fields = adsb_fields(intr.icao, (lat, lon, alt + (rp.alt_offset_m or 0.0)), vel,
                             intr.callsign, intr.emitter_type, flags, intr.squawk)  # fmt: skip
        if rp.alt_offset_m is not None:
            fields["altitude_type"] = 0  # pressure (QNH)
        return fields | {"_t_s": t_s}
    if intr.last_report is not None and rng.random() < intr.stale_prob:
        stale = dict(intr.last_report)
        stale["tslc"] = max(2, int(round(t_s - stale["_t_s"])))
        return stale
    noise_h = rng.normal(0.0, intr.pos_noise_m, 2) if intr.pos_noise_m else np.zeros(2)
    noise_v = rng.normal(0.0, intr.alt_noise_m) if intr.alt_noise_m else 0.0
    pos = intr.pos + np.array([noise_h[0], noise_h[1], noise_v])
    vel = intr.vel + (rng.normal(0.0, intr.vel_noise_mps, 3) if intr.vel_noise_mps else 0.0)
    flags = ADSB_FLAGS_ALL
    if rng.random() < intr.flags_dropout:
        flags &= ~ADSB_VELOCITY_FLAGS
    report = adsb_fields(intr.icao, enu_to_lla(pos), vel, intr.callsign, intr.emitter_type,
                         flags, intr.squawk) | {"_t_s": t_s}  # fmt: skip
    intr.last_report = report
    return report


def noisy_state(intr: Intruder, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(pos, vel) of a MAVLink intruder's report with its configured noise."""
    noise = np.array(
        [
            rng.normal(0.0, intr.pos_noise_m) if intr.pos_noise_m else 0.0,
            rng.normal(0.0, intr.pos_noise_m) if intr.pos_noise_m else 0.0,
            rng.normal(0.0, intr.alt_noise_m) if intr.alt_noise_m else 0.0,
        ]
    )
    vnoise = rng.normal(0.0, intr.vel_noise_mps, 3) if intr.vel_noise_mps else np.zeros(3)
    return intr.pos + noise, intr.vel + vnoise
