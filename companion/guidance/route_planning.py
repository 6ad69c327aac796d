"""From tracks to a checked route: plan with CC-RRT*, check a route against fresh predictions.

Clock: "vehicle time" (s) is the companion's time base (the autopilot's boot clock). A plan has an
``epoch_s``: the vehicle time at which the planner's t = 0 falls, i.e. when the vehicle leaves the
route's first point. Obstacles come from ``TrackManager.obstacles(plan_t0_s=epoch)``, each with
the protected radius as its radius r (paper section 3: keeping r from the risk domain bounds
P(loss of separation) by alpha_i). Frames: ENU metres around home.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import norm

from companion.airspace import Airspace
from companion.config import PlanningConfig
from planner.chance import RiskModel, allocate_risk
from planner.obstacles import MAX_TURN_RATE_RPS, ConstantVelocityObstacle, MixtureObstacle
from planner.risk import RiskChecker
from planner.rrt import PlannerConfig, plan_alternatives
from planner.scenario import ScenarioError, build_scenario
from planner.zones import Zone


@dataclass(frozen=True)
class RoutePlan:
    """A planned route, or the reason there is none: a timed path (``planner.timing``: a repeated
    point is a hover, legs may be slower than cruise), ``path_enu_m`` (N, 2) with ``times_s``
    (N,) on the planner clock (vehicle time - epoch_s)."""

    feasible: bool
    path_enu_m: np.ndarray
    times_s: np.ndarray
    epoch_s: float
    length_m: float
    plan_time_s: float
    iterations: int
    obstacles: int
    reason: str | None = None
    wait_s: float = 0.0
    """How much later than the earliest epoch offered the route leaves its first point."""
    first_solution_s: float | None = None
    clock_s: float = 0.0
    """Seconds of the planner's budget clock used (wall, or work / planning.work_rate_hz)."""


@dataclass(frozen=True)
class CheckedRoute:
    """What a check was made on, kept so that it can be recorded and audited: the route
    (``points_enu_m`` (N, 2), ENU m) at ``times_s`` (N,) on the planner clock of
    ``obstacles``, the risk settings (Delta, model, step s), and the zones with the margin
    they were kept at (m)."""

    points_enu_m: np.ndarray
    times_s: np.ndarray
    obstacles: tuple[ConstantVelocityObstacle | MixtureObstacle, ...]
    risk_delta: float
    risk_model: str
    dt_s: float
    zones: tuple[Zone, ...]
    zone_margin_m: float


@dataclass(frozen=True)
class RouteCheck:
    """Result of checking a route: free at every step, the first failing leg, and the Boole
    bound on the per-step probability of a loss of separation (sum over intruders of each one's
    worst step, see ``risk_bound``); ``route`` is what was checked."""

    free: bool
    bad_leg: int
    risk: float
    obstacles: int
    route: CheckedRoute


def thresholds_for(
    obstacles: list[ConstantVelocityObstacle], delta: float, model: RiskModel
) -> np.ndarray:
    """k_i of each risk domain with alpha_i = Delta / B (Eq. 10) under ``model``:
    F^-1(1 - alpha_i, 2) (Eq. 9) for the ellipse, Phi^-1(1 - alpha_i)^2 for the half-plane."""
    if not obstacles:
        return np.zeros(0)
    return np.atleast_1d(model.threshold(allocate_risk(delta, [None] * len(obstacles))))


def plan_route(
    start_enu_m: np.ndarray,
    goal_enu_m: np.ndarray,
    options: list[tuple[float, list[ConstantVelocityObstacle]]],
    cfg: PlanningConfig,
    seed: int = 0,
    airspace: Airspace | None = None,
) -> RoutePlan:
    """CC-RRT* from start to the goal region, leaving the start at one of the offered epochs.

    ``options`` are (epoch_s, obstacles predicted from that epoch), earliest first; the epochs
    after the first are waits at the start. They are searched side by side in one budget
    (``planner.rrt.plan_alternatives``) and the route arriving first, wait included, is kept.
    ``airspace``: zones the route keeps to, with the airspace's planning margin.
    """
    airspace = airspace or Airspace()
    t0 = time.perf_counter()
    start = np.asarray(start_enu_m, float)[:2]
    goal = np.asarray(goal_enu_m, float)[:2]
    lo = np.minimum(start, goal) - cfg.margin_m
    hi = np.maximum(start, goal) + cfg.margin_m
    first_epoch = options[0][0]
    diag = float(np.hypot(*(hi - lo)))
    horizon_s = 4.0 * diag / cfg.cruise_speed_mps
    # When the vehicle could be at the goal: from a straight flight there to the horizon.
    earliest = float(np.hypot(*(goal - start))) / cfg.cruise_speed_mps
    goal_times = np.linspace(earliest, max(horizon_s, earliest), 33)
    empty = RoutePlan(
        False, np.zeros((0, 2)), np.zeros(0), first_epoch, math.inf, 0.0, 0, len(options[0][1])
    )
    try:
        scenarios = [
            build_scenario(
                np.column_stack([lo, hi]),
                start,
                goal,
                cfg.goal_radius_m,
                [replace(o, radius=o.radius + cfg.plan_margin_m) for o in obstacles],
                cfg.risk_delta * cfg.plan_risk_fraction,
                goal_times,
                airspace.zones,
                airspace.margin_m,
                cfg.risk_model,
            )
            for _, obstacles in options
        ]
    except ScenarioError as exc:
        return replace(empty, reason=f"no route: {exc}", plan_time_s=time.perf_counter() - t0)
    pcfg = PlannerConfig(
        iterations=cfg.max_iterations,
        time_budget_s=cfg.time_budget_s,
        refine_s=cfg.refine_s,
        restart_s=cfg.restart_s,
        explore_first=True,
        shortcut_budget_s=cfg.shortcut_budget_s,
        seed=seed,
        speed_mps=cfg.cruise_speed_mps,
        dt_s=cfg.check_dt_s,
        horizon_s=horizon_s,
        max_nodes=cfg.max_iterations + 1,
        work_rate_hz=cfg.work_rate_hz,
        length_weight=cfg.length_weight,
    )
    waits = [epoch - first_epoch for epoch, _ in options]
    k, result = plan_alternatives(scenarios, pcfg, waits)
    elapsed = time.perf_counter() - t0
    if not result.feasible:
        return replace(
            empty,
            reason=result.reason or "no route",
            plan_time_s=elapsed,
            iterations=result.iterations,
            clock_s=result.clock_s,
        )
    return RoutePlan(
        True,
        result.path,
        result.times_s,
        options[k][0],
        result.cost,
        elapsed,
        result.iterations,
        len(options[k][1]),
        wait_s=waits[k],
        first_solution_s=result.first_solution_s,
        clock_s=result.clock_s,
    )


def check_route(
    points_enu_m: np.ndarray,
    times_s: np.ndarray,
    obstacles: list[ConstantVelocityObstacle],
    cfg: PlanningConfig,
    airspace: Airspace | None = None,
) -> RouteCheck:
    """Is the route (flown at ``times_s`` on the obstacles' planner clock) clear of every grown
    risk domain at the current allocation alpha_i = Delta / B, and inside the airspace (at its
    check margin)? Exact, as in planning."""
    pts = np.array(points_enu_m, float)[:, :2]  # copies: the record must not change
    times_s = np.array(times_s, float)
    airspace = airspace or Airspace()
    route = CheckedRoute(pts, times_s, tuple(obstacles), cfg.risk_delta, cfg.risk_model,
                         cfg.check_dt_s, airspace.zones, airspace.check_margin_m)  # fmt: skip
    if (not obstacles and not airspace) or len(pts) < 2:
        return RouteCheck(True, -1, 0.0, len(obstacles), route)
    horizon = float(times_s[-1]) + 2.0 * cfg.check_dt_s
    thresholds = thresholds_for(obstacles, cfg.risk_delta, cfg.risk)
    checker = RiskChecker.build(
        obstacles, thresholds, cfg.check_dt_s, horizon, airspace.zones, airspace.check_margin_m,
        cfg.risk,
    )  # fmt: skip
    free, leg = checker.path_free(pts, times_s)
    risk = risk_bound(pts, times_s, obstacles, cfg.check_dt_s)
    return RouteCheck(free, leg, risk, len(obstacles), route)


def risk_bound(points: np.ndarray, times_s: np.ndarray, obstacles: list, dt_s: float) -> float:
    """Boole bound (Eq. 11) on P(loss of separation) at the worst time step of the route.

    For each intruder and sampled step, the point x(t) at Mahalanobis distance m from the
    predicted mean d = x - mu: the half-plane with normal n along Sigma^-1 d lies
    m sqrt(n^T Sigma n) beyond the mean in n, and a point within r of x lies at least
    m - r / sigma_min of those sigmas beyond it, so P(|X - x| <= r) <= Q(m - r / sigma_min),
    Q the standard normal tail (planner/chance.py's half-plane argument; it is below Eq. 7's
    exp(-(m - r / sigma_min)^2 / 2), whichever model planned the route). A mixture's bound at
    a step is sum_k w_k of its components' (planner/chance.py). The bound sums each intruder's
    worst step.
    """
    if not obstacles or len(points) < 2:
        return 0.0
    ts, xs = _steps(points, times_s, dt_s)
    total = 0.0
    for obs in obstacles:
        parts = (
            zip(obs.weights, obs.components, strict=True)
            if isinstance(obs, MixtureObstacle)
            else [(1.0, obs)]
        )
        total += float(sum(w * _gaussian_bound(xs, ts, c) for w, c in parts).max())
    return min(total, 1.0)


def _steps(points: np.ndarray, times_s: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The route sampled every ``dt_s`` or less from its first time to its last: times (n,)
    and horizontal positions (n, 2), ENU m."""
    pts = np.asarray(points, float)[:, :2]
    times_s = np.asarray(times_s, float)
    n = max(2, int(math.ceil((times_s[-1] - times_s[0]) / dt_s)) + 1)
    ts = np.linspace(times_s[0], times_s[-1], n)
    return ts, np.column_stack(
        [np.interp(ts, times_s, pts[:, 0]), np.interp(ts, times_s, pts[:, 1])]
    )


def _gaussian_bound(xs: np.ndarray, ts: np.ndarray, obs: ConstantVelocityObstacle) -> np.ndarray:
    """Per sampled step, the bound Q(m - r / sigma_min) of ``risk_bound`` for one Gaussian."""
    return norm.sf(_margin(xs, ts, obs))


ESCAPE_BANK_DEG = 30.0
"""The bank of the tightest turn an escape is scored against: a coordinated turn at 30 deg
bank, lateral acceleration g tan(30 deg) = 5.7 m/s^2, an ordinary turn for any aircraft (a
rate-one turn at 60 m/s banks about 17 deg)."""

TURN_FRACTIONS = np.arange(-8, 9) / 8.0
"""The turns of ``turn_rates``, as fractions of the tightest either side of the fan's centre
(negative: to the right of it; 0: the centre, straight unless the track has been turning)."""
TURN_PRIOR_SIGMA = 0.5
"""Their prior weights: a normal density of the fraction with this std, normalised (the centre
the likeliest; a 30-deg-bank turn off it sustained over the whole horizon 7.4 times less
likely). A prior, not a fit: it ranks escapes and claims no probability."""


@dataclass(frozen=True)
class EscapeRisk:
    """How an escape is scored (``escape_risk``): ``exposure_s``, the seconds of the route
    weighted by the bound on the chance of a loss of separation at each step under the turn
    prior (a bound on the expected time inside an intruder's protected radius; lower is
    safer), and ``margin``, the worst step's margin in sigmas at the fan's centre (the
    prediction as tracked, or along the turn the track has been flying; higher is safer: it
    ranks escapes of equal exposure)."""

    exposure_s: float
    margin: float

    @property
    def rank(self) -> tuple[float, float]:
        """The order of escapes: the smallest first."""
        return self.exposure_s, -self.margin


def turn_rates(
    obs: ConstantVelocityObstacle, observed_rps: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The turn rates (rad/s) an escape scores one Gaussian at, with their prior weights: the
    ``TURN_FRACTIONS`` of the rate of an ``ESCAPE_BANK_DEG`` turn at its estimated speed (at
    most ``MAX_TURN_RATE_RPS``) either way, about its own rate (a mixture component's), else
    about the rate its track has been flying (``observed_rps``), else straight, weighted by
    ``TURN_PRIOR_SIGMA``: a fan of arcs from the likeliest motion to the tightest ordinary turn
    either side of it, none tighter than ``MAX_TURN_RATE_RPS``. A glider circling at 9 deg/s
    is likeliest to go on circling, not to fly straight out of its thermal."""
    g_tan = 9.80665 * math.tan(math.radians(ESCAPE_BANK_DEG))
    full = min(g_tan / max(float(np.hypot(*obs.state[2:])), 1e-6), MAX_TURN_RATE_RPS)
    centre = obs.turn_rate_rps if obs.turn_rate_rps != 0.0 else (observed_rps or 0.0)
    w = np.exp(-0.5 * (TURN_FRACTIONS / TURN_PRIOR_SIGMA) ** 2)
    rates = np.clip(centre + TURN_FRACTIONS * full, -MAX_TURN_RATE_RPS, MAX_TURN_RATE_RPS)
    return rates, w / w.sum()


def escape_risk(
    points_enu_m: np.ndarray,
    times_s: np.ndarray,
    obstacles: list[ConstantVelocityObstacle | MixtureObstacle],
    dt_s: float,
    turns_rps: Mapping[str, float] | None = None,
) -> EscapeRisk:
    """An escape route (timed, ENU m on the obstacles' planner clock) scored against the
    intruders and their turns: ``risk_bound``'s Boole bound at each step with each Gaussian
    replaced by the mixture of its means flown at its ``turn_rates`` (about the rate its track
    has been turning at, ``turns_rps`` by obstacle name) under their prior (same
    covariance), summed over the steps times their length (the exposure), and the margin
    z = m - r / sigma_min of ``risk_bound`` at the fan's centre. The safe action escapes by it
    when no motion passes the check: the straight prediction alone would let an escape dodge
    its line into the arc of a turning aircraft; the worst case over the turns alone ranks
    nothing (a fast aircraft's fan of arcs reaches every place an escape can go); and the worst
    step alone ranks nothing when it is now (every escape starts where the vehicle is)."""
    if not obstacles or len(points_enu_m) < 2:
        return EscapeRisk(0.0, math.inf)
    ts, xs = _steps(points_enu_m, times_s, dt_s)
    risk, margin = np.zeros(len(ts)), math.inf
    for obs in obstacles:
        parts = (
            zip(obs.weights, obs.components, strict=True)
            if isinstance(obs, MixtureObstacle)
            else [(1.0, obs)]
        )
        # A mixture's components carry their own turns (its straight one may roll out).
        observed = None if isinstance(obs, MixtureObstacle) else (turns_rps or {}).get(obs.name)
        for w, g in parts:
            rates, prior = turn_rates(g, observed)
            z = _margin(xs, ts, g, rates)
            risk += w * (prior[:, None] * norm.sf(z)).sum(axis=0)
            margin = min(margin, float(z[len(rates) // 2].min()))  # at the fan's centre
    step_s = (ts[-1] - ts[0]) / (len(ts) - 1)
    return EscapeRisk(float(np.minimum(risk, 1.0).sum() * step_s), margin)


def _margin(
    xs: np.ndarray,
    ts: np.ndarray,
    obs: ConstantVelocityObstacle,
    rates_rps: np.ndarray | None = None,
) -> np.ndarray:
    """Per sampled step, the margin m - r / sigma_min of ``risk_bound`` for one Gaussian (n,);
    with ``rates_rps`` (R,), per rate its mean flown at that turn rate, same covariance (R, n)."""
    means, covs = obs.predict(ts)
    if rates_rps is not None:
        means = obs.arc_means(ts, rates_rps)
    d = xs - means
    m = np.sqrt(np.einsum("...ni,nij,...nj->...n", d, np.linalg.inv(covs), d))
    sigma_min = np.sqrt(np.linalg.eigvalsh(covs)[:, 0])
    return m - obs.radius / sigma_min  # negative: x within r of the mean's region


def along_route(points_enu_m: np.ndarray, distance_m: float) -> tuple[np.ndarray, int]:
    """The point ``distance_m`` along the polyline and the index of the leg it lies on."""
    pts = np.asarray(points_enu_m, float)[:, :2]
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if distance_m >= cum[-1]:
        return pts[-1].copy(), len(pts) - 2
    i = int(np.searchsorted(cum, distance_m, side="right")) - 1
    f = (distance_m - cum[i]) / seg[i] if seg[i] > 0 else 0.0
    return pts[i] + f * (pts[i + 1] - pts[i]), i
