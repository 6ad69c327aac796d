"""Monte Carlo check of the risk bound: how often does a planned path really collide?

The planner guarantees, per obstacle, P(collision) <= alpha_i at each time step (Eqs. 8-10 with the
radius argument of ``planner.chance``) and, by Boole's inequality, P(any collision) <= sum alpha_i
(Eq. 11; = Delta under Eq. 10). This module samples the obstacles' TRUE positions and counts how
often the ownship comes within the obstacle's radius r_i of one (ENU metres, planner seconds):

* Static obstacle: X ~ N(mu, Sigma), one draw per sample; collision when the exact Euclidean
  distance from X to the path polyline is <= r_i. Because the r-neighbourhood of a feasible path is
  disjoint from the risk ellipse, this whole-path probability is itself <= alpha_i.
* Moving obstacle (``ConstantVelocityObstacle``): the initial state ~ N(state, state_cov) at t0_s,
  then white-noise acceleration of PSD q simulated with the exact discretisation per step
  (F = [[I, dt I], [0, I]], Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]), so each simulated
  position at time t has exactly the predicted N(mean(t), cov(t)). Times before t0_s keep the state
  at t0_s, as ``predict`` does. The obstacle is simulated on a step grid (the path's time span cut
  into steps of at most ``dt_s``); within a step it is taken to move on the chord between its
  step-end positions (exact for q = 0, the only approximation otherwise). The ownship moves linearly
  in time between path vertices, whose times are added as breakpoints, so the relative motion is
  piecewise linear and the minimum separation over every piece is checked in closed form: a fast
  crossing between two grid times is not missed.
  The paper's bound is per time step: P(collision at time t) <= alpha_i. Over a whole path the
  obstacle's independent per-step noise lets that union exceed alpha_i; ``p_step_max`` reports
  the worst probability at a step-grid time (what the bound promises) next to the whole-path
  ``p``. The max over many grid times of noisy estimates is biased upward by sampling noise.
  A turning component's mean flies an arc (``turn_rate_rps``): its simulated trajectories are
  the straight ones moved by the arc's offset from the straight mean, so each position still has
  exactly the predicted distribution.
* Mixture obstacle (``MixtureObstacle``): each draw picks a component with probability its
  weight and simulates that component's trajectory as above.
* Static obstacles get the same per-instant figure: ``p_step_max`` is the worst, over points of
  the path at most ``_POINT_SPACING`` x min(radius, smallest sigma) apart (but no more than
  ``_MAX_POINTS`` points), of the fraction of
  samples within r of that point; ``RiskEstimate.p_point_max`` is the worst such fraction for
  any obstacle (the union at one point, what Eq. 11 bounds per instant), for all-static
  scenarios. This is what the half-plane risk model (``planner.chance``) bounds: it keeps the
  per-point bound but not the whole-path one.

Intervals are 95 % Clopper-Pearson (``scipy.stats.binomtest(...).proportion_ci``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.stats import binomtest

from planner.obstacles import ConstantVelocityObstacle, GaussianObstacle, MixtureObstacle
from planner.scenario import Scenario

_CHUNK = 25_000  # samples per chunk (bounds memory; progress is reported per chunk)
_BLOCK = 4_096  # static obstacles: samples per block in the pruned distance computation
_MOVING_ELEMENTS = 500_000  # moving obstacles: samples x grid times simulated at once
_POINT_SPACING = 0.25  # static per-point figures: path points this many min(r, sigma) apart
_MAX_POINTS = 4_000  # ... but at most this many points


@dataclass(frozen=True)
class ObstacleRisk:
    """Empirical collision probability with one obstacle, next to its risk level alpha."""

    name: str
    alpha: float
    moving: bool
    hits: int
    p: float
    ci95: tuple[float, float]
    p_step_max: float  # worst per-instant probability: per grid time (moving), path point (static)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "alpha": self.alpha,
            "moving": self.moving,
            "hits": self.hits,
            "p": self.p,
            "ci95": list(self.ci95),
            "within_alpha": self.ci95[0] <= self.alpha,
            "p_step_max": self.p_step_max,
        }


@dataclass(frozen=True)
class RiskEstimate:
    """Empirical P(any collision) over ``samples`` draws, next to the bound sum(alpha_i) (Eq. 11).

    ``within_bound`` is True when the lower end of the 95 % interval is <= the bound, i.e. the
    samples do not show the bound to be violated.
    """

    samples: int
    seed: int
    dt_s: float
    hits: int
    p_collision: float
    ci95: tuple[float, float]
    bound: float
    delta: float | None
    per_obstacle: tuple[ObstacleRisk, ...]
    elapsed_s: float
    p_point_max: float | None = None  # all-static: worst union probability at one path point

    @property
    def within_bound(self) -> bool:
        return self.ci95[0] <= self.bound

    def to_dict(self) -> dict:
        return {
            "samples": self.samples,
            "seed": self.seed,
            "dt_s": self.dt_s,
            "hits": self.hits,
            "p_collision": self.p_collision,
            "ci95": list(self.ci95),
            "bound": self.bound,
            "delta": self.delta,
            "within_bound": self.within_bound,
            "per_obstacle": [o.to_dict() for o in self.per_obstacle],
            "elapsed_s": self.elapsed_s,
            "p_point_max": self.p_point_max,
        }


def _ci95(hits: int, n: int) -> tuple[float, float]:
    ci = binomtest(hits, n).proportion_ci(confidence_level=0.95, method="exact")
    return float(ci.low), float(ci.high)


def _point_segment_distance(
    x: np.ndarray, a: np.ndarray, d: np.ndarray, dd: np.ndarray
) -> np.ndarray:
    """Distances (S, M) from points x (S, 2) to segments a + s d, s in [0, 1] (dd = |d|^2)."""
    rel = x[:, None, :] - a[None, :, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(dd > 0.0, np.einsum("smk,mk->sm", rel, d) / dd, 0.0)
    s = np.clip(s, 0.0, 1.0)
    return np.linalg.norm(rel - s[..., None] * d[None], axis=2)


def _static_hits(x: np.ndarray, mean: np.ndarray, path: np.ndarray, radius: float) -> np.ndarray:
    """For each sample position x (S, 2): is the exact distance to the polyline <= radius?

    Exact, but pruned: a segment farther than |x - mean| + radius from ``mean`` cannot be within
    radius of x (triangle inequality), so samples are processed in blocks of increasing |x - mean|
    against only the segments that can matter.
    """
    if len(path) == 1:
        return np.linalg.norm(x - path[0], axis=1) <= radius
    a = path[:-1]
    d = path[1:] - a
    dd = np.einsum("ij,ij->i", d, d)
    seg_dist = _point_segment_distance(mean[None], a, d, dd)[0]
    rho = np.linalg.norm(x - mean, axis=1)
    order = np.argsort(rho)
    hits = np.zeros(len(x), dtype=bool)
    for lo in range(0, len(x), _BLOCK):
        idx = order[lo : lo + _BLOCK]
        near = seg_dist <= rho[idx[-1]] + radius
        if near.any():
            dist = _point_segment_distance(x[idx], a[near], d[near], dd[near])
            hits[idx] = (dist <= radius).any(axis=1)
    return hits


def _dense_points(path: np.ndarray, spacing: float) -> np.ndarray:
    """Points (M, 2) along the polyline, every vertex and at most ``spacing`` m apart."""
    pts = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        pts.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.concatenate(pts)


def _point_spacing(scenario: Scenario, path: np.ndarray) -> float:
    """Spacing (m) of the per-point figures for static obstacles (``_POINT_SPACING``)."""
    scales = [
        min(float(o.radius), float(np.sqrt(np.linalg.eigvalsh(o.cov)[0])))
        for o in scenario.obstacles
        if isinstance(o, GaussianObstacle) and o.radius > 0.0
    ]
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    floor = length / _MAX_POINTS
    return max(_POINT_SPACING * min(scales, default=1.0), floor, 1e-9)


def _count_near_points(
    drawn: dict[int, np.ndarray],
    obstacles: tuple,
    points: np.ndarray,
    counts: np.ndarray,
    union: np.ndarray,
) -> None:
    """Add, per static obstacle i (samples ``drawn[i]`` (S, 2)) and path point m, the samples
    within r_i of the point to ``counts[i, m]``, and those within r of it for any obstacle (the
    same sample index: one joint draw) to ``union[m]``. Blocks of samples bound the memory."""
    if not drawn:
        return
    n = len(next(iter(drawn.values())))
    block = max(1, 2_000_000 // len(points))
    for lo in range(0, n, block):
        any_near = np.zeros((min(block, n - lo), len(points)), dtype=bool)
        for i, x in drawn.items():
            d = x[lo : lo + block, None, :] - points[None, :, :]
            near = np.einsum("smk,smk->sm", d, d) <= float(obstacles[i].radius) ** 2
            counts[i] += near.sum(axis=0)
            any_near |= near
        union += any_near.sum(axis=0)


def _trajectories(
    x0: np.ndarray, dts: np.ndarray, q: float, rng: np.random.Generator
) -> np.ndarray:
    """Positions (S, T, 2) after each of the steps ``dts`` (T,) from initial states x0 (S, 4).

    Exact discretisation of the white-noise-acceleration model per axis: over a step dt the
    (position, velocity) noise is N(0, q [[dt^3/3, dt^2/2], [dt^2/2, dt]]), drawn through its
    Cholesky factor [[a, 0], [b, c]]; the recursion is unrolled with cumulative sums over time.
    """
    s, t = len(x0), len(dts)
    step_v = np.broadcast_to(x0[:, None, 2:], (s, t, 2))
    drift = dts[None, :, None] * step_v
    if q > 0.0 and np.any(dts > 0.0):
        a = np.sqrt(q * dts**3 / 3.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            b = np.where(a > 0.0, q * dts**2 / 2.0 / a, 0.0)
        c = np.sqrt(q * dts / 4.0)
        z = rng.standard_normal((s, t, 2, 2))  # [sample, step, axis, (z1, z2)]
        w_pos = a[None, :, None] * z[..., 0]
        w_vel = b[None, :, None] * z[..., 0] + c[None, :, None] * z[..., 1]
        # Velocity at the start of step k: v0 + the velocity noise of the steps before it.
        v_start = step_v + np.cumsum(w_vel, axis=1) - w_vel
        drift = dts[None, :, None] * v_start + w_pos
    return x0[:, None, :2] + np.cumsum(drift, axis=1)


def _moving_hits(
    obs: ConstantVelocityObstacle,
    n: int,
    path: np.ndarray,
    times_s: np.ndarray,
    dt_s: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Whole-path hits (n,) and per-step hit counts (T,) for n sampled true trajectories.

    The obstacle is simulated on the step grid: the path's span cut into steps of at most dt_s,
    plus t0_s when it falls inside (before it the state stands still). Within a step it moves on
    the chord between its step-end positions; the ownship's vertex times are added as breakpoints
    (positions there interpolated on that chord), so the relative motion is exactly piecewise
    linear and its minimum distance over each piece is taken in closed form.
    """
    r2 = float(obs.radius) ** 2
    t_first, t_last = float(times_s[0]), float(times_s[-1])
    steps = int(np.ceil((t_last - t_first) / dt_s)) if t_last > t_first else 0
    extra = [obs.t0_s] if t_first < obs.t0_s < t_last else []
    grid = np.unique(np.concatenate([t_first + dt_s * np.arange(steps), [t_last], extra]))
    eff = np.maximum(grid, obs.t0_s)
    dts = np.diff(np.concatenate([[obs.t0_s], eff]))  # step 0 takes the state to grid[0]
    fine = np.unique(np.concatenate([grid, times_s]))
    k = np.clip(np.searchsorted(grid, fine, side="right") - 1, 0, max(len(grid) - 2, 0))
    k1 = np.minimum(k + 1, len(grid) - 1)
    span = grid[k1] - grid[k]
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(span > 0.0, (fine - grid[k]) / span, 0.0)[None, :, None]
    own_step = np.column_stack([np.interp(grid, times_s, path[:, j]) for j in (0, 1)])
    own_fine = np.column_stack([np.interp(fine, times_s, path[:, j]) for j in (0, 1)])
    hits = np.zeros(n, dtype=bool)
    counts = np.zeros(len(grid), dtype=np.int64)
    sub = max(16, _MOVING_ELEMENTS // len(fine))
    for lo in range(0, n, sub):
        m = min(sub, n - lo)
        x0 = rng.multivariate_normal(obs.state, obs.state_cov, size=m, method="cholesky")
        pos = _trajectories(x0, dts, obs.accel_psd, rng)  # (m, steps, 2) at the grid times
        if obs.turn_rate_rps != 0.0:  # the arc's offset from the straight mean
            straight = obs.state[:2] + (eff - obs.t0_s)[:, None] * obs.state[2:]
            pos = pos + (obs.mean_positions(grid) - straight)[None]
        at_step = pos - own_step[None]
        counts += (np.einsum("stk,stk->st", at_step, at_step) <= r2).sum(axis=0)
        rel = (1.0 - w) * pos[:, k] + w * pos[:, k1] - own_fine[None]
        near = np.einsum("stk,stk->st", rel, rel) <= r2
        # Minimum of |rel_j + s (rel_j+1 - rel_j)| over s in [0, 1] on each linear piece.
        e = np.diff(rel, axis=1)
        ee = np.einsum("stk,stk->st", e, e)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(ee > 0.0, -np.einsum("stk,stk->st", rel[:, :-1], e) / ee, 0.0)
        closest = rel[:, :-1] + np.clip(s, 0.0, 1.0)[..., None] * e
        swept = np.einsum("stk,stk->st", closest, closest) <= r2
        hits[lo : lo + m] = near.any(axis=1) | swept.any(axis=1)
    return hits, counts


def _mixture_hits(
    obs: MixtureObstacle,
    n: int,
    path: np.ndarray,
    times_s: np.ndarray,
    dt_s: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """``_moving_hits`` for a mixture: each of the n draws follows the component drawn for it
    (probability its weight). Every component's step grid is the same (the path's)."""
    pick = rng.choice(len(obs.weights), size=n, p=obs.weights)
    hits = np.zeros(n, dtype=bool)
    counts = None
    for k, comp in enumerate(obs.components):
        mine = pick == k
        if not mine.any():
            continue
        hit, got = _moving_hits(comp, int(mine.sum()), path, times_s, dt_s, rng)
        hits[mine] = hit
        counts = got if counts is None else counts + got
    return hits, counts


def _check_inputs(
    path: np.ndarray, times_s: np.ndarray, samples: int, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    path = np.asarray(path, dtype=float)
    times_s = np.asarray(times_s, dtype=float)
    if path.ndim != 2 or path.shape[1] != 2 or len(path) < 1 or not np.all(np.isfinite(path)):
        raise ValueError(f"path: expected a finite (N, 2) array of ENU metres, got {path.shape}")
    if times_s.shape != (len(path),) or not np.all(np.isfinite(times_s)):
        raise ValueError(
            f"times_s: expected {len(path)} finite arrival times (one per path point), "
            f"got shape {times_s.shape}"
        )
    dt = np.diff(times_s)
    moved = np.any(np.diff(path, axis=0) != 0.0, axis=1)
    if np.any(dt < 0.0) or np.any((dt == 0.0) & moved):
        raise ValueError("times_s: must increase along the path wherever the position changes")
    if isinstance(samples, bool) or int(samples) != samples or samples < 1:
        raise ValueError(f"samples: expected a positive integer, got {samples!r}")
    if not np.isfinite(dt_s) or dt_s <= 0.0:
        raise ValueError(f"dt_s: expected a positive finite step in seconds, got {dt_s!r}")
    return path, times_s


def monte_carlo_risk(
    scenario: Scenario,
    path: np.ndarray,
    times_s: np.ndarray,
    samples: int,
    seed: int,
    dt_s: float = 0.1,
    progress: Callable[[int, int], None] | None = None,
) -> RiskEstimate:
    """Empirical collision probabilities of ``path`` (N, 2) ENU m flown at ``times_s`` (N,) s.

    ``samples`` draws of every obstacle's true position (static) or trajectory (moving), with
    ``numpy.random.default_rng`` streams spawned from ``seed`` (one per obstacle, so results depend
    only on seed and samples). ``dt_s`` is the largest simulation step for moving obstacles (s).
    ``progress(done, total)`` is called after each chunk of samples.
    """
    started = time.perf_counter()
    path, times_s = _check_inputs(path, times_s, samples, dt_s)
    samples = int(samples)
    obstacles = scenario.obstacles
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(obstacles))]
    moving = [not isinstance(o, GaussianObstacle) for o in obstacles]
    hits_per = np.zeros(len(obstacles), dtype=np.int64)
    step_counts: list[np.ndarray | None] = [None] * len(obstacles)
    union_hits = 0
    points = _dense_points(path, _point_spacing(scenario, path))
    point_counts = np.zeros((len(obstacles), len(points)), dtype=np.int64)
    point_union = np.zeros(len(points), dtype=np.int64)
    for lo in range(0, samples, _CHUNK):
        n = min(_CHUNK, samples - lo)
        any_hit = np.zeros(n, dtype=bool)
        drawn: dict[int, np.ndarray] = {}
        for i, obs in enumerate(obstacles):
            if isinstance(obs, GaussianObstacle):
                x = rngs[i].multivariate_normal(obs.mean, obs.cov, size=n, method="cholesky")
                hit = _static_hits(x, obs.mean, path, float(obs.radius))
                if obs.radius > 0.0:  # a point obstacle is never within 0 of a point
                    drawn[i] = x
            else:
                draw = _mixture_hits if isinstance(obs, MixtureObstacle) else _moving_hits
                hit, counts = draw(obs, n, path, times_s, dt_s, rngs[i])
                step_counts[i] = counts if step_counts[i] is None else step_counts[i] + counts
            hits_per[i] += hit.sum()
            any_hit |= hit
        union_hits += int(any_hit.sum())
        _count_near_points(drawn, obstacles, points, point_counts, point_union)
        if progress is not None:
            progress(lo + n, samples)
    per = tuple(
        ObstacleRisk(
            name=obs.name or f"obstacles[{i}]",
            alpha=float(scenario.alphas[i]),
            moving=moving[i],
            hits=int(hits_per[i]),
            p=float(hits_per[i]) / samples,
            ci95=_ci95(int(hits_per[i]), samples),
            p_step_max=float((step_counts[i] if moving[i] else point_counts[i]).max()) / samples,
        )
        for i, obs in enumerate(obstacles)
    )
    return RiskEstimate(
        samples=samples,
        seed=int(seed),
        dt_s=float(dt_s),
        hits=union_hits,
        p_collision=union_hits / samples,
        ci95=_ci95(union_hits, samples),
        bound=scenario.risk_bound,
        delta=scenario.delta,
        per_obstacle=per,
        elapsed_s=time.perf_counter() - started,
        p_point_max=None if any(moving) else float(point_union.max()) / samples,
    )
