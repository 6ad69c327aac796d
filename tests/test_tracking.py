"""Kalman tracking: exact discretisation, prediction without side effects, and consistency (NEES
and ellipse coverage) on simulated straight, turning and accelerating intruders.

Consistency set-up (all scenarios): ADS-B-like reports at irregular intervals (0.5-1.5 s), 60 s
per run, horizontal position noise 5 m, altitude 5 m, velocity 0.5 m/s (10 % of reports lack
velocity; the first always has it). NEES is of the horizontal position (2 dof), of the estimate
at each report and of its 10 s prediction. The band for the run-and-time average over M runs is
the chi-square 95 % band chi2(2M)/M: per time step the M-run average has exactly that law, and
averaging over time steps of one run (positively correlated) can only narrow the spread, so the
band is conservative. Coverage: the fraction of samples whose truth falls outside the predicted
1-alpha ellipse; tolerance 3 binomial sigma with n = M (one independent sample per run, again
conservative for the correlated samples within a run).

Process noise (m^2/s^3) is chosen per scenario as a tracker would be configured for that kind
of traffic, by one stated rule. A piecewise-constant random acceleration with per-axis mean square
s2, redrawn every T s (random phase), displaces a position predicted h <= T ahead by a variance
s2 (h^4/4 - h^5/(15 T)); the white-noise model gives q h^3/3, so the white-noise equivalent at
horizon h is q(h) = 3 s2 (h/4 - h^2/(15 T)) when the velocity at the start is known. The filter
uses q(1 s), the report interval. For the 10 s prediction that rule is too small, because the
filter's velocity lag is correlated with the acceleration that goes on (10 s NEES 2.5 with it), so
the prediction q was calibrated by Monte Carlo on a separate seed (1000, 150 runs) to a 10 s NEES
of 2.0; the tests below check it on independent seeds:

* straight: the truth is itself white-noise acceleration, q_true = 0.1 -> filter and prediction
  0.1 (no calibration);
* turning: 20 m/s, turn rate redrawn uniformly in [-3, 3] deg/s every 10 s: s2 = v^2 w_max^2 / 6
  = 0.183 m^2/s^4 -> filter q(1 s) = 0.133; prediction calibrated 1.35 (q(10 s) = 1.005);
* accelerating: along-track acceleration redrawn uniformly in [-1.5, 1.5] m/s^2 every 10 s,
  heading random per run: s2 = 0.75 / 2 per axis -> filter 0.274; prediction calibrated 2.5
  (q(10 s) = 2.06).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise
from scipy.stats import chi2

from companion.config import Manoeuvre
from companion.traffic.measurement import Measurement
from companion.traffic.tracking import (
    HORIZONTAL,
    Track,
    cv_process_noise,
    cv_transition,
    manoeuvre_sigma_at,
    predict_horizontal_batch,
)

POS_SD, ALT_SD, VEL_SD = 5.0, 5.0, 0.5
RUN_S, STEP_S, HORIZON_S = 60.0, 0.1, 10.0
N_RUNS = 300
Q_VERT = 0.01


def make_measurement(t_s, pos, vel, rng, with_velocity=True) -> Measurement:
    z = pos + rng.normal(0.0, [POS_SD, POS_SD, ALT_SD])
    v = vel + rng.normal(0.0, VEL_SD, 3) if with_velocity else None
    return Measurement(
        track_id="icao:ABCDEF",
        source="adsb",
        t_s=t_s,
        pos_enu_m=z,
        pos_cov_m2=np.diag([POS_SD**2, POS_SD**2, ALT_SD**2]),
        vel_enu_mps=v,
        vel_cov_m2ps2=None if v is None else np.eye(3) * VEL_SD**2,
    )


def truth_path(kind: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (K, 3) on a 0.1 s grid over RUN_S + HORIZON_S."""
    n = int(round((RUN_S + HORIZON_S + 2.0) / STEP_S)) + 1
    pos = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    heading = rng.uniform(0, 2 * np.pi)
    speed = 20.0 if kind != "accelerating" else 25.0
    vel[0] = [speed * math.sin(heading), speed * math.cos(heading), rng.normal(0, 1.0)]
    pos[0] = [rng.uniform(-2000, 2000), rng.uniform(-2000, 2000), 100.0]
    if kind == "straight":
        f = cv_transition(STEP_S)
        chol = np.linalg.cholesky(cv_process_noise(STEP_S, 0.1, Q_VERT))
        for k in range(1, n):
            x = f @ np.concatenate([pos[k - 1], vel[k - 1]]) + chol @ rng.normal(size=6)
            pos[k], vel[k] = x[:3], x[3:]
        return pos, vel
    phase = rng.uniform(0.0, 10.0)
    chol_v = math.sqrt(Q_VERT)
    rate = accel = 0.0
    for k in range(1, n):
        t = k * STEP_S
        if k == 1 or int((t + phase) // 10.0) != int((t - STEP_S + phase) // 10.0):
            rate = math.radians(rng.uniform(-3.0, 3.0))
            accel = rng.uniform(-1.5, 1.5)
        v = vel[k - 1].copy()
        if kind == "turning":
            c, s = math.cos(rate * STEP_S), math.sin(rate * STEP_S)
            v[:2] = [c * v[0] + s * v[1], -s * v[0] + c * v[1]]  # clockwise for rate > 0
        else:
            v[:2] += accel * STEP_S * np.array([math.sin(heading), math.cos(heading)])
        v[2] += chol_v * math.sqrt(STEP_S) * rng.normal()
        pos[k] = pos[k - 1] + 0.5 * (vel[k - 1] + v) * STEP_S
        vel[k] = v
    return pos, vel


def horizon_matched_q(s2: float, h_s: float, t_corr_s: float = 10.0) -> float:
    """White-noise PSD matching a correlated random acceleration at horizon h (docstring)."""
    return 3.0 * s2 * (h_s / 4.0 - h_s**2 / (15.0 * t_corr_s))


def run_consistency(kind: str, q: float, q_pred: float, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    nees_est, nees_pred = [], []
    for _ in range(N_RUNS):
        pos, vel = truth_path(kind, rng)
        k = 0
        track = None
        while k * STEP_S <= RUN_S:
            t = k * STEP_S
            meas = make_measurement(t, pos[k], vel[k], rng, track is None or rng.random() > 0.1)
            if track is None:
                track = Track(meas, q, Q_VERT, predict_accel_psd_m2ps3=q_pred)
            else:
                assert track.update(meas) is None
            e = pos[k, :2] - track.state[:2]
            nees_est.append(e @ np.linalg.solve(track.state_cov[:2, :2], e))
            j = k + int(round(HORIZON_S / STEP_S))
            pred = track.predict(pos_t := j * STEP_S)
            assert pred.t_s == pytest.approx(pos_t)
            e = pos[j, :2] - pred.pos_enu_m[:2]
            nees_pred.append(e @ np.linalg.solve(pred.pos_cov_m2[:2, :2], e))
            k += int(rng.integers(5, 16))  # next report 0.5 .. 1.5 s later
    return {"estimate": np.array(nees_est), "prediction_10s": np.array(nees_pred)}


SEEDS = {"straight": 11, "turning": 12, "accelerating": 13}
S2_TURN = 20.0**2 * math.radians(3.0) ** 2 / 6.0
S2_ACCEL = 1.5**2 / 3.0 / 2.0
CASES = [
    ("straight", 0.1, 0.1),
    ("turning", horizon_matched_q(S2_TURN, 1.0), 1.35),
    ("accelerating", horizon_matched_q(S2_ACCEL, 1.0), 2.5),
]


@pytest.mark.parametrize("kind, q, q_pred", CASES)
def test_nees_and_ellipse_coverage_are_consistent(kind, q, q_pred):
    results = run_consistency(kind, q, q_pred, seed=SEEDS[kind])
    lo, hi = chi2.ppf([0.025, 0.975], 2 * N_RUNS) / N_RUNS
    report = [f"{kind}: filter q {q:.3f}, prediction q {q_pred:.3f} m^2/s^3, {N_RUNS} runs"]
    for name, nees in results.items():
        mean = float(nees.mean())
        report.append(f"{kind} {name}: mean NEES {mean:.3f} (band {lo:.3f}..{hi:.3f})")
        for alpha in (0.05, 0.2):
            outside = float(np.mean(nees > chi2.ppf(1.0 - alpha, 2)))
            tol = 3.0 * math.sqrt(alpha * (1.0 - alpha) / N_RUNS)
            report.append(f"  alpha {alpha}: outside {outside:.4f} (tolerance +-{tol:.4f})")
            assert abs(outside - alpha) <= tol, "\n".join(report)
        assert lo <= mean <= hi, "\n".join(report)
    print("\n".join(report))


def test_process_noise_is_exact_continuous_white_noise_form():
    for dt in (0.01, 0.7, 3.0, 25.0):
        ours = cv_process_noise(dt, 0.8, 0.8)
        ref = Q_continuous_white_noise(dim=2, dt=dt, spectral_density=0.8, block_size=3)
        # filterpy orders by dimension ([E, vE, N, vN, U, vU]); reorder to ours.
        order = [0, 2, 4, 1, 3, 5]
        np.testing.assert_allclose(ours, ref[np.ix_(order, order)], rtol=1e-12)
    q = cv_process_noise(2.0, 1.0, 0.1)
    assert q[2, 2] == pytest.approx(0.1 * 8 / 3) and q[0, 0] == pytest.approx(8 / 3)


def first_measurement(t_s=10.0) -> Measurement:
    return make_measurement(
        t_s, np.array([100.0, 200.0, 50.0]), np.array([10.0, 0, 0]), np.random.default_rng(0)
    )


def test_predict_leaves_state_unchanged_and_grows_uncertainty():
    track = Track(first_measurement(), 0.5, 0.1)
    x, p = track.state.copy(), track.state_cov.copy()
    p1 = track.predict(15.0)
    p2 = track.predict(40.0)
    np.testing.assert_array_equal(track.state, x)
    np.testing.assert_array_equal(track.state_cov, p)
    assert track.t_s == 10.0
    assert np.all(np.linalg.eigvalsh(p2.pos_cov_m2 - p1.pos_cov_m2) > 0)
    np.testing.assert_allclose(p1.pos_enu_m, x[:3] + 5.0 * x[3:])
    before = track.predict(5.0)  # no back-prediction
    np.testing.assert_array_equal(before.pos_enu_m, x[:3])


def test_the_manoeuvre_allowance_rises_with_the_speed_bound_to_its_full_value():
    np.testing.assert_allclose(
        manoeuvre_sigma_at(15.0, 4.0, 15.0, [0.0, 7.5, 15.0, 60.0]), [4.0, 9.5, 15.0, 15.0]
    )
    np.testing.assert_allclose(manoeuvre_sigma_at(15.0, None, 0.0, [0.0, 60.0]), [15.0, 15.0])

    def heli(speed_mps, with_velocity=True):
        first = Measurement(
            "heli", "adsb", 0.0, np.array([0.0, 0.0, 100.0]), np.eye(3) * 25.0,
            np.array([speed_mps, 0.0, 0.0]) if with_velocity else None,
            np.eye(3) * 0.25 if with_velocity else None,
        )  # fmt: skip
        return Track(first, 2.0, 0.1, manoeuvre=Manoeuvre(15.0, 20.0, 4.0, 15.0))

    # Hovering, measured to 0.5 m/s: the speed bound is 1 m/s, so 4 + 11 / 15.
    assert heli(0.0).manoeuvre_sigma() == pytest.approx(4.0 + 11.0 / 15.0)
    assert heli(40.0).manoeuvre_sigma() == 15.0
    # No velocity measured yet (40 m/s sigma): not known to be slow, the full allowance.
    assert heli(0.0, with_velocity=False).manoeuvre_sigma() == 15.0
    hover, fast = heli(0.0), heli(40.0)
    assert hover.to_obstacle(0.0).manoeuvre_sigma_mps == hover.manoeuvre_sigma()
    # The gate asks the same model: a hovering helicopter's 15 s prediction is tighter.
    assert hover.horizontal_prediction(15.0)[1][0, 0] < fast.horizontal_prediction(15.0)[1][0, 0]


def test_out_of_order_and_duplicate_time_reports_are_not_applied():
    track = Track(first_measurement(10.0), 0.5, 0.1)
    track.update(first_measurement(11.0))
    x = track.state.copy()
    assert track.update(first_measurement(10.5)) == "out_of_order"
    assert track.update(first_measurement(11.0)) == "out_of_order"
    np.testing.assert_array_equal(track.state, x)
    assert track.n_updates == 2


def test_report_without_altitude_leaves_vertical_unknown():
    m = first_measurement()
    pos = m.pos_enu_m.copy()
    pos[2] = np.nan
    no_alt = Measurement("icao:000001", "adsb", 1.0, pos, m.pos_cov_m2)
    track = Track(no_alt, 0.5, 0.1, unknown_alt_sigma_m=1e4)
    assert not track.has_altitude and track.state_cov[2, 2] == pytest.approx(1e8)
    assert track.state_cov[3, 3] == pytest.approx(40.0**2)  # no velocity: wide prior
    track.update(Measurement("icao:000001", "adsb", 2.0, pos, m.pos_cov_m2))
    assert np.all(np.isfinite(track.state)) and not track.has_altitude


def test_obstacle_and_batch_prediction_match_the_track():
    rng = np.random.default_rng(5)
    tracks = []
    for i in range(4):
        t = Track(first_measurement(10.0 + i), 0.3 * (i + 1), 0.1)
        for k in range(1, 5):
            t.update(
                make_measurement(
                    10.0 + i + k, np.array([100.0 + 10 * k, 200, 50]), np.array([10.0, 0, 0]), rng
                )
            )
        tracks.append(t)
    plan_t0 = 20.0
    times_plan = np.array([0.0, 3.0, 12.5, 60.0])
    states = np.array([t.state[HORIZONTAL] for t in tracks])
    covs = np.array([t.state_cov[np.ix_(HORIZONTAL, HORIZONTAL)] for t in tracks])
    t0 = np.array([t.t_s for t in tracks])
    q = np.array([t.accel_psd_m2ps3 for t in tracks])
    means_b, covs_b = predict_horizontal_batch(states, covs, t0, q, times_plan + plan_t0)
    for i, tr in enumerate(tracks):
        obstacle = tr.to_obstacle(plan_t0, radius_m=15.0, alpha=0.01)
        assert obstacle.name == "icao:ABCDEF" and obstacle.t0_s == pytest.approx(tr.t_s - plan_t0)
        means_o, covs_o = obstacle.predict(times_plan)
        for j, tp in enumerate(times_plan):
            pred = tr.predict(plan_t0 + tp)
            np.testing.assert_allclose(means_o[j], pred.pos_enu_m[:2], rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(covs_o[j], pred.pos_cov_m2[:2, :2], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(means_b[i], means_o, rtol=1e-12)
        np.testing.assert_allclose(covs_b[i], covs_o, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    "has_alt, has_vel, has_vz",
    [
        (True, True, True),
        (True, True, False),
        (False, True, True),
        (True, False, False),
        (False, False, False),
    ],  # fmt: skip
)
def test_update_is_the_textbook_update_on_the_carried_components(has_alt, has_vel, has_vz):
    """One predict + update against the plain equations, with H picking exactly the components
    the report carries (the compiled measurement model and Joseph-form update must agree)."""
    rng = np.random.default_rng(3)
    track = Track(first_measurement(10.0), 0.5, 0.1)
    x0, p0 = track.state.copy(), track.state_cov.copy()
    pos = np.array([112.0, 203.0, 48.0 if has_alt else np.nan])
    vel = np.array([9.5, 0.4, -0.3 if has_vz else np.nan]) if has_vel else None
    pos_cov = np.diag(rng.uniform(4.0, 30.0, 3))
    vel_cov = np.diag(rng.uniform(0.1, 1.0, 3))
    meas = Measurement("icao:ABCDEF", "adsb", 11.3, pos, pos_cov, vel, vel_cov if has_vel else None)
    track.update(meas)

    carried = [0, 1] + ([2] if has_alt else []) + ([3, 4] if has_vel else [])
    carried += [5] if has_vel and has_vz else []
    full_z = np.concatenate([pos, vel if has_vel else np.zeros(3)])
    full_r = np.zeros((6, 6))
    full_r[:3, :3] = pos_cov
    full_r[3:, 3:] = vel_cov
    h = np.eye(6)[carried]
    z, r = full_z[carried], full_r[np.ix_(carried, carried)]
    f = cv_transition(1.3)
    x = f @ x0
    p = f @ p0 @ f.T + cv_process_noise(1.3, 0.5, 0.1)
    k = p @ h.T @ np.linalg.inv(h @ p @ h.T + r)
    x = x + k @ (z - h @ x)
    p = (np.eye(6) - k @ h) @ p
    np.testing.assert_allclose(track.state, x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(track.state_cov, p, rtol=1e-7, atol=1e-7)
    np.testing.assert_array_equal(track.state_cov, track.state_cov.T)


def test_a_surprising_report_inflates_the_prior_and_the_estimate_follows_it():
    """A glider circling at 35 m/s and 15 deg/s (a thermal's turn), reported every 10 s (a
    ground network's rate) with position and velocity, tracked with the calibrated glider q
    (2 m^2/s^3, sized for 1 s reports): every estimate after a report is within the
    chi-square(2) 99.9 % point (13.8) of the truth by its own covariance. Without the
    inflation the straight-line prior and the report averaged: a largest NEES of 24 here, 24-35
    over seeds 0-4; on the real sisteron recording at its 5-10 s rate, 40-130 m from the report
    at a claimed sigma of 12-20 m. Reports as expected (1 Hz, straight) leave the prior alone."""
    rng = np.random.default_rng(5)
    w, v = math.radians(15.0), 35.0

    def truth(t):
        r = v / w
        pos = np.array([r * math.sin(w * t), r * (1.0 - math.cos(w * t)), 300.0])
        vel = np.array([v * math.cos(w * t), v * math.sin(w * t), 0.0])
        return pos, vel

    track = Track(make_measurement(0.0, *truth(0.0), rng), 2.0, 0.1)
    nees = []
    for t in np.arange(10.0, 201.0, 10.0):
        pos, vel = truth(t)
        track.update(make_measurement(float(t), pos, vel, rng))
        err = track.state[:2] - pos[:2]
        nees.append(float(err @ np.linalg.solve(track.state_cov[:2, :2], err)))
    assert max(nees) < chi2.ppf(0.999, 2), np.round(nees, 1)
    assert track.inflations >= 15, track.inflations

    steady = Track(first_measurement(0.0), 2.0, 0.1)
    for k in range(1, 60):  # straight at 10 m/s, reported every second: never a surprise
        steady.update(make_measurement(float(k), np.array([100.0 + 10.0 * k, 200.0, 50.0]),
                                       np.array([10.0, 0.0, 0.0]), rng))  # fmt: skip
    assert steady.inflations == 0
