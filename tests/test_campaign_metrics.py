"""The campaign's metrics (companion/apps/campaign/metrics.py) and its records' store
(engine.py): separations against hand-computed passes, the weighted ratios and their intervals,
and a campaign folder resumed."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from companion.apps.campaign import engine
from companion.apps.campaign import metrics as mx
from companion.config import CompanionConfig


def _pass(hmd_m: float, vmd_m: float, speed_mps: float = 50.0, dt_s: float = 0.1):
    """An intruder flying east at ``speed_mps`` past a hovering ownship at the origin, closest
    at t = 10 s, ``hmd_m`` north and ``vmd_m`` above; samples every ``dt_s`` (not at the CPA)."""
    t = np.arange(0.0, 20.0, dt_s) + dt_s / 3
    own = np.zeros((len(t), 3))
    intr = np.column_stack([speed_mps * (t - 10.0), np.full(len(t), hmd_m),
                            np.full(len(t), vmd_m)])  # fmt: skip
    return t, own, intr, np.ones(len(t), bool)


@pytest.mark.parametrize(
    "hmd, vmd, nmac, lowc",
    [
        (150.0, 29.0, True, True),  # just inside both NMAC limits
        (154.0, 29.0, False, True),  # 500 ft is 152.4 m
        (150.0, 31.0, False, True),  # 100 ft is 30.48 m
        (600.0, 75.0, False, True),
        (612.0, 10.0, False, False),  # 2000 ft is 609.6 m
        (10.0, 77.0, False, False),  # 250 ft is 76.2 m
    ],
)
def test_nmac_and_lowc_need_both_limits_at_once_exactly_between_samples(hmd, vmd, nmac, lowc):
    t, own, intr, armed = _pass(hmd, vmd)
    sep = mx.separation(t, own, intr, armed, radius_m=50.0)
    assert sep.hmd_m == pytest.approx(hmd, abs=1e-6)  # at the CPA, between two samples
    assert sep.vmd_m == pytest.approx(vmd) and sep.t_s == pytest.approx(10.0)
    assert (sep.nmac, sep.lowc) == (nmac, lowc)
    assert sep.loss_radius == (hmd < 50.0)


def test_a_climb_through_the_nmac_band_outside_the_radius_at_that_instant_is_no_nmac():
    """Horizontally inside 500 ft only while more than 100 ft apart vertically, and vertically
    close only when far horizontally: neither instant is an NMAC."""
    t = np.linspace(0.0, 20.0, 201)
    own = np.zeros((201, 3))
    # within 152.4 m horizontally for 6.95 < t < 13.05, within 30.48 m vertically after 14.48
    intr = np.column_stack([50.0 * (t - 10.0), np.full(201, 20.0), 20.0 * (t - 16.0)])
    sep = mx.separation(t, own, intr, np.ones(201, bool), 50.0)
    assert not sep.nmac and sep.loss_radius and sep.lowc
    # the same, vertically level during the pass: an NMAC
    intr[:, 2] = 0.0
    assert mx.separation(t, own, intr, np.ones(201, bool), 50.0).nmac


def test_segments_without_the_ownship_armed_or_the_intruder_present_do_not_count():
    t, own, intr, armed = _pass(20.0, 0.0)
    armed[(t > 6.0) & (t < 14.0)] = False  # on the ground during the pass
    sep = mx.separation(t, own, intr, armed, 50.0)
    assert not sep.nmac and sep.hmd_m > 200.0
    intr[:, :] = np.nan
    assert mx.separation(t, own, intr, np.ones(len(t), bool), 50.0) is None


def test_the_weighted_ratio_and_its_paired_bootstrap_interval():
    rng = np.random.default_rng(1)
    n = 400
    w = rng.uniform(0.5, 2.0, n)
    un = rng.random(n) < 0.3
    eq = un & (rng.random(n) < 0.25)  # the equipped flight loses a quarter of them
    r = mx.weighted_ratio(w, eq, un, n_boot=1000)
    assert r.value == pytest.approx(np.dot(w, eq) / np.dot(w, un))
    assert r.low < r.value < r.high and 0.1 < r.low and r.high < 0.45
    assert (r.n_equipped, r.n_unequipped, r.n) == (eq.sum(), un.sum(), n)
    # weights count: doubling the weights of the encounters lost equipped raises the ratio
    heavier = np.where(eq, 2 * w, w)
    assert mx.weighted_ratio(heavier, eq, un, n_boot=0).value > r.value
    # no unequipped event: no ratio
    none = mx.weighted_ratio(w, eq & False, un & False, n_boot=10)
    assert not np.isfinite(none.value)
    # no equipped event: a ratio of 0, its interval the counts' exact one, not a point
    zero = mx.weighted_ratio(w[:50], np.zeros(50, bool), np.arange(50) < 7, n_boot=200)
    assert zero.value == 0.0 and zero.low == 0.0
    assert zero.high == pytest.approx((1 - 0.025 ** (1 / 7)) / 0.025 ** (1 / 7))  # 0.70


def test_strata_are_resampled_each_on_its_own():
    w = np.ones(20)
    un = np.array([True] * 10 + [False] * 10)
    eq = np.array([True] * 5 + [False] * 15)
    strata = ["a"] * 10 + ["b"] * 10
    r = mx.weighted_ratio(w, eq, un, strata, n_boot=500)
    assert r.value == pytest.approx(0.5) and np.isfinite(r.high)


def test_a_campaign_folder_is_resumed_and_refuses_other_settings(tmp_path):
    cfg = CompanionConfig()
    settings = engine.settings_of(("rotorcraft", "fwse"), cfg, 400.0)
    engine.check_settings(tmp_path, settings)
    with (tmp_path / engine.RESULTS).open("w") as f:
        for i in (0, 2, 3):
            f.write(json.dumps({"i": i, "weight": 1.0}) + "\n")
        f.write('{"i": 1, "wei')  # cut short by a stop
    assert engine.todo(tmp_path, 6) == [1, 4, 5]
    assert [r["i"] for r in engine.read_results(tmp_path)] == [0, 2, 3]
    engine.check_settings(tmp_path, settings)  # the same settings: fine
    with pytest.raises(ValueError, match="max_s"):
        engine.check_settings(tmp_path, engine.settings_of(("rotorcraft", "fwse"), cfg, 300.0))
    other = replace(cfg, planning=replace(cfg.planning, protected_radius_m=30.0))
    with pytest.raises(ValueError, match="config_sha256"):
        engine.check_settings(tmp_path, engine.settings_of(("rotorcraft", "fwse"), other, 400.0))
