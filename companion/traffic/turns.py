"""A track's prediction as a mixture of a straight and a turning motion (``tracking.mixture``).

The single Gaussian of ``Track.to_obstacle`` predicts a straight line at the estimated velocity
with an allowance wide enough for the turns real aircraft fly (README, "Tracking traffic"). A
track that has been turning steadily is likely to go on turning: the mixture predicts it along
the arc of its estimated turn rate with probability ``turn_weight``, and straight otherwise (it
may roll out), each with a fraction of the kind's allowance. The weight is fixed per mode
rather than estimated by an interacting-multiple-model filter (``filterpy.kalman.IMMEstimator``):
the IMM needs a bank of filters per track, each updated on every report (the tracker's cost per
report would triple, bench/track_bench.py), and a Markov matrix that the recordings are too few
to calibrate; the turn rate and the mode here come from the velocity estimates the track keeps
anyway (``Track.velocities``). Frames: ENU, heading counter-clockwise from east (rad), so a
positive turn rate is a left turn, as ``planner.obstacles.ConstantVelocityObstacle`` takes it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import replace

import numpy as np

from planner.obstacles import MAX_TURN_RATE_RPS, ConstantVelocityObstacle, MixtureObstacle

MIN_TURN_SPEED_MPS = 5.0  # below it a heading is noise
MIN_ESTIMATES = 3


def turn_rate_rps(
    velocities: Iterable[tuple[float, float, float]],
    now_s: float,
    window_s: float,
    max_step_rad: float = math.pi,
) -> float | None:
    """The least-squares slope (rad/s) of the unwrapped heading of the velocity estimates (t_s,
    vE, vN) over the last ``window_s`` before ``now_s``, or None: fewer than three estimates
    spanning half the window, one slower than ``MIN_TURN_SPEED_MPS``, or two in a row whose
    headings differ by more than ``max_step_rad`` (the unwrapping cannot tell which way the
    aircraft turned between them: a fast turn reported seldom, or a gap)."""
    rows = np.array([v for v in velocities if v[0] >= now_s - window_s], dtype=float)
    if len(rows) < MIN_ESTIMATES or rows[-1, 0] - rows[0, 0] < 0.5 * window_s:
        return None
    if np.any(np.hypot(rows[:, 1], rows[:, 2]) < MIN_TURN_SPEED_MPS):
        return None
    heading = np.unwrap(np.arctan2(rows[:, 2], rows[:, 1]))
    if np.any(np.abs(np.diff(heading)) > max_step_rad):
        return None
    t = rows[:, 0] - rows[:, 0].mean()
    return float(np.dot(t, heading - heading.mean()) / np.dot(t, t))


def turn_mixture(
    straight: ConstantVelocityObstacle,
    rate_rps: float | None,
    min_rate_rps: float,
    turn_weight: float,
    turn_sigma_fraction: float,
    straight_sigma_fraction: float = 1.0,
) -> ConstantVelocityObstacle | MixtureObstacle:
    """``straight`` itself when the track is not turning (no rate, or below ``min_rate_rps``
    in size), else the mixture of it with ``straight_sigma_fraction`` of its manoeuvre
    allowance (weight 1 - ``turn_weight``) and the same prediction along the arc of
    ``rate_rps`` (clipped to ``MAX_TURN_RATE_RPS``) with ``turn_sigma_fraction`` of it (weight
    ``turn_weight``). Radius and alpha move to the mixture."""
    if rate_rps is None or abs(rate_rps) < min_rate_rps:
        return straight
    rate = math.copysign(min(abs(rate_rps), MAX_TURN_RATE_RPS), rate_rps)
    base = replace(
        straight, alpha=None,
        manoeuvre_sigma_mps=straight_sigma_fraction * straight.manoeuvre_sigma_mps,
    )  # fmt: skip
    turning = replace(
        base,
        turn_rate_rps=rate,
        manoeuvre_sigma_mps=turn_sigma_fraction * straight.manoeuvre_sigma_mps,
    )
    return MixtureObstacle(
        np.array([1.0 - turn_weight, turn_weight]),
        (base, turning),
        radius=straight.radius,
        alpha=straight.alpha,
        name=straight.name,
    )
