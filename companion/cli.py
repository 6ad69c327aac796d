"""The `ccrrt` console script: one entry point, one module per subcommand.

Each subcommand lives in the module that owns it and exposes ``main(argv) -> int``; this file only
dispatches, importing the module lazily so that, e.g., ``ccrrt plan`` never loads pymavlink and
only ``ccrrt sim`` / ``demo`` / ``campaign`` load the simulated endpoint.
"""

from __future__ import annotations

import importlib
import sys

SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("planner.cli", "plan a path with CC-RRT* or CC-RRT"),
    "validate": ("planner.cli", "Monte Carlo check of a plan's risk bound"),
    "optimum": ("planner.cli", "reference optimum cost of a static scenario"),
    "figures": ("planner.cli", "write the paper's figures 1-5 as PNG"),
    "sim": ("sitl_tests.sim.server", "run the simulated MAVLink autopilot with traffic"),
    "track": ("companion.apps.track", "connect and show Kalman tracks of traffic"),
    "companion": ("companion.apps.run", "plan, upload, monitor and replan a mission"),
    "demo": ("companion.apps.demo", "simulated autopilot + traffic + companion, end to end"),
    "audit": ("companion.apps.audit", "re-check every route an event log says was uploaded"),
    "campaign": ("companion.apps.campaign", "encounter-model campaign, unequipped and equipped"),
}


def _usage() -> str:
    lines = ["usage: ccrrt <command> [options]", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_, help_) in SUBCOMMANDS.items()]
    lines += ["", "Run `ccrrt <command> --help` for a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``ccrrt <command> ...`` to the module owning the command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        print(f"ccrrt: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(SUBCOMMANDS[name][0])
    return int(module.main(rest, prog=f"ccrrt {name}", command=name) or 0)


if __name__ == "__main__":
    sys.exit(main())
