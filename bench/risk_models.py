"""Risk models side by side: route length and Monte Carlo risk, same scenarios, same run.

Four ways to turn Delta into risk domains (``planner.chance``, ``planner.allocation``):
  ellipse            the paper's chi-square ellipse, Delta shared uniformly (Eq. 9-10);
  ellipse+IRA        the same domains, Delta re-shared by iterative risk allocation;
  halfplane          the half-plane (linear chance constraint) domain, uniform share;
  halfplane+IRA      both.
Each runs on the paper's scenario (its means and covariances, obstacles given a radius so that a
collision has a probability) and on random static scenarios. Per model: the exact shortest route
(``planner.optimum``, which hugs the domains: the worst case for the bound), CC-RRT* at a fixed
iteration count (median over seeds; IRA's allocation is found on the exact optimum and then
given to CC-RRT*), and a Monte Carlo of the exact route: the whole-route P(any collision) and
the worst P(collision) at one point of the route (what the bound promises per instant), with
95 % Clopper-Pearson intervals, next to the bound sum(alpha_i).

    python bench/risk_models.py [--random 6] [--samples 200000] [--seeds 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics

import numpy as np
from scipy.stats import binomtest

from planner.allocation import iterative_risk_allocation
from planner.chance import RISK_MODELS
from planner.montecarlo import monte_carlo_risk
from planner.obstacles import GaussianObstacle
from planner.optimum import reference_optimum
from planner.rrt import PlannerConfig, plan
from planner.scenario import Scenario, ScenarioError, build_scenario, paper_scenario

SIDES = 256
# Each risk model of planner.chance, with Delta shared uniformly and by IRA.
MODELS = tuple(f"{m}{ira}" for m in RISK_MODELS for ira in ("", "+IRA"))


def paper_with_radius(radius_m: float) -> Scenario:
    """The paper's section-5 obstacles (alpha 5 % each) with a collision radius."""
    sc = paper_scenario()
    obstacles = [dataclasses.replace(o, radius=radius_m) for o in sc.obstacles]
    return build_scenario(sc.bounds, sc.start, sc.goal, sc.goal_radius, obstacles, None)


def random_scenario(seed: int) -> Scenario | None:
    """Four rotated Gaussian obstacles between (0, 0) and (10, 10), radius 0.2-0.8 m, Delta 0.1
    shared by Eq. 10; None when the start or goal falls in a risk domain."""
    rng = np.random.default_rng(seed)
    obstacles = []
    for i in range(4):
        a = rng.uniform(0, np.pi)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        cov = rot @ np.diag(rng.uniform(0.05, 0.6, 2)) @ rot.T
        mean = rng.uniform(2, 8, 2)
        obstacles.append(GaussianObstacle(mean, cov, radius=rng.uniform(0.2, 0.8), name=f"o{i}"))
    try:
        return build_scenario([[-1, 11], [-1, 11]], [0, 0], [10, 10], 0.3, obstacles, 0.1)
    except ScenarioError:
        return None


def _optimum_path(sc: Scenario) -> np.ndarray | None:
    opt = reference_optimum(sc, SIDES)
    return opt.path if np.isfinite(opt.cost_to_region) else None


def model_scenario(sc: Scenario, model: str) -> Scenario | None:
    """The scenario under ``model`` (IRA: the allocation found on the exact optimum)."""
    base = dataclasses.replace(sc, risk_model=model.split("+")[0])
    if not model.endswith("+IRA"):
        return base
    alloc = iterative_risk_allocation(base, _optimum_path, rounds=8, beta=0.5)
    return None if alloc is None else alloc.scenario


def _length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def measure(sc: Scenario, samples: int, seeds: int) -> dict:
    """Per model: exact optimum length, CC-RRT* median cost, Monte Carlo of the exact route."""
    out = {}
    for model in MODELS:
        msc = model_scenario(sc, model)
        path = None if msc is None else _optimum_path(msc)
        if path is None:
            out[model] = None
            continue
        times = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        est = monte_carlo_risk(msc, path, times, samples, seed=1)
        worst = round(est.p_point_max * samples)
        ci = binomtest(worst, samples).proportion_ci(method="exact")
        rrt = [
            plan(msc, PlannerConfig(iterations=4000, seed=s, work_rate_hz=1.0))
            for s in range(seeds)
        ]
        out[model] = {
            "optimum_m": _length(path),
            "rrt_m": statistics.median([r.cost for r in rrt if r.feasible] or [float("nan")]),
            "p_path": est.p_collision,
            "p_path_ci": est.ci95,
            "p_point": est.p_point_max,
            "p_point_ci": (float(ci.low), float(ci.high)),
            "bound": est.bound,
            "alphas": msc.alphas,
        }
    return out


def _print(name: str, res: dict) -> None:
    base = res["ellipse"]["optimum_m"] if res["ellipse"] else float("nan")
    print(f"\n{name}")
    print(
        f"  {'model':<15}{'optimum m':>10}{'/ellipse':>9}{'CC-RRT* m':>10}"
        f"{'P(route)':>10}{'95 % CI':>18}{'P(point)':>10}{'95 % CI':>18}{'bound':>7}"
    )
    for model in MODELS:
        r = res[model]
        if r is None:
            print(f"  {model:<15} no route")
            continue
        lo, hi = r["p_path_ci"]
        plo, phi = r["p_point_ci"]
        print(
            f"  {model:<15}{r['optimum_m']:>10.3f}{r['optimum_m'] / base:>9.3f}{r['rrt_m']:>10.3f}"
            f"{r['p_path']:>10.4f}  {lo:.4f}-{hi:.4f}{r['p_point']:>10.4f}  {plo:.4f}-{phi:.4f}"
            f"{r['bound']:>7.3f}"
        )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--random", type=int, default=6, help="random scenarios (seeds 0..N-1)")
    p.add_argument("--samples", type=int, default=200_000, help="Monte Carlo samples per route")
    p.add_argument("--seeds", type=int, default=5, help="CC-RRT* seeds per model")
    args = p.parse_args()
    plan(paper_scenario(), PlannerConfig(iterations=200))  # compile first
    ratios = {m: [] for m in MODELS}
    cases = [("paper scenario, obstacle radius 0.1 m", paper_with_radius(0.1))]
    for s in range(args.random):
        sc = random_scenario(s)
        if sc is not None:
            cases.append((f"random scenario {s} (Delta 0.1)", sc))
    for name, sc in cases:
        res = measure(sc, args.samples, args.seeds)
        _print(name, res)
        for m in MODELS:
            if res[m] is not None and res["ellipse"] is not None:
                ratios[m].append(res[m]["optimum_m"] / res["ellipse"]["optimum_m"])
    print("\nmedian exact-optimum length over the ellipse model's, all scenarios:")
    for m in MODELS:
        print(f"  {m:<15}{statistics.median(ratios[m]):.4f}  (n = {len(ratios[m])})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
