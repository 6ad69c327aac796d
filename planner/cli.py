"""`ccrrt plan`, `ccrrt validate`, `ccrrt optimum` and `ccrrt figures`.

Exit status: 0 with a path, 3 with no path, 2 for bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from planner.rrt import PlannerConfig, PlanResult, plan
from planner.scenario import Scenario, ScenarioError, load_scenario

EXIT_OK, EXIT_BAD_INPUT, EXIT_NO_PATH = 0, 2, 3


def _add_planning_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", required=True, help="'paper' or a .json / .toml scenario file")
    p.add_argument("--algorithm", choices=("rrtstar", "rrt"), default="rrtstar")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--iterations",
        type=int,
        default=None,
        help="iteration limit (default 20000, or unlimited with --time-budget)",
    )
    p.add_argument(
        "--time-budget",
        type=float,
        default=None,
        metavar="S",
        help="wall-clock limit in seconds; whichever limit comes first",
    )
    p.add_argument("--speed", type=float, default=1.0, help="cruise speed, m/s (arrival times)")
    p.add_argument("--dt", type=float, default=0.5, help="moving-obstacle check step, s")
    p.add_argument("--eta", type=float, default=None, help="max steer step, m")
    p.add_argument(
        "--model",
        choices=("single", "double"),
        default="single",
        help="vehicle model: single integrator (straight legs) or double integrator",
    )
    p.add_argument(
        "--max-accel", type=float, default=1.0, help="double integrator: |u| bound, m/s^2"
    )
    p.add_argument(
        "--penalty-weight", type=float, default=0.0, help="Eq. 5 penalty weight (0: off)"
    )
    p.add_argument("--penalty-scale", type=float, default=1.0, help="Eq. 5 penalty length scale, m")
    p.add_argument("--no-shortcut", action="store_true", help="return the raw tree path")


def _config(args: argparse.Namespace) -> PlannerConfig:
    iterations = args.iterations
    if iterations is None:
        iterations = 10**9 if args.time_budget is not None else 20_000
    return PlannerConfig(
        algorithm=args.algorithm,
        iterations=iterations,
        time_budget_s=args.time_budget,
        seed=args.seed,
        eta=args.eta,
        speed_mps=args.speed,
        dt_s=args.dt,
        penalty_weight=args.penalty_weight,
        penalty_scale_m=args.penalty_scale,
        shortcut=not args.no_shortcut,
        max_nodes=min(iterations + 1, 2_000_000),
    )


def _run_plan(scenario: Scenario, args: argparse.Namespace) -> PlanResult:
    from planner.warmup import warm_up

    warm_up()  # compile (or load) every kernel now: the budget is for planning, not compiling
    cfg = _config(args)
    if args.model == "double":
        from planner.kinodynamic import DoubleIntegrator, plan_kinodynamic

        return plan_kinodynamic(
            scenario, cfg, DoubleIntegrator(args.speed, args.max_accel, args.dt)
        )
    return plan(scenario, cfg)


def _summary(name: str, r: PlanResult) -> str:
    if not r.feasible:
        return f"{name}: no path: {r.reason}"
    return (
        f"{name}: path of {len(r.path)} points, cost {r.cost:.4f} m (raw tree {r.raw_cost:.4f} m), "
        f"objective {r.objective:.4f} s, {r.iterations} iterations, {r.nodes} nodes, "
        f"{r.time_s:.3f} s, risk bound {r.delta:.4g}"
    )


def _write_json(path: str | None, doc: dict) -> None:
    if path:
        Path(path).write_text(json.dumps(doc, indent=2) + "\n")


def cmd_plan(args: argparse.Namespace, scenario: Scenario) -> int:
    result = _run_plan(scenario, args)
    print(_summary(f"{args.algorithm} seed {args.seed}", result))
    doc = result.to_json()
    doc["times_s"] = result.times_s.tolist()
    doc["speed_mps"] = args.speed
    _write_json(args.json, doc)
    if args.plot:
        from planner.figures import plot_plan

        title = f"CC-{'RRT*' if args.algorithm == 'rrtstar' else 'RRT'}, seed {args.seed}"
        plot_plan(scenario, result, args.plot, title)
    return EXIT_OK if result.feasible else EXIT_NO_PATH


def _progress(done: int, total: int) -> None:
    width = 40
    filled = int(width * done / max(total, 1))
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} samples")
    if done >= total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def cmd_validate(args: argparse.Namespace, scenario: Scenario) -> int:
    from planner.montecarlo import monte_carlo_risk

    if args.plan:
        try:
            doc = json.loads(Path(args.plan).read_text())
            path = np.asarray(doc["path"], dtype=float).reshape(-1, 2)
            times = np.asarray(doc["times_s"], dtype=float)
        except (OSError, ValueError, KeyError) as exc:
            print(f"ccrrt validate: cannot read plan {args.plan}: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        if not doc.get("feasible") or len(path) < 2 or len(times) != len(path):
            print(f"ccrrt validate: plan {args.plan} has no feasible path", file=sys.stderr)
            return EXIT_NO_PATH
    else:
        result = _run_plan(scenario, args)
        print(_summary(f"{args.algorithm} seed {args.seed}", result))
        if not result.feasible:
            return EXIT_NO_PATH
        path, times = result.path, result.times_s
    progress = _progress if sys.stderr.isatty() else None
    est = monte_carlo_risk(scenario, path, times, args.samples, args.seed, progress=progress)
    doc = est.to_dict()
    lo, hi = doc["ci95"]
    print(
        f"empirical P(collision) = {doc['p_collision']:.5f} (95 % CI {lo:.5f} .. {hi:.5f}) "
        f"over {doc['samples']} samples; bound Delta = {doc['bound']:.4g}"
    )
    for ob in doc["per_obstacle"]:
        lo, hi = ob["ci95"]
        print(
            f"  {ob['name']}: p = {ob['p']:.5f} (95 % CI {lo:.5f} .. {hi:.5f}), "
            f"alpha = {ob['alpha']:.4g}"
        )
        where = "time step" if ob["moving"] else "path point"
        print(f"    worst per-{where} p = {ob['p_step_max']:.5f} (the bound is per instant)")
    if doc["p_point_max"] is not None:
        print(f"worst P(collision) at one path point = {doc['p_point_max']:.5f}")
    _write_json(args.json, doc)
    return EXIT_OK


def cmd_optimum(args: argparse.Namespace, scenario: Scenario) -> int:
    from planner.optimum import reference_optimum

    try:
        opt = reference_optimum(scenario)
    except ValueError as exc:
        print(f"ccrrt optimum: {exc}", file=sys.stderr)
        return EXIT_NO_PATH
    print(f"{opt.cost_to_region:.4f}")
    print(
        f"reference optimum: {opt.cost_to_region:.4f} m to the goal region, "
        f"{opt.cost_to_goal:.4f} m to the goal point",
        file=sys.stderr,
    )
    return EXIT_OK


def cmd_figures(args: argparse.Namespace, scenario: Scenario) -> int:
    from planner.figures import write_paper_figures

    # The figures show what each tree found (no shortcutting), as the paper's Figs. 2-5 do.
    cfg = dict(iterations=args.iterations, seed=args.seed, shortcut=False)
    star = plan(scenario, PlannerConfig(algorithm="rrtstar", **cfg))
    plain = plan(scenario, PlannerConfig(algorithm="rrt", **cfg))
    for name, r in (("CC-RRT*", star), ("CC-RRT", plain)):
        print(_summary(name, r))
    for f in write_paper_figures(args.dir, star, plain, scenario):
        print(f"wrote {f}")
    return EXIT_OK if star.feasible and plain.feasible else EXIT_NO_PATH


def build_parser(prog: str, command: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog)
    if command == "plan":
        p.description = "Plan a path with CC-RRT* or CC-RRT and print a one-line summary."
        _add_planning_options(p)
        p.add_argument("--json", metavar="FILE", help="write the plan as JSON")
        p.add_argument("--plot", metavar="FILE", help="write the tree and path as PNG")
    elif command == "validate":
        p.description = "Monte Carlo estimate of a plan's collision probability against its bound."
        _add_planning_options(p)
        p.add_argument("--plan", metavar="FILE", help="a `ccrrt plan --json` file (else plan one)")
        p.add_argument("--samples", type=int, default=100_000)
        p.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    elif command == "optimum":
        p.description = "Print the reference optimum path length (static scenarios)."
        p.add_argument("--scenario", required=True)
    elif command == "figures":
        p.description = "Write the paper's Figs. 1-5 as PNG files into DIR."
        p.add_argument("dir", metavar="DIR")
        p.add_argument("--scenario", default="paper")
        p.add_argument("--seed", type=int, default=1)
        p.add_argument("--iterations", type=int, default=3000)
    return p


COMMANDS = {
    "plan": cmd_plan,
    "validate": cmd_validate,
    "optimum": cmd_optimum,
    "figures": cmd_figures,
}


def main(argv: list[str] | None = None, prog: str | None = None, command: str | None = None) -> int:
    """Entry point for the planner's subcommands (see ``companion.cli``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if command is None:
        if not argv or argv[0] not in COMMANDS:
            print(f"usage: python -m planner.cli {{{','.join(COMMANDS)}}} ...", file=sys.stderr)
            return EXIT_BAD_INPUT
        command, argv = argv[0], argv[1:]
    parser = build_parser(prog or f"ccrrt {command}", command)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return EXIT_OK if exc.code == 0 else EXIT_BAD_INPUT
    try:
        scenario = load_scenario(args.scenario)
        if getattr(args, "samples", 1) < 1:
            raise ScenarioError(f"--samples must be >= 1, got {args.samples}")
        return COMMANDS[command](args, scenario)
    except ScenarioError as exc:
        print(f"{parser.prog}: bad scenario: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ValueError as exc:
        print(f"{parser.prog}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
