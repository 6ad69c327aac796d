"""Traffic and truth for a real autopilot: ``python -m sitl_tests.sim.inject``.

Connects to an autopilot's second link (ArduCopter SERIAL2, PX4's ground-station link), moves
the intruders of a traffic file (``sitl_tests.sim.traffic``) on the autopilot's own clock
(GLOBAL_POSITION_INT's time_boot_ms, so any ``--speedup`` tells the same story), sends their
reports into the autopilot, which routes them to the companion: ADSB_VEHICLE for ``adsb``
intruders (as from an ADS-B receiver, MAV_TYPE_ADSB, sysid 250), HEARTBEAT and
GLOBAL_POSITION_INT from their own sysid for ``mavlink`` ones. It writes the truth file the
simulated autopilot writes (``sim.server``): every 0.1 s of autopilot time the ownship as the
autopilot reports it (the autopilot's own estimate of its position, not the companion's) and
the intruders' true states, in ENU metres around the autopilot's home (HOME_POSITION, as the
companion's frame; or ``--home``). Traffic positions in ENU are relative to that home too.

Prints ``READY`` once it has the autopilot's HEARTBEAT and home; stops on SIGTERM or SIGINT.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import argparse
import json
import signal
import sys
import time

import numpy as np
import pymap3d
from pymavlink import mavutil

from sitl_tests.sim import traffic as tr

INJECTOR_SYSID, INJECTOR_COMPID = 250, 156  # MAV_COMP_ID_ADSB
MAV_TYPE_ADSB = 27
STEP_S = 0.05
TRUTH_EVERY_S = 0.1


class Injector:
    """See the module docstring."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.home = tuple(float(x) for x in args.home.split(",")) if args.home else None
        self.conn = mavutil.mavlink_connection(
            args.connect, source_system=INJECTOR_SYSID, source_component=INJECTOR_COMPID,
            dialect="ardupilotmega", autoreconnect=True,
        )  # fmt: skip
        self.traffic = None
        self.rng = np.random.default_rng(args.seed)
        self.truth = open(args.truth, "w", buffering=1) if args.truth else None  # noqa: SIM115
        self.t_s: float | None = None  # autopilot boot time of the last step
        self.next_truth_s = 0.0
        self.own: dict = {}
        self.mode, self.armed, self.seq = "", False, -1
        self.texts: list[str] = []  # the autopilot's STATUSTEXT since the last truth record
        self.autopilot: tuple[int, int] | None = None
        self.stop = False
        self.next_heartbeat = 0.0
        self.next_request = 0.0

    def _lla_to_enu(self, lat: float, lon: float, alt: float) -> np.ndarray:
        return np.array(pymap3d.geodetic2enu(lat, lon, alt, *self.home))

    def _enu_to_lla(self, enu: np.ndarray) -> tuple[float, float, float]:
        lat, lon, alt = pymap3d.enu2geodetic(enu[0], enu[1], enu[2], *self.home)
        return float(lat), float(lon), float(alt)

    def run(self) -> int:
        announced = False
        while not self.stop:
            now = time.monotonic()
            if now >= self.next_heartbeat:
                self.next_heartbeat = now + 1.0
                self.conn.mav.heartbeat_send(MAV_TYPE_ADSB, 8, 0, 0, 4)
            if self.autopilot is not None and now >= self.next_request:
                self.next_request = now + 1.0
                if not self.own:  # GLOBAL_POSITION_INT at 10 Hz on this link
                    self.conn.mav.command_long_send(*self.autopilot, 511, 0, 33, 1e5, 0, 0, 0, 0, 0)
                if self.home is None:  # HOME_POSITION, as the companion asks for it
                    self.conn.mav.command_long_send(*self.autopilot, 512, 0, 242, 0, 0, 0, 0, 0, 0)
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            self._handle(msg)
            if self.home is not None and self.traffic is None and self.args.traffic:
                self.traffic = tr.load_traffic(self.args.traffic, self._lla_to_enu)
            if self.autopilot is not None and self.home is not None and not announced:
                print("READY", flush=True)
                announced = True
        if self.truth is not None:
            self.truth.close()
        return 0

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT" and msg.autopilot != 8 and src[1] == 1 and self.autopilot is None:
            self.autopilot = src
        if self.autopilot is None or src != self.autopilot:
            return
        if kind == "HEARTBEAT":
            self.mode = mavutil.mode_string_v10(msg)
            self.armed = bool(msg.base_mode & 0x80)
        elif kind == "HOME_POSITION" and self.home is None:
            self.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        elif kind == "MISSION_CURRENT":
            self.seq = int(msg.seq)
        elif kind == "STATUSTEXT":
            self.texts.append(msg.text.rstrip("\x00") if isinstance(msg.text, str) else "")
        elif kind == "GLOBAL_POSITION_INT" and self.home is not None:
            lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
            enu = self._lla_to_enu(lat, lon, alt)
            self.own = {
                "lat": round(lat, 8),
                "lon": round(lon, 8),
                "alt_m": round(alt, 3),
                "enu_m": [round(float(x), 3) for x in (*enu[:2], msg.relative_alt * 1e-3)],
                "vel_enu_mps": [msg.vy * 0.01, msg.vx * 0.01, -msg.vz * 0.01],
                "mode": self.mode,
                "armed": self.armed,
                "mission_seq": self.seq,
            }
            if self.armed and msg.relative_alt > 1000 and self.traffic is not None:
                self.traffic.took_off(msg.time_boot_ms * 1e-3)
            self._advance(msg.time_boot_ms * 1e-3)

    def _advance(self, boot_s: float) -> None:
        """Step the intruders to the autopilot's time, send their reports, write the truth."""
        if self.t_s is None:
            self.t_s = boot_s
        while self.t_s + STEP_S <= boot_s:
            self.t_s += STEP_S
            self._step(self.t_s)
            if self.truth is not None and self.t_s >= self.next_truth_s:
                self.next_truth_s = self.t_s + TRUTH_EVERY_S - 1e-9
                self._write_truth(self.t_s)

    def _step(self, boot_s: float) -> None:
        if self.traffic is None:
            return
        t = self.traffic.time(boot_s)
        if t is None:
            return
        for intr in self.traffic.intruders:
            if not intr.active(t):
                continue
            intr.step(t, STEP_S, self.rng)
            if intr.kind == "mavlink" and t >= intr.next_heartbeat_s:
                intr.next_heartbeat_s += 1.0
                self._send_as(intr.sysid, self.conn.mav.heartbeat_encode(2, 0, 0x59, 0, 4))
            if not intr.report_due(t):
                continue
            if intr.kind == "adsb":
                r = tr.adsb_report(intr, t, self.rng, self._enu_to_lla)
                self.conn.mav.adsb_vehicle_send(
                    r["ICAO_address"], r["lat"], r["lon"], r["altitude_type"], r["altitude"],
                    r["heading"], r["hor_velocity"], r["ver_velocity"], r["callsign"],
                    r["emitter_type"], r["tslc"], r["flags"] & ~0x40, r["squawk"],
                )  # fmt: skip
            else:
                pos, vel = tr.noisy_state(intr, self.rng)
                lat, lon, alt = self._enu_to_lla(pos)
                self._send_as(intr.sysid, self.conn.mav.global_position_int_encode(
                    int(t * 1000), int(round(lat * 1e7)), int(round(lon * 1e7)),
                    int(round(alt * 1000)), int(round(pos[2] * 1000)), int(round(vel[1] * 100)),
                    int(round(vel[0] * 100)), int(round(-vel[2] * 100)), tr.heading_cdeg(vel),
                ))  # fmt: skip

    def _send_as(self, sysid: int, msg) -> None:
        mav = self.conn.mav
        old = mav.srcSystem, mav.srcComponent
        mav.srcSystem, mav.srcComponent = sysid, 1
        try:
            mav.send(msg)
        finally:
            mav.srcSystem, mav.srcComponent = old

    def _write_truth(self, boot_s: float) -> None:
        if not self.own:
            return
        rec = {"t_sim_s": round(boot_s, 3), "time_unix": round(time.time(), 3),
               "ownship": self.own, "intruders": {}, "statustext": self.texts}  # fmt: skip
        self.texts = []
        t = self.traffic.time(boot_s) if self.traffic is not None else None
        for intr in self.traffic.intruders if t is not None else []:
            if not intr.active(t):
                continue
            lat, lon, alt = self._enu_to_lla(intr.pos)
            rec["intruders"][intr.ident] = {
                "lat": round(lat, 8), "lon": round(lon, 8), "alt_m": round(alt, 3),
                "enu_m": [round(float(x), 3) for x in intr.pos],
                "vel_enu_mps": [round(float(x), 3) for x in intr.vel],
            }  # fmt: skip
        self.truth.write(json.dumps(rec) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sitl_tests.sim.inject", description=__doc__)
    p.add_argument("--connect", required=True, help="the autopilot's second link")
    p.add_argument("--home", help="LAT,LON,ALT of the ENU origin (default: the vehicle's home)")
    p.add_argument("--traffic", help="traffic JSON file")
    p.add_argument("--truth", help="truth JSON-lines file")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    inj = Injector(args)

    def _stop(*_: object) -> None:
        inj.stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    return inj.run()


if __name__ == "__main__":
    sys.exit(main())
