"""Track management: confirmation, the gate and competing hypotheses, the two bounded pools,
coasting and deletion, altitude set-aside, snapshots, resets."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.config import TrackingConfig
from companion.traffic.measurement import Measurement
from companion.traffic.track_manager import TrackManager


def meas(track_id, t_s, e=0.0, n=0.0, u=100.0, vel=(10.0, 0.0, 0.0), sd=5.0, emitter=None):
    return Measurement(
        track_id=track_id,
        source="adsb" if track_id.startswith("icao") else "mavlink",
        t_s=t_s,
        pos_enu_m=np.array([e, n, u]),
        pos_cov_m2=np.eye(3) * sd**2,
        vel_enu_mps=None if vel is None else np.array(vel),
        vel_cov_m2ps2=None if vel is None else np.eye(3) * 0.25,
        emitter_type=emitter,
    )


def flying(mgr, track_id, t0, n, e0=0.0, north=0.0, u=100.0, dt=1.0, speed=10.0, emitter=None,
           vel=(1.0, 0.0, 0.0)):  # fmt: skip
    """``n`` reports of an aircraft flying east at ``speed`` m/s from ``e0``, with its velocity
    (``vel`` in units of ``speed``) or position-only (``vel=None``)."""
    return [
        mgr.ingest(
            meas(
                track_id,
                t0 + k * dt,
                e=e0 + speed * k * dt,
                n=north,
                u=u,
                vel=None if vel is None else tuple(speed * np.asarray(vel)),
                emitter=emitter,
            )
        )  # fmt: skip
        for k in range(n)
    ]


def obstacle_names(mgr, t_s=0.0):
    return {o.name for o in mgr.obstacles(plan_t0_s=t_s, horizon_s=30.0)[0]}


def test_a_new_address_is_tentative_until_three_consistent_reports_confirm_it():
    mgr = TrackManager(TrackingConfig(confirm_reports=3, confirm_gap_s=12.0))
    assert flying(mgr, "icao:000001", 0.0, 2, vel=None) == [None, None]  # position only
    assert not mgr.get("icao:000001").confirmed and obstacle_names(mgr) == set()
    assert mgr.picture(1.0, 30.0).tentative == 1 and mgr.picture(1.0, 30.0).track_ids == set()
    assert mgr.ingest(meas("icao:000001", 2.0, e=20.0, vel=None)) is None  # the third in a row
    assert mgr.get("icao:000001").confirmed and obstacle_names(mgr) == {"icao:000001"}
    assert mgr.counters.confirmed == 1
    # A source that reports every 5 s is confirmed too, 10 s after its first report.
    flying(mgr, "icao:000005", 0.0, 3, dt=5.0, e0=3000.0, vel=None)
    assert mgr.get("icao:000005").confirmed


def test_two_reports_whose_velocities_agree_with_their_displacement_confirm():
    """Two independent measurements of one motion (the displacement and the reported
    velocities) confirm at the second report; a velocity field that disagrees does not."""
    mgr = TrackManager(TrackingConfig(confirm_reports=3, confirm_reports_corroborated=2))
    assert flying(mgr, "icao:000001", 0.0, 2) == [None, None]  # 10 m/s, velocity 10 m/s
    assert mgr.get("icao:000001").confirmed
    # A 0.1 Hz feed: 10 s after the first report.
    flying(mgr, "icao:000002", 0.0, 2, dt=10.0, e0=4000.0, speed=60.0)
    assert mgr.get("icao:000002").confirmed
    # Reports moving at 100 m/s whose velocity field says 10 m/s: the third confirms.
    for k in range(2):
        mgr.ingest(meas("icao:000003", 5.0 * k, e=-4000.0 + 500.0 * k, vel=(10.0, 0.0, 0.0)))
    assert not mgr.get("icao:000003").confirmed
    mgr.ingest(meas("icao:000003", 10.0, e=-3000.0, vel=(10.0, 0.0, 0.0)))
    assert mgr.get("icao:000003").confirmed


def test_a_frozen_velocity_across_the_track_is_distrusted_whatever_the_time_error():
    """ADS-B report times are off by about 1 s (sigma): at 86 m/s that moves a position 86 m,
    but along the velocity only. A field frozen at 86 m/s east while the aircraft flies 35 m/s
    off it to the north (every 5 s) is distrusted at its second report; the same
    disagreement along the track (the aircraft 35 m/s faster than its field) is what the
    time errors could make of it, and is not."""

    def reports(mgr, track_id, vel_true):
        for k in range(4):
            m = meas(track_id, 5.0 * k, e=vel_true[0] * 5.0 * k, n=vel_true[1] * 5.0 * k,
                     vel=(86.0, 0.0, 0.0))  # fmt: skip
            mgr.ingest(replace(m, time_sigma_s=1.0))

    across, along = TrackManager(TrackingConfig()), TrackManager(TrackingConfig())
    reports(across, "icao:000001", (86.0, 35.0))
    reports(along, "icao:000002", (121.0, 0.0))
    assert across.counters.velocity_distrusted == 1
    assert along.counters.velocity_distrusted == 0


def test_a_gap_restarts_confirmation_and_silent_tentative_tracks_are_deleted():
    mgr = TrackManager(TrackingConfig(confirm_reports=3, confirm_gap_s=12.0))
    mgr.ingest(meas("icao:00000A", 0.0))  # a single report, never again
    flying(mgr, "icao:00000B", 0.0, 2, dt=2.0, vel=None)  # 2 reports, then 13 s of silence ...
    mgr.ingest(meas("icao:00000C", 1.0, e=900.0, vel=None))
    flying(mgr, "icao:00000C", 14.0, 2, e0=1030.0, vel=None)  # ... and C starts again after 13 s
    assert not mgr.get("icao:00000C").confirmed and mgr.get("icao:00000C").n_updates == 2
    assert mgr.get("icao:00000A") is None and mgr.get("icao:00000B") is None  # silent > 12 s
    assert mgr.prune(27.5) == ["icao:00000C"]
    assert len(mgr) == 0 and mgr.counters.unconfirmed == 4 and mgr.counters.confirmed == 0
    assert mgr.counters.reacquired == 1


def test_lifecycle_coast_delete_reconfirm_reacquire():
    mgr = TrackManager(TrackingConfig(delete_after_s=20.0, reconfirm_s=60.0))
    flying(mgr, "icao:000001", 0.0, 6)
    flying(mgr, "sysid:1", 0.0, 3, e0=500.0)  # ICAO 1 and sysid 1 kept apart
    assert len(mgr) == 2 and mgr.n_confirmed == 2
    track = mgr.get("icao:000001")
    assert track.n_updates == 6
    # Coasting: predictions spread with time; the snapshot is a copy.
    sd_5 = np.sqrt(mgr.tracks(10.0)[0].prediction.pos_cov_m2[0, 0])
    sd_20 = np.sqrt(mgr.tracks(25.0)[0].prediction.pos_cov_m2[0, 0])
    assert sd_20 > sd_5 > np.sqrt(track.state_cov[0, 0])
    track.state[0] = 1e9
    assert mgr.get("icao:000001").state[0] != 1e9  # readers hold copies, not the filter
    assert mgr.prune(22.5) == ["sysid:1"]  # silent 20.5 s; the other for 17.5 s
    assert mgr.prune(25.5) == ["icao:000001"]
    assert len(mgr) == 0 and mgr.counters.deleted == 2
    # Back 35 s after its last report, within reach: a fresh track from the new report (not
    # the old state), confirmed at once: a dropout does not make an aircraft new again.
    assert mgr.ingest(meas("icao:000001", 40.0, e=-300.0, vel=None)) is None
    fresh = mgr.get("icao:000001")
    assert fresh.n_updates == 1 and fresh.state[0] == -300.0 and fresh.confirmed
    assert mgr.counters.reacquired == 1 and mgr.counters.reconfirmed == 1
    # Back after longer than reconfirm_s: tentative, as any new address.
    assert mgr.ingest(meas("sysid:1", 85.0, e=500.0, vel=None)) is None
    assert not mgr.get("sysid:1").confirmed and mgr.counters.reconfirmed == 1


def test_a_slow_feed_coasts_its_own_report_intervals_before_deletion():
    mgr = TrackManager(TrackingConfig(delete_after_s=20.0, coast_intervals=4.0))
    flying(mgr, "icao:000001", 0.0, 4, dt=10.0, speed=50.0)  # a 0.1 Hz feed, last at 30 s
    flying(mgr, "icao:000002", 0.0, 30, e0=5000.0)  # 1 Hz, last at 29 s
    assert mgr.prune(55.0) == ["icao:000002"]  # silent 26 s: more than 20 s
    assert mgr.prune(69.0) == []  # 39 s: less than 4 report intervals
    assert mgr.prune(71.0) == ["icao:000001"]


def test_a_jump_is_gated_counted_and_followed_as_a_competing_hypothesis():
    mgr = TrackManager(TrackingConfig(gate_prob=0.999))
    flying(mgr, "icao:ABCDEF", 0.0, 5)  # confirmed, at E 40 at t 4
    # A spoofed position 2 km away: gated, the track keeps its course.
    assert mgr.ingest(meas("icao:ABCDEF", 5.0, e=2050.0, n=0.0)) == "gate"
    assert mgr.get("icao:ABCDEF").state[0] == pytest.approx(40.0, abs=1.0)
    assert mgr.counters.gated == 1
    assert not mgr.get("icao:ABCDEF#2").confirmed
    # The real aircraft goes on (passes the gate), and so does the spoof: both stay known.
    for k in range(6, 10):
        assert mgr.ingest(meas("icao:ABCDEF", k - 0.5, e=10.0 * (k - 0.5))) is None
        assert mgr.ingest(meas("icao:ABCDEF", float(k), e=2000.0 + 10.0 * k)) == "gate"
    # Two consistent hypotheses for one address: planning avoids both.
    assert obstacle_names(mgr, 9.0) == {"icao:ABCDEF", "icao:ABCDEF#2"}
    # The first goes silent; the one that keeps being reported takes the address.
    for k in range(10, 32):
        mgr.ingest(meas("icao:ABCDEF", float(k), e=2000.0 + 10.0 * k))
    assert mgr.get("icao:ABCDEF#2") is None
    assert mgr.get("icao:ABCDEF").state[0] == pytest.approx(2310.0, abs=5.0)
    assert mgr.get("icao:ABCDEF").confirmed


def test_a_shadow_of_the_same_aircraft_is_merged_back():
    mgr = TrackManager(TrackingConfig())
    flying(mgr, "icao:ABCDEF", 0.0, 5)  # east at 10 m/s, at E 40 at t 4
    assert mgr.ingest(meas("icao:ABCDEF", 5.0, e=250.0)) == "gate"  # one report 200 m off
    assert mgr.get("icao:ABCDEF#2") is not None
    for k in (6.0, 7.0, 8.0, 9.0):
        assert mgr.ingest(meas("icao:ABCDEF", k, e=10.0 * k)) is None
    mgr.prune(7.0)  # 2 s on, the 10 m/s shadow's spread does not yet reach 170 m: kept
    assert mgr.get("icao:ABCDEF#2") is not None
    mgr.prune(10.0)  # its prediction has spread over the aircraft's own: merged
    assert mgr.get("icao:ABCDEF#2") is None and mgr.counters.merged == 1


def test_single_shot_addresses_replace_each_other_and_never_a_confirmed_track():
    mgr = TrackManager(TrackingConfig(max_tentative=8, max_tracks=4))
    flying(mgr, "icao:000001", 0.0, 3, e0=5000.0)  # a real, far aircraft: confirmed
    for i in range(1, 200):  # invented addresses, each once, all very near
        mgr.ingest(meas(f"icao:F{i:05X}", 2.0 + 0.01 * i, e=10.0, n=float(i)))
    assert mgr.n_confirmed == 1 and mgr.get("icao:000001").confirmed
    assert len(mgr) <= 1 + 8
    # A real newcomer among the flood still gets confirmed while fewer new addresses than the
    # tentative pool (8) arrive between two of its reports: the flood replaces its own kind.
    for k in range(3):
        mgr.ingest(meas("icao:000002", 4.0 + k * 0.5, e=1000.0 + 5.0 * k))
        for i in range(7):
            mgr.ingest(meas(f"icao:E{k:02X}{i:03X}", 4.0 + k * 0.5 + 0.01 * (i + 1), e=20.0))
    assert mgr.get("icao:000002").confirmed
    # The bound of that: more than the pool between two of its reports, and it is lost.
    for k in range(3):
        mgr.ingest(meas("icao:000003", 6.0 + k * 0.5, e=1500.0 + 5.0 * k))
        for i in range(9):
            mgr.ingest(meas(f"icao:D{k:02X}{i:03X}", 6.0 + k * 0.5 + 0.01 * (i + 1), e=20.0))
    assert mgr.get("icao:000003") is None


def test_the_confirmed_pool_keeps_the_nearest():
    mgr = TrackManager(TrackingConfig(max_tracks=3))
    mgr.set_ownship(np.array([1000.0, 0.0, 100.0]))
    for i, e in enumerate([0.0, 500.0, 900.0]):  # ranges ~1000, ~500, ~100
        flying(mgr, f"icao:00000{i + 1}", 0.0, 3, e0=e, speed=0.1)
    far = flying(mgr, "icao:00000A", 1.0, 3, e0=-2000.0, speed=0.1)  # 3000 m: farther
    assert far == [None, None, None] and not mgr.get("icao:00000A").confirmed
    flying(mgr, "icao:00000B", 1.0, 3, e0=1200.0, speed=0.1)  # 200 m: replaces the 1000 m one
    names = {t.track_id for t in mgr.tracks(confirmed_only=True)}
    assert names == {"icao:000002", "icao:000003", "icao:00000B"}
    assert mgr.counters.evicted == 1


def test_altitude_band_rule_sets_aside_only_improbable_intruders():
    cfg = TrackingConfig(vertical_margin_m=100.0, set_aside_prob=1e-4, confirm_reports=1)
    mgr = TrackManager(cfg)
    mgr.set_ownship(np.array([0.0, 0.0, 100.0]))
    mgr.ingest(meas("icao:000001", 0.0, u=1500.0, vel=(10, 0, 0)))  # far above, level
    mgr.ingest(meas("icao:000002", 0.0, u=260.0))  # 140 m above the band top, 40 m above the margin
    mgr.ingest(meas("icao:000003", 0.0, u=2000.0, vel=(10, 0, -30.0)))  # diving at 30 m/s
    mgr.ingest(meas("icao:000004", 0.0, vel=None, u=np.nan))  # no altitude known
    obstacles, aside = mgr.obstacles(plan_t0_s=0.0, horizon_s=60.0, band_up_m=(80.0, 120.0))
    assert aside == ["icao:000001"]
    assert {o.name for o in obstacles} == {"icao:000002", "icao:000003", "icao:000004"}
    # Track 2 is 40 m above the widened band at 5 m sigma now (p ~ 6e-16), but its vertical
    # uncertainty grows (velocity sigma 0.5 m/s, q_v 0.1) so over 60 s it may enter: kept.
    t2 = mgr.get("icao:000002")
    assert mgr.band_probability(t2, (80.0, 120.0), np.array([0.0])) < 1e-12
    assert mgr.band_probability(t2, (80.0, 120.0), np.linspace(0.0, 60.0, 21)) > 1e-4
    _, aside_default = mgr.obstacles(plan_t0_s=0.0, horizon_s=60.0)
    assert aside_default == ["icao:000001"]


def test_obstacles_are_on_the_planner_clock_with_the_manoeuvre_model_and_the_cap():
    cfg = TrackingConfig(accel_psd_m2ps3=0.2, predict_accel_psd_m2ps3=1.5, confirm_reports=1)
    mgr = TrackManager(cfg)
    mgr.ingest(meas("icao:000001", 100.0, e=50.0, emitter=14))
    (obstacle,), _ = mgr.obstacles(plan_t0_s=103.0, horizon_s=30.0, radius_m=20.0, alpha=0.01,
                                   cov_cap_s=15.0)  # fmt: skip
    assert obstacle.t0_s == pytest.approx(-3.0) and obstacle.accel_psd == 1.5
    uav = cfg.manoeuvre["14"]
    assert (obstacle.manoeuvre_sigma_mps, obstacle.manoeuvre_tau_s) == (uav.sigma_mps, uav.tau_s)
    means, covs = obstacle.predict(np.array([0.0, 15.0, 40.0]))
    np.testing.assert_allclose(means[0], [80.0, 0.0])  # 3 s at 10 m/s from E = 50
    np.testing.assert_allclose(covs[2], covs[1])  # capped at T_c = 15 s
    assert means[2, 0] > means[1, 0]  # while the mean goes on moving
    ids, m_all, c_all = mgr.predict_horizontal(np.array([103.0, 113.0]))
    assert ids == ["icao:000001"] and m_all.shape == (1, 2, 2) and c_all.shape == (1, 2, 2, 2)
    np.testing.assert_allclose(m_all[0, 1], [180.0, 0.0])


def _reported(mgr, track_id, speed_mps, rng, n=20, with_velocity=True):
    """``n`` 1 Hz ADS-B reports of a UAV flying east at ``speed_mps`` (0: hovering), with
    5 m position and 0.2 m/s velocity noise (the sim's), or without velocity."""
    for k in range(n):
        pos = rng.normal([speed_mps * k, 0.0, 100.0], [5.0, 5.0, 0.0])
        vel = rng.normal([speed_mps, 0.0, 0.0], [0.2, 0.2, 0.0]) if with_velocity else None
        mgr.ingest(
            Measurement(track_id, "adsb", float(k), pos, np.eye(3) * 25.0, vel,
                        np.eye(3) * 0.04 if with_velocity else None, emitter_type=14)
        )  # fmt: skip


@pytest.mark.parametrize("seed", range(5))
def test_a_hovering_aircraft_stays_put_beyond_the_cap_and_a_slow_one_does_not(seed):
    rng = np.random.default_rng(seed)
    mgr = TrackManager()
    _reported(mgr, "icao:000001", 0.0, rng)
    _reported(mgr, "icao:000002", 2.0, rng)  # the overtaking geometry's slow intruder
    # Position only, 3 reports: its velocity is not known, so not known to be slow either.
    _reported(mgr, "icao:000003", 5.0, rng, n=3, with_velocity=False)
    hover, slow, unknown = mgr.obstacles(plan_t0_s=19.0, horizon_s=120.0, cov_cap_s=15.0)[0]
    assert unknown.mean_stop_s is None
    assert (hover.mean_stop_s, slow.mean_stop_s) == (15.0, None)
    means = hover.predict(np.array([15.0, 120.0]))[0]
    np.testing.assert_allclose(means[1], means[0])
    assert slow.predict(np.array([120.0]))[0][0, 0] == pytest.approx(2.0 * 139.0, rel=0.1)
    # Without the rule the same reports give a mean that drifts on with the velocity noise.
    off = TrackManager(TrackingConfig(hover_prob=0.0))
    _reported(off, "icao:000001", 0.0, np.random.default_rng(seed))
    (drifting,), _ = off.obstacles(plan_t0_s=19.0, horizon_s=120.0, cov_cap_s=15.0)
    far = drifting.predict(np.array([15.0, 120.0]))[0]
    assert drifting.mean_stop_s is None and np.linalg.norm(far[1] - far[0]) > 1.0


def test_reset_drops_everything():
    mgr = TrackManager()
    flying(mgr, "icao:000001", 1.0, 3)
    mgr.reset()
    assert len(mgr) == 0 and mgr.n_confirmed == 0 and mgr.counters.resets == 1
    assert mgr.ingest(meas("icao:000001", 0.5)) is None  # earlier times are fine after a reset


def test_emitter_specific_process_noise():
    mgr = TrackManager(TrackingConfig(accel_psd_by_emitter={"7": 2.0}, confirm_reports=1))
    mgr.ingest(meas("icao:000001", 1.0, emitter=7))
    mgr.ingest(meas("icao:000002", 1.0, emitter=14))
    by_name = {o.name: o for o in mgr.obstacles(1.0, 30.0)[0]}
    heli, uav = mgr._tracks["icao:000001"], mgr._tracks["icao:000002"]
    assert (heli.accel_psd_m2ps3, uav.accel_psd_m2ps3) == (2.0, 0.5)
    assert by_name["icao:000001"].manoeuvre_sigma_mps > by_name["icao:000002"].manoeuvre_sigma_mps


def test_the_picture_carries_the_turn_rate_each_track_has_been_flying():
    """A track circling left at 0.15 rad/s for 30 s (1 Hz, 30 m/s) has that turn rate in the
    picture; one flying straight has none to speak of; one with too few velocity estimates over
    the window has none (``tracking.turn_window_s``)."""
    mgr = TrackManager(TrackingConfig())
    rate, speed, radius = 0.15, 30.0, 200.0
    for k in range(31):
        a = rate * k - math.pi / 2  # from the circle's bottom, counter-clockwise
        vel = (-speed * math.sin(a), speed * math.cos(a), 0.0)
        mgr.ingest(meas("icao:000001", float(k), e=radius * math.cos(a),
                        n=radius * math.sin(a) + radius, vel=vel))  # fmt: skip
    flying(mgr, "icao:000002", 0.0, 31, north=2000.0, speed=30.0)
    flying(mgr, "icao:000003", 28.0, 3, north=-2000.0, speed=30.0)
    turns = mgr.picture(30.0, 30.0).turn_rates_rps
    assert turns["icao:000001"] == pytest.approx(rate, rel=0.05)
    assert abs(turns["icao:000002"]) < 1e-3
    assert "icao:000003" not in turns


def test_a_fast_turn_reported_seldom_has_no_turn_rate_rather_than_the_wrong_one():
    """Circling left at 0.35 rad/s, reported every 10 s: 200 degrees between reports, which
    unwrapping would take for 160 degrees to the right. The picture says nothing rather than
    the mirror-image turn (the escape would centre its fan on it)."""
    mgr = TrackManager(TrackingConfig())
    rate, speed = 0.35, 30.0
    radius = speed / rate
    for k in range(5):
        a = rate * 10.0 * k - math.pi / 2
        vel = (-speed * math.sin(a), speed * math.cos(a), 0.0)
        mgr.ingest(meas("icao:000001", 10.0 * k, e=radius * math.cos(a),
                        n=radius * math.sin(a) + radius, vel=vel))  # fmt: skip
    pic = mgr.picture(40.0, 30.0)
    assert "icao:000001" in pic.track_ids and "icao:000001" not in pic.turn_rates_rps
