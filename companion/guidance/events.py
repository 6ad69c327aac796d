"""The companion's event log: one JSON line per decision that matters (plans, checks, uploads,
replans, safe actions), with the vehicle and Unix time it happened, arrays in full precision (so
a flight's planning problems can be replayed offline)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np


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


def obstacle_records(obstacles: list) -> list[dict]:
    """The obstacles a decision used, for the event log (planner clock of that decision)."""
    return [
        {
            "name": o.name,
            "state": o.state,
            "state_cov": o.state_cov,
            "t0_s": o.t0_s,
            "accel_psd": o.accel_psd,
            "manoeuvre_sigma_mps": o.manoeuvre_sigma_mps,
            "manoeuvre_tau_s": o.manoeuvre_tau_s,
            "cov_cap_s": o.cov_cap_s,
            "mean_stop_s": o.mean_stop_s,
            "radius": o.radius,
        }
        for o in obstacles
    ]


def event_json(event: dict) -> str:
    """One event as a line of the JSON-lines log (arrays as lists, in full precision)."""
    return json.dumps(event, default=_jsonable)


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)
