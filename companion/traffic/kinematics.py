"""What an aircraft can do: kinematic checks of an address's reports against one another.

A track keeps the last few reports that updated it as ``Fix`` values. These tests ask whether a
new report could come from the same aircraft, whatever its velocity field says and however
irregular the report times are. They are the classic two- and three-point tests of logic-based
track initiation (Bar-Shalom, Willett, Tian, *Tracking and Data Fusion*, sec. 3.3): the second
report must lie within the reach of the first at the fastest speed an aircraft has, the third
within what the fastest turn or acceleration can make of the first two.

Errors allowed for: each report's position noise (its per-axis variance), its time's error
(``time_sigma_s``: a report whose time is not its position's time, as in network feeds; it moves
the position along the track by speed x error), and the bounds ``max_speed_mps`` and
``max_accel_mps2``. A bound is a hard limit on the motion; noise terms are scaled to the
chi-square(2) point ``n_sigma`` (3.72 at 99.9 %), and both are added: a report is implausible
only when no motion within the bounds and no noise within ``n_sigma`` explains it.

Frames and units: ENU metres (horizontal E, N), m/s, seconds on the vehicle clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from companion.traffic.measurement import Measurement


@dataclass(frozen=True, slots=True)
class Fix:
    """One report as the kinematic checks see it."""

    t_s: float
    en_m: np.ndarray  # (2,) horizontal position
    var_m2: float  # per-axis position variance (the larger of E, N)
    time_sigma_s: float  # std of the report time's error
    vel_en_mps: np.ndarray | None = None  # (2,) reported horizontal velocity
    vel_var_m2ps2: float = 0.0  # its per-axis variance

    @classmethod
    def of(cls, meas: Measurement) -> Fix:
        cov = meas.pos_cov_m2
        vel = None if meas.vel_enu_mps is None else np.asarray(meas.vel_enu_mps[:2], float)
        vcov = meas.vel_cov_m2ps2
        vvar = 0.0 if vcov is None else float(max(vcov[0, 0], vcov[1, 1]))
        return cls(
            float(meas.t_s),
            np.asarray(meas.pos_enu_m[:2], float),
            float(max(cov[0, 0], cov[1, 1])),
            float(meas.time_sigma_s),
            vel,
            vvar,
        )


@dataclass(frozen=True)
class Limits:
    """What any aircraft can do, and how far noise is allowed to reach."""

    max_speed_mps: float = 350.0
    max_accel_mps2: float = 20.0
    n_sigma: float = 3.72  # sqrt of the chi-square(2) 99.9 % point


def reachable(a: Fix, b: Fix, limits: Limits, speed_mps: float | None = None) -> bool:
    """``b`` is within the reach of ``a`` at ``max_speed_mps`` over the stamped interval, and
    at ``speed_mps`` (a bound on the aircraft's speed: its track's; None: ``max_speed_mps``)
    over the time errors of both, which can make the true interval that much longer."""
    speed = limits.max_speed_mps if speed_mps is None else min(speed_mps, limits.max_speed_mps)
    jitter = limits.n_sigma * math.hypot(a.time_sigma_s, b.time_sigma_s)
    noise = limits.n_sigma * math.sqrt(a.var_m2 + b.var_m2)
    reach = limits.max_speed_mps * abs(b.t_s - a.t_s) + speed * jitter + noise
    return float(np.hypot(*(b.en_m - a.en_m))) <= reach


def plausible(
    chain: Sequence[Fix], new: Fix, limits: Limits, speed_mps: float | None = None
) -> bool:
    """``new`` could be the same aircraft as the reports of ``chain`` (oldest first): reachable
    from the last one, and, with two or more, within what ``max_accel_mps2`` can make of the
    constant-velocity extrapolation of the last two (the three-point test). ``speed_mps``
    bounds the aircraft's speed for the time errors (``reachable``). An empty chain explains
    nothing."""
    if not chain:
        return False
    last = chain[-1]
    if not new.t_s > last.t_s or not reachable(last, new, limits, speed_mps):
        return False
    if len(chain) < 2:
        return True
    p0, p1 = chain[-2], last
    dt01 = p1.t_s - p0.t_s
    if not dt01 > 0.0:
        return True
    dt12 = new.t_s - p1.t_s
    r = dt12 / dt01
    vel = (p1.en_m - p0.en_m) / dt01
    predicted = p1.en_m + vel * dt12
    # Under |a| <= a_max the two-point extrapolation is off by at most a_max/2 dt12 (dt12 + dt01).
    bound = 0.5 * limits.max_accel_mps2 * dt12 * (dt12 + dt01)
    var = new.var_m2 + (1.0 + r) ** 2 * p1.var_m2 + r**2 * p0.var_m2
    speed2 = max(float(vel @ vel), 0.0 if speed_mps is None else speed_mps**2)
    var += speed2 * (new.time_sigma_s**2 + (1.0 + r) ** 2 * p1.time_sigma_s**2
                     + r**2 * p0.time_sigma_s**2)  # fmt: skip
    miss = float(np.hypot(*(new.en_m - predicted)))
    return miss <= bound + limits.n_sigma * math.sqrt(var)


def velocity_nis(a: Fix, b: Fix, limits: Limits) -> float | None:
    """How far the displacement from ``a`` to ``b`` disagrees with their reported velocities
    (None unless both carry one): the normalised squared difference between the displacement
    and the trapezoid (v_a + v_b) / 2 dt. Under the reported velocities the difference comes
    from position noise, the velocities' noise, the time errors moving each position along its
    own velocity, and an acceleration within ``max_accel_mps2`` (at most a_max dt^2 / 4, taken
    as one more standard deviation). Chi-square(2) when the velocities are right, large when a
    velocity field is stale or wrong. Two velocities equal to the last bit are a claim that
    the velocity did not change: no acceleration is allowed for then (a frozen field moving
    over positions that do not follow it is found at any report interval)."""
    if a.vel_en_mps is None or b.vel_en_mps is None:
        return None
    dt = b.t_s - a.t_s
    if not dt > 0.0:
        return None
    mean_vel = 0.5 * (a.vel_en_mps + b.vel_en_mps)
    err = (b.en_m - a.en_m) - mean_vel * dt
    var = a.var_m2 + b.var_m2 + 0.25 * dt * dt * (a.vel_var_m2ps2 + b.vel_var_m2ps2)
    if not np.array_equal(a.vel_en_mps, b.vel_en_mps):
        # A velocity that changed may have changed in any way an acceleration allows; one
        # reported twice to the last bit claims it did not change (a frozen field: it is then
        # tested as a constant velocity, which a circling aircraft's never is).
        var += (0.25 * limits.max_accel_mps2 * dt * dt) ** 2
    # A time error moves a position along its own velocity only (rank one, as the filter's
    # jitter term): taken in every direction, 1 s at 86 m/s hid a frozen field 50 m/s off
    # across the track until 5 s before the meeting (bench/real_encounters.py, sydney).
    cov = var * np.eye(2)
    cov += a.time_sigma_s**2 * np.outer(a.vel_en_mps, a.vel_en_mps)
    cov += b.time_sigma_s**2 * np.outer(b.vel_en_mps, b.vel_en_mps)
    return float(err @ np.linalg.solve(cov, err))
