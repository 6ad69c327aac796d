"""Hostile ADS-B for ``--faults``: a flood of single-shot addresses and a position spoof.

* ``Flood``: ``rate`` ADSB_VEHICLE per sim second, each from a new ICAO address counted up from
  ``FLOOD_FIRST_ICAO`` (never one of a traffic file's, which the tests keep below it), each sent
  once, uniformly at random within ``radius_m`` of the ownship (horizontal), within 30 m of its
  altitude, with a random velocity of up to 15 m/s and every validity flag set: nothing tells it
  from a real aircraft's first report.
* ``spoofed``: a copy of a real report displaced ``offset_m`` east (the spoofer claims the
  aircraft's address at another place; the real aircraft goes on reporting too).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from sitl_tests.sim.traffic import adsb_fields

FLOOD_FIRST_ICAO = 0xF00000
_FLOOD_SPEED_MAX_MPS = 15.0
_FLOOD_ALT_SPREAD_M = 30.0


class Flood:
    """Single-shot invented aircraft near the ownship (sim seconds, ENU metres from home)."""

    def __init__(self, rate_hz: float, radius_m: float, rng: np.random.Generator) -> None:
        self.rate_hz = rate_hz
        self.radius_m = radius_m
        self.rng = rng
        self.sent = 0

    def reports(
        self,
        t_s: float,
        ownship_enu_m: np.ndarray,
        enu_to_lla: Callable[[np.ndarray], tuple[float, float, float]],
    ) -> list[dict]:
        """The ADSB_VEHICLE field values due by sim time ``t_s``."""
        out = []
        for _ in range(int(t_s * self.rate_hz) - self.sent):
            rng = self.rng
            r = self.radius_m * math.sqrt(rng.random())
            bearing = rng.uniform(0.0, 2.0 * math.pi)
            pos = np.asarray(ownship_enu_m, dtype=float) + [
                r * math.cos(bearing),
                r * math.sin(bearing),
                rng.uniform(-_FLOOD_ALT_SPREAD_M, _FLOOD_ALT_SPREAD_M),
            ]
            speed, course = rng.uniform(0.0, _FLOOD_SPEED_MAX_MPS), rng.uniform(0, 2 * math.pi)
            vel = np.array([speed * math.sin(course), speed * math.cos(course), 0.0])
            icao = FLOOD_FIRST_ICAO + self.sent % (0x1000000 - FLOOD_FIRST_ICAO)
            self.sent += 1
            out.append(adsb_fields(icao, enu_to_lla(pos), vel, f"F{icao & 0xFFFFF:05X}", 14))
        return out


def spoofed(
    report: dict,
    offset_m: float,
    lla_to_enu: Callable[[float, float, float], np.ndarray],
    enu_to_lla: Callable[[np.ndarray], tuple[float, float, float]],
) -> dict:
    """A copy of ADSB_VEHICLE field values ``report`` moved ``offset_m`` east."""
    pos = lla_to_enu(report["lat"] * 1e-7, report["lon"] * 1e-7, report["altitude"] * 1e-3)
    lat, lon, _ = enu_to_lla(np.asarray(pos, dtype=float) + [offset_m, 0.0, 0.0])
    return dict(report, lat=int(round(lat * 1e7)), lon=int(round(lon * 1e7)))
