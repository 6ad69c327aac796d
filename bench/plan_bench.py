"""Planner benchmark: ccrrt's CC-RRT* / CC-RRT next to OMPL in the same run, on two scenarios.

* ``paper``: the paper's scenario (four static Gaussian obstacles).
* ``zones``: the same obstacles and box with deterministic zones kept at a 0.2 m margin: a
  U-shaped exclusion zone across the direct route (open toward the start) and a flying area
  (inclusion zone) with its north-west part cut away. The optimum goes west of the first
  obstacle, bends round the flying area's reflex corner (0.4, 2.4), passes east of the second
  obstacle and round the U's two west corners, west of the fourth obstacle, to the goal.

Per scenario it prints the reference optimum (``planner.optimum``, exact from above; also at a
coarser resolution, to show its convergence) and, over N seeds (medians): time to first solution,
cost / optimum after each wall-clock budget (raw tree path, and after shortcutting), and
iterations per second. When the `ompl` Python bindings are importable, OMPL's RRT*,
InformedRRT* and RRT run on the same problem with a Python state-validity checker and an exact
Python motion validator (the same exact ellipse test and, with zones, the same exact zone
checks ``zones_point_ok`` / ``zones_segment_ok``), and the ratios are printed side by side.
OMPL's paths end at a state inside the goal disc (often the goal point); their cost is taken up
to where they first enter it (``cut_at_disc``), as ccrrt's paths end on the disc.

    python bench/plan_bench.py [--scenario paper|zones|both] [--seeds 20]
                               [--budgets 0.05 0.2 1.0] [--no-ompl]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time

import numpy as np

from planner.geometry import point_ellipse_distance, segment_hits
from planner.optimum import DEFAULT_SIDES, reference_optimum
from planner.rrt import PlannerConfig, plan
from planner.scenario import Scenario, build_scenario, paper_scenario
from planner.zones import Zone, zone_arrays, zones_point_ok, zones_segment_ok

COARSE_SIDES = 256  # the optimum's coarser resolution, printed to show its convergence


def zones_scenario() -> Scenario:
    """The paper scenario with a U-shaped exclusion zone and a flying area (module docstring)."""
    paper = paper_scenario()
    u = [[2.4, 6.0], [3.2, 6.0], [3.2, 6.8], [4.6, 6.8], [4.6, 6.0], [5.4, 6.0], [5.4, 7.4],
         [2.4, 7.4]]  # fmt: skip
    area = [[-1.8, -1.8], [9.8, -1.8], [9.8, 11.8], [0.4, 11.8], [0.4, 2.4], [-1.8, 2.4]]
    zones = [
        Zone("exclusion", polygon=np.array(u), name="U"),
        Zone("inclusion", polygon=np.array(area), name="flying area"),
    ]
    return build_scenario(paper.bounds, paper.start, paper.goal, paper.goal_radius,
                          paper.obstacles, None, zones=zones, zone_margin_m=0.2)  # fmt: skip


SCENARIOS = {"paper": paper_scenario, "zones": zones_scenario}


def run_ccrrt(sc: Scenario, algorithm: str, seeds: range, budgets: list[float]) -> dict:
    plan(sc, PlannerConfig(iterations=500, seed=0))  # compile / load the numba cache first
    first = [
        plan(
            sc,
            PlannerConfig(
                algorithm=algorithm, iterations=10**9, time_budget_s=5.0, seed=s, stop_on_first=True
            ),
        ).first_solution_s
        for s in seeds
    ]
    out = {"first_s": statistics.median(first), "raw": {}, "short": {}, "ips": {}}
    for b in budgets:
        runs = [
            plan(
                sc,
                PlannerConfig(
                    algorithm=algorithm,
                    iterations=10**9,
                    time_budget_s=b,
                    seed=s,
                    max_nodes=2_000_000,
                ),
            )
            for s in seeds
        ]
        out["raw"][b] = statistics.median(r.raw_cost for r in runs)
        out["short"][b] = statistics.median(r.cost for r in runs)
        out["ips"][b] = statistics.median(r.iterations / r.time_s for r in runs)
    return out


def cut_at_disc(points: np.ndarray, centre: np.ndarray, radius: float) -> float:
    """Length (m) of the polyline up to where it first enters the disc (as ccrrt's paths end:
    OMPL's end at a state inside it, often the goal point itself)."""
    total = 0.0
    for a, b in zip(points[:-1], points[1:], strict=True):
        d, f = b - a, a - centre
        if np.hypot(*f) <= radius:
            return total
        # |f + s d| = radius, smallest s in [0, 1]
        qa, qb, qc = d @ d, 2.0 * f @ d, f @ f - radius**2
        disc = qb * qb - 4.0 * qa * qc
        if qa > 0.0 and disc >= 0.0:
            s = (-qb - math.sqrt(disc)) / (2.0 * qa)
            if 0.0 <= s <= 1.0:
                return total + s * math.sqrt(qa)
        total += math.sqrt(qa)
    return total


def run_ompl(sc: Scenario, name: str, seeds: range, budgets: list[float]) -> dict | None:
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError:
        return None
    ou.setLogLevel(ou.LOG_NONE)
    cen = [o.mean for o in sc.obstacles]
    shp = [k * o.cov for o, k in zip(sc.obstacles, sc.thresholds, strict=True)]
    rad = [float(o.radius) for o in sc.obstacles]
    zones = zone_arrays(sc.zones, sc.zone_margin_m)

    def valid(state) -> bool:
        return zones_point_ok(zones, state[0], state[1]) and all(
            point_ellipse_distance(state[0], state[1], c[0], c[1], s[0, 0], s[0, 1], s[1, 1]) > r
            for c, s, r in zip(cen, shp, rad, strict=True)
        )

    class ExactMotion(ob.MotionValidator):
        def checkMotion(self, s1, s2, *rest) -> bool:  # noqa: N802 (OMPL's name)
            return zones_segment_ok(zones, s1[0], s1[1], s2[0], s2[1]) and not any(
                segment_hits(s1[0], s1[1], s2[0], s2[1], c[0], c[1], s[0, 0], s[0, 1], s[1, 1], r)
                for c, s, r in zip(cen, shp, rad, strict=True)
            )

    def solve(seed: int, budget: float, first_only: bool):
        ou.RNG.setSeed(seed + 1)
        space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        for i in range(2):
            bounds.setLow(i, float(sc.bounds[i, 0]))
            bounds.setHigh(i, float(sc.bounds[i, 1]))
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(valid)
        motion = ExactMotion(si)
        si.setMotionValidator(motion)
        si.setup()
        start, goal = space.allocState(), space.allocState()
        for i in range(2):
            start[i] = float(sc.start[i])
            goal[i] = float(sc.goal[i])
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(start, goal, float(sc.goal_radius))
        pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
        planner = getattr(og, name)(si)
        planner.setProblemDefinition(pdef)
        planner.setup()
        t0 = time.perf_counter()
        if first_only:
            # RRT*'s solution reaches the problem definition only when solve() returns, so
            # stop on the planner's own best cost becoming finite (checked every iteration).
            has_cost = hasattr(planner, "bestCost")
            deadline = t0 + budget

            def done() -> bool:
                if time.perf_counter() >= deadline:
                    return True
                if has_cost:
                    return math.isfinite(planner.bestCost().value())
                return pdef.hasExactSolution()

            planner.solve(ob.PlannerTerminationCondition(done))
        else:
            planner.solve(budget)
        elapsed = time.perf_counter() - t0
        if not pdef.hasExactSolution():
            return elapsed, np.inf, 0
        iters = planner.numIterations() if hasattr(planner, "numIterations") else 0
        path = pdef.getSolutionPath()
        pts = np.array(
            [[path.getState(k)[0], path.getState(k)[1]] for k in range(path.getStateCount())]
        )
        return elapsed, cut_at_disc(pts, sc.goal, sc.goal_radius), iters

    out = {
        "first_s": statistics.median(solve(s, 5.0, True)[0] for s in seeds),
        "raw": {},
        "ips": {},
    }
    for b in budgets:
        runs = [solve(s, b, False) for s in seeds]
        out["raw"][b] = statistics.median(r[1] for r in runs)
        out["ips"][b] = statistics.median(r[2] / r[0] for r in runs) if runs[0][2] else float("nan")
    return out


def bench(label: str, sc: Scenario, seeds: range, budgets: list[float], ompl: bool) -> None:
    """Print one scenario's table: the optimum, then ccrrt's and OMPL's rows (metres, seconds)."""
    opt = reference_optimum(sc).cost_to_region
    coarse = reference_optimum(sc, COARSE_SIDES).cost_to_region
    # The excess over the true optimum falls as 1/sides^2: at 4x the sides it is 1/16th.
    excess = (coarse - opt) / ((DEFAULT_SIDES / COARSE_SIDES) ** 2 - 1.0)
    print(
        f"{label} scenario, reference optimum {opt:.4f} m, {len(seeds)} seeds, medians\n"
        f"  optimum from above: {coarse:.6f} m at {COARSE_SIDES} sides, {opt:.6f} m at "
        f"{DEFAULT_SIDES}, so about {excess:.0e} m above the true optimum (1/sides^2)"
    )
    rows = [
        ("ccrrt CC-RRT*", run_ccrrt(sc, "rrtstar", seeds, budgets)),
        ("ccrrt CC-RRT", run_ccrrt(sc, "rrt", seeds, budgets)),
    ]
    if ompl:
        for name in ("RRTstar", "InformedRRTstar", "RRT"):
            res = run_ompl(sc, name, seeds, budgets)
            if res is None:
                print("(ompl not importable: `pip install ompl` to compare)")
                break
            rows.append((f"OMPL {name}", res))
    head = f"{'planner':<22}{'first sol':>10}"
    for b in budgets:
        head += f"{f'c/opt@{b:g}s':>14}{'(shortcut)':>11}{'it/s':>9}"
    print(head)
    for name, r in rows:
        line = f"{name:<22}{r['first_s'] * 1e3:>8.2f}ms"
        for b in budgets:
            short = r.get("short", {}).get(b)
            line += f"{r['raw'][b] / opt:>14.4f}"
            line += f"{short / opt:>11.4f}" if short is not None else f"{'-':>11}"
            line += f"{r['ips'][b]:>9.0f}"
        print(line)
    base = rows[0][1]
    for name, r in rows[2:]:
        print(
            f"ratio ccrrt CC-RRT* / {name}: first solution time "
            f"{base['first_s'] / r['first_s']:.3f}, iterations/s "
            f"{base['ips'][budgets[-1]] / r['ips'][budgets[-1]]:.1f}x"
        )
    print()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", choices=[*SCENARIOS, "both"], default="both")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--budgets", type=float, nargs="+", default=[0.05, 0.2, 1.0])
    p.add_argument("--no-ompl", action="store_true")
    args = p.parse_args()
    names = list(SCENARIOS) if args.scenario == "both" else [args.scenario]
    for name in names:
        bench(name, SCENARIOS[name](), range(args.seeds), args.budgets, not args.no_ompl)
    sys.stdout.flush()
    os._exit(0)  # skip OMPL's nanobind leak report at interpreter exit


if __name__ == "__main__":
    raise SystemExit(main())
