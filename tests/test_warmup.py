"""No kernel compiles after the warm-up.

numba compiles on the first call with a new type signature; inside a planning budget that eats
the budget (``ccrrt plan --time-budget 1`` once found no path on its first call), beside the
MAVLink receive thread it starves the link. ``planner.warmup.warm_up`` runs every entry point
first; afterwards, what the companion does must add no signature to any compiled kernel. (A
cold first run of ``ccrrt plan`` is tested on the installed wheel: tests/test_wheel.py.)
"""

from __future__ import annotations

import numba
import numpy as np

from companion.airspace import Airspace
from companion.config import PlanningConfig
from companion.guidance.route_planning import check_route, plan_route
from companion.traffic import tracking
from planner import boxed, geometry, optimum, risk, tree, zones
from planner.obstacles import ConstantVelocityObstacle
from planner.warmup import warm_up
from planner.zones import Zone


def _signatures() -> dict[str, int]:
    out = {}
    for module in (tree, risk, boxed, geometry, optimum, zones, tracking):
        for name in dir(module):
            f = getattr(module, name)
            if isinstance(f, numba.core.registry.CPUDispatcher):
                out[f"{module.__name__}.{name}"] = len(f.signatures)
    return out


def test_nothing_compiles_after_the_warm_up():
    warm_up(extra=tracking.exercise_kernels)
    before = _signatures()
    # What a companion does: a replan against crossing traffic, checks, track updates.
    crossers = [
        ConstantVelocityObstacle(
            np.array([800.0, 300.0, -15.0, 0.5]),
            np.eye(4) * 25.0,
            -1.2,
            0.5,
            radius=50.0,
            name=f"icao:{k}",
            cov_cap_s=15.0,  # the committed horizon, as the companion predicts
        )  # fmt: skip
        for k in range(3)
    ]
    cfg = PlanningConfig(work_rate_hz=50_000.0)
    route = plan_route(np.zeros(2), np.array([0.0, 800.0]), [(0.0, crossers), (10.0, crossers)],
                       cfg, seed=4)  # fmt: skip
    assert route.feasible and route.iterations > 0
    check_route(np.array([[0.0, 0.0], [0.0, 800.0]]), np.array([0.0, 80.0]), crossers, cfg)
    # A fenced vehicle: the fence's zones made, a replan round a wall, a check inside it.
    wall = Zone("exclusion", polygon=np.array([[-200, 380], [200, 380], [200, 420], [-200, 420]]))
    airspace = Airspace((wall,), 10.0)
    fenced = plan_route(np.zeros(2), np.array([0.0, 800.0]), [(0.0, crossers)], cfg, seed=4,
                        airspace=airspace)  # fmt: skip
    assert fenced.feasible
    check_route(fenced.path_enu_m, fenced.times_s, crossers, cfg, airspace)
    assert airspace.violation(np.array([0.0, 400.0])) is not None
    tracking.exercise_kernels()
    after = _signatures()
    assert after == before, {k: (before.get(k), v) for k, v in after.items() if v != before.get(k)}
