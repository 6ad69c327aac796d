"""An audit of every route the companion uploaded, from its event log alone (``ccrrt audit``).

Each "upload" event carries what its decision checked (``upload_record``): the route (ENU m)
with its times on that check's planner clock (t = 0 at vehicle time ``epoch_s``), every
obstacle of the check (``events.obstacle_record``: enough to rebuild it exactly), the risk
settings, the zones with the margin they were kept at, and the mission items as uploaded. The
audit re-derives, from those records and independently of the code that decided the upload:

1. **timing as uploaded**: the mission's route rebuilt from its items alone (waypoint
   positions from degE7, the hover at each from NAV_WAYPOINT param 1, each leg's speed from
   the DO_CHANGE_SPEED in force before its waypoint), started when the checked route reaches
   the mission's first vertex (the lead before it as recorded: the climb, or the approach to
   P and the wait there). It must be the checked route's end, point for point, within the
   items' own rounding (``ROUTE_TOL_M``, and the time that rounding makes on each leg). The
   final item must end the route where it ends (NAV_LAND, NAV_LOITER_UNLIM at the last
   vertex; NAV_RETURN_TO_LAUNCH is the configured way home, outside every route).
2. **the exact check**: ``planner.risk.RiskChecker`` built afresh from the rebuilt obstacles,
   the risk levels of ``planner.chance`` (alpha_i = Delta / B, Eq. 10; k_i of the risk model)
   and the recorded step, with the zones at their margin: every leg free at the times it is
   flown.
3. **a dense point check**, a second method: the route's position every ``check_dt_s /
   DENSE_PER_STEP`` s (and at every vertex) against each obstacle's risk domain at that very
   instant (the ellipse (mu(t), k Sigma(t)), ``planner.geometry``'s exact point-ellipse
   distance, more than the radius away) and against the zones (``planner.zones``). The exact
   check's step regions contain every instant's domain, so a route it passes passes this one:
   a failure here alone is a fault in the checker. A mixture obstacle's domains are its
   components', each at the level the check gave it for the step that holds the instant
   (``planner.risk.mixture_step_thresholds``, which shares alpha_i with ``planner.chance``'s
   ``mixture_levels``).

An upload that fails any of them is reported with the leg, the time and the obstacle (or
zone). "upload_refused" events (the runner's guard: a check that did not pass is never sent)
are counted. Times in a report are vehicle seconds (``epoch_s`` + planner time).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from companion.airspace import zone_record
from companion.geodesy import EnuFrame
from companion.guidance.events import EventRecordError, obstacle_from_record, obstacle_records
from companion.guidance.machine import AUTOPILOTS
from companion.guidance.route_planning import CheckedRoute
from companion.mavlink.mission_items import (
    DO_CHANGE_SPEED,
    NAV_LAND,
    NAV_LOITER_UNLIM,
    NAV_RTL,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    Mission,
    MissionItem,
)
from planner.chance import allocate_risk, risk_model_named
from planner.geometry import point_ellipse_distance
from planner.obstacles import MixtureObstacle, Obstacle
from planner.risk import RiskChecker, mixture_step_thresholds
from planner.scenario import ScenarioError, zone_from_dict
from planner.zones import point_in_zones, zone_arrays, zone_violation

ROUTE_TOL_M = 0.05
"""How far an uploaded waypoint may lie from the checked vertex (m): MISSION_ITEM_INT keeps
degE7, 1.1 cm of latitude, and the ENU conversion adds micrometres."""

DENSE_PER_STEP = 10  # dense samples per check step (0.05 s at the default 0.5 s)

REQUIRED = (
    "mission_id",
    "kind",
    "flavor",
    "home_lla",
    "epoch_s",
    "route_enu_m",
    "route_times_s",
    "obstacles",
    "risk_delta",
    "risk_model",
    "check_dt_s",
    "zones",
    "zone_margin_m",
    "mission_items",
)


class AuditError(ValueError):
    """An event log the audit cannot read; the message names the line and the field."""


def upload_record(
    mission: Mission,
    route: CheckedRoute,
    epoch_s: float,
    flavor: str,
    home_lla: tuple[float, float, float],
) -> dict:
    """The fields of an "upload" event that make it auditable on its own (module docstring):
    the route as checked, its clock, obstacles, settings and zones, and the items uploaded."""
    return {
        "flavor": flavor,
        "home_lla": list(home_lla),
        "epoch_s": epoch_s,
        "route_enu_m": route.points_enu_m,
        "route_times_s": route.times_s,
        "obstacles": obstacle_records(route.obstacles),
        "risk_delta": route.risk_delta,
        "risk_model": route.risk_model,
        "check_dt_s": route.dt_s,
        "zones": [zone_record(z) for z in route.zones],
        "zone_margin_m": route.zone_margin_m,
        "mission_items": [asdict(i) for i in mission.items],
    }


# ------------------------------------------------------------------------------- the report


@dataclass(frozen=True)
class Finding:
    """One way an upload fails: which check, what, and where (leg index of the checked route,
    vehicle time s, obstacle or zone name) when known."""

    check: str  # "timing", "exact", "dense"
    detail: str
    leg: int | None = None
    t_s: float | None = None
    obstacle: str | None = None

    def __str__(self) -> str:
        where = [f"leg {self.leg}"] if self.leg is not None else []
        where += [f"vehicle t {self.t_s:.2f} s"] if self.t_s is not None else []
        where += [self.obstacle] if self.obstacle is not None else []
        return f"{self.check}: {self.detail}" + (f" ({', '.join(where)})" if where else "")


@dataclass(frozen=True)
class UploadAudit:
    """The audit of one upload event (``line``: its line in the log, 1-based; ``verified``:
    an "upload", the vehicle holds it; else an "upload_failed")."""

    line: int | None
    mission_id: int
    kind: str
    verified: bool
    epoch_s: float
    legs: int
    obstacles: int
    samples: int
    findings: tuple[Finding, ...]

    @property
    def passed(self) -> bool:
        return not self.findings

    def __str__(self) -> str:
        at = f"line {self.line}: " if self.line is not None else ""
        sent = "" if self.verified else ", upload failed"
        head = (
            f"{at}mission {self.mission_id} ({self.kind}{sent}, checked at vehicle t "
            f"{self.epoch_s:.2f} s): "
        )
        if self.passed:
            return head + (
                f"passed ({self.legs} legs, {self.obstacles} obstacles, "
                f"{self.samples} dense samples)"
            )
        return head + "FAILED\n" + "\n".join(f"    {f}" for f in self.findings)


@dataclass(frozen=True)
class AuditReport:
    """Every upload of a log audited, and the uploads the runner's guard refused."""

    uploads: tuple[UploadAudit, ...]
    refused: int

    @property
    def failed(self) -> tuple[UploadAudit, ...]:
        return tuple(u for u in self.uploads if not u.passed)

    def summary(self) -> dict:
        """Counts and each failure as text (the demo's summary): ``audited`` uploads (every
        one sent), of which ``verified`` on the vehicle, ``passed``, ``failed``; ``refused``
        by the guard."""
        return {
            "audited": len(self.uploads),
            "verified": sum(u.verified for u in self.uploads),
            "passed": len(self.uploads) - len(self.failed),
            "failed": len(self.failed),
            "refused": self.refused,
            "failures": [str(u) for u in self.failed],
        }

    def totals(self) -> str:
        """The report's last line: the counts."""
        s = self.summary()
        return (
            f"{s['audited']} uploads audited ({s['verified']} verified on the vehicle): "
            f"{s['passed']} passed, {s['failed']} failed; {s['refused']} refused by the guard"
        )


# -------------------------------------------------------------------------------- reading


def read_events(path: str | Path, first_line: int = 1) -> list[tuple[int, dict]]:
    """(line number, event) of a JSON-lines event log from ``first_line`` on; AuditError
    naming the line when one is not a JSON object."""
    out = []
    try:
        with open(path) as f:
            for n, text in enumerate(f, 1):
                if n < first_line or not text.strip():
                    continue
                try:
                    event = json.loads(text)
                except json.JSONDecodeError as exc:
                    raise AuditError(f"{path}: line {n}: not JSON ({exc})") from None
                if not isinstance(event, dict) or "event" not in event:
                    raise AuditError(f'{path}: line {n}: not an event (no "event" field)')
                out.append((n, event))
    except OSError as exc:
        raise AuditError(f"{path}: {exc.strerror or exc}") from None
    return out


def audit_file(path: str | Path, first_line: int = 1) -> AuditReport:
    """The audit of an event log file (from ``first_line`` on); AuditError naming the file,
    the line and the field when it cannot be read."""
    events = read_events(path, first_line)
    try:
        return audit_events(events)
    except AuditError as exc:
        raise AuditError(f"{path}: {exc}") from None


def audit_events(events: Iterable[dict | tuple[int, dict]]) -> AuditReport:
    """The audit of events (dicts, or (line, dict) pairs as ``read_events`` gives them): every
    "upload" (verified on the vehicle) and "upload_failed" (sent, or partly sent: the
    vehicle may hold it all the same), and a count of "upload_refused"."""
    uploads, refused = [], 0
    for item in events:
        line, event = item if isinstance(item, tuple) else (None, item)
        if event.get("event") in ("upload", "upload_failed"):
            uploads.append(audit_upload(event, line))
        elif event.get("event") == "upload_refused":
            refused += 1
    return AuditReport(tuple(uploads), refused)


@dataclass(frozen=True)
class _Upload:
    """An upload event's records, rebuilt."""

    mission_id: int
    kind: str
    flavor: str
    frame: EnuFrame
    epoch_s: float
    points: np.ndarray
    times: np.ndarray
    obstacles: tuple[Obstacle, ...]
    delta: float
    model: str
    dt_s: float
    zones: tuple
    margin_m: float
    items: tuple[MissionItem, ...]


def _parse(event: dict, where: str) -> _Upload:
    missing = [k for k in REQUIRED if k not in event]
    if missing:
        raise AuditError(
            f"{where}: upload event without {missing} (a log from before the "
            "audit's fields were recorded?)"
        )

    def field(name: str, convert: Any) -> Any:
        try:
            return convert(event[name])
        except (TypeError, ValueError) as exc:
            raise AuditError(f"{where}: field {name}: {exc}") from None

    def array(shape: str) -> Any:
        def convert(value: Any) -> np.ndarray:
            a = np.asarray(value, float)
            ok = a.ndim == 2 and a.shape[1] == 2 if shape == "points" else a.ndim == 1
            if not ok or not np.all(np.isfinite(a)):
                raise ValueError(f"expected finite {shape}, got shape {a.shape}")
            return a

        return convert

    points = field("route_enu_m", array("points"))
    times = field("route_times_s", array("times"))
    if len(points) != len(times) or len(points) < 2:
        raise AuditError(
            f"{where}: field route_times_s: {len(times)} times for "
            f"{len(points)} points (need as many, at least 2)"
        )
    try:
        obstacles = tuple(
            obstacle_from_record(r, f"obstacles[{i}]") for i, r in enumerate(event["obstacles"])
        )
        zones = tuple(zone_from_dict(z, i) for i, z in enumerate(event["zones"]))
        items = tuple(MissionItem(**rec) for rec in event["mission_items"])
        frame = EnuFrame(*(float(x) for x in event["home_lla"]))
    except (EventRecordError, ScenarioError, TypeError, ValueError) as exc:
        raise AuditError(f"{where}: {exc}") from None
    flavor = field("flavor", str)
    if flavor not in AUTOPILOTS:
        raise AuditError(f"{where}: field flavor: {flavor!r} is not one of {sorted(AUTOPILOTS)}")
    return _Upload(
        field("mission_id", int),
        field("kind", str),
        flavor,
        frame,
        field("epoch_s", float),
        points,
        times,
        obstacles,
        field("risk_delta", float),
        field("risk_model", str),
        field("check_dt_s", _positive),
        zones,
        field("zone_margin_m", float),
        items,
    )


def _positive(value: Any) -> float:
    x = float(value)
    if not x > 0.0:
        raise ValueError(f"must be > 0, got {value!r}")
    return x


# ------------------------------------------------------------------------------ the audit


def audit_upload(event: dict, line: int | None = None) -> UploadAudit:
    """The three checks of the module docstring on one "upload" event."""
    where = f"line {line}" if line is not None else f"upload of mission {event.get('mission_id')}"
    u = _parse(event, where)
    findings = _timing(u)
    try:
        ks = thresholds(u.obstacles, u.delta, u.model)
    except ValueError as exc:
        raise AuditError(f"{where}: risk settings: {exc}") from None
    findings += _exact(u, ks)
    dense, samples = _dense(u, ks)
    findings += dense
    return UploadAudit(
        line,
        u.mission_id,
        u.kind,
        event.get("event") == "upload",
        u.epoch_s,
        len(u.points) - 1,
        len(u.obstacles),
        samples,
        tuple(findings),
    )


def thresholds(obstacles: tuple[Obstacle, ...], delta: float, model: str) -> np.ndarray:
    """k_i of each obstacle's risk domain: alpha_i = Delta / B (Eq. 10, as the check shares
    it), k_i = the named risk model's ``threshold(alpha_i)``; both from ``planner.chance``."""
    if not obstacles:
        return np.zeros(0)
    alphas = allocate_risk(delta, [None] * len(obstacles))
    return np.atleast_1d(risk_model_named(model).threshold(alphas))


def uploaded_route(u: _Upload) -> tuple[np.ndarray, np.ndarray, list[Finding]]:
    """The mission's route from its items alone: (points (M, 2) ENU m, times (M,) s from the
    first vertex), and what in the items keeps them from being a checked route."""
    findings: list[Finding] = []
    items = sorted(u.items, key=lambda i: i.seq)
    if [i.seq for i in items] != list(range(len(items))):
        findings.append(Finding("timing", "the items' seqs are not 0, 1, 2, ..."))
    verts: list[tuple[int, int]] = []  # degE7
    holds: list[float] = []
    into: list[float] = []  # the speed of the leg into each vertex (m/s)
    speed = math.nan  # none set yet
    end = None
    after_takeoff = False  # the take-off is the last vertex: a waypoint there is its hover
    for it in items[AUTOPILOTS[u.flavor].first_seq :]:  # after ArduPilot's home at seq 0
        if end is not None:
            findings.append(Finding("timing", f"item seq {it.seq} after the final item"))
            break
        if it.command == NAV_TAKEOFF and not verts:
            verts.append((it.x, it.y))
            holds.append(0.0)
            into.append(math.nan)
            after_takeoff = True
        elif it.command == DO_CHANGE_SPEED:
            if it.param2 > 0.0:
                speed = float(it.param2)
        elif it.command == NAV_WAYPOINT:
            if after_takeoff and verts[-1] == (it.x, it.y):
                holds[-1] = float(it.param1)  # a hover over the take-off point after the climb
                after_takeoff = False
                continue
            after_takeoff = False
            if verts and not speed > 0.0:
                findings.append(Finding("timing", f"no speed set before waypoint seq {it.seq}"))
            verts.append((it.x, it.y))
            holds.append(float(it.param1))
            into.append(speed)
        elif it.command in (NAV_LAND, NAV_LOITER_UNLIM, NAV_RTL):
            end = it
        else:
            findings.append(
                Finding(
                    "timing",
                    f"item seq {it.seq}: command {it.command} is none a checked route is made of",
                )
            )
    if end is None:
        findings.append(Finding("timing", "the mission has no final item"))
    elif end.command != NAV_RTL and verts and (end.x, end.y) != verts[-1]:
        findings.append(
            Finding(
                "timing",
                f"the final item (seq {end.seq}) is not at the last "
                "waypoint: the vehicle would fly an unchecked leg",
            )
        )
    if len(verts) < 2:
        findings.append(Finding("timing", f"{len(verts)} vertices in the mission"))
        return np.zeros((0, 2)), np.zeros(0), findings
    lat_lon = np.array(verts, float) * 1e-7
    enu = u.frame.to_enu(lat_lon[:, 0], lat_lon[:, 1], np.full(len(verts), u.frame.alt0_m))
    vertices = enu[:, :2]
    # What the autopilot flies: arrive, hover the hold, fly the next leg at its speed.
    pts, times, t = [vertices[0]], [0.0], 0.0
    for k in range(len(vertices)):
        if holds[k] > 0.0:
            t += holds[k]
            pts.append(vertices[k])
            times.append(t)
        if k + 1 < len(vertices):
            t += float(np.hypot(*(vertices[k + 1] - vertices[k]))) / into[k + 1]
            pts.append(vertices[k + 1])
            times.append(t)
    return np.array(pts), np.array(times), findings


def _timing(u: _Upload) -> list[Finding]:
    """The route as uploaded is the end of the route as checked (module docstring, 1)."""
    findings = []
    dt = np.diff(u.times)
    legs = np.hypot(*np.diff(u.points, axis=0).T)
    for k in np.flatnonzero((dt < 0.0) | ((dt == 0.0) & (legs > 0.0))):
        findings.append(
            Finding(
                "timing",
                f"the checked route's leg {k} takes {dt[k]:g} s for {legs[k]:.1f} m",
                int(k),
            )
        )
    if u.times[0] < 0.0:
        findings.append(Finding("timing", f"the checked route starts at t {u.times[0]:g} s < 0"))
    pts, times, found = uploaded_route(u)
    findings += found
    if not len(pts):
        return findings
    n0 = len(u.points) - len(pts)
    if n0 < 1:
        findings.append(
            Finding(
                "timing",
                f"the uploaded route has {len(pts)} points, more "
                f"than the checked route's {len(u.points)} less its start",
            )
        )
        return findings
    times = times + u.times[n0]  # the lead to the mission's first vertex, as checked
    off = np.hypot(*(pts - u.points[n0:]).T)
    # A leg's length, so its time, may differ by what its two ends' offsets make of it (a
    # hover's time is its whole seconds either way).
    length = np.hypot(*np.diff(pts, axis=0).T)
    per_s = np.divide(np.diff(times), length, out=np.zeros(len(length)), where=length > 0.0)
    tol_s = 1e-6 + np.concatenate([[0.0], np.cumsum((off[:-1] + off[1:]) * per_s)])
    late = np.abs(times - u.times[n0:])
    for k in np.flatnonzero(off > ROUTE_TOL_M)[:1]:
        findings.append(
            Finding(
                "timing",
                f"uploaded point {k} lies {off[k]:.2f} m from the checked one",
                n0 + int(k) - 1,
                u.epoch_s + u.times[n0 + k],
            )
        )
    for k in np.flatnonzero(late > tol_s)[:1]:
        findings.append(
            Finding(
                "timing",
                f"uploaded point {k} is reached at {u.epoch_s + times[k]:.3f} s, the checked "
                f"route's at {u.epoch_s + u.times[n0 + k]:.3f} s",
                n0 + int(k) - 1,
                u.epoch_s + u.times[n0 + k],
            )
        )
    return findings


def _checker(u: _Upload, obstacles: tuple, ks: np.ndarray, zones: tuple = ()) -> RiskChecker:
    horizon = float(u.times[-1]) + 2.0 * u.dt_s
    return RiskChecker.build(
        obstacles, ks, u.dt_s, horizon, zones, u.margin_m, risk_model_named(u.model)
    )


def _exact(u: _Upload, ks: np.ndarray) -> list[Finding]:
    """Every leg free at the times it is flown (module docstring, 2); a failing leg is
    explained by the obstacle (and check step) or the zone that fails it."""
    free, leg = _checker(u, u.obstacles, ks, u.zones).path_free(u.points, u.times)
    if free:
        return []
    a, b, ta, tb = u.points[leg], u.points[leg + 1], u.times[leg], u.times[leg + 1]
    for o, k in zip(u.obstacles, ks, strict=True):
        one = _checker(u, (o,), np.array([k]))
        if one.edge_free(a, b, ta, tb):
            continue
        # The first check step of the leg whose part fails: when it happens.
        cuts = np.concatenate(
            [[ta], np.arange(math.floor(ta / u.dt_s) + 1, math.ceil(tb / u.dt_s)) * u.dt_s, [tb]]
        )
        for t0, t1 in zip(cuts[:-1], cuts[1:], strict=True):
            p, q = (a + (b - a) * ((t - ta) / (tb - ta) if tb > ta else 0.0) for t in (t0, t1))
            if not one.edge_free(p, q, t0, t1):
                return [
                    Finding(
                        "exact",
                        f"the leg enters the grown risk domain in the check step "
                        f"[{u.epoch_s + t0:.2f}, {u.epoch_s + t1:.2f}] s",
                        leg,
                        u.epoch_s + t0,
                        o.name or "an unnamed obstacle",
                    )
                ]
        return [
            Finding(
                "exact",
                "the leg enters the grown risk domain",
                leg,
                u.epoch_s + ta,
                o.name or "an unnamed obstacle",
            )
        ]
    for z in u.zones:
        if not _checker(u, (), np.zeros(0), (z,)).edge_free(a, b, ta, tb):
            return [
                Finding(
                    "exact",
                    f"the leg breaks {z.kind} zone {z.name!r} (margin {u.margin_m:g} m)",
                    leg,
                    u.epoch_s + ta,
                    z.name,
                )
            ]
    return [Finding("exact", "the leg fails the check", leg, u.epoch_s + ta)]


def _instant_domains(
    u: _Upload, o: Obstacle, k: float, ts: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Means (T, 2) and shapes k Sigma(t) (T, 2, 2) of the obstacle's domains at the instants
    ``ts``: one for a Gaussian; a mixture's components at the levels of the check steps that
    hold the instants (module docstring, 3)."""
    if not isinstance(o, MixtureObstacle):
        means, covs = o.predict(ts)
        return [(means, k * covs)]
    n_steps = int(math.ceil((float(u.times[-1]) + 2.0 * u.dt_s) / u.dt_s))
    ((_, step_ks),) = mixture_step_thresholds([(o, k)], u.dt_s, n_steps, risk_model_named(u.model))
    step = np.clip((ts / u.dt_s).astype(int), 0, n_steps - 1)
    out = []
    for comp, kc in zip(o.components, step_ks, strict=True):
        means, covs = comp.predict(ts)
        out.append((means, kc[step][:, None, None] * covs))
    return out


def _first_inside(
    u: _Upload, o: Obstacle, xs, ts, legs, means: np.ndarray, shape: np.ndarray
) -> Finding | None:
    """The first sampled point within the radius of the domain (means, shape), as a finding."""
    for j in range(len(ts)):
        d = point_ellipse_distance(
            xs[j, 0], xs[j, 1], means[j, 0], means[j, 1], shape[j, 0, 0], shape[j, 0, 1],
            shape[j, 1, 1],
        )  # fmt: skip
        if d <= o.radius:
            return Finding(
                "dense",
                f"the route's point ({xs[j, 0]:.1f}, {xs[j, 1]:.1f}) m is {d:.1f} m from the "
                f"risk domain, radius {o.radius:g} m",
                int(legs[j]),
                u.epoch_s + ts[j],
                o.name or "an unnamed obstacle",
            )
    return None


def _dense(u: _Upload, ks: np.ndarray) -> tuple[list[Finding], int]:
    """Every sampled instant's point outside every obstacle's grown risk domain at that
    instant, and inside the airspace (module docstring, 3); the earliest failure of each
    obstacle (and of the zones) is reported."""
    t0, t1 = float(u.times[0]), float(u.times[-1])
    n = max(2, math.ceil((t1 - t0) * DENSE_PER_STEP / u.dt_s) + 1)
    ts = np.union1d(np.linspace(t0, t1, n), u.times)
    xs = np.column_stack(
        [np.interp(ts, u.times, u.points[:, 0]), np.interp(ts, u.times, u.points[:, 1])]
    )
    legs = np.clip(np.searchsorted(u.times, ts, side="right") - 1, 0, len(u.points) - 2)
    findings = []
    for o, k in zip(u.obstacles, ks, strict=True):
        found = [_first_inside(u, o, xs, ts, legs, m, c) for m, c in _instant_domains(u, o, k, ts)]
        found = [f for f in found if f is not None]
        if found:  # the earliest, of any of a mixture's components
            findings.append(min(found, key=lambda f: f.t_s))
    if u.zones:
        arrays = zone_arrays(u.zones, u.margin_m)
        for j in range(len(ts)):
            if not point_in_zones(arrays, xs[j]):
                why = zone_violation(u.zones, u.margin_m, xs[j])
                findings.append(
                    Finding(
                        "dense",
                        f"the route's point ({xs[j, 0]:.1f}, {xs[j, 1]:.1f}) m lies {why}",
                        int(legs[j]),
                        u.epoch_s + ts[j],
                    )
                )
                break
    return findings, len(ts)
