"""The vehicle's own airspace: its geofence as deterministic zones for planning (ENU metres).

Two sources, combined:

* the fence the autopilot keeps (mission type FENCE, downloaded with the mission client):
  MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION (5001 / 5002; param1 = the polygon's
  vertex count, its vertices in consecutive items), MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION /
  _EXCLUSION (5003 / 5004; param1 = radius m). The return point (5000) is not a zone.
* a fence file for vehicles that keep none: GeoJSON (WGS84 degrees, [lon, lat] as GeoJSON
  orders them), a FeatureCollection of Polygon features and of Point features with a
  ``radius_m`` property (circles); ``properties.kind`` is "exclusion" (default) or "inclusion".

The fence's parameters add what the FENCE mission does not hold (read by PARAM_REQUEST_READ,
``fence_from_params``): ArduPilot, when FENCE_ENABLE is 1 or FENCE_AUTOENABLE switches it on
at arming, a maximum altitude FENCE_ALT_MAX (FENCE_TYPE value 1) and a circle of FENCE_RADIUS
round home (value 2), and its FENCE_MARGIN; PX4
GF_MAX_VER_DIST (a maximum altitude above home) and GF_MAX_HOR_DIST (a circle round home), each
when above 0. A route altitude above the maximum (less the check margin) is refused.

Rally points (mission type RALLY, MAV_CMD_NAV_RALLY_POINT 5100 at x = lat, y = lon) are the
safe places ``loop.no_path_action = "rally"`` flies to; one that breaks the fence is dropped.

A route keeps ``margin_m`` from every boundary when planned (the fence's own margin plus the
expected path deviation, ``planning.fence_margin_m``), and half of it when checked, so that a
fresh route keeps passing its checks while the vehicle flies it a few metres off.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.geodesy import EnuFrame
from companion.mavlink.mission_items import MissionItem
from planner.zones import Zone, path_in_zones, zone_arrays, zone_violation

FENCE_POLYGON_INCLUSION = 5001
FENCE_POLYGON_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
FENCE_RETURN_POINT = 5000
RALLY_POINT = 5100


class AirspaceError(ValueError):
    """A fence that cannot be used, or a goal it forbids; the message says which and where."""


@dataclass(frozen=True)
class Airspace:
    """Zones in the home ENU frame, the margin (m) planning keeps from them, and the rally
    points (ENU m, horizontal)."""

    zones: tuple[Zone, ...] = ()
    margin_m: float = 0.0
    rally_enu_m: tuple[tuple[float, float], ...] = ()
    alt_max_rel_m: float | None = None  # the fence's maximum altitude above home (m)
    alt_source: str = ""  # the parameter it came from

    def __bool__(self) -> bool:
        return bool(self.zones)

    @property
    def check_margin_m(self) -> float:
        """The margin a route is checked at (half the planning margin: module docstring)."""
        return 0.5 * self.margin_m

    def violation(self, point_enu_m: np.ndarray, margin_m: float | None = None) -> str | None:
        """Why the point (ENU m) breaks the airspace with the margin, or None when it keeps it."""
        return zone_violation(
            self.zones, self.margin_m if margin_m is None else margin_m, point_enu_m
        )

    def keeps_to(self, points_enu_m: np.ndarray) -> bool:
        """The polyline (ENU m, horizontal) keeps to every zone at the check margin."""
        if not self.zones:
            return True
        bundle = zone_arrays(self.zones, self.check_margin_m)
        return path_in_zones(bundle, np.asarray(points_enu_m, float)[:, :2]) < 0

    def altitude_violation(self, alt_rel_m: float) -> str | None:
        """Why a route at ``alt_rel_m`` above home breaks the fence's maximum altitude (with
        the check margin), or None."""
        if self.alt_max_rel_m is None or alt_rel_m <= self.alt_max_rel_m - self.check_margin_m:
            return None
        return (
            f"above the fence's maximum altitude {self.alt_max_rel_m:g} m above home "
            f"({self.alt_source}) less the {self.check_margin_m:g} m margin"
        )


FENCE_PARAMS = {
    "ardupilot": (
        "FENCE_ENABLE",
        "FENCE_AUTOENABLE",
        "FENCE_TYPE",
        "FENCE_ALT_MAX",
        "FENCE_RADIUS",
        "FENCE_MARGIN",
    ),
    "px4": ("GF_MAX_VER_DIST", "GF_MAX_HOR_DIST"),
}


@dataclass(frozen=True)
class FenceParams:
    """What a flavor's fence parameters add (module docstring): a maximum altitude above home
    (m), a circle round home (radius m), the autopilot's own margin (m), where each came from."""

    alt_max_rel_m: float | None = None
    home_radius_m: float | None = None
    margin_m: float = 0.0
    alt_source: str = ""
    radius_source: str = ""


def fence_from_params(flavor: str, values: dict[str, float]) -> FenceParams:
    """The fence parameters' limits from the values read (missing names count as absent)."""
    if flavor == "ardupilot":
        # On now, or switched on at arming (FENCE_AUTOENABLE): the limits will apply in flight.
        if values.get("FENCE_ENABLE", 0.0) != 1.0 and values.get("FENCE_AUTOENABLE", 0.0) < 1.0:
            return FenceParams()
        kind = int(values.get("FENCE_TYPE", 0.0))
        alt = values.get("FENCE_ALT_MAX") if kind & 1 else None
        radius = values.get("FENCE_RADIUS") if kind & 2 else None
        return FenceParams(alt, radius, values.get("FENCE_MARGIN", 0.0),
                           "FENCE_ALT_MAX", "FENCE_RADIUS")  # fmt: skip
    if flavor == "px4":
        alt = values.get("GF_MAX_VER_DIST", 0.0)
        radius = values.get("GF_MAX_HOR_DIST", 0.0)
        return FenceParams(alt if alt > 0.0 else None, radius if radius > 0.0 else None, 0.0,
                           "GF_MAX_VER_DIST", "GF_MAX_HOR_DIST")  # fmt: skip
    return FenceParams()


def home_circle(params: FenceParams) -> tuple[Zone, ...]:
    """The inclusion circle round home (ENU origin) that the parameters set, if any."""
    if params.home_radius_m is None or params.home_radius_m <= 0.0:
        return ()
    return (_zone("inclusion", params.radius_source, center=np.zeros(2),
                  radius_m=params.home_radius_m),)  # fmt: skip


def zone_record(z: Zone) -> dict:
    """A zone as the event log keeps it (ENU m, full precision): name, kind, and polygon or
    circle; ``planner.scenario.zone_from_dict`` reads it back exactly."""
    rec: dict = {"name": z.name, "kind": z.kind}
    if z.polygon is not None:
        rec["polygon"] = z.polygon.tolist()
    else:
        rec["circle"] = {"center": z.center.tolist(), "radius": z.radius_m}
    return rec


def from_fence_items(items: Sequence[MissionItem], frame: EnuFrame) -> tuple[Zone, ...]:
    """Zones of a downloaded FENCE mission (module docstring); AirspaceError names the item."""
    zones: list[Zone] = []
    k = 0
    while k < len(items):
        it = items[k]
        if it.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            n = int(round(it.param1))
            group = items[k : k + n]
            if n < 3 or len(group) < n or any(g.command != it.command for g in group):
                raise AirspaceError(
                    f"fence item {it.seq}: a polygon of {n} vertices needs {n} consecutive "
                    f"vertex items (command {it.command})"
                )
            lla = np.array([[g.x * 1e-7, g.y * 1e-7] for g in group])
            enu = frame.to_enu(lla[:, 0], lla[:, 1], np.full(n, frame.alt0_m))[:, :2]
            kind = "inclusion" if it.command == FENCE_POLYGON_INCLUSION else "exclusion"
            zones.append(_zone(kind, f"fence item {it.seq}", polygon=enu))
            k += n
            continue
        if it.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            c = frame.to_enu(it.x * 1e-7, it.y * 1e-7, frame.alt0_m)[:2]
            kind = "inclusion" if it.command == FENCE_CIRCLE_INCLUSION else "exclusion"
            zones.append(_zone(kind, f"fence item {it.seq}", center=c, radius_m=it.param1))
        elif it.command != FENCE_RETURN_POINT:
            raise AirspaceError(f"fence item {it.seq}: command {it.command} is not a fence item")
        k += 1
    return tuple(zones)


def from_rally_items(items: Sequence[MissionItem], frame: EnuFrame) -> list[tuple[float, float]]:
    """Horizontal ENU positions (m) of a downloaded RALLY mission's points; AirspaceError names
    an item that is not a rally point."""
    points = []
    for it in items:
        if it.command != RALLY_POINT:
            raise AirspaceError(f"rally item {it.seq}: command {it.command} is not a rally point")
        e, n = frame.to_enu(it.x * 1e-7, it.y * 1e-7, frame.alt0_m)[:2]
        points.append((float(e), float(n)))
    return points


def rally_items(
    points_enu_m: Sequence[Sequence[float]], frame: EnuFrame, alt_rel_m: float
) -> list[MissionItem]:
    """A RALLY mission of the points (ENU m) at ``alt_rel_m`` above home, in
    MAV_FRAME_GLOBAL_RELATIVE_ALT (as ground stations send them)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    items = []
    for seq, (e, n) in enumerate(points_enu_m):
        lat, lon, _ = frame.to_lla(np.array([e, n, 0.0]))
        items.append(
            MissionItem(
                seq=seq,
                frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                command=RALLY_POINT,
                x=int(round(lat * 1e7)),
                y=int(round(lon * 1e7)),
                z=float(alt_rel_m),
                mission_type=mavlink.MAV_MISSION_TYPE_RALLY,
            )
        )
    return items


def fence_items(zones: Sequence[Zone], frame: EnuFrame) -> list[MissionItem]:
    """FENCE mission items for zones (ENU m in ``frame``): the inverse of ``from_fence_items``,
    in MAV_FRAME_GLOBAL_INT as both autopilots store them."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    items: list[MissionItem] = []
    for z in zones:
        inclusion = z.kind == "inclusion"
        if z.polygon is not None:
            cmd = FENCE_POLYGON_INCLUSION if inclusion else FENCE_POLYGON_EXCLUSION
            lla = frame.to_lla(np.column_stack([z.polygon, np.zeros(len(z.polygon))]))
            pts = [(lat, lon, float(len(z.polygon))) for lat, lon, _ in lla]
        else:
            cmd = FENCE_CIRCLE_INCLUSION if inclusion else FENCE_CIRCLE_EXCLUSION
            lat, lon, _ = frame.to_lla(np.array([*z.center, 0.0]))
            pts = [(lat, lon, z.radius_m)]
        for lat, lon, p1 in pts:
            items.append(
                MissionItem(
                    seq=len(items),
                    frame=mavlink.MAV_FRAME_GLOBAL_INT,
                    command=cmd,
                    param1=p1,
                    x=int(round(lat * 1e7)),
                    y=int(round(lon * 1e7)),
                    mission_type=mavlink.MAV_MISSION_TYPE_FENCE,
                )  # fmt: skip
            )
    return items


def from_geojson(path: str | Path, frame: EnuFrame) -> tuple[Zone, ...]:
    """Zones of a GeoJSON fence file (module docstring); AirspaceError names the feature."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise AirspaceError(f"fence file {path}: cannot read: {exc}") from None
    features = doc.get("features") if isinstance(doc, dict) else None
    if not isinstance(features, list):
        raise AirspaceError(f"fence file {path}: expected a FeatureCollection with 'features'")
    zones = []
    for i, f in enumerate(features):
        where = f"fence file {path}: features[{i}]"
        geom = f.get("geometry") if isinstance(f, dict) else None
        props = (f.get("properties") or {}) if isinstance(f, dict) else {}
        if not isinstance(geom, dict) or geom.get("type") not in ("Polygon", "Point"):
            raise AirspaceError(f"{where}.geometry: expected a Polygon or a Point")
        kind = props.get("kind", "exclusion")
        name = str(props.get("name", f"features[{i}]"))
        try:
            coords = np.asarray(geom["coordinates"], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise AirspaceError(f"{where}.geometry.coordinates: expected numbers") from None
        if geom["type"] == "Polygon":
            if coords.ndim != 3 or coords.shape[2] < 2:
                raise AirspaceError(f"{where}.geometry.coordinates: expected [[[lon, lat], ...]]")
            ring = coords[0, :, :2]
            if len(ring) > 1 and np.allclose(ring[0], ring[-1]):
                ring = ring[:-1]  # GeoJSON closes its rings
            enu = frame.to_enu(ring[:, 1], ring[:, 0], np.full(len(ring), frame.alt0_m))[:, :2]
            zones.append(_zone(kind, name, polygon=enu, where=where))
        else:
            if coords.shape[:1] != (2,) and coords.shape[:1] != (3,):
                raise AirspaceError(f"{where}.geometry.coordinates: expected [lon, lat]")
            radius = props.get("radius_m")
            if not isinstance(radius, int | float):
                raise AirspaceError(f"{where}.properties.radius_m: a circle needs its radius")
            c = frame.to_enu(coords[1], coords[0], frame.alt0_m)[:2]
            zones.append(_zone(kind, name, center=c, radius_m=float(radius), where=where))
    return tuple(zones)


def _zone(kind: str, name: str, where: str | None = None, **shape) -> Zone:
    try:
        return Zone(kind, name=name, **shape)
    except ValueError as exc:
        raise AirspaceError(f"{where or name}: {exc}") from None
