"""`ccrrt campaign`: encounter-model campaigns, each encounter flown unequipped and equipped.

    ccrrt campaign --encounters N --out DIR [--models rotorcraft fwse] [--address ADDR]
                   [--workers K] [--in-process] [--config FILE] [--max-s S]
    ccrrt campaign report DIR [--boot 2000]

Encounter ``i`` (0..N-1) is model ``models[i % len(models)]``'s encounter ``i``
(``sitl_tests.sim.encounters``), flown twice on the simulated autopilot in lock-step
(``flights``): unequipped (the straight mission, no companion) and equipped (the companion).
The pairs run as Ray tasks (``engine``), locally on every core by default, on a cluster with
``--address``; each record is appended to ``DIR/results.jsonl`` as it comes, so running the same
command again resumes. The report (``report``) prints the table (NMAC, LoWC and loss of the
protected radius, the weighted ratios with their bootstrap intervals, the time cost) and draws
``DIR/report.png``.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from companion.config import ConfigError, load_config


def _report(argv: list[str], prog: str) -> int:
    from companion.apps.campaign import report
    from companion.apps.campaign.engine import read_results

    p = argparse.ArgumentParser(prog=f"{prog} report", description="the campaign's table and plots")
    p.add_argument("dir", help="the campaign's --out folder")
    p.add_argument("--boot", type=int, default=2000, help="bootstrap resamples per interval")
    args = p.parse_args(argv)
    folder = Path(args.dir)
    records = read_results(folder)
    if not records:
        print(f"{p.prog}: no records in {folder / 'results.jsonl'}", file=sys.stderr)
        return 2
    print(report.table(records, args.boot))
    print()
    print(report.cost_text(records))
    report.plot(records, folder / "report.png", args.boot)
    report.write_parquet(records, folder / "results.parquet")
    print(f"plots: {folder / 'report.png'}; table: {folder / 'results.parquet'}")
    return 0


def main(argv: list[str] | None = None, prog: str | None = None, command: str | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    prog = prog or "ccrrt campaign"
    if argv[:1] == ["report"]:
        return _report(argv[1:], prog)
    from companion.apps.campaign import engine
    from companion.apps.campaign.pair import MODELS
    from sitl_tests.sim.encounters import MODELS as SHIPPED

    p = argparse.ArgumentParser(
        prog=prog, description=__doc__.splitlines()[0].split(": ", 1)[1],
        epilog=f"{prog} report DIR: the table and the plots of DIR's records",
    )  # fmt: skip
    p.add_argument("--encounters", type=int, required=True, help="encounters 0..N-1")
    p.add_argument("--out", required=True, help="folder of the records (resumed when it has some)")
    p.add_argument("--models", nargs="+", default=list(MODELS), choices=sorted(SHIPPED))
    p.add_argument("--address", help="a running Ray cluster's address (ray start --head)")
    p.add_argument("--workers", type=int, help="local Ray: CPUs to use (default: all)")
    p.add_argument("--in-process", action="store_true", help="no Ray: one pair after another here")
    p.add_argument("--config", metavar="FILE", help="companion TOML configuration")
    p.add_argument("--max-s", type=float, default=400.0, help="sim seconds per flight at most")
    p.add_argument("-v", "--verbose", action="store_true")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")  # fmt: skip
    if args.encounters < 1:
        p.error("--encounters must be >= 1")
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    folder = Path(args.out)
    models = tuple(args.models)
    try:
        engine.check_settings(folder, engine.settings_of(models, cfg, args.max_s))
    except ValueError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    ids = engine.todo(folder, args.encounters)
    done = engine.read_results(folder)
    print(f"{len(done)} pairs on record in {folder}, {len(ids)} to fly", flush=True)
    progress = engine.Progress(len(ids), done)
    try:
        if args.in_process:
            failed = engine.run_in_process(folder, ids, models, cfg, args.max_s, progress.add)
        else:
            failed = engine.run_on_ray(folder, ids, models, cfg, args.max_s, args.address,
                                       args.workers, progress.add)  # fmt: skip
    finally:
        progress.close()
    if failed:
        print(f"{prog}: {failed} pairs failed (DIR/errors.jsonl); run again to fly them",
              file=sys.stderr)  # fmt: skip
    return _report([str(folder)], prog) if not failed else 1
