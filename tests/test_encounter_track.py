"""Intruder trajectories from the encounter models (sitl_tests/sim/encounters/track.py): the
dynamics against hand-computed flights, the sampled flights within the model's bins and the
MATLAB's limits, and the recording the sim's replay intruder plays."""

from __future__ import annotations

import json
import math

import numpy as np
import pymap3d
import pytest

from sitl_tests.sim.encounters.model import (
    FPM_MPS,
    FT_M,
    KT_MPS,
    MODELS,
    Sequence,
    load_model,
)
from sitl_tests.sim.encounters.track import (
    G_MPS2,
    _limits,
    fly,
    recording_doc,
    sample_intruder,
    write_recording,
)
from sitl_tests.sim.recording import load_recording
from sitl_tests.sim.traffic import load_traffic


def _sequence(v_kt: float, alt_ft: float, controls: list[tuple[float, float, float]]) -> Sequence:
    """A hand-made sample: per second (vdot kt/s, hdot ft/min, psidot deg/s)."""
    values = np.array(controls, dtype=float)
    first = dict(zip(("vdot", "hdot", "psidot"), values[0], strict=True))
    init = {"G": 1.0, "A": 4.0, "L": alt_ft, "v": v_kt, **first}
    return Sequence({k: 1 for k in init}, init, np.ones((len(values), 3), int), values, 0)


def test_a_steady_turn_closes_its_circle_at_the_commanded_rate_and_radius():
    tr = fly(_sequence(100.0, 1000.0, [(0.0, 0.0, 3.0)] * 120))
    speed = 100 * KT_MPS
    assert tr.t_s[-1] == 120.0 and len(tr) == 1201
    np.testing.assert_allclose(np.linalg.norm(tr.vel_enu_mps, axis=1), speed, rtol=1e-9)
    course = np.unwrap(np.arctan2(tr.vel_enu_mps[:, 0], tr.vel_enu_mps[:, 1]))
    np.testing.assert_allclose(np.degrees(course[-1] - course[0]), 360.0, atol=1e-6)
    radius = speed / math.radians(3.0)
    centre = np.array([radius, 0.0])  # a right turn from north: the centre is east
    np.testing.assert_allclose(np.linalg.norm(tr.pos_enu_m[:, :2] - centre, axis=1), radius,
                               rtol=1e-4)  # fmt: skip
    np.testing.assert_allclose(tr.pos_enu_m[:, 2], 1000 * FT_M)


def test_vertical_rate_and_turn_rate_follow_their_commands_within_the_rate_limits():
    controls = [(0.0, 0.0, 0.0)] * 10 + [(0.0, 1000.0, 6.0)] * 50
    tr = fly(_sequence(60.0, 500.0, controls))
    speed = 60 * KT_MPS
    vrate = tr.vel_enu_mps[:, 2]
    ramp = 1000 * FPM_MPS / (speed * math.radians(3.0))  # s, at the pitch-rate limit
    assert ramp > 1.0
    k = np.searchsorted(tr.t_s, 10.0 + ramp)
    np.testing.assert_allclose(vrate[k + 1 :], 1000 * FPM_MPS)
    assert np.all(np.diff(vrate) <= speed * math.radians(3.0) * 0.1 + 1e-9)
    climbed = tr.pos_enu_m[-1, 2] - tr.pos_enu_m[0, 2]
    expected = 1000 * FPM_MPS * (50.0 - ramp / 2)
    assert abs(climbed - expected) < 1e-6 * expected + 0.01
    course = np.unwrap(np.arctan2(tr.vel_enu_mps[:, 0], tr.vel_enu_mps[:, 1]))
    turn = np.diff(course) / 0.1
    accel_limit = G_MPS2 * 0.524 / speed  # rad/s^2, at the roll-rate limit
    assert np.all(np.abs(np.diff(turn)) <= accel_limit * 0.1 * 1.01 + 1e-9)
    np.testing.assert_allclose(np.degrees(turn[-100:]), 6.0, rtol=1e-6)


def test_speed_integrates_the_acceleration():
    tr = fly(_sequence(80.0, 500.0, [(1.0, 0.0, 0.0)] * 10 + [(-0.5, 0.0, 0.0)] * 10))
    speed = np.linalg.norm(tr.vel_enu_mps, axis=1) / KT_MPS
    assert speed[100] == pytest.approx(90.0) and speed[-1] == pytest.approx(85.0)
    assert tr.pos_enu_m[-1, 1] == pytest.approx(KT_MPS * (10 * 85 + 10 * 87.5), rel=1e-9)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_sampled_flights_keep_within_the_models_bins_and_the_matlabs_limits(name):
    model = load_model(name)
    rng = np.random.default_rng(5)
    draws = 0
    for _ in range(150):
        intruder = sample_intruder(model, rng, 90)
        draws += intruder.draws
        seq, tr = intruder.seq, intruder.track
        b = seq.initial_bins
        speed = np.linalg.norm(tr.vel_enu_mps, axis=1)
        v_min, v_max = _limits(model, b["G"], b["A"], b["L"])
        assert v_min <= speed.min() and speed.max() <= v_max <= 300 * KT_MPS
        assert np.abs(tr.vel_enu_mps[:, 2]).max() <= 2000 * FPM_MPS + 1e-9
        course = np.unwrap(np.arctan2(tr.vel_enu_mps[:, 0], tr.vel_enu_mps[:, 1]))
        assert np.degrees(np.abs(np.diff(course))).max() / 0.1 <= 8.0 + 1e-6
        assert np.abs(np.diff(speed)).max() / 0.1 <= 2.0 * KT_MPS + 1e-9
        up = tr.pos_enu_m[:, 2]
        assert 50 * FT_M <= up.min() and up.max() <= 5000 * FT_M
        assert model.edges[2][b["L"] - 1] * FT_M <= up[0] <= model.edges[2][b["L"]] * FT_M
        assert np.all(np.abs(seq.values[:, 0]) <= 2.0) and np.all(np.abs(seq.values[:, 2]) <= 8)
    assert 150 < draws < 150 * 2  # some samples fail the checks, most pass


def test_the_recording_replays_in_the_sim_where_the_track_flew(tmp_path):
    rng = np.random.default_rng(6)
    tr = sample_intruder(load_model("rotorcraft"), rng, 60).track
    home = (-35.363261, 149.165230, 584.0)
    doc, entry = recording_doc(tr, home, "E00007", "rotorcraft", 7, "ENC7", from_s=5.0)
    path = write_recording(tmp_path / "enc7.json.gz", doc)
    rec = load_recording(path)
    assert (rec.kind, rec.emitter_type, rec.icao, rec.callsign) == ("rotorcraft", 7, 0xE00007,
                                                                    "ENC7")  # fmt: skip
    assert rec.t_s[0] == 0.0 and np.allclose(np.diff(rec.t_s), 1.0)
    assert entry["start_s"] == 5.0
    t = rec.t_s + 5.0
    want = np.column_stack([np.interp(t, tr.t_s, tr.pos_enu_m[:, i]) for i in range(3)])
    e, n, u = pymap3d.geodetic2enu(rec.lat_deg, rec.lon_deg, rec.alt_m, *home)
    np.testing.assert_allclose(np.column_stack([e, n, u]), want, atol=0.02)  # 1e-7 deg rounding
    # The sim places it in the first report's frame: within its distortion over the replay.
    np.testing.assert_allclose(entry["start_enu_m"] + rec.enu_m(), want, atol=0.5)
    want_v = np.column_stack([np.interp(t, tr.t_s, tr.vel_enu_mps[:, i]) for i in range(3)])
    np.testing.assert_allclose(rec.vel_enu_mps(), want_v, atol=1e-5)
    traffic = tmp_path / "traffic.json"
    traffic.write_text(json.dumps({"times_from": "takeoff",
                                   "intruders": [{**entry, "recording": path.name}]}))  # fmt: skip
    (intruder,) = load_traffic(traffic, lla_to_enu=None).intruders
    assert intruder.ident == "icao:E00007" and intruder.emitter_type == 7
    pos, _ = intruder.replay.state_at(30.0)
    np.testing.assert_allclose(pos, tr.at(30.0)[0], atol=0.5)


def test_a_truth_recording_is_reported_at_rate_hz_with_the_noise_asked_for(tmp_path):
    """An encounter's truth at 0.1 s rows reaches the companion at ``rate_hz`` with Gaussian
    ``pos_noise_m`` / ``alt_noise_m`` / ``vel_noise_mps`` (the truth unchanged); without the
    keys every row is a report, as recorded; the same seed gives the same reports."""
    rng = np.random.default_rng(8)
    tr = sample_intruder(load_model("fwse"), rng, 90).track
    home = (-35.363261, 149.165230, 584.0)
    doc, entry = recording_doc(tr, home, "E00008", "fwse", 1, period_s=0.1)
    write_recording(tmp_path / "enc8.json", doc)
    noisy = {**entry, "recording": "enc8.json", "rate_hz": 1.0, "pos_noise_m": 5.0,
             "alt_noise_m": 8.0, "vel_noise_mps": 0.5, "seed": 3}  # fmt: skip

    def load(spec: dict):
        path = tmp_path / "traffic.json"
        path.write_text(json.dumps({"times_from": "takeoff", "intruders": [spec]}))
        return load_traffic(path, lla_to_enu=None).intruders[0].replay

    plain, rp = load({**entry, "recording": "enc8.json"}), load(noisy)
    assert len(plain.send_s) == len(doc["rows"]) and np.allclose(np.diff(plain.send_s), 0.1)
    np.testing.assert_array_equal(plain.report_pos, plain.pos)  # as recorded
    np.testing.assert_array_equal(rp.pos, plain.pos)  # the truth is the recording's
    assert np.allclose(np.diff(rp.send_s), 1.0) and len(rp.send_s) == 91  # 0..90 s
    truth = np.array([rp.state_at(t)[0] for t in rp.send_s])
    truth_v = np.array([rp.state_at(t)[1] for t in rp.send_s])
    err, err_v = rp.report_pos - truth, rp.report_vel - truth_v
    assert np.std(err[:, :2]) == pytest.approx(5.0, rel=0.15)
    assert np.std(err[:, 2]) == pytest.approx(8.0, rel=0.2)
    assert np.std(err_v) == pytest.approx(0.5, rel=0.15)
    assert abs(np.mean(err[:, :2])) < 1.0
    again = load(noisy)
    np.testing.assert_array_equal(again.report_pos, rp.report_pos)
    other = load({**noisy, "seed": 4})
    assert not np.allclose(other.report_pos, rp.report_pos)
    with pytest.raises(ValueError, match="rate_hz"):
        load({**noisy, "rate_hz": 0})
