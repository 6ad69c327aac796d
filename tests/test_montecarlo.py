"""Monte Carlo risk check (planner.montecarlo) against closed forms and brute-force simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import ncx2, norm

from planner.chance import chi2_threshold
from planner.montecarlo import monte_carlo_risk
from planner.obstacles import ConstantVelocityObstacle, GaussianObstacle
from planner.scenario import Scenario, build_scenario

K95 = float(chi2_threshold(0.05))


def _scenario(obstacles: list, box: float = 200.0) -> Scenario:
    """A scenario holding ``obstacles``; start and goal sit in a far corner, out of the way."""
    return build_scenario(
        [[-box, box], [-box, box]], [box - 1, box - 1], [box - 2, box - 1], 0.3, obstacles, None
    )


def _times(path: np.ndarray, speed_mps: float = 1.0) -> np.ndarray:
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)]) / speed_mps


def _close(p_hat: float, p_true: float, n: int, extra: float = 0.0) -> bool:
    """|p_hat - p_true| within 4 binomial standard deviations (false alarm ~ 6e-5)."""
    return abs(p_hat - p_true) <= 4.0 * math.sqrt(max(p_true * (1 - p_true), 1e-12) / n) + extra


def test_loop_hugging_the_grown_risk_domain_meets_the_bound_and_a_path_through_it_does_not():
    # A closed path at exactly distance r from the 95 % ellipse of an isotropic obstacle: its
    # r-neighbourhood is the annulus rho0 <= |X| <= rho0 + 2 r (less slivers of ~1e-6), so the
    # collision probability is exp(-rho0^2 / 2) - exp(-(rho0 + 2 r)^2 / 2) ~= alpha: the worst case.
    r, n = 2.0, 100_000
    rho0 = math.sqrt(K95)
    obstacle = GaussianObstacle(np.zeros(2), np.eye(2), radius=r, alpha=0.05, name="o")
    sides = 720
    u = 2 * np.pi * np.arange(sides + 1) / sides
    loop = (rho0 + r) / math.cos(math.pi / sides) * np.column_stack([np.cos(u), np.sin(u)])
    scenario = _scenario([obstacle])
    est = monte_carlo_risk(scenario, loop, _times(loop), n, seed=3)
    annulus = math.exp(-(rho0**2) / 2) - math.exp(-((rho0 + 2 * r) ** 2) / 2)
    ob = est.per_obstacle[0]
    assert _close(ob.p, annulus, n)
    assert ob.ci95[0] <= ob.alpha and est.within_bound
    assert ob.p > 0.045  # the bound is nearly tight here: a miscount would show

    through = np.array([[-8.0, 0.0], [8.0, 0.0]])
    est = monte_carlo_risk(scenario, through, _times(through), 20_000, seed=3)
    assert _close(est.p_collision, norm.cdf(r) - norm.cdf(-r), 20_000)
    assert not est.within_bound


@pytest.mark.parametrize("angle_deg", [0.0, 30.0])
def test_long_straight_path_matches_the_perpendicular_gaussian_tail(angle_deg):
    # Far from the ends, P(X within r of the line) = P(|Y - c| <= r) with Y the perpendicular
    # coordinate of X ~ N(0, s_y^2): Phi((c + r) / s_y) - Phi((c - r) / s_y).
    s_x, s_y, c, r, n = 2.0, 0.5, 1.5, 0.4, 100_000
    a = math.radians(angle_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    mean = np.array([3.0, -2.0])
    cov = rot @ np.diag([s_x**2, s_y**2]) @ rot.T
    obstacle = GaussianObstacle(mean, cov, radius=r, alpha=0.01, name="o")
    path = mean + np.array([[-100.0, c], [0.0, c], [100.0, c]]) @ rot.T
    est = monte_carlo_risk(_scenario([obstacle]), path, _times(path), n, seed=11)
    exact = norm.cdf((c + r) / s_y) - norm.cdf((c - r) / s_y)
    assert _close(est.per_obstacle[0].p, exact, n)


def _brute_force_crossing(
    obs: ConstantVelocityObstacle,
    path: np.ndarray,
    times_s: np.ndarray,
    n: int,
    seed: int,
    fine_dt_s: float,
) -> tuple[float, float]:
    """Dense-grid simulation written independently: fraction of samples within r at some fine
    grid time, and the same counted only at whole seconds (a coarse point check)."""
    rng = np.random.default_rng(seed)
    t = np.arange(times_s[0], times_s[-1] + fine_dt_s / 2, fine_dt_s)
    own = np.column_stack([np.interp(t, times_s, path[:, j]) for j in (0, 1)])
    coarse = np.isclose(np.mod(t + 1e-9, 1.0), 0.0, atol=1e-6)
    q = obs.accel_psd
    steps = np.diff(np.concatenate([[obs.t0_s], t]))
    hit_fine = hit_coarse = 0
    for lo in range(0, n, 2_000):
        m = min(2_000, n - lo)
        x = rng.multivariate_normal(obs.state, obs.state_cov, size=m)
        near_f = np.zeros(m, bool)
        near_c = np.zeros(m, bool)
        for k, dt in enumerate(steps):
            f = np.eye(4)
            f[0, 2] = f[1, 3] = dt
            x = x @ f.T
            if q > 0 and dt > 0:
                blk = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
                qq = np.kron(blk, np.eye(2))  # order [E, N, vE, vN]
                x += rng.standard_normal((m, 4)) @ np.linalg.cholesky(qq).T
            close = np.linalg.norm(x[:, :2] - own[k], axis=1) <= obs.radius
            near_f |= close
            if coarse[k]:
                near_c |= close
        hit_fine += near_f.sum()
        hit_coarse += near_c.sum()
    return hit_fine / n, hit_coarse / n


def test_fast_crossing_matches_a_dense_brute_force_simulation():
    # The intruder crosses the ownship's track at 15 m/s at t = 3.5 s; the Monte Carlo step is 1 s
    # (15 m), so only the within-step sweep of the relative motion can see these encounters.
    path = np.array([[-3.0, 0.0], [3.0, 0.0]])
    times = np.array([0.0, 6.0])
    cov = np.diag([0.5, 0.5, 0.01, 0.04])
    obs = ConstantVelocityObstacle(
        np.array([0.0, -52.5, 0.0, 15.0]), cov, 0.0, 0.0, radius=1.0, alpha=0.05, name="x"
    )
    n = 20_000
    est = monte_carlo_risk(_scenario([obs]), path, times, n, seed=5, dt_s=1.0)
    dense, coarse = _brute_force_crossing(obs, path, times, n, seed=99, fine_dt_s=0.004)
    p = est.per_obstacle[0].p
    sigma = math.sqrt(p * (1 - p) / n + dense * (1 - dense) / n)
    assert abs(p - dense) <= 4 * sigma
    assert dense > 0.3 and coarse < 0.1 * dense  # a point check at the 1 s step misses them


def test_noisy_crossing_matches_a_dense_brute_force_simulation():
    path = np.array([[-4.0, 0.0], [4.0, 0.0]])
    times = np.array([0.0, 8.0])
    cov = np.diag([0.3, 0.3, 0.02, 0.02])
    obs = ConstantVelocityObstacle(
        np.array([0.5, -6.0, 0.0, 1.5]), cov, -1.0, 0.2, radius=0.8, alpha=0.05, name="x"
    )
    n = 20_000
    est = monte_carlo_risk(_scenario([obs]), path, times, n, seed=6, dt_s=0.1)
    dense, _ = _brute_force_crossing(obs, path, times, n, seed=77, fine_dt_s=0.01)
    p = est.per_obstacle[0].p
    sigma = math.sqrt(p * (1 - p) / n + dense * (1 - dense) / n)
    # The 0.1 s chord of the obstacle's own noisy motion costs well under a percent here.
    assert abs(p - dense) <= 4 * sigma + 0.005
    assert 0.05 < p < 0.95  # a discriminating case, not a sure hit or a sure miss


def test_per_step_probability_follows_the_predicted_gaussian_and_whole_path_exceeds_it():
    # Ownship holds still at the origin; the intruder's mean passes through it while its
    # covariance grows (white-noise acceleration). At each time the simulated position must be
    # N(mean(t), cov(t)) of ConstantVelocityObstacle.predict: P(|X(t)| <= r) is a noncentral chi2.
    r, n = 1.0, 50_000
    cov = np.diag([0.2, 0.2, 0.05, 0.05])
    obs = ConstantVelocityObstacle(
        np.array([-5.0, 0.0, 1.0, 0.0]), cov, 0.0, 0.5, radius=r, alpha=0.05, name="x"
    )
    path = np.zeros((2, 2))
    times = np.array([0.0, 10.0])
    est = monte_carlo_risk(_scenario([obs]), path, times, n, seed=8, dt_s=0.1)
    grid = np.arange(0.0, 10.0 + 1e-9, 0.1)
    means, covs = obs.predict(grid)
    var = covs[:, 0, 0]
    assert np.allclose(covs[:, 0, 1], 0.0) and np.allclose(covs[:, 1, 1], var)
    per_step = ncx2.cdf(r**2 / var, 2, np.sum(means**2, axis=1) / var)
    ob = est.per_obstacle[0]
    assert _close(ob.p_step_max, per_step.max(), n)
    assert ob.p > ob.p_step_max + 0.05  # the whole-path risk exceeds the per-step one (documented)


def test_union_and_per_obstacle_figures_and_json():
    o1 = GaussianObstacle(np.array([0.0, 1.0]), np.eye(2) * 0.25, radius=0.5, alpha=0.05, name="a")
    o2 = GaussianObstacle(np.array([4.0, -1.0]), np.eye(2) * 0.25, radius=0.5, alpha=0.05, name="b")
    path = np.array([[-3.0, 0.0], [7.0, 0.0]])
    calls = []
    est = monte_carlo_risk(
        _scenario([o1, o2]),
        path,
        _times(path),
        60_000,
        seed=2,
        progress=lambda d, t: calls.append((d, t)),
    )
    doc = est.to_dict()
    assert calls[-1] == (60_000, 60_000) and len(calls) >= 2
    assert doc["bound"] == pytest.approx(0.1)
    assert [o["name"] for o in doc["per_obstacle"]] == ["a", "b"]
    single = norm.cdf((1.0 + 0.5) / 0.5) - norm.cdf((1.0 - 0.5) / 0.5)
    # Per point: the worst point of the path is the one under each mean (1 m off the line).
    at_point = ncx2.cdf(0.5**2 / 0.25, 2, 1.0**2 / 0.25)
    for ob in doc["per_obstacle"]:
        assert _close(ob["p"], single, 60_000)
        assert _close(ob["p_step_max"], at_point, 60_000) and ob["within_alpha"] is False
    assert _close(doc["p_point_max"], at_point, 60_000)  # the two never both near one point
    union = 1 - (1 - single) ** 2  # independent obstacles
    assert _close(doc["p_collision"], union, 60_000)
    assert doc["ci95"][0] <= doc["p_collision"] <= doc["ci95"][1]
    assert doc["within_bound"] is (doc["ci95"][0] <= 0.1)


def test_same_seed_reproduces_and_another_seed_differs():
    o = GaussianObstacle(np.zeros(2), np.eye(2), radius=1.0, alpha=0.05, name="o")
    mover = ConstantVelocityObstacle(
        np.array([0.0, -5.0, 0.0, 1.0]), np.eye(4) * 0.1, 0.0, 0.1, radius=0.5, alpha=0.05
    )
    path = np.array([[-5.0, 2.0], [5.0, 2.0]])
    run = [
        monte_carlo_risk(_scenario([o, mover]), path, _times(path), 30_000, seed=s).to_dict()
        for s in (4, 4, 5)
    ]
    for doc in run:
        doc.pop("elapsed_s")
    assert run[0] == run[1]
    assert run[0]["per_obstacle"] != run[2]["per_obstacle"]


@pytest.mark.parametrize(
    ("path", "times", "samples", "dt_s", "match"),
    [
        (np.zeros((3, 3)), np.arange(3.0), 10, 0.1, "path"),
        (np.zeros((3, 2)), np.arange(2.0), 10, 0.1, "times_s"),
        (np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([1.0, 1.0]), 10, 0.1, "times_s"),
        (np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([1.0, 0.0]), 10, 0.1, "times_s"),
        (np.zeros((2, 2)), np.arange(2.0), 0, 0.1, "samples"),
        (np.zeros((2, 2)), np.arange(2.0), 10, 0.0, "dt_s"),
    ],
)
def test_bad_inputs_are_named(path, times, samples, dt_s, match):
    o = GaussianObstacle(np.zeros(2), np.eye(2), radius=1.0, alpha=0.05, name="o")
    with pytest.raises(ValueError, match=match):
        monte_carlo_risk(_scenario([o]), path, times, samples, seed=0, dt_s=dt_s)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shortest_paths_on_random_scenarios_with_radii_respect_every_alpha(seed):
    # The reference optimum hugs the grown risk domains (the worst case for the bound); on random
    # static scenarios with r > 0 its empirical risk must stay at or below each alpha_i and the
    # union at or below sum(alpha_i) (Eq. 11), within the 95 % intervals.
    from planner.optimum import reference_optimum

    rng = np.random.default_rng(seed)
    obstacles = []
    for i in range(3):
        a = rng.uniform(0, np.pi)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        cov = rot @ np.diag(rng.uniform(0.05, 0.6, 2)) @ rot.T
        mean = np.array([rng.uniform(2, 8), rng.uniform(2, 8)])
        obstacles.append(
            GaussianObstacle(mean, cov, radius=rng.uniform(0.2, 0.8), alpha=0.1, name=f"o{i}")
        )
    scenario = build_scenario([[-1, 11], [-1, 11]], [0, 0], [10, 10], 0.3, obstacles, None)
    opt = reference_optimum(scenario, 256)
    n = 50_000
    est = monte_carlo_risk(scenario, opt.path, _times(opt.path), n, seed=seed)
    for ob in est.per_obstacle:
        assert ob.ci95[0] <= ob.alpha, ob
    assert est.within_bound
    assert est.p_collision > 0.0  # the path does pass close: the check is not vacuous
