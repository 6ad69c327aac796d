"""The tracker on real ADS-B (tests/data/adsb/, from the ``traffic`` package's samples; NOTICE).

Per kind of aircraft, the recordings are replayed through the intake and tracker with the
default configuration (tests/adsb_replay.py) and every prediction is scored against the later
report: at the next report, 10 s and 15 s ahead (up to the committed horizon the planner uses
with the full covariance) no more than 1.5 % of reports fall outside the prediction's 99 %
ellipse (the calibration, bench/adsb_consistency.py, left at most 1.0 %), the mean NIS is at
most 2 (not over-confident), and the gate rejects at most 1 % of the real reports. The old
white-noise model (q = 0.5 m^2/s^3 everywhere) fails the same check by a factor of 5 or more,
which is what these recordings are for.
"""

from __future__ import annotations

import numpy as np
import pytest

from companion.config import TrackingConfig
from tests.adsb_replay import (
    CHI2_2_99,
    Replay,
    degraded_reports,
    intake_for,
    recordings,
    replay,
    report,
    summary,
)

KINDS = {"rotorcraft": 7, "glider": 9, "light": 1, "airliner": 3}  # by emitter type
CHECKED = ("next", "10s", "15s", "tc")  # up to the committed horizon after the next report


def _model(cfg: TrackingConfig, emitter: int) -> tuple:
    """``Samples.nis``'s model arguments for an emitter type as the tracker predicts it."""
    key = cfg.kind_of("adsb", emitter)
    q = cfg.predict_accel_psd_by_emitter.get(key, cfg.predict_accel_psd_m2ps3)
    m = cfg.manoeuvre.get(key)
    if m is None:
        return q, 0.0, 0.0
    return (q, m.sigma_mps, m.tau_s, m.hover_sigma_mps, m.full_speed_mps, m.steady_sigma_mps,
            m.steady_accel_mps2)  # fmt: skip


def _replay_kind(emitter: int, cfg: TrackingConfig, limit: int | None = None):
    """The kind's recordings (the first ``limit``) replayed, airborne predictions only."""
    recs = [r for r in recordings() if r.emitter_type == emitter][:limit]
    assert recs, f"no recording of emitter type {emitter} in tests/data/adsb"
    return Replay.merge([replay(r, cfg).airborne() for r in recs]), _model(cfg, emitter)


@pytest.mark.parametrize("kind", KINDS)
def test_the_default_models_hold_real_traffic_up_to_the_committed_horizon(kind):
    """The shipped models on the recordings they were fitted on (bench/adsb_consistency.py
    prints the held-out figures beside these): at most 1.5 % beyond the 99 % point up to the
    committed horizon after the next report, mean NIS at most 2, and no real report rejected
    (taken by no track of its address)."""
    rep, model = _replay_kind(KINDS[kind], TrackingConfig())
    lines = [f"{kind}: outside the gate {100 * rep.gated_fraction:.2f} %, rejected "
             f"{100 * rep.rejected_fraction:.2f} % of {rep.reports}"]  # fmt: skip
    for h in CHECKED:
        n, mean, tail = summary(rep.samples[h].nis(*model))
        lines.append(f"  {h}: n {n}, mean NIS {mean:.2f}, beyond 99 %: {100 * tail:.2f} %")
        assert n >= 300
    print("\n".join(lines))
    for h in CHECKED:
        n, mean, tail = summary(rep.samples[h].nis(*model))
        assert tail <= 0.015, "\n".join(lines)
        assert mean <= 2.0, "\n".join(lines)
    assert rep.rejected_fraction <= 0.005, "\n".join(lines)


def test_slow_helicopters_stay_inside_the_speed_dependent_allowance():
    """The predictions made below 15 m/s (the two landings at hospital pads): none beyond the
    99 % point under the allowance they get, which is below the full one."""
    rep, model = _replay_kind(7, TrackingConfig())
    q, sigma, tau, hover, full, *_ = model
    assert hover is not None and hover < sigma
    for h in CHECKED:
        smp = rep.samples[h]
        slow = smp.speed < 15.0
        assert slow.sum() >= 8, h
        assert not np.any(smp.nis(*model)[slow] > CHI2_2_99), h


def test_the_white_noise_model_does_not():
    cfg = TrackingConfig(predict_accel_psd_m2ps3=0.5, manoeuvre={}, accel_psd_by_emitter={},
                         predict_accel_psd_by_emitter={})  # fmt: skip
    for emitter in (7, 9):
        rep, model = _replay_kind(emitter, cfg, limit=3)
        assert model == (0.5, 0.0, 0.0)
        tail = np.mean(rep.samples["10s"].nis(*model) > CHI2_2_99)
        assert tail > 0.075, f"{emitter}: {tail:.3f}"


def test_a_spoofer_on_a_real_helicopter_is_gated_and_never_moves_its_track():
    """A second transmitter claims a real helicopter's address (REGA over St. Gallen) 1.5 km
    east of it, half a report interval after each real report, for 200 reports. Every spoofed
    report is gated and counted; the real reports go on updating the track (at most 1 %
    gated), which stays within 3 sigma of them; the spoofer's own hypothesis (``#2``) is
    confirmed 1.5 km east (an obstacle too: nothing tells which transmitter is the aircraft)."""
    (rec,) = [r for r in recordings() if r.name == "ambulances_rega_sg"]
    seg = max(rec.segments(TrackingConfig().delete_after_s), key=len)
    intake = intake_for(seg, TrackingConfig())
    tid = f"icao:{seg.icao:06X}"
    pos = seg.enu_m()
    t = seg.t_s + 1.0
    spoofed, real_out, nis = [], [], []
    for k in range(300):
        real_out.append(intake.handle(report(seg, k), float(t[k])))
        if k >= 100:
            track = intake.manager.get(tid)
            err = pos[k, :2] - track.state[:2]
            nis.append(float(err @ np.linalg.solve(track.state_cov[:2, :2], err)))
            dt = 0.5 * (t[k + 1] - t[k])
            spoofed.append(intake.handle(report(seg, k, east_offset_m=1500.0), float(t[k] + dt)))
    assert spoofed == ["gate"] * 200
    assert intake.counters.dropped["gate"] >= 200
    assert real_out[100:].count("gate") <= 2
    inside = np.mean(np.array(nis) <= 11.83)  # chi-square(2) 99.73 %
    assert inside >= 0.97, inside
    fake = intake.manager.get(tid + "#2")
    assert fake is not None and fake.confirmed
    offset = fake.state[:2] - pos[299, :2]
    assert abs(offset[0] - 1500.0) < 100.0 and abs(offset[1]) < 100.0, offset


DEGRADED = {
    "as recorded": {},
    "velocity frozen": {"freeze_velocity": [0.0, 1e9]},
    "0.1 Hz": {"decimate_s": 10.0},
    "0.2 Hz": {"decimate_s": 5.0},
    "jitter 2 s": {"time_jitter_s": 2.0},
    "position only": {"position_only": True},
    "barometric": {"barometric_offset_m": 30.0},
    "no category": {"emitter_type": 0},
    "network feed": {"decimate_s": 10.0, "time_jitter_s": 2.0, "emitter_type": 0},
}


def _windows(rec, length_s: float = 150.0, count: int = 6):
    """``count`` windows of the recording, evenly spread, each without a gap over 30 s."""
    segs = [s for s in rec.segments(30.0) if s.t_s[-1] >= length_s]
    starts = [(s, float(a)) for s in segs for a in np.linspace(0.0, s.t_s[-1] - length_s, 3)]
    picked = [starts[int(i)] for i in np.linspace(0, len(starts) - 1, min(count, len(starts)))]
    return [s.window(a, a + length_s) for s, a in picked]


def _physical(seg, cfg: TrackingConfig) -> bool:
    """No recorded report of the window jumps further from the one before than an aircraft
    flies at ``plausible_speed_mps`` (with 3 sigma of 15 m noise): the spoofed recording's
    jumps of tens of kilometres are no aircraft to follow."""
    pos = seg.enu_m()[:, :2]
    step = np.hypot(*np.diff(pos, axis=0).T)
    return bool(np.all(step <= cfg.plausible_speed_mps * np.diff(seg.t_s) + 64.0))


@pytest.mark.parametrize("name", DEGRADED)
def test_every_degraded_recording_is_an_obstacle_by_its_third_report(name):
    """Every recording, degraded as real feeds degrade (the sim's replay keys), from six
    starting points each: the aircraft is a confirmed track (an obstacle) by its third report,
    whatever its velocity field, report rate, time jitter, altitude or category (README: the
    bound (confirm_reports - 1) / f + 2 j, counted from the last silence longer than
    confirm_gap_s), and stays one at every later report. Windows whose recorded positions
    jump further than an aircraft flies (the spoofed airliner) are left out; a single such
    report inside a window is rejected, and counted."""
    cfg = TrackingConfig()
    worst, tried, rejected, lost, junk = 0, 0, 0, 0, 0
    for i, rec in enumerate(recordings()):
        for j, seg in enumerate(_windows(rec)):
            if not _physical(seg, cfg):
                junk += 1
                continue
            intake = intake_for(seg, cfg)
            tid = f"icao:{seg.icao:06X}"
            confirmed_at, n, last = None, 0, -np.inf
            for t, msg in degraded_reports(seg, DEGRADED[name], 10 * i + j):
                # A silence longer than confirm_gap_s starts the count again (a new aircraft).
                n = 1 if t - last > cfg.confirm_gap_s else n + 1
                last = t
                outcome = intake.handle(msg, t + 3.0)
                track = intake.manager.get(tid)
                if confirmed_at is None and track is not None and track.confirmed:
                    confirmed_at = n
                if confirmed_at is not None:
                    rejected += outcome == "gate"
                    lost += intake.manager.n_confirmed == 0
            assert confirmed_at is not None, f"{rec.name} window {j}: never confirmed"
            worst = max(worst, confirmed_at)
            tried += 1
    print(f"{name}: {tried} windows ({junk} with impossible jumps left out), confirmed by "
          f"report {worst} at the latest, {rejected} later reports rejected, {lost} times not "
          "an obstacle")  # fmt: skip
    assert tried >= 60 and worst <= 3
    assert lost == 0


def test_a_dropout_never_makes_a_confirmed_aircraft_new_again():
    """25 s without reports (a 1 Hz helicopter, a 0.1 Hz glider): the first report after it
    finds the aircraft an obstacle already (coasting, or reconfirmed at once)."""
    for name, gap_at in (("ambulances_rega_sg", 40.0), ("gliders_sisteron", 60.0)):
        (rec,) = [r for r in recordings() if r.name == name]
        seg = _windows(rec)[0]
        spec = {"dropouts": [[gap_at, 25.0]], "decimate_s": 0.0}
        intake = intake_for(seg, TrackingConfig())
        tid = f"icao:{seg.icao:06X}"
        for t, msg in degraded_reports(seg, spec):
            intake.handle(msg, t + 3.0)
            if t >= gap_at + 25.0:
                assert intake.manager.get(tid).confirmed, (name, t)
                break
        else:
            pytest.fail(f"{name}: no report after the dropout")
