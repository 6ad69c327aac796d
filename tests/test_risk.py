"""The validity checker (planner/risk.py): path checks, whether times matter, and the search
asking it only through its interface."""

import ast
from pathlib import Path

import numpy as np

from planner import risk
from planner.obstacles import ConstantVelocityObstacle, GaussianObstacle
from planner.risk import RiskChecker, time_varying
from planner.zones import Zone

PLANNER = Path(risk.__file__).parent
STATIC = GaussianObstacle(np.array([50.0, 50.0]), np.diag([20.0, 10.0]), radius=2.0)
CROSSER = ConstantVelocityObstacle(
    np.array([0.0, 20.0, 2.0, 0.0]), np.diag([4.0, 4.0, 1e-3, 1e-3]), 0.0, 0.0, radius=3.0
)


def test_a_path_check_names_the_first_leg_that_a_motion_check_refuses():
    wall = Zone("exclusion", polygon=np.array([[70.0, -10.0], [75.0, -10.0], [75.0, 10.0]]))
    checker = RiskChecker.build([STATIC, CROSSER], np.array([9.0, 9.0]), 0.5, 200.0, [wall])
    rng = np.random.default_rng(5)
    firsts = set()
    for _ in range(200):
        pts = rng.uniform(-10.0, 110.0, (6, 2))
        times = np.concatenate([[0.0], np.cumsum(rng.uniform(1.0, 20.0, 5))])
        legs = [checker.edge_free(pts[i], pts[i + 1], times[i], times[i + 1]) for i in range(5)]
        first = legs.index(False) if False in legs else -1
        assert checker.path_free(pts, times) == (first < 0, first)
        firsts.add(first)
    assert firsts == {-1, 0, 1, 2, 3, 4}  # free paths, and each leg the first refused
    # A path handed over as a non-contiguous view, or with integer times, is read the same.
    pts = np.array([[0.0, 0.0, 9.0], [100.0, 100.0, 9.0]])
    assert checker.path_free(pts[:, :2], np.array([0, 60])) == checker.path_free(
        np.ascontiguousarray(pts[:, :2]), np.array([0.0, 60.0])
    )


def test_times_matter_only_with_moving_obstacles():
    k = np.array([9.0])
    assert not time_varying(RiskChecker.build([STATIC], k).bundle)
    assert time_varying(RiskChecker.build([CROSSER], k, 0.5, 60.0).bundle)


def _reads_inside(module: Path, name: str) -> list[str]:
    """Attribute reads and subscripts of the variable ``name`` in a module's source."""
    found = []
    for node in ast.walk(ast.parse(module.read_text())):
        if isinstance(node, ast.Attribute | ast.Subscript):
            if isinstance(node.value, ast.Name) and node.value.id == name:
                found.append(f"{module.name}:{node.lineno}")
    return found


def test_the_search_asks_the_risk_model_only_through_its_interface():
    # OMPL's habit: the searches hold the risk bundle (its type named for the search's own
    # bundle) and hand it back unopened.
    tree = ast.parse((PLANNER / "tree.py").read_text())
    imported = {
        alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module == "planner.risk"
        for alias in node.names
    }
    assert imported == {"RiskBundle", "motion_free", "motion_penalty", "time_varying"}
    assert _reads_inside(PLANNER / "tree.py", "risk") == []
    assert _reads_inside(PLANNER / "rrt.py", "risk") == []
