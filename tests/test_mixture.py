"""Mixture obstacles: the risk allocation (planner/chance.py), the checker's component domains
(planner/risk.py), Monte Carlo, scenario files, event records, the route check and the audit."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from companion.config import CompanionConfig, Manoeuvre, TrackingConfig
from companion.guidance.audit import audit_file
from companion.guidance.events import (
    EventRecordError,
    event_json,
    obstacle_from_record,
    obstacle_record,
)
from companion.guidance.route_planning import check_route, risk_bound
from companion.traffic.measurement import Measurement
from companion.traffic.picture import TrafficPicture
from companion.traffic.track_manager import TrackManager
from companion.traffic.tracking import Track
from planner.chance import RISK_MODELS, mixture_levels
from planner.cli import main as planner_cli
from planner.montecarlo import monte_carlo_risk
from planner.obstacles import ConstantVelocityObstacle, MixtureObstacle, risk_domains
from planner.risk import RiskChecker, mixture_step_thresholds
from planner.scenario import ScenarioError, build_scenario, scenario_from_dict
from tests.test_audit import replan_upload, runner
from tests.test_machine import context

MODELS = list(RISK_MODELS.values())


def parked(at, sd=20.0, radius=30.0, name="c", vel=(0.0, 0.0), turn=0.0, q=0.0, vsd=0.0):
    """A constant-velocity Gaussian at ``at`` (ENU m), position std ``sd`` (velocity std
    ``vsd``: 0 keeps the covariance constant in time)."""
    cov = np.diag([sd**2, (0.7 * sd) ** 2, max(vsd, 1e-6) ** 2, max(vsd, 1e-6) ** 2])
    return ConstantVelocityObstacle(
        np.array([*at, *vel], float), cov, 0.0, q, radius=radius, name=name, turn_rate_rps=turn
    )


def two_lobes(radius=30.0, **kw) -> MixtureObstacle:
    a = parked((0.0, 0.0), 20.0, radius, "a", **kw)
    b = parked((300.0, 0.0), 60.0, radius, "b", **kw)
    return MixtureObstacle(np.array([0.7, 0.3]), (a, b), name="mix")


# ------------------------------------------------------------------------------ allocation


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_the_allocation_keeps_the_weighted_sum_within_alpha(model):
    rng = np.random.default_rng(1)
    for n in (2, 3, 5):
        w = rng.dirichlet(np.ones(n), size=200).T  # (n, 200) columns of weights
        spreads = rng.uniform(1.0, 1e5, size=(n, 200))
        alpha = rng.uniform(1e-4, 0.4, size=200)
        levels, ks = mixture_levels(alpha, w, spreads, model)
        assert np.all(np.sum(w * levels, axis=0) <= alpha)
        assert np.all(np.sum(w * levels, axis=0) >= alpha * (1 - 1e-9))  # nothing wasted
        assert np.all((levels > 0) & (levels < model.alpha_limit))
        assert np.allclose(ks, model.threshold(levels), rtol=1e-12)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_one_component_gets_the_obstacles_level(model):
    levels, ks = mixture_levels(0.0123, np.array([1.0]), np.array([[5.0, 50.0, 500.0]]), model)
    assert np.all(levels == 0.0123) and np.all(ks == model.threshold(0.0123))


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_a_level_beyond_the_models_limit_is_capped_and_its_share_given_to_the_others(model):
    # A light, wide component would get alpha a_k / (w_k sum a) > the limit: capped just below
    # it, and the heavy, narrow one gets what is left of the budget.
    w = np.array([0.99, 0.01])
    spreads = np.array([1.0, 1000.0])
    alpha = 0.3 if model.name == "ellipse" else 0.05
    levels, _ = mixture_levels(alpha, w, spreads, model)
    assert levels[1] == pytest.approx(model.alpha_limit, rel=1e-6) and levels[1] < model.alpha_limit
    assert w @ levels <= alpha and w @ levels == pytest.approx(alpha, rel=1e-9)
    assert levels[0] == pytest.approx((alpha - 0.01 * levels[1]) / 0.99, rel=1e-9)


def test_the_ellipse_allocation_is_the_smallest_total_area():
    # Sum of areas pi k_k a_k at the allocation against every other split of the same budget.
    model = RISK_MODELS["ellipse"]
    w, a, alpha = np.array([0.6, 0.4]), np.array([50.0, 400.0]), 0.01
    levels, ks = mixture_levels(alpha, w, a, model)
    best = float(ks @ a)
    for x in np.linspace(0.05, 0.95, 19):  # the share of alpha given to component 0
        other = np.array([x * alpha / w[0], (1 - x) * alpha / w[1]])
        if np.all(other < 1.0):
            assert best <= float(model.threshold(other) @ a) + 1e-9


def test_bad_allocation_inputs_are_refused():
    m = RISK_MODELS["halfplane"]
    with pytest.raises(ValueError, match="alpha must lie in"):
        mixture_levels(0.6, np.array([0.5, 0.5]), np.array([1.0, 1.0]), m)
    with pytest.raises(ValueError, match="sum to 1"):
        mixture_levels(0.01, np.array([0.5, 0.6]), np.array([1.0, 1.0]), m)
    with pytest.raises(ValueError, match="spreads"):
        mixture_levels(0.01, np.array([0.5, 0.5]), np.array([1.0, np.nan]), m)


# ------------------------------------------------------------------------------ obstacles


def test_a_mixture_validates_its_fields_naming_the_obstacle():
    a, b = parked((0, 0), name="a"), parked((10, 0), name="b")
    with pytest.raises(ValueError, match="'m'.*sum to 1"):
        MixtureObstacle(np.array([0.5, 0.6]), (a, b), name="m")
    with pytest.raises(ValueError, match="'m'.*2 finite positive"):
        MixtureObstacle(np.array([1.0]), (a, b), name="m")
    with pytest.raises(ValueError, match="'m'.*different radii"):
        MixtureObstacle(np.array([0.5, 0.5]), (a, replace(b, radius=1.0)), name="m")
    with pytest.raises(ValueError, match="'m'.*share t0_s"):
        MixtureObstacle(np.array([0.5, 0.5]), (a, replace(b, t0_s=-1.0)), name="m")
    with pytest.raises(ValueError, match="'m'.*no alpha"):
        MixtureObstacle(np.array([0.5, 0.5]), (a, replace(b, alpha=0.1)), name="m")
    with pytest.raises(ValueError, match="'m'.*ConstantVelocityObstacle"):
        MixtureObstacle(np.array([1.0]), (object(),), name="m")
    m = MixtureObstacle(np.array([0.5, 0.5]), (a, b), radius=99.0, name="m")
    assert all(c.radius == 99.0 for c in m.components)  # the mixture's radius is theirs
    assert replace(m, radius=5.0).components[1].radius == 5.0


def test_moment_matching_and_shifting():
    m = two_lobes(vel=(10.0, 0.0))
    mean, cov = m.predict(np.array([0.0, 10.0]))
    assert np.allclose(mean[0], [0.3 * 300.0, 0.0]) and np.allclose(mean[1], [100.0 + 90.0, 0.0])
    spread = 0.7 * 0.3 * 300.0**2  # the two means' contribution along x
    assert cov[0, 0, 0] == pytest.approx(0.7 * 400.0 + 0.3 * 3600.0 + spread)
    later = m.shifted(4.0)
    assert np.allclose(later.predict(np.array([6.0]))[0], mean[1:])


def test_a_turning_component_flies_its_arc():
    w = 0.1
    c = parked((0.0, 0.0), vel=(20.0, 0.0), turn=w)
    t = np.array([0.0, np.pi / w, 2 * np.pi / w])  # half a circle, a full one
    means = c.predict(t)[0]
    assert np.allclose(means[1], [0.0, 2 * 20.0 / w]) and np.allclose(means[2], [0.0, 0.0])
    with pytest.raises(ValueError, match="turn_rate_rps"):
        parked((0, 0), turn=2.0)


# ------------------------------------------------------------------------------- checker


def _component_checker(comp, k, horizon):
    return RiskChecker.build([comp], np.array([k]), 0.5, horizon)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_the_checker_of_a_mixture_is_the_union_of_its_components_at_their_levels(model):
    mix = two_lobes(vel=(2.0, 1.0))  # constant covariances: one level per component
    alpha, horizon = 0.01, 120.0
    k = model.threshold(alpha)
    checker = RiskChecker.build([mix], np.array([k]), 0.5, horizon, risk=model)
    ((_, ks),) = mixture_step_thresholds([(mix, k)], 0.5, 240, model)
    assert np.allclose(ks, ks[:, :1])  # constant per component
    levels = model.level(ks[:, 0])
    assert mix.weights @ levels <= alpha
    parts = [
        _component_checker(c, kc, horizon) for c, kc in zip(mix.components, ks[:, 0], strict=True)
    ]
    rng = np.random.default_rng(3)
    agree = blocked = 0
    for _ in range(600):
        a, b = rng.uniform([-300, -300], [700, 300], size=(2, 2))
        ta = rng.uniform(0.0, 80.0)
        tb = ta + rng.uniform(0.0, 30.0)
        got = checker.edge_free(a, b, ta, tb)
        want = all(p.edge_free(a, b, ta, tb) for p in parts)
        agree += got == want
        blocked += not want
    assert agree == 600 and 50 < blocked < 550


def test_a_component_inside_another_at_every_step_is_dropped():
    model = RISK_MODELS["halfplane"]
    a = parked((0.0, 0.0), 60.0, vel=(5.0, 0.0))
    inner = parked((0.0, 0.0), 10.0, vel=(5.0, 0.0))  # the same mean, a tenth of the spread
    far = parked((0.0, 900.0), 10.0, vel=(5.0, 0.0))
    k = model.threshold(0.01)
    for comps, rows in (((a, inner), 1), ((a, a), 1), ((a, far), 2)):
        mix = MixtureObstacle(np.array([0.5, 0.5]), comps)
        checker = RiskChecker.build([mix], np.array([k]), 0.5, 100.0, risk=model)
        assert checker.bundle.mv_cen.shape[0] == rows
    with pytest.raises(ValueError, match="risk model"):
        RiskChecker.build([mix], np.array([k]), 0.5, 100.0)


def test_non_mixture_bundles_are_unchanged_by_the_risk_model_argument():
    o = parked((0.0, 0.0), vel=(3.0, 0.0), q=0.1, vsd=1.0)
    k = RISK_MODELS["halfplane"].threshold(0.01)
    a = RiskChecker.build([o], np.array([k]), 0.5, 300.0).bundle
    b = RiskChecker.build([o], np.array([k]), 0.5, 300.0, risk=RISK_MODELS["halfplane"]).bundle
    for x, y in zip(a[:7], b[:7], strict=True):
        assert np.array_equal(x, y)


# ---------------------------------------------------------------------- Monte Carlo, bound


def mixture_entry(alpha=0.05, radius=30.0) -> dict:
    """A scenario file's mixture: a heavy narrow lobe at the origin, a light wide one east."""
    return {
        "alpha": alpha,
        "radius": radius,
        "mixture": {
            "weights": [0.7, 0.3],
            "components": [
                {"mean": [0, 0], "cov": [[400, 0], [0, 196]], "velocity": [0, 0]},
                {"mean": [300, 0], "cov": [[3600, 0], [0, 1764]], "velocity": [0, 0]},
            ],
        },
    }


def _scenario(model_name: str):
    raw = {"bounds": [[-1000, 1000], [-1000, 1000]], "start": [0, 900], "goal": [900, 900],
           "goal_radius": 5, "risk_model": model_name, "obstacles": [mixture_entry()]}  # fmt: skip
    return scenario_from_dict(raw)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_monte_carlo_of_a_mixture_stays_within_its_bound(model):
    """A hover at the first point north of the lobes that the checker passes: the measured
    risk there is within alpha = 5 % (95 % Clopper-Pearson); a hover on the heavy lobe is
    measured far above it (the test can fail)."""
    sc = _scenario(model.name)
    checker = RiskChecker.for_scenario(sc, 0.5, 60.0)
    x = 150.0
    y = next(y for y in np.arange(0.0, 600.0, 0.5)
             if checker.edge_free(np.array([x, y]), np.array([x, y]), 0.0, 5.0))  # fmt: skip
    times = np.array([0.0, 5.0])
    edge = monte_carlo_risk(sc, np.array([[x, y], [x, y]]), times, 40_000, seed=4, dt_s=1.0)
    assert edge.within_bound and edge.per_obstacle[0].ci95[0] <= 0.05, edge.to_dict()
    assert edge.per_obstacle[0].p > 0.0  # the point is at the domain's edge, not far away
    on = monte_carlo_risk(sc, np.array([[0.0, 40.0], [0.0, 40.0]]), times, 4_000, 4, 1.0)
    assert on.per_obstacle[0].ci95[0] > 0.05


def test_the_route_risk_bound_of_a_mixture_is_the_weighted_sum_of_its_components():
    mix = two_lobes()
    pts = np.array([[-400.0, 150.0], [700.0, 150.0]])
    ts = np.array([0.0, 100.0])
    whole = risk_bound(pts, ts, [mix], 0.5)
    parts = [risk_bound(pts, ts, [c], 0.5) for c in mix.components]
    assert whole <= float(mix.weights @ parts) + 1e-12  # each component's worst step apart
    assert whole >= max(w * p for w, p in zip(mix.weights, parts, strict=True)) - 1e-12


# ------------------------------------------------------------------------ scenario files


def test_scenario_files_take_mixtures_and_errors_name_the_field(tmp_path):
    base = {"bounds": [[-1000, 1000], [-1000, 1000]], "start": [0, 900], "goal": [900, 900]}
    sc = scenario_from_dict({**base, "obstacles": [mixture_entry()]})
    (mix,) = sc.obstacles
    assert isinstance(mix, MixtureObstacle) and mix.name == "obstacles[0]" and mix.radius == 30.0
    assert sc.alphas[0] == 0.05
    bad = [
        ({"weights": [0.7, 0.3]}, r"obstacles\[0\]\.mixture: expected"),
        ({"weights": [0.7], "components": [{}, {}]}, r"obstacles\[0\]\.mixture\.weights"),
        ({"weights": [0.7, "x"], "components": [{}, {}]}, r"mixture\.weights\[1\]"),
        ({"weights": [0.7, 0.7], "components": [{}, {}]}, r"mixture\.weights: must .* sum to 1"),
    ]
    for mixture, match in bad:
        with pytest.raises(ScenarioError, match=match):
            scenario_from_dict({**base, "obstacles": [{"mixture": mixture}]})
    entry = mixture_entry()
    entry["mixture"]["components"][1]["velocity"] = [1, 2, 3]
    with pytest.raises(ScenarioError, match=r"mixture\.components\[1\]\.velocity"):
        scenario_from_dict({**base, "obstacles": [entry]})
    entry = mixture_entry()
    del entry["mixture"]["components"][0]["cov"]
    with pytest.raises(ScenarioError, match=r"mixture\.components\[0\]\.cov: missing"):
        scenario_from_dict({**base, "obstacles": [entry]})
    entry = mixture_entry()
    entry["mixture"]["components"][0]["turn_rate"] = 3.0
    with pytest.raises(ScenarioError, match=r"components\[0\]\.turn_rate"):
        scenario_from_dict({**base, "obstacles": [entry]})
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]: unknown key.*mean"):
        scenario_from_dict({**base, "obstacles": [{**mixture_entry(), "mean": [0, 0]}]})
    with pytest.raises(ScenarioError, match="start: .* inside the risk domain of obstacles"):
        scenario_from_dict({**base, "start": [300, 10], "obstacles": [mixture_entry()]})
    path = tmp_path / "mix.json"
    path.write_text(json.dumps({**base, "obstacles": [mixture_entry()]}))
    out = tmp_path / "mc.json"
    argv = ["validate", "--scenario", str(path), "--samples", "4000", "--iterations", "400",
            "--json", str(out)]  # fmt: skip
    assert planner_cli([*argv]) == 0  # plans round the mixture and checks the plan
    doc = json.loads(out.read_text())
    assert doc["within_bound"] and doc["per_obstacle"][0]["name"] == "obstacles[0]"


def test_start_and_goal_tests_use_the_components_domains():
    # The moment-matched Gaussian is centred between the lobes: a start there is fine, a start
    # on the heavy lobe is not.
    mix = two_lobes()
    b = [[-1000, 1000], [-1000, 1000]]
    build_scenario(b, [150.0, 0.0], [900, 900], 5.0, [mix], 0.05, risk_model="halfplane")
    with pytest.raises(ScenarioError, match="start"):
        build_scenario(b, [10.0, 0.0], [900, 900], 5.0, [mix], 0.05, risk_model="halfplane")
    (d0, d1) = risk_domains(mix, 0.05, RISK_MODELS["halfplane"], np.zeros(1))
    assert np.allclose(d0[0][0], [0, 0]) and np.allclose(d1[0][0], [300, 0])


# ------------------------------------------------------------------- records and the check


def test_mixture_records_round_trip_exactly():
    mix = MixtureObstacle(
        np.array([0.25, 0.75]),
        (parked((1.0 / 3.0, 2.0), vel=(3.0, 1.0), q=0.01, vsd=0.5),
         parked((4.0, 5.0), vel=(3.0, 1.0), turn=0.07, vsd=0.5)),
        radius=50.5, alpha=0.011, name="icao:ABCDEF",
    )  # fmt: skip
    back = obstacle_from_record(json.loads(event_json(obstacle_record(mix))))
    assert repr(back) == repr(mix)
    ts = np.linspace(0.0, 60.0, 30)
    for c, d in zip(mix.components, back.components, strict=True):
        for x, y in zip(c.predict(ts), d.predict(ts), strict=True):
            assert np.array_equal(x, y)
    rec = obstacle_record(mix)
    with pytest.raises(EventRecordError, match=r"obstacles\[2\]: missing .*components"):
        obstacle_from_record({k: v for k, v in rec.items() if k != "components"}, "obstacles[2]")
    rec["components"][1]["state"] = [0, 0]
    with pytest.raises(EventRecordError, match=r"obstacles\[2\]\.components\[1\]"):
        obstacle_from_record(json.loads(event_json(rec)), "obstacles[2]")


def test_check_route_and_the_audit_take_mixtures():
    cfg = CompanionConfig().planning
    mix = replace(two_lobes(), radius=50.0)
    ts = np.array([0.0, 120.0])
    clear = check_route(np.array([[-500.0, 400.0], [700.0, 400.0]]), ts, [mix], cfg)
    through_light_lobe = check_route(np.array([[300.0, -500.0], [300.0, 500.0]]), ts, [mix], cfg)
    assert clear.free and not through_light_lobe.free
    assert through_light_lobe.risk > clear.risk


# ------------------------------------------------------------------------- the tracker


def _turning_track(rate_rps: float, cfg: TrackingConfig) -> Track:
    """A track of an aircraft at 30 m/s turning at ``rate_rps``, reported at 1 Hz for 30 s."""
    cov, vcov = np.eye(3) * 25.0, np.eye(3) * 0.25
    speed = 30.0
    track = None
    for t in np.arange(0.0, 31.0):
        h = rate_rps * t
        if rate_rps:
            pos = speed / rate_rps * np.array([np.sin(h), 1.0 - np.cos(h), 0.0])
        else:
            pos = np.array([speed * t, 0.0, 0.0])
        vel = speed * np.array([np.cos(h), np.sin(h), 0.0])
        meas = Measurement("icao:000001", "adsb", float(t), pos + [0, 0, 300], cov, vel, vcov)
        if track is None:
            track = Track(meas, 2.0, 0.1, manoeuvre=Manoeuvre(20.0, 15.0))
        else:
            track.update(meas)
    return track


def test_a_turning_track_is_predicted_as_a_mixture_along_its_arc_when_on():
    cfg = replace(TrackingConfig(), mixture=True)
    track = _turning_track(0.1, cfg)
    obs = track.to_obstacle(30.0, radius_m=50.0, mixture=cfg)
    assert isinstance(obs, MixtureObstacle) and obs.radius == 50.0 and obs.name == "icao:000001"
    straight, turning = obs.components
    assert np.allclose(obs.weights, [1 - cfg.mixture_turn_weight, cfg.mixture_turn_weight])
    assert turning.turn_rate_rps == pytest.approx(0.1, abs=0.01)
    single = track.to_obstacle(30.0)
    assert turning.manoeuvre_sigma_mps == pytest.approx(
        cfg.mixture_turn_sigma_fraction * single.manoeuvre_sigma_mps
    )
    assert straight.manoeuvre_sigma_mps == pytest.approx(
        cfg.mixture_straight_sigma_fraction * single.manoeuvre_sigma_mps
    )
    h = 0.1 * 45.0  # the truth 15 s later
    truth = 300.0 * np.array([np.sin(h), 1.0 - np.cos(h)])
    t = np.array([15.0])
    assert np.hypot(*(turning.predict(t)[0][0] - truth)) < 0.2 * np.hypot(
        *(straight.predict(t)[0][0] - truth)
    )
    assert isinstance(track.to_obstacle(30.0), ConstantVelocityObstacle)  # off: one Gaussian
    flying_straight = _turning_track(0.0, cfg).to_obstacle(30.0, mixture=cfg)
    assert isinstance(flying_straight, ConstantVelocityObstacle)


def test_the_manager_hands_over_mixtures_only_with_the_option_on():
    for on in (False, True):
        cfg = replace(TrackingConfig(), mixture=on, confirm_reports=1)
        manager = TrackManager(cfg)
        cov, vcov = np.eye(3) * 25.0, np.eye(3) * 0.25
        for t in np.arange(0.0, 21.0):
            h = 0.1 * t
            pos = 300.0 * np.array([np.sin(h), 1.0 - np.cos(h), 0.0])
            vel = 30.0 * np.array([np.cos(h), np.sin(h), 0.0])
            manager.ingest(Measurement("icao:000002", "adsb", float(t), pos, cov, vel, vcov))
        (obs,), _ = manager.obstacles(20.0, 60.0)
        assert isinstance(obs, MixtureObstacle) == on


# ----------------------------------------------------------------------------- the audit


def _mixture_picture(t_s: float, on_route, far=(8000.0, 8000.0)) -> TrafficPicture:
    """A mixture intruder: mostly (0.9) hovering far away, possibly (0.1) at ``on_route``."""
    comps = tuple(
        ConstantVelocityObstacle(
            np.array([*at, 0.0, 0.0]),
            np.diag([4.0, 4.0, 1e-4, 1e-4]),
            0.0,
            1e-4,
            radius=50.0,
            name=f"icao:ABCDEF/{k}",
        )  # fmt: skip
        for k, at in enumerate((far, on_route))
    )
    mix = MixtureObstacle(np.array([0.9, 0.1]), comps, name="icao:ABCDEF")
    return TrafficPicture(t_s, (mix,), frozenset({"icao:ABCDEF"}))


def test_the_audit_passes_a_clear_mixture_route_and_fails_one_through_a_light_component(
    tmp_path, monkeypatch
):
    ctx = context()
    up, t = replan_upload(ctx)
    r = up.check.route
    cfg = ctx.cfg.planning
    clear = _mixture_picture(t, on_route=(-6000.0, 300.0)).at(up.epoch_s)
    ok = check_route(r.points_enu_m, r.times_s, clear, cfg, ctx.airspace)
    on_route = tuple(0.5 * (r.points_enu_m[-2] + r.points_enu_m[-1]))
    blocking = _mixture_picture(t, on_route).at(up.epoch_s)
    bad = check_route(r.points_enu_m, r.times_s, blocking, cfg, ctx.airspace)
    # The moment-matched Gaussian is 7 km away from the route: only the light lobe blocks it.
    mean = blocking[0].predict(np.array([0.0]))[0][0]
    assert np.hypot(*(mean - np.array(on_route))) > 5000.0
    assert ok.free and not bad.free
    c = runner(tmp_path, ctx)
    assert c._upload(replace(up, check=ok)).ok
    assert c._upload(replace(up, check=replace(bad, free=True))).ok  # a faulty "free"
    passed, failed = audit_file(tmp_path / "events.jsonl").uploads
    assert passed.passed, str(passed)
    assert {f.check for f in failed.findings} == {"exact", "dense"}
    assert all(f.obstacle == "icao:ABCDEF" for f in failed.findings)
    monkeypatch.setattr(RiskChecker, "path_free", lambda self, p, ts: (True, -1))
    _, failed = audit_file(tmp_path / "events.jsonl").uploads
    assert [f.check for f in failed.findings] == ["dense"]  # the second method on its own


def test_the_bounding_circles_only_skip_regions_the_exact_test_would_pass():
    """The checker's quick rejection (``RiskBundle.mv_bnd``) against none at all: the same
    answer for every motion, near the regions' edges too."""
    model = RISK_MODELS["halfplane"]
    rng = np.random.default_rng(7)
    obstacles = [
        parked(
            rng.uniform(-300, 300, 2),
            rng.uniform(5, 60),
            30.0,
            f"o{i}",
            vel=rng.uniform(-10, 10, 2),
            q=0.05,
            vsd=1.0,
        )  # fmt: skip
        for i in range(4)
    ] + [two_lobes(vel=(3.0, -2.0), vsd=0.5)]
    ks = np.full(5, model.threshold(0.01))
    checker = RiskChecker.build(obstacles, ks, 0.5, 200.0, risk=model)
    bundle = checker.bundle
    open_bundle = bundle._replace(mv_bnd=np.full_like(bundle.mv_bnd, np.inf))
    plain = RiskChecker(open_bundle, checker.horizon_s)
    near = 0
    for _ in range(3000):
        a, b = rng.uniform(-500, 800, size=(2, 2))
        ta = rng.uniform(0.0, 150.0)
        tb = ta + rng.uniform(0.0, 40.0)
        got = checker.edge_free(a, b, ta, tb)
        assert got == plain.edge_free(a, b, ta, tb)
        near += not got
    assert 300 < near < 2700
