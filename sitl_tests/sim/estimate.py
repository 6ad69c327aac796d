"""PX4's position estimate on the ground, disarmed: a bounded, seeded random walk.

Measured on the real PX4 1.15 SITL (README, "Found on the real PX4 (1.15 SITL) about home"):
while disarmed PX4 sends a new HOME_POSITION with each update of its position estimate, equal to
that estimate (149 in 28 s), successive ones 0.1-0.5 m apart horizontally and up to 1.6 m
vertically; arming fixes the home. The sim keeps one position per vehicle, its estimate, so in
the PX4 flavour that position wanders by this walk about the point where the vehicle rests, and
its home follows it until arming (``Vehicle.wander``). Offsets are ENU metres from the resting
point; the walk is drawn from the sim's ``--seed`` only, so a lock-step run repeats it.
"""

from __future__ import annotations

import math

import numpy as np

STEP_M = (0.1, 0.5)  # horizontal distance between successive estimates (measured)
RADIUS_M = 2.0  # horizontal bound of the walk about the resting point
VERTICAL_STEP_M = 0.4  # standard deviation of a vertical step
VERTICAL_M = 1.6  # vertical bound (the largest vertical difference measured)


class EstimateWander:
    """The walk's steps: ``step(offset)`` is the estimate's next offset from the resting point."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def step(self, offset: np.ndarray) -> np.ndarray:
        """The offset (ENU m) after ``offset``: a horizontal step of STEP_M in a random
        direction (toward the resting point instead when it would leave RADIUS_M), a normal
        vertical step of VERTICAL_STEP_M clipped to +-VERTICAL_M."""
        dist = self.rng.uniform(*STEP_M)
        heading = self.rng.uniform(0.0, 2.0 * math.pi)
        xy = offset[:2] + dist * np.array([math.cos(heading), math.sin(heading)])
        if np.linalg.norm(xy) > RADIUS_M:
            back = offset[:2] / max(float(np.linalg.norm(offset[:2])), 1e-9)
            xy = offset[:2] - dist * back
        z = float(np.clip(offset[2] + self.rng.normal(0.0, VERTICAL_STEP_M), -VERTICAL_M,
                          VERTICAL_M))  # fmt: skip
        return np.array([xy[0], xy[1], z])
