"""The traffic picture on a link: intake + track manager wired to a ``MavLink``, and its snapshot.

``TrafficService(config, link)`` subscribes intake to the link; ``snapshot()`` gives every track's
estimate at one instant in the JSON form of ``ccrrt track --json``: the confirmed tracks (those
planning avoids) under "tracks", the tentative ones (not confirmed yet) under "tentative"::

    {"reference": {"lat": .., "lon": .., "alt": ..}, "time_unix": ..,
     "counters": {"accepted": n, "dropped": {"reason": n, ...},
                  "tracks": {"created": n, "confirmed": n, "gated": n, "evicted": n, ...}},
     "tracks": [{"id": "icao:4840D6", "lat": .., "lon": .., "alt_m": .., "enu_m": [e, n, u],
                 "vel_enu_mps": [ve, vn, vu], "cov_en_m2": [[.., ..], [.., ..]],
                 "last_update_unix": ..}, ...],
     "tentative": [{...the same fields...}, ...]}

Units: WGS84 degrees, metres (alt AMSL), ENU metres around the reference, m/s, Unix seconds on
the vehicle's clock (SYSTEM_TIME; the wall clock without it). A track without a known altitude
has ``alt_m``, U and vU null.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from companion.config import CompanionConfig
from companion.mavlink.link import MavLink
from companion.traffic.intake import TrafficIntake
from companion.traffic.track_manager import TrackManager


class TrafficService:
    """Traffic intake and tracking running on a link's receive thread."""

    def __init__(self, config: CompanionConfig, link: MavLink) -> None:
        self.link = link
        self.manager = TrackManager(config.tracking)
        self.intake = TrafficIntake(config.intake, self.manager, link.clock)
        self.intake.attach(link)

    def snapshot(self, t_s: float | None = None) -> dict[str, Any]:
        """Every track's estimate at vehicle time ``t_s`` (default: now), as a JSON-able dict."""
        clock = self.link.clock
        t_s = clock.now_s() if t_s is None else t_s
        self.manager.prune(t_s)
        frame = self.intake.frame
        snaps = sorted(self.manager.tracks(t_s), key=lambda tr: tr.track_id)  # copies, one set
        out: dict[bool, list] = {True: [], False: []}
        for track in snaps:
            pred = track.prediction
            enu = pred.pos_enu_m.copy()
            vel = pred.vel_enu_mps.copy()
            if not track.has_altitude:
                enu[2] = vel[2] = np.nan
            lat = lon = alt = None
            if frame is not None:
                lat, lon, alt = frame.to_lla(np.nan_to_num(enu, nan=0.0))
            out[track.confirmed].append(
                {
                    "id": track.track_id,
                    "lat": None if lat is None else float(lat),
                    "lon": None if lon is None else float(lon),
                    "alt_m": None if alt is None or not track.has_altitude else float(alt),
                    "enu_m": _floats(enu),
                    "vel_enu_mps": _floats(vel),
                    "cov_en_m2": pred.pos_cov_m2[:2, :2].tolist(),
                    "last_update_unix": clock.to_unix(track.t_s),
                }
            )
        counters = self.intake.counters
        return {
            "reference": None
            if frame is None
            else {"lat": frame.lat0_deg, "lon": frame.lon0_deg, "alt": frame.alt0_m},
            "time_unix": clock.to_unix(t_s),
            "counters": {
                "accepted": counters.accepted,
                "dropped": dict(sorted(counters.dropped.items())),
                "tracks": self.manager.counters.as_dict(),
            },
            "tracks": out[True],
            "tentative": out[False],
        }


def _floats(values: np.ndarray) -> list[float | None]:
    return [None if not math.isfinite(v) else float(v) for v in values]
