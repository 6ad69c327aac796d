"""The runner's observation when the vehicle's home is not the companion's ENU origin.

PX4 moves its home with its position estimate until arming (README, "Found on the real PX4
(1.15 SITL) about home"); the companion keeps the frame of the first HOME_POSITION. Traffic is
in that frame (U above its origin); the vehicle's relative altitudes are above its current
home. ``Companion.observe`` gives the track manager the ownship in the traffic's frame and the
altitude band from the home to route altitude above it, in that frame; the decisions get U
above home.
"""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from companion.config import CompanionConfig
from companion.geodesy import EnuFrame
from companion.guidance.runner import Companion
from companion.mavlink.link import MavLink
from companion.mavlink.vehicle import VehicleState

ORIGIN = (-35.363261, 149.165230, 584.0)


class SpyManager:
    """The track manager's calls that ``observe`` makes, recorded; an empty picture."""

    def __init__(self) -> None:
        self.ownship: np.ndarray | None = None
        self.band_up_m: tuple[float, float] | None = None

    def set_ownship(self, pos_enu_m: np.ndarray) -> None:
        self.ownship = np.array(pos_enu_m, float)

    def prune(self, t_s: float) -> None:
        pass

    def picture(self, t_s, horizon_s, band_up_m, radius_m, committed_s):
        self.band_up_m = band_up_m
        return SimpleNamespace(track_ids=frozenset())


@pytest.mark.parametrize("home_up_m", [0.0, 1.4, -0.9])
def test_observe_puts_the_band_at_the_vehicles_home_in_the_companions_frame(home_up_m):
    cfg = CompanionConfig()
    c = Companion(cfg, None, MavLink(cfg.link))
    frame = EnuFrame(*ORIGIN)
    c.frame = frame
    c.manager = SpyManager()
    c.ctx = SimpleNamespace(goal_enu_m=np.array([0.0, 700.0]))
    home = tuple(frame.to_lla(np.array([1.5, -0.8, home_up_m])))  # moved since the first
    at = frame.to_lla(np.array([3.0, 40.0, home_up_m + 12.0]))  # 12 m above that home
    c.vehicle = SimpleNamespace(state=VehicleState(
        mode="AUTO", armed=True, lat_deg=float(at[0]), lon_deg=float(at[1]),
        alt_amsl_m=float(at[2]), alt_rel_m=12.0, home=home))  # fmt: skip
    obs = c.observe()
    alt = cfg.planning.alt_rel_m
    assert c.manager.band_up_m == pytest.approx((home_up_m, home_up_m + alt), abs=1e-3)
    assert c.manager.ownship == pytest.approx([3.0, 40.0, home_up_m + 12.0], abs=1e-3)
    assert obs.vehicle.pos_enu_m == pytest.approx([3.0, 40.0, 12.0], abs=1e-3)  # above home
    # Without relative altitude (a foreign autopilot), U above home from AMSL and home.
    c.vehicle.state = replace(c.vehicle.state, alt_rel_m=None)
    assert c.observe().vehicle.pos_enu_m[2] == pytest.approx(12.0, abs=1e-3)
