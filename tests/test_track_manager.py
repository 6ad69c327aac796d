"""Track management: lifecycle, the track bound and its policy, altitude set-aside, resets."""

from __future__ import annotations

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


def test_lifecycle_create_update_coast_delete_reacquire():
    mgr = TrackManager(TrackingConfig(delete_after_s=20.0))
    assert mgr.ingest(meas("icao:000001", 0.0)) is None
    assert mgr.ingest(meas("sysid:1", 0.0, e=500)) is None  # ICAO 1 and sysid 1 kept apart
    for k in range(1, 6):
        assert mgr.ingest(meas("icao:000001", float(k), e=10.0 * k)) is None
    assert len(mgr) == 2 and mgr.counters.created == 2 and mgr.counters.updated == 5
    track = mgr.get("icao:000001")
    assert track.n_updates == 6 and mgr.get("sysid:1").n_updates == 1
    # Coasting: no reports, prediction spreads with time, state untouched.
    sd_5 = np.sqrt(track.predict(10.0).pos_cov_m2[0, 0])
    sd_20 = np.sqrt(track.predict(25.0).pos_cov_m2[0, 0])
    assert sd_20 > sd_5 > np.sqrt(track.state_cov[0, 0])
    assert mgr.prune(24.9) == ["sysid:1"]  # silent for 24.9 s > 20 s; the other for 19.9 s
    assert mgr.prune(25.5) == ["icao:000001"]
    assert len(mgr) == 0 and mgr.counters.deleted == 2
    # Re-acquisition: a fresh track from the new report, not the old state.
    assert mgr.ingest(meas("icao:000001", 40.0, e=-300.0, vel=None)) is None
    fresh = mgr.get("icao:000001")
    assert fresh is not track and fresh.n_updates == 1 and fresh.state[0] == -300.0
    assert mgr.counters.reacquired == 1


def test_bound_keeps_the_nearest_to_the_ownship():
    mgr = TrackManager(TrackingConfig(max_tracks=3))
    mgr.set_ownship(np.array([1000.0, 0.0, 100.0]))
    for i, e in enumerate([0.0, 500.0, 900.0]):  # ranges 1000, 500, 100
        assert mgr.ingest(meas(f"icao:00000{i + 1}", 1.0, e=e)) is None
    assert mgr.ingest(meas("icao:00000A", 1.1, e=-2000.0)) == "table_full"  # 3000 m: farther
    assert mgr.ingest(meas("icao:00000B", 1.2, e=1200.0)) is None  # 200 m evicts the 1000 m one
    assert {t.track_id for t in mgr.tracks()} == {"icao:000002", "icao:000003", "icao:00000B"}
    assert mgr.counters.evicted == 1
    # A full table makes room for newcomers once silent tracks are deleted.
    assert mgr.ingest(meas("icao:00000C", 30.0, e=-5000.0)) is None
    assert len(mgr) == 1


def test_altitude_band_rule_sets_aside_only_improbable_intruders():
    cfg = TrackingConfig(vertical_margin_m=100.0, set_aside_prob=1e-4)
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
    # Default band: the ownship's current altitude.
    _, aside_default = mgr.obstacles(plan_t0_s=0.0, horizon_s=60.0)
    assert aside_default == ["icao:000001"]


def test_obstacles_are_on_the_planner_clock():
    mgr = TrackManager(TrackingConfig(accel_psd_m2ps3=0.2, predict_accel_psd_m2ps3=1.5))
    mgr.ingest(meas("icao:000001", 100.0, e=50.0))
    (obstacle,), _ = mgr.obstacles(plan_t0_s=103.0, horizon_s=30.0, radius_m=20.0, alpha=0.01)
    assert obstacle.t0_s == pytest.approx(-3.0) and obstacle.accel_psd == 1.5
    means, _ = obstacle.predict(np.array([0.0]))
    np.testing.assert_allclose(means[0], [80.0, 0.0])  # 3 s at 10 m/s from E = 50
    ids, m_all, c_all = mgr.predict_horizontal(np.array([103.0, 113.0]))
    assert ids == ["icao:000001"] and m_all.shape == (1, 2, 2) and c_all.shape == (1, 2, 2, 2)
    np.testing.assert_allclose(m_all[0, 1], [180.0, 0.0])


def test_reset_drops_everything():
    mgr = TrackManager()
    mgr.ingest(meas("icao:000001", 1.0))
    mgr.reset()
    assert len(mgr) == 0 and mgr.counters.resets == 1
    assert mgr.ingest(meas("icao:000001", 0.5)) is None  # earlier times are fine after a reset


def test_emitter_specific_process_noise():
    mgr = TrackManager(TrackingConfig(accel_psd_by_emitter={"7": 2.0}))
    mgr.ingest(meas("icao:000001", 1.0, emitter=7))
    mgr.ingest(meas("icao:000002", 1.0, emitter=14))
    assert mgr.get("icao:000001").accel_psd_m2ps3 == 2.0
    assert mgr.get("icao:000002").accel_psd_m2ps3 == 0.5
