"""`ccrrt companion`: plan, upload, monitor and replan a mission on a real or simulated vehicle.

    ccrrt companion --connect udpin:0.0.0.0:14550 --goal -35.3578,149.1652,30 --fly

Every option can also be set in the TOML configuration (``--config``); options given on the
command line override the file. ALT of ``--goal`` is relative to home (metres).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import sys

from companion.airspace import AirspaceError
from companion.argv import join_negative_values, parse_lat_lon_alt
from companion.config import CompanionConfig, ConfigError, load_config, validate
from companion.guidance.runner import Companion, StopRequested

# (option, config section, field) for every option that overrides the configuration.
_OVERRIDES = [
    ("connect", "link", "connect"),
    ("risk", "planning", "risk_delta"),
    ("protected_radius", "planning", "protected_radius_m"),
    ("speed", "planning", "cruise_speed_mps"),
    ("alt", "planning", "alt_rel_m"),
    ("plan_budget", "planning", "time_budget_s"),
    ("final", "mission", "final_action"),
    ("uploader", "mission", "uploader"),
    ("no_path_action", "loop", "no_path_action"),
    ("event_log", "loop", "event_log"),
    ("duration", "loop", "max_duration_s"),
    ("signing_key", "link", "signing_key_file"),
]


def build_parser(prog: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    p.add_argument("--connect", help="MAVProxy-style connection string (udpin:/udpout:/tcp:...)")
    p.add_argument(
        "--goal",
        help="LAT,LON,ALT (degrees, metres above home); default: the last "
        "position item of the mission already on the vehicle",
    )
    p.add_argument("--risk", type=float, metavar="DELTA", help="risk bound Delta per time step")
    p.add_argument(
        "--protected-radius",
        type=float,
        metavar="M",
        help="horizontal separation that counts as a collision (default 50 m)",
    )
    p.add_argument("--speed", type=float, metavar="M/S", help="cruise speed")
    p.add_argument("--alt", type=float, metavar="M", help="route altitude above home")
    p.add_argument("--plan-budget", type=float, metavar="S", help="planning time per plan")
    p.add_argument("--final", choices=("land", "loiter", "rtl"), help="what to do at the goal")
    p.add_argument("--uploader", choices=("pymavlink", "mavsdk"))
    p.add_argument(
        "--no-path-action",
        choices=("hold", "rtl", "rally"),
        help="safe action while no feasible route exists (rally: the nearest of the vehicle's "
        "rally points that a checked straight route reaches)",
    )
    p.add_argument("--event-log", metavar="FILE", help="JSON-lines log of plans and uploads")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S wall seconds")
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key file")
    p.add_argument(
        "--fly",
        action="store_true",
        default=None,
        help="arm, take off and start the mission after the first upload",
    )
    p.add_argument("--config", metavar="FILE", help="TOML configuration")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def configure(args: argparse.Namespace) -> CompanionConfig:
    """The configuration file's values with the command line's on top; ConfigError if bad."""
    cfg = load_config(args.config)
    for option, section, name in _OVERRIDES:
        value = getattr(args, option)
        if value is not None:
            cfg = dataclasses.replace(
                cfg, **{section: dataclasses.replace(getattr(cfg, section), **{name: value})}
            )
    if args.fly:
        cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, fly=True))
    validate(cfg, "command line")
    return cfg


def main(argv: list[str] | None = None, prog: str | None = None, command: str | None = None) -> int:
    argv = join_negative_values(list(sys.argv[1:] if argv is None else argv), {"--goal"})
    parser = build_parser(prog or "ccrrt companion")
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        cfg = configure(args)
        goal = parse_lat_lon_alt(args.goal) if args.goal else None
    except (ConfigError, ValueError) as exc:
        print(f"{parser.prog}: {exc}", file=sys.stderr)
        return 2
    companion = Companion(cfg, goal)
    stopped_by: list[int] = []

    def on_signal(signum: int, _frame: object) -> None:
        """SIGINT, SIGTERM: stop within 2 s whatever the phase (runner.Companion.stop)."""
        if stopped_by:
            return  # stopping already; it takes well under 2 s
        stopped_by.append(signum)
        companion.stop()
        if companion.connecting:
            raise StopRequested(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        stats = companion.run()
    except AirspaceError as exc:  # a goal the fence forbids, or a fence that cannot be used
        print(f"{parser.prog}: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - a clear last word, the traceback with -v
        logging.getLogger(__name__).debug("fatal", exc_info=True)
        print(f"{parser.prog}: {exc}", file=sys.stderr)
        return 1
    if stopped_by:
        name = signal.Signals(stopped_by[0]).name
        print(f"{parser.prog}: stopped by {name}; the vehicle: {companion.left}", file=sys.stderr)
        return 128 + stopped_by[0]
    print(
        f"goal reached: {stats.reached_goal}; plans {stats.plans}, replans {stats.replans}, "
        f"uploads {stats.uploads}"
    )
    if cfg.loop.event_log:
        print(f"audit the uploads: ccrrt audit {cfg.loop.event_log}")
    return 0 if stats.reached_goal else 1
