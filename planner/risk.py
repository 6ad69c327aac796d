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
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numba import njit

from planner.boxed import Boxed, boxed
from planner.geometry import point_ellipse_distance, segment_hits
from planner.obstacles import Obstacle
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
    dt: float,
) -> bool:
    """True when the straight motion a (at ta) -> b (at tb) is clear of every grown risk domain."""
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
        for i in range(n_mv):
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
        risk.mv_rad, risk.dt_s,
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
    ) -> RiskChecker:
        """Precompute the risk domains: static ones once, moving ones per step up to horizon."""
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        static = [(o, k) for o, k in zip(obstacles, thresholds, strict=True) if o.is_static]
        moving = [(o, k) for o, k in zip(obstacles, thresholds, strict=True) if not o.is_static]
        st_cen = np.array([o.mean for o, _ in static], dtype=float).reshape(-1, 2)
        st_shp = _shape_entries(np.array([k * o.cov for o, k in static]).reshape(-1, 2, 2))
        st_rad = np.array([o.radius for o, _ in static], dtype=float)
        n_steps = int(np.ceil(horizon_s / dt_s)) if moving else 0
        mv_cen = np.zeros((len(moving), n_steps, 2))
        mv_shp = np.zeros((len(moving), n_steps, 3))
        mv_rad = np.zeros((len(moving), n_steps))
        if moving:
            times = np.arange(n_steps + 1) * dt_s
            for i, (obs, k) in enumerate(moving):
                means, covs = obs.predict(times)
                lo, hi = covs[:-1], covs[1:]
                upper = np.where(
                    _dominates(hi, lo)[:, None, None],
                    hi,
                    np.where(_dominates(lo, hi)[:, None, None], lo, lo + hi),
                )
                mv_cen[i] = 0.5 * (means[:-1] + means[1:])
                mv_shp[i] = _shape_entries(k * upper)
                mv_rad[i] = obs.radius + 0.5 * np.linalg.norm(means[1:] - means[:-1], axis=1)
        bundle = RiskBundle(
            st_cen=np.ascontiguousarray(st_cen),
            st_shp=np.ascontiguousarray(st_shp),
            st_rad=st_rad,
            mv_cen=mv_cen,
            mv_shp=mv_shp,
            mv_rad=mv_rad,
            dt_s=float(dt_s),
            zones=zone_arrays(zones, zone_margin_m),
        )
        return cls(bundle, float(n_steps * dt_s if moving else horizon_s))

    @classmethod
    def for_scenario(cls, scenario: Scenario, dt_s: float = 0.5, horizon_s: float = 600.0):
        return cls.build(
            scenario.obstacles, scenario.thresholds, dt_s, horizon_s, scenario.zones,
            scenario.zone_margin_m,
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
