"""The start's optional reads: the vehicle's fence (mission type FENCE), its fence parameters
(PARAM_REQUEST_READ) and its rally points (mission type RALLY), side by side, with one deadline.

They run on threads of their own from HOME_POSITION on, while the loop settles and plans its
first route (``runner``). The two mission-type downloads go one after the other, each holding
the link's ``mission_transfer()`` (PX4 keeps one mission transfer at a time for all types, so
they never overlap the loop's own upload); the parameters are read beside them, all at once (a
different protocol). An autopilot that answers none of them costs the deadline once, instead
of 8 s per parameter and 9 s per download one after the other. What has not arrived by the
deadline is named in ``StartReads.missing``; the caller reports it and goes on without it.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Sequence
from dataclasses import dataclass

from companion.mavlink.link import LinkError, MavLink, mavlink
from companion.mavlink.mission_client import MissionClient, MissionError
from companion.mavlink.mission_items import MissionItem
from companion.mavlink.params import ParamError, get_params

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StartReads:
    """What the reads gave: the FENCE and RALLY missions (None: not read), the parameter values
    read, and what could not be read (each with why)."""

    fence_items: tuple[MissionItem, ...] | None
    rally_items: tuple[MissionItem, ...] | None
    params: dict[str, float]
    missing: tuple[str, ...]
    took_s: float  # timebase s from the start of the reads to the last answer (or the deadline)


class StartReader:
    """Runs the reads (module docstring): ``start()``, then ``result()`` is None until both
    threads are done (at the latest ``deadline_s`` timebase seconds after ``start()``)."""

    def __init__(
        self, link: MavLink, missions: MissionClient, names: Sequence[str], deadline_s: float
    ) -> None:
        self._link = link
        self._missions = missions
        self._names = tuple(names)
        self._deadline_s = deadline_s
        self._t0 = 0.0
        self._fence: tuple[MissionItem, ...] | None = None
        self._rally: tuple[MissionItem, ...] | None = None
        self._params: dict[str, float] = {}
        self._missing: list[str] = []
        self._ended = 0.0  # timebase time the last read ended
        self._lock = threading.Lock()
        self._threads = [
            threading.Thread(target=self._read_missions, name="ccrrt-start-missions", daemon=True),
            threading.Thread(target=self._read_params, name="ccrrt-start-params", daemon=True),
        ]

    def start(self) -> StartReader:
        self._t0 = self._link.timebase.monotonic()
        for t in self._threads:
            t.start()
        return self

    def _left_s(self) -> float:
        return self._t0 + self._deadline_s - self._link.timebase.monotonic()

    def _miss(self, what: str) -> None:
        with self._lock:
            self._missing.append(what)

    def _end(self) -> None:
        with self._lock:
            self._ended = max(self._ended, self._link.timebase.monotonic())

    def _read_missions(self) -> None:
        try:
            self._download_both()
        finally:
            self._end()

    def _download_both(self) -> None:
        for kind, mtype in (("FENCE", mavlink.MAV_MISSION_TYPE_FENCE),
                            ("RALLY", mavlink.MAV_MISSION_TYPE_RALLY)):  # fmt: skip
            left = self._left_s()
            if left <= 0.0:
                self._miss(f"{kind} mission (no time left before the deadline)")
                continue
            try:
                items = tuple(self._missions.download(mtype, deadline_s=left))
            except (MissionError, LinkError) as exc:
                self._miss(f"{kind} mission ({exc})")
                continue
            if kind == "FENCE":
                self._fence = items
            else:
                self._rally = items

    def _read_params(self) -> None:
        try:
            values = get_params(self._link, self._names, max(self._left_s(), 0.0))
        except (ParamError, LinkError) as exc:
            self._miss(f"fence parameters ({exc})")
            return
        finally:
            self._end()
        self._params = values
        for name in self._names:
            if name not in values:
                self._miss(f"parameter {name} (no PARAM_VALUE)")

    def result(self) -> StartReads | None:
        """The reads' outcome once both are done, else None."""
        if any(t.is_alive() for t in self._threads):
            return None
        with self._lock:
            missing = tuple(self._missing)
            took = self._ended - self._t0
        return StartReads(self._fence, self._rally, dict(self._params), missing, took)
