"""Recorded ADS-B trajectories (``tests/data/adsb/``'s format, see its ``extract.py``).

A ``Recording`` is one aircraft's position reports: times (s from the first), WGS84 degrees,
metres (AMSL, geometric or barometric as the file says), ground speed m/s, track degrees
clockwise from north, vertical rate m/s up. ``enu_m`` puts them in an ENU frame whose origin is
the first report of a window, so a replay can place the trajectory anywhere near home and keep
its shape (over the few kilometres a replay spans, the frame's distortion is centimetres).
"""

from __future__ import annotations

import gzip
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pymap3d

_EARTH_RADIUS_M = 6_371_000.0
COLUMNS = ["t_s", "lat_deg", "lon_deg", "alt_m", "gs_mps", "track_deg", "vrate_mps"]


@dataclass(frozen=True)
class Recording:
    """One recorded aircraft; arrays of one row per position report, NaN where not reported."""

    name: str
    icao: int
    callsign: str
    kind: str
    emitter_type: int
    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    gs_mps: np.ndarray
    track_deg: np.ndarray
    vrate_mps: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    def window(self, from_s: float = 0.0, to_s: float | None = None) -> Recording:
        """The reports with from_s <= t < to_s, times counted from from_s."""
        keep = self.t_s >= from_s
        if to_s is not None:
            keep &= self.t_s < to_s
        if not keep.any():
            raise ValueError(f"{self.name}: no report between {from_s} s and {to_s} s")
        arrays = {c: getattr(self, c)[keep] for c in COLUMNS}
        arrays["t_s"] = arrays["t_s"] - from_s
        return Recording(self.name, self.icao, self.callsign, self.kind, self.emitter_type,
                         **arrays)  # fmt: skip

    def enu_m(self) -> np.ndarray:
        """(N, 3) positions in the ENU frame at the first report (metres; up from its alt)."""
        alt = np.nan_to_num(self.alt_m, nan=float(np.nanmean(self.alt_m)))
        e, n, u = pymap3d.geodetic2enu(
            self.lat_deg, self.lon_deg, alt, self.lat_deg[0], self.lon_deg[0], alt[0]
        )
        return np.column_stack([e, n, u])

    def vel_enu_mps(self) -> np.ndarray:
        """(N, 3) reported velocity (ENU m/s; NaN where a component was not reported)."""
        trk = np.radians(self.track_deg)
        return np.column_stack([self.gs_mps * np.sin(trk), self.gs_mps * np.cos(trk),
                                self.vrate_mps])  # fmt: skip

    def segments(self, max_gap_s: float, max_range_m: float = 30_000.0) -> list[Recording]:
        """Pieces without a gap longer than ``max_gap_s`` between reports, each within
        ``max_range_m`` of its first report (the traffic a companion tracks in its ENU frame
        around home: an airliner's 500 km would bend that frame's north by degrees)."""
        starts = [0]
        lat0, lon0 = self.lat_deg[0], self.lon_deg[0]
        for k in range(1, len(self)):
            north = math.radians(self.lat_deg[k] - lat0) * _EARTH_RADIUS_M
            east = (math.radians(self.lon_deg[k] - lon0) * _EARTH_RADIUS_M
                    * math.cos(math.radians(lat0)))  # fmt: skip
            if self.t_s[k] - self.t_s[k - 1] > max_gap_s or math.hypot(east, north) > max_range_m:
                starts.append(k)
                lat0, lon0 = self.lat_deg[k], self.lon_deg[k]
        bounds = [*starts, len(self)]
        return [
            self.window(float(self.t_s[a]), float(self.t_s[b - 1]) + 1e-6)
            for a, b in zip(bounds[:-1], bounds[1:], strict=True)
        ]


def load_recording(path: str | Path) -> Recording:
    """Read one extract file; ValueError naming the file and field when it is not one."""
    path = Path(path)
    try:
        doc = json.loads(gzip.decompress(path.read_bytes()) if path.suffix == ".gz"
                         else path.read_text())  # fmt: skip
    except (OSError, ValueError) as exc:
        raise ValueError(f"recording {path}: cannot read: {exc}") from None
    for key in ("icao24", "kind", "emitter_type", "columns", "rows"):
        if key not in doc:
            raise ValueError(f"recording {path}: missing {key!r}")
    if doc["columns"] != COLUMNS:
        raise ValueError(f"recording {path}: 'columns' must be {COLUMNS}")
    try:
        table = np.array(doc["rows"], dtype=float)  # None -> nan
        icao = int(doc["icao24"], 16)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"recording {path}: bad 'rows' or 'icao24': {exc}") from None
    if table.ndim != 2 or table.shape[1] != len(COLUMNS) or len(table) < 2:
        raise ValueError(f"recording {path}: 'rows' must be at least 2 rows of {len(COLUMNS)}")
    if np.any(np.diff(table[:, 0]) <= 0) or not np.all(np.isfinite(table[:, :3])):
        raise ValueError(f"recording {path}: times must increase and positions be given")
    cols = {c: table[:, i] for i, c in enumerate(COLUMNS)}
    return Recording(path.name.split(".")[0], icao, str(doc.get("callsign") or "").strip(),
                     str(doc["kind"]), int(doc["emitter_type"]), **cols)  # fmt: skip
