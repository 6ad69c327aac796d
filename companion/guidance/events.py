"""The companion's event log: one JSON line per decision that matters (plans, checks, uploads,
replans, safe actions), with the vehicle and Unix time it happened, arrays in full precision (so
a flight's planning problems can be replayed offline)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from planner.obstacles import ConstantVelocityObstacle, MixtureObstacle, Obstacle


class EventLog:
    """JSON-lines record of every plan, check, upload and replan (nothing when path is None)."""

    def __init__(self, path: str | Path | None, clock: Any) -> None:
        self._file = open(path, "a", buffering=1) if path else None  # noqa: SIM115
        self._clock = clock
        self.events: list[dict] = []

    def record(self, event_type: str, **fields: Any) -> dict:
        event = {
            "event": event_type,
            "time_unix": time.time(),
            "t_vehicle_s": self._clock.now_s(),
            **fields,
        }
        self.events.append(event)
        if self._file is not None:
            self._file.write(event_json(event) + "\n")
        return event

    def close(self) -> None:
        if self._file is not None:
            self._file.close()


class EventRecordError(ValueError):
    """A record of the event log that cannot be read back; the message names where."""


OBSTACLE_TYPES = ("constant_velocity", "mixture")
"""The obstacle kinds an event log records (``obstacle_record``'s "type"). A new kind is one
more branch in ``obstacle_record`` and in ``obstacle_from_record``."""

# A constant-velocity obstacle's fields, as its record keeps them (every one: exact rebuild).
_CV_FIELDS = ("name", "state", "state_cov", "t0_s", "accel_psd", "manoeuvre_sigma_mps",
              "manoeuvre_tau_s", "cov_cap_s", "mean_stop_s", "radius", "alpha",
              "turn_rate_rps")  # fmt: skip
_CV_REQUIRED = ("state", "state_cov", "t0_s")
# A mixture's: its own fields, and each component's record (constant-velocity ones).
_MIX_FIELDS = ("name", "weights", "radius", "alpha", "components")


def obstacle_records(obstacles: list) -> list[dict]:
    """The obstacles a decision used, for the event log (planner clock of that decision): every
    field, in full precision, so that ``obstacle_from_record`` rebuilds each exactly."""
    return [obstacle_record(o) for o in obstacles]


def obstacle_record(o: Obstacle) -> dict:
    """One obstacle as the event log keeps it; "type" says which kind (``OBSTACLE_TYPES``)."""
    if isinstance(o, ConstantVelocityObstacle):
        return {"type": "constant_velocity", **{k: getattr(o, k) for k in _CV_FIELDS}}
    if isinstance(o, MixtureObstacle):
        return {
            "type": "mixture",
            "name": o.name,
            "weights": o.weights,
            "radius": o.radius,
            "alpha": o.alpha,
            "components": [obstacle_record(c) for c in o.components],
        }
    raise TypeError(f"no event record for obstacles of type {type(o).__name__}")


def obstacle_from_record(rec: dict, where: str = "obstacle") -> Obstacle:
    """The obstacle ``obstacle_record`` wrote (JSON-decoded or not); a record without "type"
    (logs from before it was kept) is a constant-velocity one. Raises EventRecordError naming
    ``where`` and the field when the record is not one."""
    if not isinstance(rec, dict):
        raise EventRecordError(f"{where}: expected an object, got {type(rec).__name__}")
    kind = rec.get("type", "constant_velocity")
    if kind == "constant_velocity":
        missing = [k for k in _CV_REQUIRED if k not in rec]
        unknown = sorted(set(rec) - {"type", *_CV_FIELDS})
        if missing or unknown:
            raise EventRecordError(f"{where}: missing field(s) {missing}, unknown {unknown}")
        kw = {k: rec[k] for k in _CV_FIELDS if k in rec}
        try:
            kw["state"] = np.asarray(kw["state"], float)
            kw["state_cov"] = np.asarray(kw["state_cov"], float)
            return ConstantVelocityObstacle(**kw)
        except (TypeError, ValueError) as exc:
            raise EventRecordError(f"{where}: {exc}") from None
    if kind == "mixture":
        missing = [k for k in ("weights", "components") if k not in rec]
        unknown = sorted(set(rec) - {"type", *_MIX_FIELDS})
        if missing or unknown:
            raise EventRecordError(f"{where}: missing field(s) {missing}, unknown {unknown}")
        comps = rec["components"]
        if not isinstance(comps, list):
            raise EventRecordError(f"{where}.components: expected a list")
        parts = []
        for k, c in enumerate(comps):
            part = obstacle_from_record(c, f"{where}.components[{k}]")
            if not isinstance(part, ConstantVelocityObstacle):
                raise EventRecordError(f"{where}.components[{k}]: not a constant-velocity one")
            parts.append(part)
        try:
            return MixtureObstacle(
                np.asarray(rec["weights"], float), tuple(parts), rec.get("radius"),
                rec.get("alpha"), rec.get("name", ""),
            )  # fmt: skip
        except (TypeError, ValueError) as exc:
            raise EventRecordError(f"{where}: {exc}") from None
    raise EventRecordError(
        f"{where}.type: unknown obstacle type {kind!r} (known: {OBSTACLE_TYPES})"
    )


def event_json(event: dict) -> str:
    """One event as a line of the JSON-lines log (arrays as lists, in full precision)."""
    return json.dumps(event, default=_jsonable)


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)
