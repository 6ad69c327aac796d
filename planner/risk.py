"""The chance-constraint checker: is a state, a motion, a path free of every risk domain (and
inside the deterministic zones, ``planner.zones``)?

This is the planner's validity checker and motion validator (in OMPL's sense): the searches in
``planner.rrt`` and ``planner.tree`` never know why a motion is unsafe, they only ask this
module. They hold a ``RiskBundle`` and hand it back unopened to the compiled questions
``motion_free`` (is the motion free?), ``motion_penalty`` (its Eq. 5 penalty) and
``time_varying`` (can the answer depend on when the motion is flown?).

Static obstacles: risk domain i is the ellipse (mu_i, k_i Sigma_i), k_i = F^-1(1 - alpha_i, 2)
(Eq. 9), grown by the obstacle's radius r_i; edges are decided exactly (``planner.geometry``).

Moving obstacles: each motion carries arrival times (planner clock, seconds). Time is cut into
steps of ``dt_s``; for step j = [j dt, (j+1) dt] the part of the motion flown during the step is
checked against a region that contains the obstacle's risk domain at EVERY instant of the step,
so nothing slips through between steps:
  * the mean moves linearly within the step (constant-velocity prediction; one that stops,
    ``mean_stop_s``, stops on that segment), so it stays within |m_{j+1} - m_j| / 2 of the
    step's mid-mean: the radius grows by that much;
  * n^T Sigma(t) n is convex in t for the constant-velocity model (its position covariance is
    P_pp + t (P_pv + P_vp) + t^2 P_vv + q t^3 / 3 I with P_vv >= 0, q >= 0), so on the step it is
    at most max(n^T Sigma_j n, n^T Sigma_{j+1} n); the shape used is Sigma_{j+1} or Sigma_j when one
    dominates the other in the Loewner order, else their sum, which dominates both.
This is the discrete-time constraint of Eq. 5 made continuous at the cost of a small inflation
(shrinking with dt). Motions that end after the prediction horizon (``horizon_s``) are not free.

Mixture obstacles (``planner.obstacles.MixtureObstacle``): each component is a moving domain of
its own, at a level that may change from step to step (``mixture_step_thresholds``: the
obstacle's alpha_i shared by ``planner.chance.mixture_levels`` at the step's spreads, so that
sum_k w_k alpha_k <= alpha_i at every instant of the step). A component whose grown step
region lies inside another's at every step is left out (``_contained``): a motion clear of
the other is clear of it. The searches see only more moving domains.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numba import njit

from planner.boxed import Boxed, boxed
from planner.chance import RiskModel, mixture_levels
from planner.geometry import point_ellipse_distance, segment_hits
from planner.obstacles import MixtureObstacle, Obstacle
from planner.scenario import Scenario
from planner.zones import Zone, ZoneBundle, zone_arrays, zones_segment_ok


class RiskBundle(NamedTuple):
    """Grown risk domains and zones as the compiled checks read them (``RiskChecker.build``):
    the only thing the searches hold of the risk model. Static obstacles: centre, shape
    [s11, s12, s22] of k Sigma, radius; moving ones the same per time step of ``dt_s``. ENU m,
    seconds on the planner clock."""

    st_cen: np.ndarray  # (B, 2)
    st_shp: np.ndarray  # (B, 3)
    st_rad: np.ndarray  # (B,)
    mv_cen: np.ndarray  # (M, J, 2)
    mv_shp: np.ndarray  # (M, J, 3)
    mv_rad: np.ndarray  # (M, J)
    mv_bnd: np.ndarray  # (M, J) bounding radius of each grown region about its centre
    dt_s: float
    zones: ZoneBundle


@njit(cache=True, nogil=True)
def edge_free_arrays(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    ta: float,
    tb: float,
    st_cen: np.ndarray,
    st_shp: np.ndarray,
    st_rad: np.ndarray,
    mv_cen: np.ndarray,
    mv_shp: np.ndarray,
    mv_rad: np.ndarray,
    mv_bnd: np.ndarray,
    dt: float,
) -> bool:
    """True when the straight motion a (at ta) -> b (at tb) is clear of every grown risk domain.
    A moving region whose bounding circle (``mv_bnd``) the motion's part misses is skipped
    before the exact test: most regions are far from most motions (each mixture component is
    one more region)."""
    for i in range(st_cen.shape[0]):
        if segment_hits(
            ax,
            ay,
            bx,
            by,
            st_cen[i, 0],
            st_cen[i, 1],
            st_shp[i, 0],
            st_shp[i, 1],
            st_shp[i, 2],
            st_rad[i],
        ):
            return False
    n_mv = mv_cen.shape[0]
    if n_mv == 0:
        return True
    n_steps = mv_cen.shape[1]
    if tb > n_steps * dt:
        return False
    j0 = int(ta / dt)
    j1 = min(int(tb / dt), n_steps - 1)
    span = tb - ta
    for j in range(j0, j1 + 1):
        t_lo = max(ta, j * dt)
        t_hi = min(tb, (j + 1) * dt)
        if span > 0.0:
            f_lo = (t_lo - ta) / span
            f_hi = (t_hi - ta) / span
        else:
            f_lo = 0.0
            f_hi = 0.0
        px = ax + f_lo * (bx - ax)
        py = ay + f_lo * (by - ay)
        qx = ax + f_hi * (bx - ax)
        qy = ay + f_hi * (by - ay)
        ex = qx - px
        ey = qy - py
        ee = ex * ex + ey * ey
        for i in range(n_mv):
            wx = mv_cen[i, j, 0] - px
            wy = mv_cen[i, j, 1] - py
            u = 0.0
            if ee > 0.0:
                u = min(1.0, max(0.0, (wx * ex + wy * ey) / ee))
            gx = wx - u * ex
            gy = wy - u * ey
            if gx * gx + gy * gy > mv_bnd[i, j] * mv_bnd[i, j]:
                continue
            if segment_hits(
                px,
                py,
                qx,
                qy,
                mv_cen[i, j, 0],
                mv_cen[i, j, 1],
                mv_shp[i, j, 0],
                mv_shp[i, j, 1],
                mv_shp[i, j, 2],
                mv_rad[i, j],
            ):
                return False
    return True


@njit(cache=True, nogil=True)
def clearance_penalty(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    ta: float,
    tb: float,
    st_cen: np.ndarray,
    st_shp: np.ndarray,
    mv_cen: np.ndarray,
    mv_shp: np.ndarray,
    dt: float,
    weight: float,
    scale_m: float,
) -> float:
    """Sum over the motion's time steps of phi(x_t) dt (Eq. 5).

    phi = weight * sum_i exp(-d_i / scale).

    d_i is the Euclidean distance (m) from x_t to risk domain i; the penalty discourages paths
    that graze the risk-domain boundaries. Units: seconds of equivalent flight time.
    """
    if weight <= 0.0:
        return 0.0
    span = tb - ta
    n = max(1, int(np.ceil(span / dt)))
    total = 0.0
    n_steps = mv_cen.shape[1] if mv_cen.shape[0] > 0 else 0
    for k in range(n):
        f = (k + 0.5) / n
        x = ax + f * (bx - ax)
        y = ay + f * (by - ay)
        phi = 0.0
        for i in range(st_cen.shape[0]):
            d = point_ellipse_distance(
                x, y, st_cen[i, 0], st_cen[i, 1], st_shp[i, 0], st_shp[i, 1], st_shp[i, 2]
            )
            phi += np.exp(-d / scale_m)
        if n_steps > 0:
            j = min(int((ta + f * span) / dt), n_steps - 1)
            for i in range(mv_cen.shape[0]):
                d = point_ellipse_distance(
                    x,
                    y,
                    mv_cen[i, j, 0],
                    mv_cen[i, j, 1],
                    mv_shp[i, j, 0],
                    mv_shp[i, j, 1],
                    mv_shp[i, j, 2],
                )
                phi += np.exp(-d / scale_m)
        total += weight * phi * (span / n)
    return total


@njit(cache=True, nogil=True)
def motion_free(
    risk: RiskBundle, ax: float, ay: float, bx: float, by: float, ta: float, tb: float
) -> bool:
    """The straight motion a (at ta) -> b (at tb) is clear of every grown risk domain (a == b:
    a hover) and keeps to every deterministic zone (``planner.zones``)."""
    return zones_segment_ok(risk.zones, ax, ay, bx, by) and edge_free_arrays(
        ax, ay, bx, by, ta, tb, risk.st_cen, risk.st_shp, risk.st_rad, risk.mv_cen, risk.mv_shp,
        risk.mv_rad, risk.mv_bnd, risk.dt_s,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def motion_penalty(
    risk: RiskBundle, ax: float, ay: float, bx: float, by: float, ta: float, tb: float,
    weight: float, scale_m: float,
) -> float:  # fmt: skip
    """The Eq. 5 clearance penalty of the motion (s), ``clearance_penalty`` over the bundle."""
    return clearance_penalty(
        ax, ay, bx, by, ta, tb, risk.st_cen, risk.st_shp, risk.mv_cen, risk.mv_shp, risk.dt_s,
        weight, scale_m,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def time_varying(risk: RiskBundle) -> bool:
    """Whether a motion is free can depend on when it is flown (there are moving obstacles):
    then a search must try slower motions and waits, and re-check the motions whose times it
    changes; otherwise only where a motion goes matters."""
    return risk.mv_cen.shape[0] > 0


@njit(cache=True, nogil=True)
def _boxed_motion_free(
    boxed_risk: Boxed, ax: float, ay: float, bx: float, by: float, ta: float, tb: float
) -> bool:
    """``motion_free`` called from Python, on the boxed bundle (``planner.boxed``)."""
    return motion_free(boxed_risk.value, ax, ay, bx, by, ta, tb)


@njit(cache=True, nogil=True)
def _first_blocked_leg(boxed_risk: Boxed, points: np.ndarray, times_s: np.ndarray) -> int:
    """The first leg i (points[i] at times_s[i] -> points[i + 1]) that ``motion_free`` refuses,
    or -1: one call from Python per path, not one per leg."""
    risk = boxed_risk.value
    for i in range(points.shape[0] - 1):
        if not motion_free(
            risk, points[i, 0], points[i, 1], points[i + 1, 0], points[i + 1, 1], times_s[i],
            times_s[i + 1],
        ):  # fmt: skip
            return i
    return -1


def _shape_entries(shapes: np.ndarray) -> np.ndarray:
    """(..., 2, 2) symmetric matrices -> (..., 3) as [s11, s12, s22]."""
    return np.stack([shapes[..., 0, 0], shapes[..., 0, 1], shapes[..., 1, 1]], axis=-1)


def _dominates(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a - b positive semidefinite, for stacks of 2x2 matrices."""
    d = a - b
    det = d[..., 0, 0] * d[..., 1, 1] - d[..., 0, 1] * d[..., 1, 0]
    return (d[..., 0, 0] >= 0.0) & (d[..., 1, 1] >= 0.0) & (det >= -1e-12 * np.abs(a).max())


def step_regions(obs: Obstacle, dt_s: float, n_steps: int) -> tuple[np.ndarray, ...]:
    """A moving Gaussian's region per check step (module docstring): centres (J, 2), shapes
    (J, 2, 2) that dominate Sigma(t) on the step (to be scaled by the threshold k), and radii
    (J,) grown by half the mean's motion on the step. ENU m, steps of ``dt_s`` from t = 0."""
    times = np.arange(n_steps + 1) * dt_s
    means, covs = obs.predict(times)
    lo, hi = covs[:-1], covs[1:]
    upper = np.where(
        _dominates(hi, lo)[:, None, None],
        hi,
        np.where(_dominates(lo, hi)[:, None, None], lo, lo + hi),
    )
    centres = 0.5 * (means[:-1] + means[1:])
    radii = obs.radius + 0.5 * np.linalg.norm(means[1:] - means[:-1], axis=1)
    return centres, upper, radii


def spread(shapes: np.ndarray) -> np.ndarray:
    """sqrt(det) of each 2x2 matrix (..., 2, 2): a Gaussian's spread (m^2 for a covariance),
    as ``planner.chance.mixture_levels`` takes it."""
    det = shapes[..., 0, 0] * shapes[..., 1, 1] - shapes[..., 0, 1] * shapes[..., 1, 0]
    return np.sqrt(np.maximum(det, 0.0))


def _major_std(shapes: np.ndarray) -> np.ndarray:
    """sqrt of the largest eigenvalue of each 2x2 symmetric matrix (..., 2, 2), closed form."""
    a, b, c = shapes[..., 0, 0], shapes[..., 0, 1], shapes[..., 1, 1]
    return np.sqrt(0.5 * (a + c) + np.hypot(0.5 * (a - c), b))


def mixture_step_thresholds(
    mixtures: list[tuple[MixtureObstacle, float]], dt_s: float, n_steps: int, risk: RiskModel
) -> list[tuple[tuple[np.ndarray, ...], np.ndarray]]:
    """Per mixture (obstacle, its threshold k_i, so alpha_i = ``risk.level(k_i)``): each
    component's ``step_regions`` and its thresholds (K, J) per step, from one vectorised
    ``mixture_levels`` over every mixture's steps, with the spreads of the step's shapes."""
    if not mixtures:
        return []
    regions = [[step_regions(c, dt_s, n_steps) for c in m.components] for m, _ in mixtures]
    width = max(len(m.components) for m, _ in mixtures)
    spreads = np.ones((width, len(mixtures), n_steps))
    weights = np.zeros((width, len(mixtures), n_steps))
    alphas = np.empty((len(mixtures), n_steps))
    for i, ((m, k), regs) in enumerate(zip(mixtures, regions, strict=True)):
        for c, (_, upper, _) in enumerate(regs):
            spreads[c, i] = np.maximum(spread(upper), 1e-12)
            weights[c, i] = m.weights[c]
        alphas[i] = risk.level(k)
    _, ks = mixture_levels(alphas.reshape(-1), weights.reshape(width, -1),
                           spreads.reshape(width, -1), risk)  # fmt: skip
    ks = ks.reshape(width, len(mixtures), n_steps)
    return [(regs, ks[: len(regs), i]) for i, regs in enumerate(regions)]


def _contained(cen_a, shp_a, rad_a, cen_b, shp_b, rad_b) -> bool:
    """Region a (ellipse (cen, shp) grown by rad, per step) lies inside region b at every step.

    Sufficient test on support functions: with e = |c_a - c_b| + r_a - r_b, a lies in b when
    S_b - S_a is positive semidefinite and e <= 0, or when lambda_min(S_b - S_a) >= 2 e
    sqrt(lambda_max(S_a)) + e^2 (then sqrt(n^T S_b n) >= sqrt(n^T S_a n) + e for every unit n)."""
    probe = np.unique(np.linspace(0, len(rad_a) - 1, 9).astype(int))  # most fail at a few
    if len(rad_a) > 9 and not _contained(cen_a[probe], shp_a[probe], rad_a[probe],
                                         cen_b[probe], shp_b[probe], rad_b[probe]):  # fmt: skip
        return False
    e = np.linalg.norm(cen_a - cen_b, axis=-1) + rad_a - rad_b
    d = shp_b - shp_a
    a, b, c = d[..., 0, 0], d[..., 0, 1], d[..., 1, 1]
    low = 0.5 * (a + c) - np.hypot(0.5 * (a - c), b)
    need = np.where(e > 0.0, 2.0 * e * _major_std(shp_a) + e**2, 0.0)
    return bool(np.all(low >= need - 1e-9 * np.abs(shp_b).max()))


@dataclass(frozen=True)
class RiskChecker:
    """A scenario's risk domains and zones (``bundle``) with the checks the searches and the
    companion ask of them from Python; ``horizon_s`` is how far ahead the moving obstacles'
    domains are known (planner clock, s): a motion that ends later is not free."""

    bundle: RiskBundle
    horizon_s: float

    @cached_property
    def _boxed(self) -> Boxed:
        """The bundle as Python hands it to the checks (``planner.boxed``)."""
        return boxed(self.bundle)

    @classmethod
    def build(
        cls,
        obstacles: tuple[Obstacle, ...] | list[Obstacle],
        thresholds: np.ndarray,
        dt_s: float = 0.5,
        horizon_s: float = 600.0,
        zones: tuple[Zone, ...] | list[Zone] = (),
        zone_margin_m: float = 0.0,
        risk: RiskModel | None = None,
    ) -> RiskChecker:
        """Precompute the risk domains: static ones once, moving ones per step up to horizon.
        ``thresholds``: k_i per obstacle (``RiskModel.threshold(alpha_i)``); a mixture's
        alpha_i = ``risk.level(k_i)`` is shared among its components per step (module
        docstring), which needs ``risk``, the model the thresholds came from."""
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        pairs = list(zip(obstacles, thresholds, strict=True))
        static = [(o, k) for o, k in pairs if o.is_static]
        mixtures = [(o, k) for o, k in pairs if isinstance(o, MixtureObstacle)]
        moving = [(o, k) for o, k in pairs if not (o.is_static or isinstance(o, MixtureObstacle))]
        if mixtures and risk is None:
            raise ValueError("mixture obstacles need the risk model their thresholds came from")
        for o, _ in mixtures:
            for c in o.components:
                if abs(c.turn_rate_rps) * dt_s > np.pi:
                    raise ValueError(
                        f"obstacle {o.name!r}: turn rate {c.turn_rate_rps} rad/s turns more "
                        f"than pi in a check step of {dt_s} s"
                    )
        st_cen = np.array([o.mean for o, _ in static], dtype=float).reshape(-1, 2)
        st_shp = _shape_entries(np.array([k * o.cov for o, k in static]).reshape(-1, 2, 2))
        st_rad = np.array([o.radius for o, _ in static], dtype=float)
        n_steps = int(np.ceil(horizon_s / dt_s)) if moving or mixtures else 0
        rows = [(*step_regions(o, dt_s, n_steps), np.full(n_steps, k)) for o, k in moving]
        for regs, ks in mixture_step_thresholds(mixtures, dt_s, n_steps, risk):
            grown = [(cen, k[:, None, None] * upper, rad) for (cen, upper, rad), k in
                     zip(regs, ks, strict=True)]  # fmt: skip
            kept: list[int] = []
            for a in range(len(grown)):
                inside = any(_contained(*grown[a], *grown[b]) for b in kept) or any(
                    _contained(*grown[a], *grown[b]) and not _contained(*grown[b], *grown[a])
                    for b in range(a + 1, len(grown))
                )
                if not inside:
                    kept.append(a)
            rows += [(regs[a][0], regs[a][1], regs[a][2], ks[a]) for a in kept]
        mv_cen = np.zeros((len(rows), n_steps, 2))
        mv_shp = np.zeros((len(rows), n_steps, 3))
        mv_rad = np.zeros((len(rows), n_steps))
        mv_bnd = np.zeros((len(rows), n_steps))
        for i, (cen, upper, rad, k) in enumerate(rows):
            mv_cen[i] = cen
            mv_shp[i] = _shape_entries(k[:, None, None] * upper)
            mv_rad[i] = rad
            # sqrt(lambda_max) + r, widened far beyond rounding: only a quick rejection.
            mv_bnd[i] = (np.sqrt(k) * _major_std(upper) + rad) * (1.0 + 1e-9) + 1e-6
        bundle = RiskBundle(
            st_cen=np.ascontiguousarray(st_cen),
            st_shp=np.ascontiguousarray(st_shp),
            st_rad=st_rad,
            mv_cen=mv_cen,
            mv_shp=mv_shp,
            mv_rad=mv_rad,
            mv_bnd=mv_bnd,
            dt_s=float(dt_s),
            zones=zone_arrays(zones, zone_margin_m),
        )
        return cls(bundle, float(n_steps * dt_s if n_steps else horizon_s))

    @classmethod
    def for_scenario(cls, scenario: Scenario, dt_s: float = 0.5, horizon_s: float = 600.0):
        return cls.build(
            scenario.obstacles, scenario.thresholds, dt_s, horizon_s, scenario.zones,
            scenario.zone_margin_m, scenario.risk,
        )  # fmt: skip

    def edge_free(self, a: np.ndarray, b: np.ndarray, ta: float, tb: float) -> bool:
        """The straight motion a (at ta s) -> b (at tb s) is clear of every grown risk domain
        and keeps to the zones (``motion_free``)."""
        ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
        return bool(_boxed_motion_free(self._boxed, ax, ay, bx, by, float(ta), float(tb)))

    def path_free(self, points: np.ndarray, times_s: np.ndarray) -> tuple[bool, int]:
        """(True, -1) when every leg is free at the times it is flown, else (False, leg index)."""
        leg = int(
            _first_blocked_leg(
                self._boxed,
                np.ascontiguousarray(points, dtype=float),
                np.ascontiguousarray(times_s, dtype=float),
            )
        )
        return leg < 0, leg

    def path_penalty(
        self, points: np.ndarray, times_s: np.ndarray, weight: float, scale_m: float
    ) -> float:
        """Sum of the Eq. 5 penalty over the path's time steps (seconds)."""
        if weight <= 0.0:
            return 0.0
        b = self.bundle
        return float(
            sum(
                clearance_penalty(
                    points[i, 0],
                    points[i, 1],
                    points[i + 1, 0],
                    points[i + 1, 1],
                    times_s[i],
                    times_s[i + 1],
                    b.st_cen,
                    b.st_shp,
                    b.mv_cen,
                    b.mv_shp,
                    b.dt_s,
                    weight,
                    scale_m,
                )
                for i in range(len(points) - 1)
            )
        )
