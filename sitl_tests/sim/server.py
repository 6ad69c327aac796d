"""The simulated MAVLink autopilot with traffic (``ccrrt sim`` / ``python -m sitl_tests.sim``).

One process, one thread: a loop that advances the sim clock (``t_sim_s`` = speedup x wall time
since boot) in fixed physics steps of ``PHYSICS_DT_S``, sends the due telemetry, answers whatever
the clients sent, and waits on the socket until the next step. Sysid 1, compid 1
(MAV_COMP_ID_AUTOPILOT1). Prints exactly one ``READY <scheme>:127.0.0.1:<port>`` line on stdout
when it accepts a link; logs (mission re-requests among them) go to stderr and ``--log``.
SIGTERM or SIGINT stops it within one loop turn (well under a second).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import argparse
import json
import logging
import re
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_tests.sim import lockstep
from sitl_tests.sim import traffic as tr
from sitl_tests.sim.commands import Commands
from sitl_tests.sim.estimate import EstimateWander
from sitl_tests.sim.faults import FaultChannel, FaultSpec, parse_faults
from sitl_tests.sim.fence import (
    fence_items,
    load_fence,
    load_rally,
    rally_items,
    zones_from_items,
)
from sitl_tests.sim.flavors import FLAVORS, MAV_TYPE_QUADROTOR, PROTOCOL_ITEM_TIMEOUT_S
from sitl_tests.sim.hostile import Flood, spoofed
from sitl_tests.sim.link import ClientKey, Encoder, Link
from sitl_tests.sim.mission_server import FENCE, RALLY, MissionServer
from sitl_tests.sim.params import Params
from sitl_tests.sim.telemetry import HOME_POSITION, SYSTEM_TIME, StreamTable, Telemetry
from sitl_tests.sim.vehicle import Vehicle

log = logging.getLogger("sitl.sim")

PHYSICS_DT_S = lockstep.STEP_MS / 1000.0  # 0.05 s
TRUTH_EVERY_STEPS = 2  # truth every 0.1 sim s
MAX_STEPS_PER_TURN = 40
SYSID, COMPID = 1, 1
DEFAULT_HOME = "-35.363261,149.165230,584"

_NEGATIVE = re.compile(r"^-\d")


def _join_negative_values(argv: list[str], options: set[str]) -> list[str]:
    """``--home -35.3,149.1,584`` -> ``--home=-35.3,...`` (argparse reads ``-3...`` as a flag)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] in options and i + 1 < len(argv) and _NEGATIVE.match(argv[i + 1]):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def parse_home(text: str) -> tuple[float, float, float]:
    """``LAT,LON,ALT`` (WGS84 degrees, metres AMSL); ValueError names the bad part."""
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError(f"--home: expected LAT,LON,ALT, got {text!r}")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"--home: expected three numbers LAT,LON,ALT, got {text!r}") from None
    if not -90 <= lat <= 90:
        raise ValueError(f"--home: latitude {lat} out of [-90, 90]")
    if not -180 <= lon <= 180:
        raise ValueError(f"--home: longitude {lon} out of [-180, 180]")
    if not -1000 <= alt <= 20000:
        raise ValueError(f"--home: altitude {alt} m out of [-1000, 20000]")
    return lat, lon, alt


def build_parser(prog: str | None) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=prog, description="Simulated MAVLink autopilot (ArduCopter or PX4) with traffic."
    )
    ap.add_argument(
        "--listen",
        default="udpin:127.0.0.1:0",
        help="udpin:HOST:PORT or tcpin:HOST:PORT; port 0 picks a free port",
    )
    ap.add_argument("--flavor", choices=sorted(FLAVORS), default="ardupilot")
    ap.add_argument("--home", default=DEFAULT_HOME, help="LAT,LON,ALT (deg, deg, m AMSL)")
    ap.add_argument("--traffic", help="traffic JSON file (intruders)")
    ap.add_argument(
        "--fence", help="geofence JSON (ENU zones, rally points; sitl_tests/sim/fence.py), enforced"
    )
    ap.add_argument(
        "--fence-change",
        metavar="T:FILE",
        help="at sim time T (s) the fence becomes FILE's, as if a ground station uploaded it",
    )
    ap.add_argument("--speedup", type=float, default=1.0, help="sim time per wall time")
    ap.add_argument(
        "--lockstep",
        action="store_true",
        help="advance only as far as a client grants (sitl_tests/sim/lockstep.py); "
        "--speedup is then ignored",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--faults", default="", help="e.g. loss=0.2,delay_ms=20,outage=30:5")
    ap.add_argument("--truth", help="write ground truth JSONL here (every 0.1 sim s)")
    ap.add_argument("--port-file", help="write the bound port here (atomically)")
    ap.add_argument(
        "--rerequest-s",
        type=float,
        default=PROTOCOL_ITEM_TIMEOUT_S,
        help="mission item re-request interval, sim s (default 0.25, the "
        "protocol page's item timeout; 1.0 reproduces ArduCopter)",
    )
    ap.add_argument("--max-items", type=int, help="mission size limit (ardupilot 650, px4 500)")
    ap.add_argument(
        "--gps-fix-s",
        type=float,
        default=2.0,
        help="sim seconds after boot before the position fix (arming refused before)",
    )
    ap.add_argument(
        "--streams",
        choices=("default", "zero"),
        default="default",
        help="'zero': no telemetry until requested, like a real ArduCopter link",
    )
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="start with this parameter set (the flavour's names, e.g. ADSB_LIST_RADIUS=20000)",
    )
    ap.add_argument(
        "--minimal",
        action="store_true",
        help="a minimal foreign autopilot: no answer to the parameter protocol, nor to FENCE "
        "or RALLY mission transfers, and no SYSTEM_TIME",
    )
    ap.add_argument(
        "--fixed-home",
        action="store_true",
        help="px4 flavour: keep the home put while disarmed (by default it follows the "
        "wandering position estimate until arming, as the real PX4 1.15's does)",
    )
    ap.add_argument("--log", help="also write the log to this file")
    ap.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING"))
    return ap


class _SimTimeFilter(logging.Filter):
    def __init__(self) -> None:
        super().__init__()
        self.t_s = 0.0

    def filter(self, record: logging.LogRecord) -> bool:
        record.t_sim = f"{self.t_s:9.3f}"
        return True


def write_port_file(path: str, port: int) -> None:
    """Write ``port`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    target = Path(path)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    tmp.write_text(f"{port}\n")
    os.replace(tmp, target)


class Sim:
    """The simulated autopilot process: vehicle, mission server, traffic, link and clock."""

    def __init__(self, args: argparse.Namespace, faults: FaultSpec, time_filter: _SimTimeFilter):
        self.args = args
        self.flavor = FLAVORS[args.flavor]
        self.home = parse_home(args.home)
        self.speedup = args.speedup
        self.time_filter = time_filter
        self.faults = faults
        rng = np.random.default_rng(args.seed)
        self.rng_traffic = np.random.default_rng(rng.integers(2**63))
        self.lockstep = args.lockstep
        self.granted_s = 0.0  # lock-step: how far the clients let the sim run
        self.pending_grants: list[tuple[ClientKey, int, float]] = []
        self.link = Link(
            args.listen,
            SYSID,
            FaultChannel(faults.inbound, np.random.default_rng(rng.integers(2**63))),
            FaultChannel(faults.outbound, np.random.default_rng(rng.integers(2**63))),
            clock=(lambda: self.t_s) if args.lockstep else time.monotonic,
        )
        self.encoder = Encoder()
        self.vehicle = Vehicle(self.flavor, self.home, lambda: self.server.items, args.gps_fix_s)
        self.server = MissionServer(
            self.flavor,
            self.vehicle,
            self.send,
            args.rerequest_s,
            args.max_items or self.flavor.default_max_items,
            faults,
        )
        self.start_unix_s = time.time()
        self.telemetry = Telemetry(self.flavor, self.vehicle, self.start_unix_s)
        self.streams = StreamTable(defaults_on=args.streams == "default")
        self.commands = Commands(
            self.flavor, self.vehicle, self.server, self.streams, self.telemetry, self.send
        )
        self.params = Params(self.vehicle)
        for item in args.param:
            name, _, value = item.partition("=")
            if name not in self.params.values:
                raise ValueError(f"--param {item}: no parameter {name!r} in the "
                                 f"{args.flavor} flavour")  # fmt: skip
            try:
                self.params.set(name, float(value))
            except ValueError:
                raise ValueError(f"--param {item}: the value must be a number") from None
        if (args.fence or args.fence_change) and self.flavor.name == "ardupilot":
            # The file's fence is on, polygons and the fence items' circles only (as the real
            # ArduCopter tests set it: FENCE_TYPE 4).
            self.params.values.update(FENCE_ENABLE=1.0, FENCE_TYPE=4.0)
        self.fence = load_fence(args.fence) if args.fence else []
        self.server.side[FENCE] = fence_items(self.fence, self.vehicle.enu_to_lla)
        rally = load_rally(args.fence) if args.fence else []
        self.server.side[RALLY] = rally_items(rally, self.vehicle.enu_to_lla)
        self.server.on_fence = self._fence_uploaded
        self.fence_change = None
        if args.fence_change:
            at, _, path = args.fence_change.partition(":")
            self.fence_change = (float(at), path)
        self.breached = False
        rng_hostile = np.random.default_rng(rng.integers(2**63))
        rng_estimate = np.random.default_rng(rng.integers(2**63))  # drawn last: the others keep
        if not args.fixed_home:  # their streams of before
            self.vehicle.wander = EstimateWander(rng_estimate)
        self.flood = None if faults.flood is None else Flood(*faults.flood, rng_hostile)
        self.traffic = tr.Traffic([])
        if args.traffic:
            self.traffic = tr.load_traffic(args.traffic, self.vehicle.lla_to_enu)
        self.intruders = self.traffic.intruders
        # line-buffered, so a test may read the truth while the sim runs
        self.truth = open(args.truth, "w", buffering=1) if args.truth else None  # noqa: SIM115
        self.truth_records: list[dict] | None = None  # SimThread's: the truth kept in memory
        self.t_s = 0.0
        self.next_heartbeat_s = 0.0
        self.steps = 0
        self.fix_announced = False
        self.adsb_last_sent: dict[str, float] = {}
        self.spoofs_due: list[tuple[float, dict]] = []  # (sim time, report): the spoofer's
        self.stop = False

    # ---- sending ----------------------------------------------------------------------------
    def send(
        self, msg: mavlink2.MAVLink_message, key: ClientKey | None = None, sysid: int = SYSID
    ) -> None:
        self.link.send(self.encoder.encode(msg, sysid, COMPID), key)

    # ---- the loop ---------------------------------------------------------------------------
    def run(self) -> int:
        wall0 = time.monotonic()
        while not self.stop:
            self.link.outage = self.faults.in_outage(self.t_s)
            for key, msg in self.link.received(self.link.clock()):
                self._dispatch(key, msg)
            self._take_grants()
            if self.lockstep:
                target_s = self.granted_s
            else:
                target_s = (time.monotonic() - wall0) * self.speedup
            steps = 0
            while self.t_s + PHYSICS_DT_S <= target_s + 1e-9 and steps < MAX_STEPS_PER_TURN:
                self._step()
                steps += 1
            self.server.tick(self.t_s)
            self._drain_events()
            self.link.flush()
            self._answer_grants()
            if self.lockstep:
                busy = self.t_s + PHYSICS_DT_S <= self.granted_s + 1e-9
                self.link.wait(0.0 if busy else 0.05)
                continue
            next_step_wall = wall0 + (self.t_s + PHYSICS_DT_S) / self.speedup
            wake = next_step_wall
            pending = self.link.next_event_s()
            if pending is not None:
                wake = min(wake, pending)
            self.link.wait(min(max(wake - time.monotonic(), 0.0), 0.05))
        self.close()
        return 0

    def _take_grants(self) -> None:
        """Lock-step grants received (sitl_tests/sim/lockstep.py): run up to the latest."""
        grants, self.link.grants = self.link.grants, []
        for key, msg in grants:
            target = lockstep.grant_time_s(msg)
            self.granted_s = max(self.granted_s, target)
            self.pending_grants.append((key, int(msg.param1), target))

    def _answer_grants(self) -> None:
        """ACK each grant once the physics cannot step further within it, after everything
        those steps sent (the ACK is the client's proof that it has seen all of it)."""
        waiting = []
        for key, seq, target in self.pending_grants:
            if self.t_s + PHYSICS_DT_S <= target + 1e-9:
                waiting.append((key, seq, target))
                continue
            ack = mavlink2.MAVLink_command_ack_message(lockstep.LOCKSTEP_COMMAND, 0, 0, seq, 0, 0)
            self.link.send_now(self.encoder.encode(ack, SYSID, COMPID), key)
        self.pending_grants = waiting

    def close(self) -> None:
        self.link.close()
        if self.truth is not None:
            self.truth.close()
        log.info(
            "stopped at t_sim=%.2f s; bad messages dropped: %d; re-requests: %d",
            self.t_s,
            self.link.bad_messages,
            self.server.rerequests,
        )

    def _step(self) -> None:
        dt = PHYSICS_DT_S
        tt = self.traffic.time(self.t_s)
        for intr in self.intruders:
            if tt is not None and intr.active(tt):
                intr.step(tt, dt, self.rng_traffic)
        self.vehicle.step(dt)
        if self.vehicle.armed and not self.vehicle.landed:
            self.traffic.took_off(self.t_s)
        if self.fence_change is not None and self.t_s >= self.fence_change[0]:
            path = self.fence_change[1]
            self.fence_change = None
            self.fence = load_fence(path)
            self.server.side[FENCE] = fence_items(self.fence, self.vehicle.enu_to_lla)
            log.info("fence: changed to %s (%d zones)", path, len(self.fence))
        self.steps += 1
        self.t_s = self.vehicle.t_s = self.steps * dt  # no drift from summing dt
        self.time_filter.t_s = self.t_s
        if not self.fix_announced and self.vehicle.gps_ok:
            self.fix_announced = True
            self.vehicle.events.append(("text", 6, "EKF3 IMU0 is using GPS"))
            self.vehicle.events.append(("home",))
        if self.t_s >= self.next_heartbeat_s:
            self.next_heartbeat_s += 1.0
            self.send(self.telemetry.heartbeat())
        for mid in self.streams.due(self.t_s):
            if self.args.minimal and mid == SYSTEM_TIME:
                continue
            msg = self.telemetry.build(mid)
            if msg is not None:
                self.send(msg)
        self._traffic_reports()
        if self.flood is not None and self.commands.adsb_enabled:
            for report in self.flood.reports(self.t_s, self.vehicle.pos, self.vehicle.enu_to_lla):
                self._send_adsb(report)
        while self.spoofs_due and self.spoofs_due[0][0] <= self.t_s + 1e-9:
            self._send_adsb(self.spoofs_due.pop(0)[1])
        self._check_fence()
        if self.steps % TRUTH_EVERY_STEPS == 0 and (
            self.truth is not None or self.truth_records is not None
        ):
            self._write_truth()
        self._drain_events()

    def _fence_uploaded(self, items: list) -> None:
        """An uploaded FENCE mission replaces the enforced fence (ValueError: refused)."""
        v = self.vehicle
        self.fence = zones_from_items(
            items, lambda lat, lon: v.lla_to_enu(lat, lon, v.home_lla[2])[:2]
        )
        log.info("fence: %d zones uploaded", len(self.fence))

    def _check_fence(self) -> None:
        """ArduCopter's FENCE_ACTION RTL (sitl_tests/sim/fence.py): a breach in flight is told
        and answered with RTL, once per breach."""
        v = self.vehicle
        if not self.fence or not v.armed or v.landed:
            return
        hit = next((z for z in self.fence if z.breached(v.pos[0], v.pos[1])), None)
        if hit is not None and not self.breached:
            shape = "Polygon" if hit.polygon else "Circle"
            v.events.append(("text", 0, f"{shape} fence breached"))
            v.set_mode("RTL")
        self.breached = hit is not None

    def _dispatch(self, key: ClientKey, msg: mavlink2.MAVLink_message) -> None:
        kind = msg.get_type()
        if self.args.minimal and (
            kind.startswith("PARAM_") or getattr(msg, "mission_type", 0) not in (0, None)
        ):
            return  # --minimal: a foreign autopilot without these services (no answer at all)
        try:
            if self.server.handle(key, msg, self.t_s):
                return
            if kind in ("COMMAND_LONG", "COMMAND_INT"):
                self.commands.handle(key, msg)
            elif kind == "SET_MODE":
                self.commands.handle_set_mode(key, msg)
            elif kind == "REQUEST_DATA_STREAM":
                self.commands.handle_request_data_stream(msg)
            elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
                self.commands.handle_position_target(msg)
            elif kind.startswith("PARAM_"):
                for reply in self.params.handle(msg):
                    self.send(reply, key)
            elif kind == "TIMESYNC" and msg.tc1 == 0:
                self.send(mavlink2.MAVLink_timesync_message(int(self.t_s * 1e9), msg.ts1), key)
        except (ValueError, TypeError, AttributeError, IndexError, OverflowError) as exc:
            # A message with values we cannot use (e.g. NaN coordinates) is counted and dropped.
            self.link.bad_messages += 1
            log.warning("dropped %s from %s: %s", kind, key, exc)

    def _drain_events(self) -> None:
        events, self.vehicle.events = self.vehicle.events, []
        for ev in events:
            if ev[0] == "text":
                log.info("STATUSTEXT %s", ev[2])
                self.send(self.telemetry.statustext(ev[1], ev[2]))
            elif ev[0] == "reached":
                self.send(mavlink2.MAVLink_mission_item_reached_message(ev[1]))
            elif ev[0] == "current":
                self.send(self.telemetry.mission_current())
            elif ev[0] == "home":
                home = self.telemetry.build(HOME_POSITION)
                if home is not None:
                    self.send(home)

    # ---- traffic ----------------------------------------------------------------------------
    def _traffic_reports(self) -> None:
        t = self.traffic.time(self.t_s)
        if t is None:
            return
        for intr in self.intruders:
            if not intr.active(t):
                continue
            if intr.kind == "mavlink" and t >= intr.next_heartbeat_s:
                intr.next_heartbeat_s += 1.0
                hb = mavlink2.MAVLink_heartbeat_message(MAV_TYPE_QUADROTOR, 0, 0x59, 0, 4, 3)
                self.send(hb, sysid=intr.sysid)
            if not intr.report_due(t):
                continue
            if intr.kind == "adsb":
                self._adsb(intr, t)
            else:
                self._mavlink_intruder(intr, t)

    def _adsb(self, intr: tr.Intruder, t: float) -> None:
        if not self.commands.adsb_enabled:
            return
        last = self.adsb_last_sent.get(intr.ident)
        if last is not None and t - last < 1.0 / self.flavor.adsb_max_rate_hz - 1e-6:
            return
        radius = self.params.values.get("ADSB_LIST_RADIUS", self.flavor.adsb_list_radius_m)
        if np.linalg.norm(intr.pos[:2] - self.vehicle.pos[:2]) > radius:
            return
        r = tr.adsb_report(intr, t, self.rng_traffic, self.vehicle.enu_to_lla)
        self.adsb_last_sent[intr.ident] = t
        self._send_adsb(r)
        for icao, start_s, offset_m in self.faults.spoofs:
            if icao == intr.icao and t >= start_s:
                v = self.vehicle
                fake = spoofed(r, offset_m, v.lla_to_enu, v.enu_to_lla)
                self.spoofs_due.append((self.t_s + 0.5 / intr.rate_hz, fake))

    def _send_adsb(self, r: dict) -> None:
        """Send ADSB_VEHICLE field values (``traffic.adsb_report``'s keys)."""
        self.send(
            mavlink2.MAVLink_adsb_vehicle_message(
                r["ICAO_address"],
                r["lat"],
                r["lon"],
                r["altitude_type"],
                r["altitude"],
                r["heading"],
                r["hor_velocity"],
                r["ver_velocity"],
                r["callsign"],
                r["emitter_type"],
                r["tslc"],
                r["flags"],
                r["squawk"],
            )
        )

    def _mavlink_intruder(self, intr: tr.Intruder, t: float) -> None:
        pos, vel = tr.noisy_state(intr, self.rng_traffic)
        lat, lon, alt = self.vehicle.enu_to_lla(pos)
        msg = mavlink2.MAVLink_global_position_int_message(
            int(t * 1000),
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000)),
            int(round(pos[2] * 1000)),
            int(round(vel[1] * 100)),
            int(round(vel[0] * 100)),
            int(round(-vel[2] * 100)),
            tr.heading_cdeg(vel),
        )
        self.send(msg, sysid=intr.sysid)

    # ---- truth ------------------------------------------------------------------------------
    def _write_truth(self) -> None:
        """A truth record to the file; to ``truth_records`` instead when it is set (in memory:
        no JSON, and no WGS84 fields, which cost the most and which an ENU reader needs not)."""
        v = self.vehicle
        geo = self.truth_records is None
        rec = {
            "t_sim_s": round(self.t_s, 3),
            "time_unix": round(self.start_unix_s + self.t_s, 3),
            "ownship": {
                "enu_m": [round(float(x), 3) for x in v.pos],
                "vel_enu_mps": [round(float(x), 3) for x in v.vel],
                "mode": v.mode,
                "armed": v.armed,
                "mission_seq": v.current_seq,
                "fence_breach": self.breached,
            },
            "intruders": {},
        }
        if geo:
            lat, lon, alt = v.enu_to_lla(v.pos)
            rec["ownship"] = {"lat": round(lat, 8), "lon": round(lon, 8), "alt_m": round(alt, 3),
                              **rec["ownship"]}  # fmt: skip
        tt = self.traffic.time(self.t_s)
        for intr in self.intruders:
            if tt is None or not intr.active(tt):
                continue
            state = {
                "enu_m": [round(float(x), 3) for x in intr.pos],
                "vel_enu_mps": [round(float(x), 3) for x in intr.vel],
            }
            if geo:
                ilat, ilon, ialt = v.enu_to_lla(intr.pos)
                state = {"lat": round(ilat, 8), "lon": round(ilon, 8), "alt_m": round(ialt, 3),
                         **state}  # fmt: skip
            rec["intruders"][intr.ident] = state
        if self.truth_records is not None:
            self.truth_records.append(rec)
        else:
            self.truth.write(json.dumps(rec) + "\n")


class SimThread:
    """The simulated autopilot in a thread of the calling process, for a program that flies many
    flights (``ccrrt campaign``: no process start, no second interpreter per flight). ``argv`` is
    the command line's (``--listen`` defaults to a free loopback UDP port: ``port``); logs go to
    the calling process's "sitl" logger; ``stop()`` ends it within one loop turn and closes its
    link and truth file. With ``keep_truth`` the truth goes to ``truth`` (a list of the truth
    file's records, without their WGS84 fields) instead of a file.

    ``SystemExit`` on bad arguments (argparse), ValueError on bad values, as ``main``."""

    @property
    def truth(self) -> list[dict]:
        return self.sim.truth_records or []

    def __init__(self, argv: list[str], keep_truth: bool = False) -> None:
        parser = build_parser("sim")
        args = parser.parse_args(_join_negative_values(list(argv), {"--home"}))
        self.sim = Sim(args, parse_faults(args.faults), _SimTimeFilter())
        if keep_truth:
            self.sim.truth_records = []
        self.port = self.sim.link.port
        self._thread = threading.Thread(target=self.sim.run, name="sim", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 10.0) -> None:
        self.sim.stop = True
        self._thread.join(timeout_s)


def main(argv: list[str] | None = None, prog: str | None = None, command: str | None = None) -> int:
    """Run the simulated autopilot until SIGTERM/SIGINT; 2 on bad arguments, 1 if it cannot bind."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(prog)
    args = parser.parse_args(_join_negative_values(argv, {"--home"}))
    try:
        faults = parse_faults(args.faults)
        parse_home(args.home)
        if not args.speedup > 0:
            raise ValueError(f"--speedup must be > 0, got {args.speedup}")
        if not args.rerequest_s > 0:
            raise ValueError(f"--rerequest-s must be > 0, got {args.rerequest_s}")
        if args.max_items is not None and args.max_items < 1:
            raise ValueError(f"--max-items must be >= 1, got {args.max_items}")
    except ValueError as exc:
        parser.error(str(exc))
    time_filter = _SimTimeFilter()
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if args.log:
        handlers.append(logging.FileHandler(args.log, mode="w"))
    fmt = logging.Formatter("%(asctime)s t_sim=%(t_sim)s %(name)s %(levelname)s %(message)s")
    root = logging.getLogger("sitl")
    root.setLevel(args.log_level)
    for h in handlers:
        h.setFormatter(fmt)
        h.addFilter(time_filter)
        root.addHandler(h)
    try:
        sim = Sim(args, faults, time_filter)
    except ValueError as exc:
        parser.error(str(exc))
    except OSError as exc:
        print(f"{parser.prog}: cannot listen on {args.listen}: {exc}", file=sys.stderr)
        return 1

    def _stop(signum, frame) -> None:
        sim.stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    if args.port_file:
        write_port_file(args.port_file, sim.link.port)
    log.info(
        "%s flavor, home %s, speedup %g, listening on %s",
        args.flavor,
        sim.home,
        args.speedup,
        sim.link.url,
    )
    print(f"READY {sim.link.url}", flush=True)
    return sim.run()


if __name__ == "__main__":
    sys.exit(main())
