"""Where plans are computed: in the companion's own process, or in a worker process.

Planning is seconds of compiled search per minute of flight. In the companion's process it
competes with the MAVLink receive thread for the interpreter (the kernels release it, but the
search driver between kernel calls holds it); in a worker process it runs on a core of its own,
and the receive thread is never kept waiting by it. ``bench/link_bench.py`` measures both:
the longest gap between two messages the link handles, and the intake rate, while planning runs
continuously.

``ProcessExecutor`` starts one worker with the ``spawn`` method (a fork of a process with
threads is unsafe), waits until it has loaded the planner's compiled kernels, and sends it one
request at a time over a pipe: the start, the goal, the (epoch, obstacles) options, the planning
configuration and the seed, all plain values. A worker that dies or does not answer in time is
replaced, and that plan is reported as failed (the loop's safe action follows, and it plans
again on the next tick).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, Protocol

import numpy as np

from companion.airspace import Airspace
from companion.config import PlanningConfig
from companion.guidance.route_planning import RoutePlan, plan_route

log = logging.getLogger(__name__)


class PlanExecutor(Protocol):
    def plan(
        self,
        start_enu_m: np.ndarray,
        goal_enu_m: np.ndarray,
        options: list[tuple[float, list]],
        cfg: PlanningConfig,
        seed: int,
        airspace: Airspace | None = None,
    ) -> RoutePlan: ...

    def close(self) -> None: ...


class InlineExecutor:
    """Plans in the calling thread."""

    def plan(self, start_enu_m, goal_enu_m, options, cfg, seed, airspace=None) -> RoutePlan:
        return plan_route(start_enu_m, goal_enu_m, options, cfg, seed=seed, airspace=airspace)

    def close(self) -> None:
        pass


def _worker(conn: Any) -> None:
    """The worker process: warm up, then answer plan requests until the pipe closes."""
    from planner.warmup import warm_up

    warm_up(announce=None)
    conn.send("ready")
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return
        if request is None:
            return
        start, goal, options, cfg, seed, airspace = request
        try:
            conn.send(plan_route(start, goal, options, cfg, seed=seed, airspace=airspace))
        except Exception as exc:  # noqa: BLE001 - reported to the caller as a failed plan
            conn.send(exc)


class ProcessExecutor:
    """Plans in a worker process (module docstring)."""

    def __init__(
        self, ready_timeout_s: float = 300.0, interrupted: Callable[[], bool] | None = None
    ) -> None:
        self._interrupted = interrupted or (lambda: False)
        self._ctx = mp.get_context("spawn")
        self._ready_timeout_s = ready_timeout_s
        self._proc: Any = None
        self._conn: Any = None
        self.restarts = 0
        self._start()

    def _start(self) -> None:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=_worker, args=(child,), name="ccrrt-planner", daemon=True)
        proc.start()
        child.close()
        if not parent.poll(self._ready_timeout_s) or parent.recv() != "ready":
            proc.kill()
            raise RuntimeError("the planning worker did not start")
        self._proc, self._conn = proc, parent

    def plan(self, start_enu_m, goal_enu_m, options, cfg, seed, airspace=None) -> RoutePlan:
        timeout = 5.0 + 4.0 * (cfg.time_budget_s + cfg.refine_s + cfg.shortcut_budget_s)
        if cfg.work_rate_hz is not None:
            timeout += 4.0 * cfg.max_iterations / cfg.work_rate_hz
        t0 = time.perf_counter()
        try:
            self._conn.send((start_enu_m, goal_enu_m, options, cfg, seed, airspace))
            end = time.monotonic() + timeout
            while not self._conn.poll(max(0.0, min(end - time.monotonic(), 0.1))):
                if self._interrupted():  # the companion is stopping: no route from this plan
                    self._stop(join_s=0.0)
                    return _failed(options, "interrupted", time.perf_counter() - t0)
                if time.monotonic() >= end:
                    break
            else:
                answer = self._conn.recv()
                if isinstance(answer, Exception):
                    raise answer
                return answer
            reason = f"the planning worker gave no answer in {timeout:.0f} s"
        except (EOFError, OSError, BrokenPipeError) as exc:
            reason = f"the planning worker failed: {exc}"
        log.error("%s; restarting it", reason)
        self._restart()
        return _failed(options, reason, time.perf_counter() - t0)

    def _restart(self) -> None:
        self.restarts += 1
        self._stop()
        self._start()

    def _stop(self, join_s: float = 2.0) -> None:
        if self._proc is None:
            return
        try:
            self._conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self._proc.join(timeout=join_s)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._conn.close()
        self._proc = self._conn = None

    def close(self) -> None:
        """End the worker: at once after its plan in hand (a stopping companion ends within
        2 s; a plan takes its budget, 0.1 s by default), killed past 0.5 s."""
        self._stop(join_s=0.5)


def _failed(options: list, reason: str, elapsed_s: float) -> RoutePlan:
    epoch = options[0][0]
    empty = RoutePlan(False, np.zeros((0, 2)), np.zeros(0), epoch, np.inf, 0.0, 0, 0)
    return replace(empty, reason=reason, plan_time_s=elapsed_s)


def make_executor(kind: str, interrupted: Callable[[], bool] | None = None) -> PlanExecutor:
    """``planning.executor``: "process" or "inline". ``interrupted()`` true ends a plan
    under way in the worker (a stopping companion; the inline one plans within its budget)."""
    return ProcessExecutor(interrupted=interrupted) if kind == "process" else InlineExecutor()
