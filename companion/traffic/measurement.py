"""A time-stamped traffic measurement: what intake hands to the tracker.

Frame and units: ENU metres around the intake's reference, velocities in m/s, times in seconds
on the vehicle clock (companion/clock.py). Components the report did not carry are NaN in the
vector and have no meaning in the covariance (``has_*`` say which are valid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Measurement:
    """One report of one intruder."""

    track_id: str
    """"icao:%06X" (ADS-B), "sysid:%d" (MAVLink vehicle) or "uas:<hex>" (UTM)."""
    source: str
    """"adsb", "mavlink" or "utm"."""
    t_s: float
    """Vehicle time of the position (s)."""
    pos_enu_m: np.ndarray
    """(3,) ENU position; U is NaN without a valid altitude."""
    pos_cov_m2: np.ndarray
    """(3, 3) position covariance."""
    vel_enu_mps: np.ndarray | None = None
    """(3,) ENU velocity or None; vU NaN without a valid vertical speed."""
    vel_cov_m2ps2: np.ndarray | None = None
    """(3, 3) velocity covariance."""
    alt_m: float | None = None
    """Reported altitude (m, as reported: AMSL)."""
    emitter_type: int | None = None
    callsign: str = ""
    time_sigma_s: float = 0.0
    """Std (s) of the error of ``t_s`` as the position's time: a network feed's row time is not
    its position's (README, "Tracking traffic"); it moves the position along the track."""

    @property
    def has_altitude(self) -> bool:
        return math.isfinite(self.pos_enu_m[2])

    @property
    def has_velocity(self) -> bool:
        return self.vel_enu_mps is not None

    @property
    def has_vertical_velocity(self) -> bool:
        return self.vel_enu_mps is not None and math.isfinite(self.vel_enu_mps[2])
