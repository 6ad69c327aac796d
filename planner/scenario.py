"""Planning scenarios: the paper's built-in scenario and JSON / TOML scenario files.

A scenario file holds (ENU metres):
    {"bounds": [[xmin, xmax], [ymin, ymax]], "start": [x, y], "goal": [x, y], "goal_radius": 0.3,
     "delta": 0.2, "obstacles": [{"mean": [x, y], "cov": [[sxx, sxy], [sxy, syy]], "alpha": 0.05,
     "radius": 0.0, "velocity": [vx, vy], "velocity_cov": [[..], [..]], "accel_psd": 0.0}, ...]}
Deterministic zones (``planner.zones``) may be added:
    "zones": [{"polygon": [[x, y], ...], "kind": "exclusion" | "inclusion"},
              {"circle": {"center": [x, y], "radius": r}, "kind": ...}], "zone_margin": m
(default margin 0). ``"risk_model": "halfplane"`` uses the tighter half-plane risk domains
(``planner.chance``; default "ellipse", the paper's chi-square ellipse). Per obstacle,
``alpha`` and ``radius`` are optional (alpha defaults to delta / B, Eq. 10); ``delta`` may be
left out when every obstacle has its alpha. ``velocity`` (m/s), ``velocity_cov``
(m^2/s^2) and ``accel_psd`` (m^2/s^3) make the obstacle a moving constant-velocity one;
without them it is static. A mixture of moving Gaussians (``MixtureObstacle``) is an obstacle
with ``"mixture": {"weights": [w, ...], "components": [{"mean": .., "cov": .., "velocity": ..,
"velocity_cov": .., "accel_psd": .., "turn_rate": ..}, ...]}`` and optional ``alpha`` and
``radius`` beside it (the mixture's, shared by its components; ``turn_rate`` rad/s,
counter-clockwise, makes a component's mean fly a coordinated turn).
Every error names the field it is about.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.chance import RISK_MODELS, RiskModel, allocate_risk, risk_model_named
from planner.geometry import point_distance_to_ellipse
from planner.obstacles import (
    MAX_TURN_RATE_RPS,
    ConstantVelocityObstacle,
    GaussianObstacle,
    MixtureObstacle,
    Obstacle,
    risk_domains,
)
from planner.zones import Zone, zone_violation


class ScenarioError(ValueError):
    """A scenario that cannot be planned; the message names the offending field."""


@dataclass(frozen=True)
class Scenario:
    """A planning problem: a box, start and goal region, Gaussian obstacles, risk levels."""

    bounds: np.ndarray  # [[xmin, xmax], [ymin, ymax]], metres
    start: np.ndarray  # (2,) metres
    goal: np.ndarray  # (2,) metres
    goal_radius: float  # metres
    obstacles: tuple[Obstacle, ...]
    alphas: np.ndarray  # (B,) per-obstacle risk level, Eq. 10
    delta: float | None = None  # the total risk bound asked for (None: sum of the given alphas)
    zones: tuple[Zone, ...] = ()  # deterministic: never entered (exclusion) / left (inclusion)
    zone_margin_m: float = 0.0  # kept from every zone boundary, metres
    risk_model: str = "ellipse"  # the risk domain: "ellipse" (Eq. 9) or "halfplane" (chance.py)

    @property
    def risk(self) -> RiskModel:
        """The risk model named by ``risk_model`` (``planner.chance.RISK_MODELS``)."""
        return risk_model_named(self.risk_model)

    @property
    def risk_bound(self) -> float:
        """Bound on P(collision with any obstacle) per time step: sum of alpha_i (Eq. 11)."""
        return float(np.sum(self.alphas))

    @property
    def thresholds(self) -> np.ndarray:
        """Squared Mahalanobis radius k_i of each risk domain: F^-1(1 - alpha_i, 2) (Eq. 9), or
        Phi^-1(1 - alpha_i)^2 under the half-plane model (``RiskModel.threshold``)."""
        if not len(self.alphas):
            return np.zeros(0)
        return np.atleast_1d(self.risk.threshold(self.alphas))


def paper_scenario() -> Scenario:
    """Section 5 of the paper: four obstacles, Sigma = diag(2/3, 1/6), alpha = 5 % each."""
    cov = np.diag([2.0 / 3.0, 1.0 / 6.0])
    means = [(1.0, 1.0), (1.0, 5.0), (6.0, 1.0), (6.0, 8.8)]
    obstacles = tuple(
        GaussianObstacle(np.array(m), cov, alpha=0.05, name=f"obstacles[{i}]")
        for i, m in enumerate(means)
    )
    return build_scenario(
        bounds=[[-2.0, 10.0], [-2.0, 12.0]],
        start=[0.0, 0.0],
        goal=[6.0, 10.0],
        goal_radius=0.3,
        obstacles=obstacles,
        delta=None,
    )


_TOP_KEYS = {
    "bounds", "start", "goal", "goal_radius", "delta", "obstacles", "zones", "zone_margin",
    "risk_model",
}  # fmt: skip
_OBSTACLE_KEYS = {"mean", "cov", "alpha", "radius", "velocity", "velocity_cov", "accel_psd"}
_COMPONENT_KEYS = {"mean", "cov", "velocity", "velocity_cov", "accel_psd", "turn_rate"}


def _vector(value: object, field: str, n: int = 2) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{field}: expected {n} numbers, got {value!r}") from None
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{field}: expected {n} finite numbers, got {value!r}")
    return arr


def _matrix(value: object, field: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{field}: expected a 2x2 matrix, got {value!r}") from None
    if arr.shape != (2, 2) or not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{field}: expected a finite 2x2 matrix, got {value!r}")
    if not np.allclose(arr, arr.T) or np.linalg.eigvalsh(0.5 * (arr + arr.T))[0] <= 0.0:
        raise ScenarioError(f"{field}: not symmetric positive definite: {arr.tolist()}")
    return arr


def _number(value: object, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise ScenarioError(f"{field}: expected a finite number, got {value!r}")
    return float(value)


def _obstacle_from_dict(raw: object, i: int) -> Obstacle:
    field = f"obstacles[{i}]"
    if not isinstance(raw, dict):
        raise ScenarioError(f"{field}: expected an object, got {raw!r}")
    if "mixture" in raw:
        return _mixture_from_dict(raw, field)
    unknown = set(raw) - _OBSTACLE_KEYS
    if unknown:
        raise ScenarioError(f"{field}: unknown key(s) {sorted(unknown)}")
    radius, alpha = _radius_alpha(raw, field)
    if "velocity" not in raw:
        for key in ("mean", "cov"):
            if key not in raw:
                raise ScenarioError(f"{field}.{key}: missing")
        for key in ("velocity_cov", "accel_psd"):
            if key in raw:
                raise ScenarioError(f"{field}.{key}: only allowed with {field}.velocity")
        mean = _vector(raw["mean"], f"{field}.mean")
        cov = _matrix(raw["cov"], f"{field}.cov")
        return GaussianObstacle(mean, cov, radius=radius, alpha=alpha, name=field)
    return _moving_from_dict(raw, field, radius, alpha)


def _radius_alpha(raw: dict, field: str) -> tuple[float, float | None]:
    radius = _number(raw.get("radius", 0.0), f"{field}.radius")
    if radius < 0.0:
        raise ScenarioError(f"{field}.radius: must be >= 0, got {radius}")
    alpha = raw.get("alpha")
    if alpha is not None:
        alpha = _number(alpha, f"{field}.alpha")
        if not 0.0 < alpha < 1.0:
            raise ScenarioError(f"{field}.alpha: must lie in (0, 1), got {alpha}")
    return radius, alpha


def _moving_from_dict(
    raw: dict, field: str, radius: float, alpha: float | None, turn: bool = False
) -> ConstantVelocityObstacle:
    """A constant-velocity obstacle (a mixture's component with ``turn``: it may turn)."""
    for key in ("mean", "cov", "velocity"):
        if key not in raw:
            raise ScenarioError(f"{field}.{key}: missing")
    mean = _vector(raw["mean"], f"{field}.mean")
    cov = _matrix(raw["cov"], f"{field}.cov")
    vel = _vector(raw["velocity"], f"{field}.velocity")
    vel_cov = (
        _matrix(raw["velocity_cov"], f"{field}.velocity_cov")
        if "velocity_cov" in raw
        else np.eye(2) * 1e-9
    )
    q = _number(raw.get("accel_psd", 0.0), f"{field}.accel_psd")
    if q < 0.0:
        raise ScenarioError(f"{field}.accel_psd: must be >= 0, got {q}")
    omega = _number(raw.get("turn_rate", 0.0), f"{field}.turn_rate") if turn else 0.0
    if abs(omega) > MAX_TURN_RATE_RPS:
        raise ScenarioError(
            f"{field}.turn_rate: must be at most {MAX_TURN_RATE_RPS} rad/s in size, got {omega}"
        )
    state_cov = np.zeros((4, 4))
    state_cov[:2, :2] = cov
    state_cov[2:, 2:] = vel_cov
    return ConstantVelocityObstacle(
        np.concatenate([mean, vel]), state_cov, 0.0, q, radius=radius, alpha=alpha, name=field,
        turn_rate_rps=omega,
    )  # fmt: skip


def _mixture_from_dict(raw: dict, field: str) -> MixtureObstacle:
    unknown = set(raw) - {"mixture", "alpha", "radius"}
    if unknown:
        raise ScenarioError(
            f"{field}: unknown key(s) {sorted(unknown)} beside mixture (allowed: alpha, radius)"
        )
    radius, alpha = _radius_alpha(raw, field)
    mix = raw["mixture"]
    where = f"{field}.mixture"
    if not isinstance(mix, dict) or set(mix) != {"weights", "components"}:
        raise ScenarioError(f"{where}: expected {{'weights': [...], 'components': [...]}}")
    comps = mix["components"]
    if not isinstance(comps, list) or not comps:
        raise ScenarioError(f"{where}.components: expected a non-empty list")
    weights = mix["weights"]
    if not isinstance(weights, list) or len(weights) != len(comps):
        raise ScenarioError(
            f"{where}.weights: expected {len(comps)} numbers (one per component), got {weights!r}"
        )
    w = np.array([_number(x, f"{where}.weights[{k}]") for k, x in enumerate(weights)])
    if np.any(w <= 0.0) or abs(w.sum() - 1.0) > 1e-9:
        raise ScenarioError(f"{where}.weights: must be > 0 and sum to 1, got {weights!r}")
    parts = []
    for k, c in enumerate(comps):
        at = f"{where}.components[{k}]"
        if not isinstance(c, dict):
            raise ScenarioError(f"{at}: expected an object, got {c!r}")
        bad = set(c) - _COMPONENT_KEYS
        if bad:
            raise ScenarioError(f"{at}: unknown key(s) {sorted(bad)}")
        parts.append(_moving_from_dict(c, at, radius, None, turn=True))
    return MixtureObstacle(w, tuple(parts), radius=radius, alpha=alpha, name=field)


def build_scenario(
    bounds: object,
    start: object,
    goal: object,
    goal_radius: float,
    obstacles: tuple[Obstacle, ...] | list[Obstacle],
    delta: float | None,
    goal_times_s: np.ndarray | None = None,
    zones: tuple[Zone, ...] | list[Zone] = (),
    zone_margin_m: float = 0.0,
    risk_model: str = "ellipse",
) -> Scenario:
    """Validate and assemble a scenario; raise ScenarioError naming the bad field.

    The start must lie outside every risk domain at t = 0. The goal must lie outside each
    obstacle's risk domain at one of ``goal_times_s`` at least (planner s: when the vehicle
    could get there; default t = 0 only): a moving obstacle over the goal now may be gone by
    the time the vehicle arrives."""
    try:
        b = np.asarray(bounds, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(
            f"bounds: expected [[xmin, xmax], [ymin, ymax]], got {bounds!r}"
        ) from None
    if b.shape != (2, 2) or not np.all(np.isfinite(b)) or np.any(b[:, 0] >= b[:, 1]):
        raise ScenarioError(
            f"bounds: expected [[xmin, xmax], [ymin, ymax]] with min < max, got {bounds!r}"
        )
    s = _vector(start, "start")
    g = _vector(goal, "goal")
    goal_radius = _number(goal_radius, "goal_radius")
    if goal_radius <= 0.0:
        raise ScenarioError(f"goal_radius: must be > 0, got {goal_radius}")
    for name, p in (("start", s), ("goal", g)):
        if np.any(p < b[:, 0]) or np.any(p > b[:, 1]):
            raise ScenarioError(f"{name}: {p.tolist()} lies outside bounds {b.tolist()}")
    if delta is not None:
        delta = _number(delta, "delta")
        if not 0.0 < delta < 1.0:
            raise ScenarioError(f"delta: must lie in (0, 1), got {delta}")
    obstacles = tuple(obstacles)
    try:
        alphas = allocate_risk(delta, [o.alpha for o in obstacles])
    except ValueError as exc:
        raise ScenarioError(f"delta: {exc}") from None
    if risk_model not in RISK_MODELS:
        raise ScenarioError(f"risk_model: must be one of {list(RISK_MODELS)}, got {risk_model!r}")
    model = RISK_MODELS[risk_model]
    if not model.admits(alphas):
        raise ScenarioError(
            f"risk_model: the {model.label} model needs every alpha below {model.alpha_limit:g}"
        )
    if not (np.isfinite(zone_margin_m) and zone_margin_m >= 0.0):
        raise ScenarioError(f"zone_margin: must be >= 0, got {zone_margin_m}")
    zones = tuple(zones)
    for name, p in (("start", s), ("goal", g)):
        why = zone_violation(zones, zone_margin_m, p)
        if why is not None:
            raise ScenarioError(f"{name}: {p.tolist()} lies {why}")
    scenario = Scenario(
        b, s, g, goal_radius, obstacles, alphas, delta, zones, zone_margin_m, risk_model
    )
    at_goal = np.zeros(1) if goal_times_s is None else np.asarray(goal_times_s, float)
    for i, (obs, a) in enumerate(zip(obstacles, alphas, strict=True)):
        label = obs.name or f"obstacles[{i}]"
        where = f"the risk domain of {label} (alpha = {a:.4g}, radius = {obs.radius})"
        now = risk_domains(obs, a, model, np.zeros(1))
        if any(point_distance_to_ellipse(s, m[0], c[0]) <= obs.radius for m, c in now):
            raise ScenarioError(f"start: {s.tolist()} lies inside {where}")
        later = risk_domains(obs, a, model, at_goal)
        if all(
            any(point_distance_to_ellipse(g, m[j], c[j]) <= obs.radius for m, c in later)
            for j in range(len(at_goal))
        ):
            when = "" if goal_times_s is None else (
                f" at every time the vehicle could get there ({at_goal[0]:.0f}-{at_goal[-1]:.0f} s)"
            )  # fmt: skip
            raise ScenarioError(f"goal: {g.tolist()} lies inside {where}{when}")
    return scenario


def scenario_from_dict(raw: object) -> Scenario:
    """Build a scenario from the decoded JSON / TOML document (see the module docstring)."""
    if not isinstance(raw, dict):
        raise ScenarioError("scenario: expected an object at the top level")
    unknown = set(raw) - _TOP_KEYS
    if unknown:
        raise ScenarioError(f"unknown key(s) {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}")
    for key in ("bounds", "start", "goal", "obstacles"):
        if key not in raw:
            raise ScenarioError(f"{key}: missing")
    if not isinstance(raw["obstacles"], list):
        raise ScenarioError("obstacles: expected a list")
    obstacles = [_obstacle_from_dict(o, i) for i, o in enumerate(raw["obstacles"])]
    zones = raw.get("zones", [])
    if not isinstance(zones, list):
        raise ScenarioError("zones: expected a list")
    return build_scenario(
        raw["bounds"],
        raw["start"],
        raw["goal"],
        raw.get("goal_radius", 0.3),
        obstacles,
        raw.get("delta"),
        zones=[zone_from_dict(z, i) for i, z in enumerate(zones)],
        zone_margin_m=_number(raw.get("zone_margin", 0.0), "zone_margin"),
        risk_model=raw.get("risk_model", "ellipse"),
    )


def zone_from_dict(raw: object, i: int) -> Zone:
    """One entry of ``zones`` (module docstring); errors name ``zones[i].<field>``."""
    where = f"zones[{i}]"
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: expected an object")
    unknown = set(raw) - {"polygon", "circle", "kind", "name"}
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {sorted(unknown)}")
    kind = raw.get("kind", "exclusion")
    if kind not in ("exclusion", "inclusion"):
        raise ScenarioError(f"{where}.kind: must be 'exclusion' or 'inclusion', got {kind!r}")
    name = str(raw.get("name", where))
    if ("polygon" in raw) == ("circle" in raw):
        raise ScenarioError(f"{where}: give exactly one of 'polygon' or 'circle'")
    if "polygon" in raw:
        try:
            poly = np.asarray(raw["polygon"], dtype=float)
        except (TypeError, ValueError):
            raise ScenarioError(f"{where}.polygon: expected [[x, y], ...] numbers") from None
        shape = dict(polygon=poly)
    else:
        c = raw["circle"]
        if not isinstance(c, dict) or set(c) != {"center", "radius"}:
            raise ScenarioError(f"{where}.circle: expected {{'center': [x, y], 'radius': r}}")
        center = _vector(c["center"], f"{where}.circle.center")
        shape = dict(center=center, radius_m=_number(c["radius"], f"{where}.circle.radius"))
    try:
        return Zone(kind, name=name, **shape)
    except ValueError as exc:  # Zone's own checks: the message names the zone and the field
        raise ScenarioError(f"{where}: {exc}") from None


def load_scenario(name_or_path: str) -> Scenario:
    """``paper`` for the built-in scenario, else a path to a .json or .toml scenario file."""
    if name_or_path == "paper":
        return paper_scenario()
    path = Path(name_or_path)
    if not path.is_file():
        raise ScenarioError(f"scenario: no such file {name_or_path!r} (or use 'paper')")
    text = path.read_text()
    try:
        raw = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(f"scenario {path}: cannot parse: {exc}") from None
    return scenario_from_dict(raw)
