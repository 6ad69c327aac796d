"""The simulated autopilot's geofence (``--fence FILE``): zones it serves and enforces.

The file is ``{"zones": [{"polygon": [[east, north], ...], "kind": "exclusion" | "inclusion"},
{"circle": {"center": [east, north], "radius": r}, "kind": ...}], "rally": [[east, north],
...]}`` in ENU metres around the sim's home (the planner's scenario format; ``rally`` is
optional: rally points, served as the RALLY mission, MAV_CMD_NAV_RALLY_POINT at ``RALLY_ALT_M``
above home). The sim serves the zones as a FENCE mission (mission type 1:
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_* with the vertex count in param1, one item per vertex;
MAV_CMD_NAV_FENCE_CIRCLE_* with the radius in param1; MAV_FRAME_GLOBAL_INT), as ArduPilot's
AC_PolyFence_loader hands them out, and enforces them as ArduCopter does with FENCE_ENABLE 1
and its default FENCE_ACTION (RTL): a breach while flying sends STATUSTEXT "Polygon fence
breached" (or "Circle fence breached") and switches to RTL. No margin: the boundary itself.
Written here, not taken from the planner, so that the companion's zone checks are held to
something they did not write. A FENCE mission uploaded to the sim (as a ground station or
``ccrrt demo``'s ``install_fence`` does) replaces the file's and is enforced the same way
(``zones_from_items``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

from sitl_tests.sim.mission_items import MissionItem

POLY = {"inclusion": 5001, "exclusion": 5002}
CIRCLE = {"inclusion": 5003, "exclusion": 5004}
FRAME_GLOBAL_INT = 5
MISSION_TYPE_FENCE = 1
MISSION_TYPE_RALLY = 2
RETURN_POINT = 5000
RALLY_POINT = 5100
RALLY_ALT_M = 30.0
FRAME_GLOBAL_RELATIVE_ALT = 3


@dataclass(frozen=True)
class SimZone:
    kind: str
    polygon: tuple[tuple[float, float], ...] = ()
    center: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 0.0

    def inside(self, e: float, n: float) -> bool:
        if not self.polygon:
            return math.hypot(e - self.center[0], n - self.center[1]) < self.radius_m
        inside, p = False, self.polygon
        for i in range(len(p)):
            (x1, y1), (x2, y2) = p[i], p[i - 1]
            if (y1 > n) != (y2 > n) and e < x1 + (n - y1) * (x2 - x1) / (y2 - y1):
                inside = not inside
        return inside

    def breached(self, e: float, n: float) -> bool:
        return self.inside(e, n) == (self.kind == "exclusion")


def load_fence(path: str) -> list[SimZone]:
    doc = json.loads(Path(path).read_text())
    zones = []
    for i, z in enumerate(doc["zones"]):
        kind = z.get("kind", "exclusion")
        if kind not in POLY:
            raise ValueError(f"{path}: zones[{i}].kind must be exclusion or inclusion")
        if "polygon" in z:
            zones.append(SimZone(kind, tuple((float(e), float(n)) for e, n in z["polygon"])))
        else:
            c = z["circle"]
            zones.append(SimZone(kind, center=tuple(c["center"]), radius_m=float(c["radius"])))
    return zones


def load_rally(path: str) -> list[tuple[float, float]]:
    """The file's rally points (east, north m), none when it has no ``rally`` key."""
    doc = json.loads(Path(path).read_text())
    points = doc.get("rally", [])
    for i, p in enumerate(points):
        if not (isinstance(p, list) and len(p) == 2):
            raise ValueError(f"{path}: rally[{i}] must be [east, north]")
    return [(float(e), float(n)) for e, n in points]


def rally_items(points: list[tuple[float, float]], enu_to_lla) -> list[MissionItem]:
    """The RALLY mission the sim hands out: one MAV_CMD_NAV_RALLY_POINT per point."""
    items = []
    for e, n in points:
        lat, lon, _ = enu_to_lla((e, n, 0.0))
        item = MissionItem(len(items), FRAME_GLOBAL_RELATIVE_ALT, RALLY_POINT, 0, 1, 0.0, 0.0,
                           0.0, 0.0, round(lat * 1e7), round(lon * 1e7), RALLY_ALT_M)  # fmt: skip
        items.append(replace(item, mission_type=MISSION_TYPE_RALLY))
    return items


def zones_from_items(items: list[MissionItem], to_en) -> list[SimZone]:
    """The zones of an uploaded FENCE mission (the inverse of ``fence_items``; ``to_en(lat,
    lon)`` gives east, north m from home); ValueError names an item that does not fit (a
    polygon's vertex count, an unknown command)."""
    zones, k = [], 0
    kinds = {v: k for k, v in POLY.items()} | {v: k for k, v in CIRCLE.items()}
    while k < len(items):
        it = items[k]
        if it.command in POLY.values():
            n = int(round(it.param1))
            group = items[k : k + n]
            if n < 3 or len(group) < n or any(g.command != it.command for g in group):
                raise ValueError(f"fence item {it.seq}: polygon of {n} vertices is incomplete")
            pts = [tuple(to_en(g.lat_deg, g.lon_deg)) for g in group]
            zones.append(SimZone(kinds[it.command], tuple(pts)))
            k += n
            continue
        if it.command in CIRCLE.values():
            e, n_ = to_en(it.lat_deg, it.lon_deg)
            zones.append(SimZone(kinds[it.command], center=(e, n_), radius_m=it.param1))
        elif it.command != RETURN_POINT:
            raise ValueError(f"fence item {it.seq}: command {it.command} is not a fence item")
        k += 1
    return zones


def fence_items(zones: list[SimZone], enu_to_lla) -> list[MissionItem]:
    """The FENCE mission the sim hands out (module docstring)."""
    items: list[MissionItem] = []

    def add(cmd: int, e: float, n: float, p1: float) -> None:
        lat, lon, _ = enu_to_lla((e, n, 0.0))
        x, y = round(lat * 1e7), round(lon * 1e7)
        item = MissionItem(len(items), FRAME_GLOBAL_INT, cmd, 0, 1, p1, 0.0, 0.0, 0.0, x, y, 0.0)
        items.append(replace(item, mission_type=MISSION_TYPE_FENCE))

    for z in zones:
        if z.polygon:
            for e, n in z.polygon:
                add(POLY[z.kind], e, n, float(len(z.polygon)))
        else:
            add(CIRCLE[z.kind], *z.center, z.radius_m)
    return items
