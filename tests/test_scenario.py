"""Scenario files: the paper's scenario and validation errors that name the field."""

import json

import numpy as np
import pytest

from planner.obstacles import ConstantVelocityObstacle, GaussianObstacle
from planner.scenario import ScenarioError, load_scenario, paper_scenario, scenario_from_dict


def _base():
    return {
        "bounds": [[0, 10], [0, 10]],
        "start": [1, 1],
        "goal": [9, 9],
        "goal_radius": 0.3,
        "delta": 0.2,
        "obstacles": [
            {"mean": [5, 5], "cov": [[1, 0.2], [0.2, 0.5]], "radius": 0.1},
            {"mean": [3, 7], "cov": [[0.5, 0], [0, 0.5]], "alpha": 0.05},
        ],
    }


def test_paper_scenario_matches_section_5():
    sc = paper_scenario()
    assert [o.mean.tolist() for o in sc.obstacles] == [[1, 1], [1, 5], [6, 1], [6, 8.8]]
    assert all(np.allclose(o.cov, np.diag([2 / 3, 1 / 6])) for o in sc.obstacles)
    assert sc.alphas.tolist() == [0.05] * 4 and sc.risk_bound == pytest.approx(0.2)
    assert sc.start.tolist() == [0, 0] and sc.goal.tolist() == [6, 10] and sc.goal_radius == 0.3


def test_alpha_defaults_to_what_delta_leaves():
    sc = scenario_from_dict(_base())
    assert sc.alphas == pytest.approx([0.15, 0.05])
    assert isinstance(sc.obstacles[0], GaussianObstacle) and sc.obstacles[0].radius == 0.1


def test_moving_obstacle_from_file_and_toml(tmp_path):
    raw = _base()
    raw["obstacles"][0].update(velocity=[1.0, 0.0], accel_psd=0.01)
    sc = scenario_from_dict(raw)
    assert isinstance(sc.obstacles[0], ConstantVelocityObstacle)
    means, covs = sc.obstacles[0].predict(np.array([0.0, 2.0]))
    assert means[1] == pytest.approx([7.0, 5.0]) and covs[1, 0, 0] > covs[0, 0, 0]
    toml = tmp_path / "s.toml"
    toml.write_text(
        "bounds = [[0, 10], [0, 10]]\nstart = [1, 1]\ngoal = [9, 9]\ndelta = 0.1\n"
        "[[obstacles]]\nmean = [5, 5]\ncov = [[1, 0], [0, 1]]\n"
    )
    assert load_scenario(str(toml)).alphas == pytest.approx([0.1])


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda r: r.update(start=[5, 5]), "start: .* inside the risk domain of obstacles\\[0\\]"),
        (lambda r: r.update(goal=[3, 7]), "goal: .* inside the risk domain of obstacles\\[1\\]"),
        (lambda r: r["obstacles"][1].update(alpha=1.5), "obstacles\\[1\\].alpha"),
        (lambda r: r.update(delta=0.0), "delta"),
        (lambda r: r.update(delta=0.04), "delta: .*sum to"),
        (
            lambda r: r["obstacles"][0].update(cov=[[1, 2], [2, 1]]),
            "obstacles\\[0\\].cov: not .*positive",
        ),
        (lambda r: r["obstacles"][0].update(cov=[[1, 0.1], [0, 1]]), "obstacles\\[0\\].cov"),
        (lambda r: r.update(bounds=[[2, 10], [0, 10]]), "start: .* outside bounds"),
        (lambda r: r.update(bounds=[[0, 10], [0, 8]]), "goal: .* outside bounds"),
        (lambda r: r.update(colour="red"), "unknown key.*colour"),
        (lambda r: r["obstacles"][0].update(sigma=1), "obstacles\\[0\\]: unknown key.*sigma"),
        (lambda r: r["obstacles"][0].pop("mean"), "obstacles\\[0\\].mean: missing"),
        (lambda r: r["obstacles"][0].update(radius=-1), "obstacles\\[0\\].radius"),
        (lambda r: r.update(start=[1, "x"]), "start"),
        (lambda r: r.pop("delta"), "delta"),
        (lambda r: r.update(risk_model="disk"), "risk_model: must be one of"),
        (
            lambda r: r.update(risk_model="halfplane", delta=0.9),  # alpha 0.85 for obstacle 0
            "risk_model: the half-plane model needs every alpha below 0.5",
        ),
    ],
)
def test_bad_scenarios_name_the_field(change, message):
    raw = _base()
    change(raw)
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(raw)


def test_unreadable_files_are_reported(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ScenarioError, match="cannot parse"):
        load_scenario(str(bad))
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(str(tmp_path / "missing.json"))
    good = tmp_path / "good.json"
    good.write_text(json.dumps(_base()))
    assert len(load_scenario(str(good)).obstacles) == 2


def test_a_goal_under_moving_traffic_is_refused_only_if_it_stays_covered():
    """A moving obstacle over the goal now but gone when the vehicle can get there does not
    make the goal infeasible; one parked there for good does, and the error says when."""
    from planner.scenario import build_scenario

    cov = np.diag([4.0, 4.0, 0.01, 0.01])
    bounds, start, goal = [[-500, 500], [-100, 900]], [0, 0], [0, 800]
    passing = ConstantVelocityObstacle(np.array([0.0, 800.0, 20.0, 0.0]), cov, 0.0, 0.01, radius=50)
    parked = ConstantVelocityObstacle(np.array([0.0, 800.0, 0.0, 0.0]), cov, 0.0, 0.01, radius=50)
    times = np.linspace(80.0, 400.0, 33)  # a straight flight at 10 m/s, then the horizon
    build_scenario(bounds, start, goal, 5.0, [passing], 0.05, times)
    with pytest.raises(ScenarioError, match=r"goal: .* at every time the vehicle could get there"):
        build_scenario(bounds, start, goal, 5.0, [parked], 0.05, times)
    with pytest.raises(ScenarioError, match="goal"):  # without times: at t = 0, as before
        build_scenario(bounds, start, goal, 5.0, [passing], 0.05)


def test_halfplane_risk_model_from_a_file_shrinks_every_domain():
    # A start 2 sigma from an obstacle (r = 0) at alpha 5 %: inside the chi-square ellipse
    # (2.45 sigma), outside the half-plane domain (1.64 sigma): refused, then accepted.
    raw = {"bounds": [[-10, 10], [-10, 10]], "start": [0, 0], "goal": [8, 8], "delta": 0.05,
           "obstacles": [{"mean": [2.0, 0.0], "cov": [[1.0, 0.0], [0.0, 1.0]]}]}  # fmt: skip
    with pytest.raises(ScenarioError, match="start: .* inside the risk domain"):
        scenario_from_dict(raw)
    sc = scenario_from_dict({**raw, "risk_model": "halfplane"})
    assert sc.risk_model == "halfplane" and sc.thresholds[0] == pytest.approx(1.6449**2, rel=1e-4)
