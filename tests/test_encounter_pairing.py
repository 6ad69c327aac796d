"""Encounters of model intruders with the ownship's mission (sitl_tests/sim/encounters/pairing.py):
the placement's geometry, the realised closest approach against the target, the importance
weights against a brute-force draw of the nominal, and reproducibility by encounter id."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from sitl_tests.sim.encounters.model import FT_M, MODELS, load_model
from sitl_tests.sim.encounters.pairing import (
    PairingSpec,
    PiecewiseUniform,
    StraightMission,
    closest_approach,
    mean_relative_speed,
    sample_encounter,
)
from sitl_tests.sim.encounters.track import STEP_S, sample_intruder


@pytest.mark.parametrize("s0, s1, dh0, dh1", [(10, 50, 0, 3), (0, 40, 0, 0), (30, 30, 2, -2),
                                              (25, 5, 0, 0)])  # fmt: skip
def test_mean_relative_speed_is_the_average_over_the_relative_course(s0, s1, dh0, dh1):
    def vrel(psi):
        return math.sqrt(s0**2 + s1**2 - 2 * s0 * s1 * math.cos(psi) + (dh1 - dh0) ** 2)

    mean = quad(vrel, 0, 2 * math.pi)[0] / (2 * math.pi)
    assert mean_relative_speed(s0, s1, dh0, dh1) == pytest.approx(mean, rel=1e-9)


def test_closest_approach_of_two_straight_tracks_is_exact_between_samples():
    t = np.arange(0.0, 20.0, 1.0)
    own = np.column_stack([np.zeros_like(t), 10.0 * t, np.full_like(t, 30.0)])
    # East-bound at 40 m/s crossing the ownship's line 25 m ahead of it at t = 7.3 s, 12 m up.
    intr = np.column_stack([40.0 * (t - 7.3), np.full_like(t, 98.0), np.full_like(t, 42.0)])
    cpa = closest_approach(t, intr, own)
    # Relative position (40 (t - 7.3), 98 - 10 t): least at t* = (1600*7.3 + 980) / 1700.
    t_star = (1600 * 7.3 + 980) / 1700
    d = math.hypot(40 * (t_star - 7.3), 98 - 10 * t_star)
    assert cpa.t_s == pytest.approx(t_star) and cpa.hmd_m == pytest.approx(d)
    assert cpa.vmd_m == pytest.approx(12.0)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_the_placed_intruder_meets_the_target_and_the_realised_cpa_is_measured(name):
    mission, spec = StraightMission(), PairingSpec()
    n, matched = 120, 0
    for i in range(n):
        enc = sample_encounter(i, name)
        tgt, real, tr = enc.target, enc.realised, enc.intruder
        assert mission.cruise_s[0] <= tgt.t_s <= mission.cruise_s[1]
        assert 0 <= tgt.hmd_m <= 2000 * FT_M and abs(tgt.vmd_m) <= 250 * FT_M
        np.testing.assert_allclose(tr.t_s[[0, -1]], [tgt.t_s - spec.lead_s,
                                                     tgt.t_s + spec.trail_s])  # fmt: skip
        # At t_cpa: |HMD| across the relative velocity, VMD above, the drawn relative course.
        pos, vel = tr.at(tgt.t_s)
        own = mission(np.array([tgt.t_s]))[0]
        rel = pos - own
        assert math.hypot(*rel[:2]) == pytest.approx(tgt.hmd_m, abs=1e-6)
        assert rel[2] == pytest.approx(tgt.vmd_m, abs=1e-6)
        v_rel = vel[:2] - np.array([0.0, mission.speed_mps])
        assert abs(rel[:2] @ v_rel) <= 1e-6 * (1 + tgt.hmd_m * np.hypot(*v_rel))
        course = math.degrees(math.atan2(vel[0], vel[1]))
        assert (course - enc.course_rel_deg + 180) % 360 - 180 == pytest.approx(0, abs=1e-6)
        # The nominal's heights: 50-5000 ft AGL, the start within the sampled layer.
        up = tr.pos_enu_m[:, 2]
        layer = load_model(name).edges[2] * FT_M
        assert layer[0] <= up.min() and up.max() <= layer[-1]
        L = enc.initial_bins["L"]
        assert layer[L - 1] <= up[0] <= layer[L]
        # Realised: never farther than the target; mostly the target itself.
        assert real.hmd_m <= tgt.hmd_m + 1e-6
        if abs(real.t_s - tgt.t_s) < 0.2 and tgt.hmd_m - real.hmd_m < 0.5:
            matched += 1
            assert real.vmd_m == pytest.approx(tgt.vmd_m, abs=0.5)
        assert enc.weight > 0 and enc.weight == pytest.approx(np.prod(list(enc.weights.values())))
        assert enc.weights["hmd"] == pytest.approx(1.0)
        assert (enc.kind, enc.emitter_type) == (MODELS[name].kind, MODELS[name].emitter_type)
    assert matched >= 0.85 * n


def test_an_encounter_id_reproduces_its_flight():
    a, b = sample_encounter(3), sample_encounter(3)
    np.testing.assert_array_equal(a.intruder.pos_enu_m, b.intruder.pos_enu_m)
    assert (a.initial_bins, a.target, a.weight) == (b.initial_bins, b.target, b.weight)
    other = sample_encounter(4)
    assert other.target != a.target
    assert sample_encounter(3, "fwse").target != a.target
    # Pinned: the same on another machine (numpy's PCG64 stream and this sampler's draws).
    assert a.initial_bins == {"G": 1, "A": 4, "L": 1, "v": 5, "vdot": 3, "hdot": 4, "psidot": 4}
    assert a.target.t_s == pytest.approx(22.98123901719658, rel=1e-12)
    np.testing.assert_allclose(a.intruder.pos_enu_m[-1], [1932.921075, 748.909461, 90.772294],
                               atol=1e-5)  # fmt: skip


def test_the_weights_make_the_drawn_set_stand_for_the_nominal_one():
    """The nominal drawn by brute force: model intruders at the model's heights, kept when their
    VMD at t_cpa is in the proposal's range, counted by their mean relative speed. The ownship
    cruises at 150 m (492 ft), near the model's 500 ft layer boundary, so that the layer boost
    and the altitude weight both matter; the HMD proposal is skewed to small distances. Measured
    (this seed): the weighted means within 0.5 standard errors of the nominal's; without the
    layer weight 7.8, without the altitude weight 4.0, without the rate weight 4.7."""
    model = load_model("rotorcraft")
    mission = StraightMission(alt_m=150.0)
    hmd = PiecewiseUniform((0.0, 500 * FT_M, 2000 * FT_M), (3.0, 1.0))
    spec = PairingSpec(hmd=hmd, lead_s=20, trail_s=10, layer_mix=0.8)
    n = 1200
    rng = np.random.default_rng(11)
    nominal = []
    while len(nominal) < n:
        t = rng.uniform(*mission.cruise_s)
        own = mission(np.array([t]))[0]
        tr = sample_intruder(model, rng, 30)  # heights the model's, flights within 50-5000 ft
        k = round(20 / STEP_S)
        vmd = tr.track.pos_enu_m[k, 2] - own[2]
        if abs(vmd) <= 250 * FT_M:
            v = tr.track.vel_enu_mps[k]
            speed = float(np.hypot(v[0], v[1]))
            nominal.append((mean_relative_speed(10.0, speed, 0.0, float(v[2])),
                            tr.seq.initial_bins["L"] == 1, vmd, speed))  # fmt: skip
    drawn = []
    for i in range(n):
        enc = sample_encounter(i, ownship=mission, spec=spec)
        _, vel = enc.intruder.at(enc.target.t_s)
        drawn.append((enc.weight, enc.initial_bins["L"] == 1, enc.target.vmd_m,
                      float(np.hypot(vel[0], vel[1])), enc.target.hmd_m))  # fmt: skip

    def mean_and_se(w: np.ndarray, x: np.ndarray) -> tuple[float, float]:
        m = np.sum(w * x) / np.sum(w)
        return m, float(np.sqrt(np.sum((w * (x - m)) ** 2)) / np.sum(w))  # delta method

    nom, enc = np.array(nominal), np.array(drawn)
    for col, what in ((1, "share of layer 1"), (2, "VMD (m)"), (3, "speed at CPA (m/s)")):
        m_nom, se_nom = mean_and_se(nom[:, 0], nom[:, col])
        m_enc, se_enc = mean_and_se(enc[:, 0], enc[:, col])
        assert abs(m_enc - m_nom) < 3.5 * math.hypot(se_nom, se_enc), (what, m_enc, m_nom)
    # Unweighted, the drawn set differs from the nominal in the layer share and the speed.
    for col in (1, 3):
        m_nom, se_nom = mean_and_se(nom[:, 0], nom[:, col])
        m_raw, se_raw = mean_and_se(np.ones(n), enc[:, col])
        assert abs(m_raw - m_nom) > 4 * math.hypot(se_nom, se_raw), col
    # |HMD|: nominal uniform on [0, 2000 ft] (mean 1000 ft), drawn mostly below 500 ft.
    m_hmd, se_hmd = mean_and_se(enc[:, 0], enc[:, 4])
    assert abs(m_hmd - 1000 * FT_M) < 4 * se_hmd and np.mean(enc[:, 4]) < 700 * FT_M


def test_a_bad_spec_or_ownship_is_refused_with_what_is_wrong():
    with pytest.raises(ValueError, match="must increase"):
        PiecewiseUniform((0.0, 100.0, 50.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="positive mass"):
        PiecewiseUniform((0.0, 100.0), (0.0,))
    with pytest.raises(ValueError, match="take-off"):
        PairingSpec(t_cpa_s=(-5.0, 10.0))
    with pytest.raises(ValueError, match="layer_mix"):
        PairingSpec(layer_mix=1.0)
    with pytest.raises(ValueError, match="t_cpa_s"):
        sample_encounter(0, ownship=lambda t: np.zeros((len(np.atleast_1d(t)), 3)))
    with pytest.raises(ValueError, match="encounter id"):
        sample_encounter(-1)
    hover = sample_encounter(0, ownship=lambda t: np.tile([0.0, 0.0, 30.0], (len(t), 1)),
                             spec=PairingSpec(t_cpa_s=(20.0, 40.0)))  # fmt: skip
    assert 20.0 <= hover.target.t_s <= 40.0 and hover.realised.hmd_m <= hover.target.hmd_m + 1e-6
