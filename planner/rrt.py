"""CC-RRT* and CC-RRT: the search driver, path extraction, re-validation and shortcutting.

``plan`` grows the compiled tree of ``planner.tree`` in chunks until the iteration count or the
wall-clock budget runs out, whichever comes first, extracts the cheapest path into the goal region,
re-validates it leg by leg at the times it is flown (``RiskChecker.path_free``), and optionally
shortcuts it (fewer, longer legs, each leg re-checked). A path that fails re-validation is never
returned: the result is then "no path" with the reason.

Units: ENU metres, seconds on the planner clock (t = 0 at the start state), speed in m/s. The
default vehicle model is a single integrator at the cruise speed, so each leg is straight and flown
at constant speed; ``planner.kinodynamic`` has the double integrator.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from planner import tree as T
from planner.risk import RiskChecker
from planner.scenario import Scenario


@dataclass(frozen=True)
class PlannerConfig:
    """Parameters of the search (metres, seconds)."""

    algorithm: str = "rrtstar"  # "rrtstar" (CC-RRT*) or "rrt" (CC-RRT)
    iterations: int = 20_000  # iteration limit
    time_budget_s: float | None = None  # wall-clock limit; whichever limit comes first
    seed: int = 0
    eta: float | None = None  # max steer step (m); default 1/8 of the bounds' diagonal
    gamma: float | None = None  # RRT* Near constant; default from Karaman & Frazzoli's bound
    goal_bias: float = 0.05
    informed: bool = True  # informed sampling once a solution exists (RRT* only)
    speed_mps: float = 1.0  # cruise speed: arrival time = path length / speed
    dt_s: float = 0.5  # time step of the moving-obstacle checks
    horizon_s: float | None = None  # prediction horizon; default 4 x diagonal / speed
    penalty_weight: float = 0.0  # Eq. 5 penalty weight (0: off)
    penalty_scale_m: float = 1.0  # Eq. 5 penalty length scale
    shortcut: bool = True  # shortcut the extracted path (each new leg re-checked)
    shortcut_rounds: int = 200
    shortcut_budget_s: float | None = None  # wall-clock limit on shortcutting (None: all rounds)
    stop_on_first: bool = False  # stop at the first solution (time-to-first-solution runs)
    refine_s: float | None = None  # after the first solution, improve it this long at most
    restart_s: float | None = None  # a search without a solution after this long starts afresh
    # CC-RRT* only: grow CC-RRT (no choose-parent, no rewiring) until the first solution.
    explore_first: bool = False
    max_nodes: int = 400_000
    # Budgets (time_budget_s, refine_s, restart_s, shortcut_budget_s) on the wall clock (None),
    # or counted in work, as work units / work_rate_hz seconds (a unit: one tree iteration or
    # one leg checked while shortcutting): then the same seed gives the same path on any machine.
    work_rate_hz: float | None = None

    def __post_init__(self) -> None:
        if self.algorithm not in ("rrtstar", "rrt"):
            raise ValueError(f"algorithm must be 'rrtstar' or 'rrt', got {self.algorithm!r}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        if self.time_budget_s is not None and not self.time_budget_s > 0:
            raise ValueError(f"time_budget_s must be > 0, got {self.time_budget_s}")
        if self.refine_s is not None and not self.refine_s >= 0:
            raise ValueError(f"refine_s must be >= 0, got {self.refine_s}")
        if self.restart_s is not None and not self.restart_s > 0:
            raise ValueError(f"restart_s must be > 0, got {self.restart_s}")
        if self.shortcut_budget_s is not None and not self.shortcut_budget_s >= 0:
            raise ValueError(f"shortcut_budget_s must be >= 0, got {self.shortcut_budget_s}")
        if not 0.0 <= self.goal_bias < 1.0:
            raise ValueError(f"goal_bias must lie in [0, 1), got {self.goal_bias}")
        if not self.speed_mps > 0.0:
            raise ValueError(f"speed_mps must be > 0, got {self.speed_mps}")
        if self.eta is not None and not self.eta > 0.0:
            raise ValueError(f"eta must be > 0, got {self.eta}")
        if self.work_rate_hz is not None and not self.work_rate_hz > 0.0:
            raise ValueError(f"work_rate_hz must be > 0, got {self.work_rate_hz}")


class BudgetClock:
    """Seconds of search for the budgets: wall time, or work done / ``work_rate_hz``."""

    def __init__(self, work_rate_hz: float | None = None) -> None:
        self.work_rate_hz = work_rate_hz
        self.work = 0
        self._t0 = time.perf_counter()

    def now(self) -> float:
        if self.work_rate_hz is None:
            return time.perf_counter() - self._t0
        return self.work / self.work_rate_hz

    def add(self, units: int) -> None:
        """Count ``units`` of work (iterations, legs checked)."""
        self.work += units


@dataclass
class Tree:
    """The search tree as plain arrays: node positions (N, 2) m, parent index (-1 at the root)."""

    pos: np.ndarray
    parent: np.ndarray
    cost: np.ndarray


@dataclass
class PlanResult:
    """Outcome of one planning call. ``path`` and ``times_s`` are empty when infeasible."""

    feasible: bool
    path: np.ndarray  # (N, 2) metres, start to a point in the goal region
    times_s: np.ndarray  # (N,) arrival times on the planner clock
    cost: float  # path length, m
    objective: float  # J of Eq. 5: time to goal + penalty, s
    iterations: int
    nodes: int
    time_s: float  # planning wall time
    first_solution_s: float | None
    first_solution_iter: int | None
    raw_cost: float | None  # path length before shortcutting
    alpha: list[float]
    delta: float
    reason: str | None
    tree: Tree | None = field(default=None, repr=False)
    clock_s: float = 0.0  # the budget clock's seconds used: wall, or work / work_rate_hz

    @classmethod
    def infeasible(cls, reason: str, **common) -> PlanResult:
        """ "No path", with the reason; never a path that fails its checks."""
        return cls(
            False,
            np.zeros((0, 2)),
            np.zeros(0),
            math.inf,
            math.inf,
            raw_cost=None,
            reason=reason,
            **common,
        )

    def to_json(self) -> dict:
        """The `ccrrt plan --json` document."""
        return {
            "feasible": self.feasible,
            "path": self.path.tolist(),
            "cost": self.cost if self.feasible else None,
            "objective": self.objective if self.feasible else None,
            "iterations": self.iterations,
            "nodes": self.nodes,
            "time_s": self.time_s,
            "alpha": self.alpha,
            "delta": self.delta,
            "reason": self.reason,
        }


def default_eta(scenario: Scenario) -> float:
    return float(np.hypot(*np.diff(scenario.bounds, axis=1).ravel()) / 8.0)


def default_gamma(scenario: Scenario) -> float:
    """gamma > 2 (1 + 1/d)^(1/d) (mu(X_free) / zeta_d)^(1/d), d = 2, with mu(X_free) <= box area."""
    area = float(np.prod(np.diff(scenario.bounds, axis=1)))
    return 1.1 * 2.0 * math.sqrt(1.5) * math.sqrt(area / math.pi)


def path_times(points: np.ndarray, speed_mps: float, t0_s: float = 0.0) -> np.ndarray:
    """Arrival time (s) at each vertex flying the polyline at constant speed from t0_s."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return t0_s + np.concatenate([[0.0], np.cumsum(seg)]) / speed_mps


def path_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


class _Search:
    """Tree state arrays and the compiled kernel's arguments, for one planning call."""

    def __init__(self, scenario: Scenario, cfg: PlannerConfig, checker: RiskChecker) -> None:
        self.scenario = scenario
        self.cfg = cfg
        self.checker = checker
        cap = int(min(cfg.max_nodes, cfg.iterations + 1))
        self.lo = np.ascontiguousarray(scenario.bounds[:, 0], dtype=float)
        self.hi = np.ascontiguousarray(scenario.bounds[:, 1], dtype=float)
        self.pos = np.zeros((cap, 2))
        self.parent = np.full(cap, -1, dtype=np.int64)
        self.cost = np.zeros(cap)
        self.length = np.zeros(cap)
        self.child_head = np.full(cap, -1, dtype=np.int64)
        self.sib_next = np.full(cap, -1, dtype=np.int64)
        self.goals = np.zeros(cap, dtype=np.int64)
        self.head = np.full(T.MAX_CELLS, -1, dtype=np.int64)
        self.nxt = np.full(cap, -1, dtype=np.int64)
        self.ints = np.zeros(8, dtype=np.int64)
        self.ints[T.I_FIRST_ITER] = -1
        self.flt = np.array([0.0, np.inf])
        self.near_buf = np.zeros(4096, dtype=np.int64)
        self.near_cost = np.zeros(4096)
        self.stack = np.zeros(cap, dtype=np.int64)
        self.buf_node = np.zeros(cap, dtype=np.int64)
        self.buf_cost = np.zeros(cap)
        self.buf_len = np.zeros(cap)
        self.pos[0] = scenario.start
        self.ints[T.I_NODES] = 1
        self.eta = cfg.eta or default_eta(scenario)
        self.gamma = cfg.gamma or default_gamma(scenario)
        T._rebuild_grid(
            self.pos, self.ints, self.flt, self.lo, self.hi, self.head, self.nxt, self.eta
        )
        if (
            T.goal_entry(*scenario.start, *scenario.start, *scenario.goal, scenario.goal_radius)
            >= 0
        ):
            self.goals[0] = 0
            self.ints[T.I_GOALS] = 1
            self.flt[T.F_BEST] = 0.0

    def run(self, n_iter: int, stop_on_first: bool) -> None:
        cfg, sc = self.cfg, self.scenario
        # explore_first: with moving obstacles, choosing the cheapest parent and rewiring give
        # every node its earliest arrival, and a tree whose early arrivals meet an intruder's
        # crossing seldom finds a route (on bench/replan_bench.py's replans, 3 of 40 CC-RRT*
        # searches of 3000 iterations did, against 35 of 40 CC-RRT ones). Exploring without
        # rewiring keeps later arrivals in the tree; once a route exists, rewiring (which keeps
        # every subtree feasible) only shortens it.
        rewire = cfg.algorithm == "rrtstar" and not (
            cfg.explore_first and self.best_cost_s == np.inf
        )
        T.run_iterations(
            n_iter,
            stop_on_first,
            rewire,
            cfg.informed and cfg.algorithm == "rrtstar",
            self.lo,
            self.hi,
            sc.start,
            sc.goal,
            sc.goal_radius,
            cfg.goal_bias,
            self.eta,
            self.gamma,
            cfg.speed_mps,
            cfg.penalty_weight,
            cfg.penalty_scale_m,
            *self.checker.arrays(),
            self.pos,
            self.parent,
            self.cost,
            self.length,
            self.child_head,
            self.sib_next,
            self.goals,
            self.head,
            self.nxt,
            self.ints,
            self.flt,
            self.near_buf,
            self.near_cost,
            self.stack,
            self.buf_node,
            self.buf_cost,
            self.buf_len,
        )

    @property
    def iterations(self) -> int:
        return int(self.ints[T.I_ITERS])

    @property
    def nodes(self) -> int:
        return int(self.ints[T.I_NODES])

    @property
    def best_cost_s(self) -> float:
        return float(self.flt[T.F_BEST])

    def extract(self) -> np.ndarray | None:
        """Best path: root .. parent of the best goal node, then its entry point into the goal."""
        n_goals = int(self.ints[T.I_GOALS])
        if n_goals == 0:
            return None
        g, _ = T.best_goal_cost(
            self.pos,
            self.parent,
            self.cost,
            self.goals,
            n_goals,
            self.scenario.goal,
            self.scenario.goal_radius,
            self.cfg.speed_mps,
        )
        if g < 0:
            return None
        chain = [g]
        while self.parent[chain[-1]] >= 0:
            chain.append(int(self.parent[chain[-1]]))
        pts = self.pos[chain[::-1]].copy()
        if len(pts) >= 2:
            s = T.goal_entry(*pts[-2], *pts[-1], *self.scenario.goal, self.scenario.goal_radius)
            if 0.0 <= s < 1.0:
                pts[-1] = pts[-2] + s * (pts[-1] - pts[-2])
        return pts


def _free(
    cand: np.ndarray,
    checker: RiskChecker,
    speed_mps: float,
    leg: int,
    a: np.ndarray,
    b: np.ndarray,
    clock: BudgetClock | None = None,
) -> bool:
    """Is ``cand`` feasible, given that its legs before ``leg`` are unchanged (same points, flown
    at the same times) and a-b is its one new segment? With moving obstacles every leg from
    ``leg`` on is flown at new times, so all of them are re-checked; with static ones only a-b.
    The legs checked are counted on ``clock``."""
    if checker.has_moving:
        times = path_times(cand, speed_mps)
        if clock is not None:
            clock.add(len(cand) - 1 - leg)
        return checker.path_free(cand[leg:], times[leg:])[0]
    if clock is not None:
        clock.add(1)
    return checker.edge_free(a, b, 0.0, 0.0)


def prune_vertices(
    points: np.ndarray, checker: RiskChecker, speed_mps: float, clock: BudgetClock | None = None
) -> np.ndarray:
    """Greedy visibility pass: from each kept vertex jump to the farthest vertex it sees directly.

    Removes needless (for instance collinear) vertices, which random shortcuts cannot, since they
    only keep strictly shorter paths. Every kept jump is checked exactly.
    """
    pts = points
    i = 0
    while i < len(pts) - 2:
        for j in range(len(pts) - 1, i + 1, -1):
            cand = np.vstack([pts[: i + 1], pts[j:]])
            if _free(cand, checker, speed_mps, i, pts[i], pts[j], clock):
                pts = cand
                break
        i += 1
    return pts


def shortcut(
    points: np.ndarray,
    checker: RiskChecker,
    speed_mps: float,
    rounds: int,
    rng: np.random.Generator,
    budget_s: float | None = None,
    clock: BudgetClock | None = None,
) -> np.ndarray:
    """Shorten a feasible path by straight shortcuts between points along it (not only vertices).

    A shortcut is kept only if the whole path stays free at the times it is then flown (a shorter
    path arrives earlier everywhere after the shortcut, so with moving obstacles the later legs are
    re-checked too). Every candidate is checked exactly; the result is feasible by construction.
    ``budget_s`` (on ``clock``: wall seconds by default) ends the random rounds early; both
    vertex-pruning passes still run.
    """
    clock = clock or BudgetClock()
    deadline = math.inf if budget_s is None else clock.now() + budget_s
    pts = prune_vertices(points.copy(), checker, speed_mps, clock)
    for _ in range(rounds):
        if len(pts) < 3 or clock.now() >= deadline:
            break
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        u, v = np.sort(rng.uniform(0.0, cum[-1], 2))
        i = int(np.searchsorted(cum, u, side="right")) - 1
        j = int(np.searchsorted(cum, v, side="right")) - 1
        if j <= i:
            continue
        pu = pts[i] + (u - cum[i]) / max(seg[i], 1e-300) * (pts[i + 1] - pts[i])
        pv = pts[j] + (v - cum[j]) / max(seg[min(j, len(seg) - 1)], 1e-300) * (
            pts[min(j + 1, len(pts) - 1)] - pts[j]
        )
        cand = np.vstack([pts[: i + 1], pu[None], pv[None], pts[j + 1 :]])
        # Drop repeated points (a shortcut that starts or ends on a vertex).
        keep = np.concatenate([[True], np.linalg.norm(np.diff(cand, axis=0), axis=1) > 1e-12])
        cand = cand[keep]
        if path_length(cand) >= cum[-1] - 1e-12:
            continue
        if _free(cand, checker, speed_mps, i, pu, pv, clock):
            pts = cand
    return prune_vertices(pts, checker, speed_mps, clock)


def _direct_path(scenario: Scenario, checker: RiskChecker, speed_mps: float) -> np.ndarray | None:
    """The straight line into the goal region, when it is free: then it is the optimum."""
    d = scenario.goal - scenario.start
    dist = float(np.hypot(*d))
    if dist <= scenario.goal_radius:
        return None
    end = scenario.start + d * (dist - scenario.goal_radius) / dist
    pts = np.vstack([scenario.start, end])
    return pts if checker.path_free(pts, path_times(pts, speed_mps))[0] else None


def _direct_result(
    scenario: Scenario, cfg: PlannerConfig, checker: RiskChecker, pts: np.ndarray
) -> PlanResult:
    times = path_times(pts, cfg.speed_mps)
    length = path_length(pts)
    objective = float(times[-1]) + checker.path_penalty(
        pts, times, cfg.penalty_weight, cfg.penalty_scale_m
    )
    tree = Tree(pts.copy(), np.array([-1, 0]), np.array([0.0, times[-1]]))
    return PlanResult(
        True,
        pts,
        times,
        length,
        objective,
        iterations=0,
        nodes=2,
        time_s=0.0,
        first_solution_s=0.0,
        first_solution_iter=0,
        raw_cost=length,
        alpha=scenario.alphas.tolist(),
        delta=scenario.risk_bound,
        reason=None,
        tree=tree,
    )


def plan(
    scenario: Scenario, cfg: PlannerConfig | None = None, checker: RiskChecker | None = None
) -> PlanResult:
    """Plan from scenario.start to the goal region with CC-RRT* (or CC-RRT)."""
    checkers = None if checker is None else [checker]
    return plan_alternatives([scenario], cfg, [0.0], checkers)[1]


@dataclass
class _Alternative:
    """One problem of ``plan_alternatives``: its checker, search and progress."""

    scenario: Scenario
    checker: RiskChecker
    added_s: float
    search: _Search | None = None
    result: PlanResult | None = None  # the straight-line optimum, when it is free
    active: bool = True
    first_s: float | None = None
    chunk: int = 64
    searched_s: float = 0.0  # wall time spent in the current search
    total_searched_s: float = 0.0  # ... and in all of its searches
    restarts: int = 0
    earlier_iterations: int = 0  # of the searches dropped by restarts

    def total_s(self) -> float:
        """Added time + the best flight time found so far (inf without a solution)."""
        if self.result is not None:
            return self.added_s + self.result.objective
        return self.added_s + (self.search.best_cost_s if self.search else math.inf)

    def bound_s(self, speed_mps: float) -> float:
        """Added time + the straight-line flight time into the goal region: no path is faster."""
        sc = self.scenario
        dist = float(np.hypot(*(sc.goal - sc.start))) - sc.goal_radius
        return self.added_s + max(dist, 0.0) / speed_mps


def plan_alternatives(
    scenarios: list[Scenario],
    cfg: PlannerConfig | None = None,
    added_time_s: list[float] | None = None,
    checkers: list[RiskChecker] | None = None,
) -> tuple[int, PlanResult]:
    """Plan several versions of one problem side by side, in one wall-clock budget: (index,
    result) of the chosen version, or (-1, a "no path" result) when none has a route.

    The versions differ in their obstacles' predictions, for instance departures delayed by
    ``added_time_s[k]`` (a wait at the start). They are ranked by added time + the best tree
    cost (time to goal, before shortcutting), and the best whose path passes re-validation is
    returned; one whose straight-line time cannot beat the best found is dropped early. Their
    searches take turns in chunks of about 2 ms, so a version without a solution costs a share of
    the budget instead of a whole one. The search stops at the budget, or ``cfg.refine_s`` after
    the first solution of any version once every version still able to arrive earlier has had
    ``cfg.restart_s`` of search. With one version this is the anytime CC-RRT* of ``plan``.

    ``cfg.restart_s``: a version's search with no solution after that much of its own time is
    dropped for a fresh tree (the random stream goes on). With moving obstacles the time to a
    first solution is heavy-tailed: a tree whose early nodes arrive where an intruder will be
    rarely recovers, since rewiring keeps the earliest arrivals, while a fresh tree often
    succeeds within a few ms (bench/replan_bench.py's replans: 5-55 % of 30 ms searches found
    a route, in 10-17 ms, where one 150 ms search did not).
    """
    cfg = cfg or PlannerConfig()
    if not scenarios:
        raise ValueError("plan_alternatives needs at least one scenario")
    added = [0.0] * len(scenarios) if added_time_s is None else [float(a) for a in added_time_s]
    alts = []
    for k, sc in enumerate(scenarios):
        checker = None if checkers is None else checkers[k]
        if checker is None:
            diag = float(np.hypot(*np.diff(sc.bounds, axis=1).ravel()))
            horizon = cfg.horizon_s or 4.0 * diag / cfg.speed_mps
            checker = RiskChecker.for_scenario(sc, cfg.dt_s, horizon)
        alt = _Alternative(sc, checker, added[k])
        # With no penalty the objective is the flight time: a free straight line is the optimum.
        direct = _direct_path(sc, checker, cfg.speed_mps) if cfg.penalty_weight <= 0 else None
        if direct is not None:
            alt.result = _direct_result(sc, cfg, checker, direct)
            alt.active = False
        alts.append(alt)
    T.seed_rng(cfg.seed)
    _drop_beaten(alts, cfg.speed_mps)  # a known straight line is at least as good
    for alt in alts:
        if alt.active:
            alt.search = _Search(alt.scenario, cfg, alt.checker)
    t_wall = time.perf_counter()
    clock = BudgetClock(cfg.work_rate_hz)
    for alt in alts:
        if alt.search is not None and alt.search.best_cost_s < np.inf:
            alt.first_s = 0.0
    first_any: float | None = None
    while any(a.active for a in alts):
        for alt in alts:
            if alt.active:
                _advance(alt, cfg, clock)
        now = clock.now()
        firsts = [a.first_s for a in alts if a.first_s is not None]
        if firsts and first_any is None:
            first_any = min(firsts)
        _drop_beaten(alts, cfg.speed_mps)
        if cfg.time_budget_s is not None and now >= cfg.time_budget_s:
            break
        if cfg.stop_on_first and first_any is not None:
            break
        if cfg.refine_s is not None and first_any is not None and now >= first_any + cfg.refine_s:
            # Refined long enough; but a version that could still arrive earlier gets at least
            # one full search (restart_s) before it is given up.
            tried = cfg.restart_s or 0.0
            if all(a.total_searched_s >= tried or a.first_s is not None for a in alts if a.active):
                break
    elapsed = time.perf_counter() - t_wall
    failures = []
    for k in sorted(range(len(alts)), key=lambda k: alts[k].total_s()):
        alt = alts[k]
        if alt.result is not None:
            alt.result.clock_s = clock.now()
            return k, alt.result
        if alt.search is not None:
            result = _finish(alt, cfg, elapsed, clock)
            result.clock_s = clock.now()
            if result.feasible:
                return k, result
            failures.append(result)
    return -1, failures[0]  # every version was searched: none had a straight line to beat


def _drop_beaten(alts: list[_Alternative], speed_mps: float) -> None:
    """Stop searching the versions that cannot arrive before the best route found so far."""
    best = min(a.total_s() for a in alts)
    for alt in alts:
        if alt.active and alt.bound_s(speed_mps) >= best:
            alt.active = False


def _advance(alt: _Alternative, cfg: PlannerConfig, clock: BudgetClock) -> None:
    """One chunk of about 2 ms of iterations (and no more than the budget left) for ``alt``."""
    search = alt.search
    if alt.first_s is None and cfg.restart_s is not None and alt.searched_s >= cfg.restart_s:
        alt.earlier_iterations += search.iterations
        search = alt.search = _Search(alt.scenario, cfg, alt.checker)
        alt.searched_s = 0.0
        alt.restarts += 1
    left = cfg.iterations - alt.earlier_iterations - search.iterations  # over all restarts
    if left <= 0 or search.nodes >= search.pos.shape[0]:
        alt.active = False
        return
    n = min(alt.chunk, left)
    before, done_before = clock.now(), search.iterations
    search.run(n, stop_on_first=alt.first_s is None)
    clock.add(search.iterations - done_before)
    now = clock.now()
    alt.searched_s += now - before
    alt.total_searched_s += now - before
    rate = max(search.iterations - done_before, 1) / max(now - before, 1e-6)
    alt.chunk = int(min(max(rate * 0.002, 16), 20_000))
    if alt.first_s is None and search.best_cost_s < np.inf:
        alt.first_s = now
        if cfg.explore_first:
            alt.chunk = 16  # rewiring from now on: iterations cost more, measure afresh
    if cfg.time_budget_s is not None:
        alt.chunk = max(1, min(alt.chunk, int(rate * (cfg.time_budget_s - now)) + 1))


def _finish(
    alt: _Alternative, cfg: PlannerConfig, elapsed: float, clock: BudgetClock
) -> PlanResult:
    """Extract, re-validate and shortcut the best path of ``alt``'s search."""
    search, scenario, checker = alt.search, alt.scenario, alt.checker
    tree = Tree(
        search.pos[: search.nodes].copy(),
        search.parent[: search.nodes].copy(),
        search.cost[: search.nodes].copy(),
    )
    common = dict(
        iterations=search.iterations,
        nodes=search.nodes,
        time_s=elapsed,
        first_solution_s=alt.first_s,
        first_solution_iter=int(search.ints[T.I_FIRST_ITER]) if alt.first_s is not None else None,
        alpha=scenario.alphas.tolist(),
        delta=scenario.risk_bound,
        tree=tree,
    )
    raw = search.extract()
    if raw is None:
        tries = f" and {alt.restarts} earlier searches" if alt.restarts else ""
        return PlanResult.infeasible(
            f"no path into the goal region found in {search.iterations} iterations{tries} "
            f"({elapsed:.3f} s); the goal may be unreachable within the risk bound",
            **common,
        )
    if np.hypot(*(raw[-1] - scenario.goal)) > scenario.goal_radius * (1 + 1e-9) + 1e-9:
        return PlanResult.infeasible("extracted path does not end in the goal region", **common)
    ok, leg = checker.path_free(raw, path_times(raw, cfg.speed_mps))
    if not ok:
        return PlanResult.infeasible(
            f"extracted path failed re-validation on leg {leg}; refusing to return it",
            **common,
        )
    raw_cost = path_length(raw)
    pts = raw
    if cfg.shortcut:
        pts = shortcut(
            raw,
            checker,
            cfg.speed_mps,
            cfg.shortcut_rounds,
            np.random.default_rng(cfg.seed),
            cfg.shortcut_budget_s,
            clock,
        )
        times = path_times(pts, cfg.speed_mps)
        ok, leg = checker.path_free(pts, times)
        if not ok:  # cannot happen by construction; never return an unchecked path
            pts = raw
    times = path_times(pts, cfg.speed_mps)
    objective = float(times[-1]) + checker.path_penalty(
        pts, times, cfg.penalty_weight, cfg.penalty_scale_m
    )
    return PlanResult(
        True, pts, times, path_length(pts), objective, raw_cost=raw_cost, reason=None, **common
    )
