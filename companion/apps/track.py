"""``ccrrt track``: connect as the companion would and show the Kalman tracks of traffic.

    ccrrt track --connect udpin:0.0.0.0:14550 [--duration S] [--json FILE] [--config FILE.toml]

Shows a live table of tracks (id, source, ENU position, speed, heading, 1-sigma position error,
age) and the intake counters; on exit (end of ``--duration`` wall seconds, or Ctrl-C) writes
every track's estimate at one instant to ``--json`` (form: companion/traffic_service.py).
``--jsonl FILE`` also appends such a snapshot at every table refresh.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from companion.argv import join_negative_values, parse_lat_lon_alt
from companion.config import ConfigError, load_config
from companion.mavlink.link import LinkError, MavLink
from companion.traffic.service import TrafficService


def build_parser(prog: str | None) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=prog, description="Connect to an autopilot and show Kalman tracks of its traffic."
    )
    p.add_argument("--connect", help="MAVLink connection (udpin:/udpout:/tcp:HOST:PORT, DEV,BAUD)")
    p.add_argument("--duration", type=float, help="run this many wall seconds (default: Ctrl-C)")
    p.add_argument("--json", type=Path, help="write the tracks here on exit")
    p.add_argument("--jsonl", type=Path, help="append a snapshot here at every refresh")
    p.add_argument("--config", type=Path, help="TOML configuration ([link], [intake], [tracking])")
    p.add_argument("--reference", help="ENU origin LAT,LON,ALT (default: config, first fix)")
    p.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file")
    p.add_argument("--target-system", type=int, help="autopilot system id to accept")
    p.add_argument("--refresh", type=float, default=1.0, help="table refresh, wall s (1)")
    p.add_argument("--quiet", action="store_true", help="no live table")
    return p


def main(argv: list[str] | None = None, prog: str | None = None, command: str | None = None) -> int:
    """Run ``ccrrt track``; returns the exit code (0 ok, 1 no autopilot seen, 2 bad usage)."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(prog)
    args = parser.parse_args(join_negative_values(args_in, {"--reference"}))
    try:
        config = load_config(args.config)
        if args.connect:
            config.link.connect = args.connect
        if args.reference:
            parse_lat_lon_alt(args.reference)
            config.intake.reference = args.reference
        if args.signing_key:
            config.link.signing_key_file = str(args.signing_key)
        if args.target_system is not None:
            config.link.target_system = args.target_system
        if args.duration is not None and not args.duration > 0:
            raise ValueError(f"--duration must be > 0 seconds, got {args.duration}")
        if not args.refresh > 0:
            raise ValueError(f"--refresh must be > 0 seconds, got {args.refresh}")
        link = MavLink(config.link)
    except (ConfigError, ValueError) as exc:
        parser.error(str(exc))
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        link.start()
    except LinkError as exc:
        print(f"{parser.prog}: {exc}", file=sys.stderr)
        return 2
    service = TrafficService(config, link)
    out = sys.stdout
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        while deadline is None or time.monotonic() < deadline:
            wait = (
                args.refresh if deadline is None else min(args.refresh, deadline - time.monotonic())
            )
            time.sleep(max(wait, 0.0))  # the table's refresh period; the link runs on its thread
            snap = service.snapshot()
            if args.jsonl:
                with args.jsonl.open("a") as f:
                    f.write(json.dumps(snap) + "\n")
            if not args.quiet:
                show_table(service, snap, out)
    except KeyboardInterrupt:
        pass
    finally:
        snap = service.snapshot()
        link.close()
        if args.json:
            _write_atomically(args.json, json.dumps(snap, indent=1))
    if link.autopilot is None:
        print(f"{parser.prog}: no autopilot heartbeat on {config.link.connect}", file=sys.stderr)
        return 1
    return 0


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def show_table(service: TrafficService, snap: dict[str, Any], out: TextIO) -> None:
    """Print the live table of ``snap`` (clearing the screen on a terminal)."""
    link = service.link
    lines = []
    ap = link.autopilot
    if ap is None:
        state = "waiting for autopilot"
    else:
        alive = "alive" if link.autopilot_alive else "SILENT"
        state = f"autopilot sysid {ap.sysid} ({ap.flavor}) {alive}"
    lines.append(
        f"{state}   vehicle t {link.clock.now_s():.1f} s   tracks {len(snap['tracks'])} "
        f"(+ {len(snap['tentative'])} tentative, not yet confirmed)"
    )
    lines.append(
        f"{'id':<14} {'src':<7} {'E m':>8} {'N m':>8} {'U m':>7} {'spd m/s':>7} {'hdg':>5}"
        f" {'1sig m':>7} {'age s':>6}"
    )
    now_unix = snap["time_unix"]
    for tr in snap["tracks"]:
        track = service.manager.get(tr["id"])
        e, n, u = tr["enu_m"]
        ve, vn, _ = tr["vel_enu_mps"]
        speed = math.hypot(ve, vn)
        heading = math.degrees(math.atan2(ve, vn)) % 360.0
        sigma = math.sqrt(max(np.linalg.eigvalsh(np.array(tr["cov_en_m2"]))))
        source = track.source if track is not None else "?"
        up = "-" if u is None else f"{u:7.1f}"
        lines.append(
            f"{tr['id']:<14} {source:<7} {e:8.1f} {n:8.1f} {up:>7} {speed:7.1f} {heading:5.0f}"
            f" {sigma:7.1f} {now_unix - tr['last_update_unix']:6.1f}"
        )
    c = service.intake.counters
    dropped = ", ".join(f"{k} {v}" for k, v in sorted(c.dropped.items())) or "none"
    lines.append(f"intake: received {c.received}, accepted {c.accepted}, dropped: {dropped}")
    lc = link.counters
    lines.append(
        f"link: received {lc.received}, bad data {lc.bad_data}, bad signature {lc.bad_signature},"
        f" unsigned rejected {lc.unsigned_rejected}"
    )
    if out.isatty():
        out.write("\x1b[H\x1b[2J")
    out.write("\n".join(lines) + "\n\n")
    out.flush()


if __name__ == "__main__":
    sys.exit(main())
