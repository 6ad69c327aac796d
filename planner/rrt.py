"""CC-RRT* and CC-RRT: the search driver, path extraction, re-validation and shortcutting.

``plan`` grows the compiled tree of ``planner.tree`` in chunks until the iteration count or the
wall-clock budget runs out, whichever comes first, extracts the cheapest path into the goal region
as a timed path (``planner.timing``: where the vehicle is when, hovers and slower legs included),
re-validates it leg by leg at the times it is flown (``RiskChecker.path_free``), and optionally
shortcuts it (fewer, longer legs, each new piece re-checked at its times). A path that fails
re-validation is never returned: the result is then "no path" with the reason.

Units: ENU metres, seconds on the planner clock (t = 0 at the start state), speed in m/s. The
vehicle model is a single integrator: each leg is straight and flown at a constant speed of at
most the cruise speed, and it may hover; ``planner.kinodynamic`` has the double integrator.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from planner import tree as T
from planner.boxed import boxed
from planner.risk import RiskChecker
from planner.scenario import Scenario
from planner.timing import path_length, path_times, position_at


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
    speed_mps: float = 1.0  # cruise speed, the fastest a leg is flown
    # Search cost: time to goal + penalty + length_weight x (distance flown / cruise speed), so
    # that where time must be lost, hovering or slowing beats flying further (planner.tree).
    length_weight: float = 1.0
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
        if not self.length_weight >= 0.0:
            raise ValueError(f"length_weight must be >= 0, got {self.length_weight}")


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
    path: (
        np.ndarray
    )  # (N, 2) metres, start to a point in the goal region; a repeated point is a hover
    times_s: np.ndarray  # (N,) times at the points on the planner clock (planner.timing)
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
            "times_s": self.times_s.tolist(),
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


class _Search:
    """The tree's bundles (``planner.tree``) for one planning call."""

    def __init__(self, scenario: Scenario, cfg: PlannerConfig, checker: RiskChecker) -> None:
        self.scenario = scenario
        self.cfg = cfg
        self.checker = checker
        cap = int(min(cfg.max_nodes, cfg.iterations + 1))
        lo = scenario.bounds[:, 0]
        hi = scenario.bounds[:, 1]
        self.eta = cfg.eta or default_eta(scenario)
        self.prob = T.problem_bundle(
            lo, hi, scenario.start, scenario.goal, scenario.goal_radius, cfg.goal_bias, self.eta,
            cfg.gamma or default_gamma(scenario), cfg.speed_mps, cfg.penalty_weight,
            cfg.penalty_scale_m, cfg.length_weight, T.OPTIONS,
        )  # fmt: skip
        self.tree = T.tree_bundle(scenario.start, cap)
        self.work = T.work_bundle(cap)
        self.bundles = boxed(T.Bundles(self.prob, checker.bundle, self.tree, self.work))
        # Views of the tree's counters (one STATE record): they follow the kernels' writes.
        state = self.tree.state
        self._iters, self._nodes, self._goals = state["iters"], state["nodes"], state["goals"]
        self._best, self._first_iter = state["best_cost_s"], state["first_iter"]
        T.rebuild_grid(self.tree, self.prob.lo, self.prob.hi, self.eta)
        if (
            T.goal_entry(*scenario.start, *scenario.start, *scenario.goal, scenario.goal_radius)
            >= 0
        ):
            self.tree.goals[0] = 0
            self._goals[0] = 1
            self._best[0] = 0.0

    @property
    def capacity(self) -> int:
        return self.tree.pos.shape[0]

    def run(self, n_iter: int, stop_on_first: bool) -> None:
        cfg = self.cfg
        # explore_first: with moving obstacles, choosing the cheapest parent and rewiring give
        # every node its earliest arrival, and a tree whose early arrivals meet an intruder's
        # crossing seldom finds a route (on bench/replan_bench.py's replans, 3 of 40 CC-RRT*
        # searches of 3000 iterations did, against 35 of 40 CC-RRT ones). Exploring without
        # rewiring keeps later arrivals in the tree; once a route exists, rewiring (which keeps
        # every subtree feasible) only shortens it.
        rewire = cfg.algorithm == "rrtstar" and not (
            cfg.explore_first and self.best_cost_s == np.inf
        )
        informed = cfg.informed and cfg.algorithm == "rrtstar"
        T.advance(self.bundles, n_iter, stop_on_first, rewire, informed)

    @property
    def iterations(self) -> int:
        return int(self._iters[0])

    @property
    def nodes(self) -> int:
        return int(self._nodes[0])

    @property
    def best_cost_s(self) -> float:
        return float(self._best[0])

    @property
    def first_solution_iter(self) -> int:
        return int(self._first_iter[0])

    def extract(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Best timed path: root .. parent of the best goal node (a hover where an edge waits),
        then its entry point into the goal region."""
        if self._goals[0] == 0:
            return None
        sc = self.scenario
        g, _ = T.best_goal_cost(self.tree, sc.goal, sc.goal_radius)
        if g < 0:
            return None
        pos, parent = self.tree.pos, self.tree.parent
        arrive, wait = self.tree.arrive, self.tree.leg_wait
        chain = [g]
        while parent[chain[-1]] >= 0:
            chain.append(int(parent[chain[-1]]))
        chain.reverse()
        pts, times = [pos[chain[0]].copy()], [float(arrive[chain[0]])]
        for p, c in zip(chain[:-1], chain[1:], strict=True):
            if wait[c] > 0.0:
                pts.append(pos[p].copy())
                times.append(float(arrive[p] + wait[c]))
            pts.append(pos[c].copy())
            times.append(float(arrive[c]))
        pts, times = np.array(pts), np.array(times)
        if len(pts) >= 2:
            s = T.goal_entry(*pts[-2], *pts[-1], *sc.goal, sc.goal_radius)
            if 0.0 <= s < 1.0:
                pts[-1] = pts[-2] + s * (pts[-1] - pts[-2])
                times[-1] = times[-2] + s * (times[-1] - times[-2])
        return pts, times


def _splice(
    pts: np.ndarray, ts: np.ndarray, tu: float, tv: float, speed_mps: float, min_speed_frac: float
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The timed path with its piece between times tu < tv replaced by a straight flight from
    where it is at tu to where it is at tv, arriving at tv: at constant speed, or, if that would
    be slower than ``min_speed_frac`` x cruise, a hover first and then cruise. Returns (points,
    times, a, b): the new piece is points[a..b]; the rest keeps its points and times."""
    pu, iu = position_at(pts, ts, tu)
    pv, iv = position_at(pts, ts, tv)
    d = float(np.hypot(*(pv - pu)))
    piece_p, piece_t = [pu], [tu]
    if d < min_speed_frac * speed_mps * (tv - tu):
        piece_p.append(pu)
        piece_t.append(tv - d / speed_mps)
    piece_p.append(pv)
    piece_t.append(tv)
    head_p, head_t = list(pts[: iu + 1]), list(ts[: iu + 1])
    if head_t and head_t[-1] >= tu - 1e-12:  # tu on a vertex: that vertex starts the piece
        head_p, head_t = head_p[:-1], head_t[:-1]
    tail_p, tail_t = list(pts[iv + 1 :]), list(ts[iv + 1 :])
    if tail_t and tail_t[0] <= tv + 1e-12:
        tail_p, tail_t = tail_p[1:], tail_t[1:]
    a = len(head_p)
    cp = np.array(head_p + piece_p + tail_p).reshape(-1, 2)
    ct = np.array(head_t + piece_t + tail_t)
    return cp, ct, a, a + len(piece_p) - 1


def _piece_free(
    checker: RiskChecker, cp: np.ndarray, ct: np.ndarray, a: int, b: int, clock: BudgetClock
) -> bool:
    """Points a..b of a timed path are free at their times (legs counted on ``clock``)."""
    clock.add(b - a)
    return checker.path_free(cp[a : b + 1], ct[a : b + 1])[0]


def prune_vertices(
    pts: np.ndarray,
    ts: np.ndarray,
    checker: RiskChecker,
    speed_mps: float,
    clock: BudgetClock,
    min_speed_frac: float = 0.35,
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy visibility pass: from each kept vertex jump to the farthest vertex it can reach
    straight at the same time (``_splice``). Removes needless (for instance collinear) vertices,
    which random shortcuts cannot, since they keep only strictly shorter paths. Every kept jump
    is checked exactly at its times."""
    i = 0
    while i < len(pts) - 2:
        for j in range(len(pts) - 1, i + 1, -1):
            if ts[j] <= ts[i]:
                continue
            cp, ct, a, b = _splice(pts, ts, ts[i], ts[j], speed_mps, min_speed_frac)
            if len(cp) < len(pts) and _piece_free(checker, cp, ct, a, b, clock):
                pts, ts = cp, ct
                break
        i += 1
    return pts, ts


def retime(
    pts: np.ndarray, ts: np.ndarray, checker: RiskChecker, speed_mps: float, clock: BudgetClock
) -> tuple[np.ndarray, np.ndarray]:
    """Fly each hover or slow leg at cruise instead where the rest of the path, then earlier,
    stays free (re-checked to the end); a hover gone leaves no point behind."""
    k = 0
    while k < len(pts) - 1:
        d = float(np.hypot(*(pts[k + 1] - pts[k])))
        saving = (ts[k + 1] - ts[k]) - d / speed_mps
        if saving > 1e-6:
            ct = ts.copy()
            ct[k + 1 :] -= saving
            clock.add(len(pts) - 1 - k)
            if checker.path_free(pts[k:], ct[k:])[0]:
                ts = ct
                if d <= 1e-9:  # the hover is gone
                    pts, ts = np.delete(pts, k + 1, axis=0), np.delete(ts, k + 1)
                    continue
        k += 1
    return pts, ts


def shortcut(
    pts: np.ndarray,
    ts: np.ndarray,
    checker: RiskChecker,
    speed_mps: float,
    rounds: int,
    rng: np.random.Generator,
    budget_s: float | None = None,
    clock: BudgetClock | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Shorten a feasible timed path: straight shortcuts between two instants along it (not only
    vertices), each arriving where and when the path did, so only the new piece needs checking;
    then ``retime`` gives back the time the shortcuts saved where the rest allows. A shortcut
    is kept only if it is strictly shorter. Every candidate is checked exactly; the result is
    feasible by construction. ``budget_s`` (on ``clock``: wall seconds by default) ends the
    random rounds early; the vertex-pruning and retiming passes still run."""
    clock = clock or BudgetClock()
    deadline = math.inf if budget_s is None else clock.now() + budget_s
    pts, ts = prune_vertices(pts.copy(), ts.copy(), checker, speed_mps, clock)
    for _ in range(rounds):
        if len(pts) < 3 or clock.now() >= deadline:
            break
        tu, tv = np.sort(rng.uniform(ts[0], ts[-1], 2))
        if tv - tu < 1e-9:
            continue
        cp, ct, a, b = _splice(pts, ts, float(tu), float(tv), speed_mps, 0.35)
        if path_length(cp) >= path_length(pts) - 1e-12:
            continue
        if _piece_free(checker, cp, ct, a, b, clock):
            pts, ts = cp, ct
    pts, ts = prune_vertices(pts, ts, checker, speed_mps, clock)
    return retime(pts, ts, checker, speed_mps, clock)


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
    length_weight: float = 0.0

    def total_s(self) -> float:
        """Added time + the best search cost found so far (s; inf without a solution)."""
        if self.result is not None:
            r = self.result
            return self.added_s + r.objective + self.length_weight * r.cost / _speed(r)
        return self.added_s + (self.search.best_cost_s if self.search else math.inf)

    def bound_s(self, speed_mps: float) -> float:
        """Added time + the search cost of the straight line into the goal region at cruise:
        no path costs less."""
        sc = self.scenario
        dist = float(np.hypot(*(sc.goal - sc.start))) - sc.goal_radius
        return self.added_s + (1.0 + self.length_weight) * max(dist, 0.0) / speed_mps


def _speed(r: PlanResult) -> float:
    """The cruise speed of a straight-line result (m/s)."""
    return r.cost / max(float(r.times_s[-1] - r.times_s[0]), 1e-12)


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
        alt = _Alternative(sc, checker, added[k], length_weight=cfg.length_weight)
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
    if left <= 0 or search.nodes >= search.capacity:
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
    n = search.nodes
    tree = Tree(
        search.tree.pos[:n].copy(), search.tree.parent[:n].copy(), search.tree.cost[:n].copy()
    )
    common = dict(
        iterations=search.iterations,
        nodes=search.nodes,
        time_s=elapsed,
        first_solution_s=alt.first_s,
        first_solution_iter=search.first_solution_iter if alt.first_s is not None else None,
        alpha=scenario.alphas.tolist(),
        delta=scenario.risk_bound,
        tree=tree,
    )
    extracted = search.extract()
    if extracted is None:
        tries = f" and {alt.restarts} earlier searches" if alt.restarts else ""
        return PlanResult.infeasible(
            f"no path into the goal region found in {search.iterations} iterations{tries} "
            f"({elapsed:.3f} s); the goal may be unreachable within the risk bound",
            **common,
        )
    raw, raw_t = extracted
    if np.hypot(*(raw[-1] - scenario.goal)) > scenario.goal_radius * (1 + 1e-9) + 1e-9:
        return PlanResult.infeasible("extracted path does not end in the goal region", **common)
    ok, leg = checker.path_free(raw, raw_t)
    if not ok:
        return PlanResult.infeasible(
            f"extracted path failed re-validation on leg {leg}; refusing to return it",
            **common,
        )
    raw_cost = path_length(raw)
    pts, times = raw, raw_t
    if cfg.shortcut:
        pts, times = shortcut(
            raw,
            raw_t,
            checker,
            cfg.speed_mps,
            cfg.shortcut_rounds,
            np.random.default_rng(cfg.seed),
            cfg.shortcut_budget_s,
            clock,
        )
        if not checker.path_free(pts, times)[0]:  # cannot happen by construction
            pts, times = raw, raw_t  # never return an unchecked path
    objective = float(times[-1]) + checker.path_penalty(
        pts, times, cfg.penalty_weight, cfg.penalty_scale_m
    )
    return PlanResult(
        True, pts, times, path_length(pts), objective, raw_cost=raw_cost, reason=None, **common
    )
