"""Compile (or load from numba's cache) every kernel the planner uses, before anything is timed.

numba compiles a kernel lazily, on its first call with a new type signature, and compiling holds
the interpreter for seconds: inside a planning budget it eats the budget, and beside a MAVLink
receive thread it starves the link. ``warm_up()`` runs every entry point once with the argument
types planning uses (static and moving obstacles, CC-RRT* and CC-RRT, with and without the Eq. 5
penalty, shortcutting, exact checks, deterministic zones), so no later call compiles;
``tests/test_warmup.py`` checks that a plan afterwards adds no signature to any kernel. The
first run after an install (or a change to a kernel) compiles and writes the cache, later runs
load it in about a second.

``warm_up(announce=...)`` prints one line to ``announce`` if the work takes more than
``announce_after_s`` (a cold cache), and how long it took when done. ``extra`` exercises
kernels of a caller (the companion's tracking) in the same go.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO

import numpy as np

_done: set[Callable[[], None]] = set()
_lock = threading.Lock()


def _exercise() -> None:
    from planner.obstacles import ConstantVelocityObstacle, GaussianObstacle
    from planner.risk import RiskChecker
    from planner.rrt import PlannerConfig, plan, plan_alternatives
    from planner.scenario import build_scenario
    from planner.zones import Zone

    static = GaussianObstacle(np.array([30.0, 60.0]), np.diag([20.0, 10.0]), radius=2.0)
    crosser = ConstantVelocityObstacle(
        np.array([5.0, 50.0, 0.0, -1.0]), np.eye(4), -0.5, 0.1, radius=1.0
    )
    bounds = [[-50.0, 150.0], [-50.0, 150.0]]
    for obstacles in ([static], [crosser], [static, crosser]):
        sc = build_scenario(bounds, [0.0, 0.0], [40.0, 120.0], 2.0, obstacles, 0.05)
        for algorithm in ("rrtstar", "rrt"):
            for penalty in (0.0, 1.0):
                cfg = PlannerConfig(algorithm=algorithm, iterations=300, seed=1, speed_mps=5.0,
                                    penalty_weight=penalty, explore_first=True)  # fmt: skip
                plan(sc, cfg)
        plan_alternatives([sc, sc], PlannerConfig(iterations=200, speed_mps=5.0), [0.0, 5.0])
        checker = RiskChecker.for_scenario(sc, 0.5, 60.0)
        checker.path_free(np.array([[0.0, 0.0], [40.0, 120.0]]), np.array([0.0, 30.0]))
    zones = [
        Zone("exclusion", polygon=np.array([[-20.0, 80.0], [60.0, 80.0], [60.0, 90.0]])),
        Zone("exclusion", center=np.array([100.0, 100.0]), radius_m=10.0),
        Zone(
            "inclusion",
            polygon=np.array([[-50.0, -50.0], [150.0, -50.0], [150.0, 150.0], [-50.0, 150.0]]),
        ),
    ]
    sc = build_scenario(bounds, [0.0, 0.0], [40.0, 20.0], 2.0, [crosser], 0.05,
                        np.array([5.0, 10.0]), zones, 2.0)  # fmt: skip
    plan(sc, PlannerConfig(iterations=300, seed=1, speed_mps=5.0))
    from planner.geometry import point_distance_to_ellipse, segment_hits_ellipse

    point_distance_to_ellipse(np.zeros(2), np.ones(2), np.eye(2))
    segment_hits_ellipse(np.zeros(2), np.ones(2), np.ones(2), np.eye(2), 1.0)


def warm_up(
    announce: TextIO | None = sys.stderr,
    announce_after_s: float = 1.5,
    extra: Callable[[], None] | None = None,
) -> float:
    """Make every planner kernel (and ``extra``'s) ready, once per process; returns the
    seconds it took."""
    with _lock:
        todo = [f for f in (_exercise, extra) if f is not None and f not in _done]
        if not todo:
            return 0.0
        t0 = time.perf_counter()
        slow = threading.Event()
        finished = threading.Event()

        def tell() -> None:
            if not finished.wait(announce_after_s) and announce is not None:
                slow.set()
                print(
                    "ccrrt: compiling the planner's kernels (first run after installing: "
                    "about a minute; cached for later runs) ...",
                    file=announce,
                    flush=True,
                )

        teller = threading.Thread(target=tell, name="ccrrt-warmup-notice", daemon=True)
        teller.start()
        try:
            for exercise in todo:
                exercise()
                _done.add(exercise)
        finally:
            finished.set()
            teller.join()
        elapsed = time.perf_counter() - t0
        if slow.is_set() and announce is not None:
            print(f"ccrrt: planner kernels ready in {elapsed:.1f} s", file=announce, flush=True)
        return elapsed
