"""Real recorded aircraft, degraded as real feeds degrade, flown against over sockets.

Each flight is the companion against the simulated autopilot in lock-step (``ccrrt demo``'s
machinery), goal 800 m north at 10 m/s, with three or four real recordings of
tests/data/adsb/ replayed as ADS-B intruders, each in another degraded form (the sim's replay
keys) and each placed on a collision course with the no-traffic flight at its own point of the
route (``sitl_tests.sim.encounters.recorded``): without avoidance every one is a collision. Every
kind of degradation of ``bench/real_encounters.py`` is flown here once. From the sim's truth and
the companion's event log, for every aircraft: it became an obstacle (``track_confirmed``) by
its third report, before the no-traffic flight would have met it, and the true horizontal
separation stayed at least the protected radius; every upload passes the audit; the goal is
reached.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from companion.apps.campaign.metrics import closest_approaches
from companion.apps.demo import DemoScenario, run_demo
from companion.config import CompanionConfig
from sitl_tests.audit_checks import assert_audited
from sitl_tests.conftest import REPO
from sitl_tests.sim.encounters.recorded import place_recording
from sitl_tests.sim.recording import load_recording

DATA = REPO / "tests" / "data" / "adsb"
# (recording, where it meets the route: m north, its degradation as replay keys)
FLIGHTS = {
    "stale velocity, 0.1 Hz, jitter": [
        ("ambulances_rega_sg", 250.0, {"freeze_velocity": [0.0, 1e9]}),
        ("gliders_sisteron", 450.0, {"decimate_s": 10.0}),
        ("surveys_liguria", 650.0, {"time_jitter_s": 2.0, "seed": 3}),
    ],
    "position only, dropout, barometric, network feed": [
        ("noisy_noisy_landing", 200.0, {"position_only": True}),
        ("calibration_sydney", 380.0, {"dropout_before_s": 25.0}),
        ("ambulances_samu31", 520.0, {"barometric_offset_m": 30.0, "emitter_type": 0}),
        (
            "gliders_franconia",
            680.0,
            {"decimate_s": 10.0, "time_jitter_s": 2.0, "seed": 4, "emitter_type": 0},
        ),  # fmt: skip
    ],
    "0.2 Hz": [("calibration_liege_sprimont", 400.0, {"decimate_s": 5.0})],
}


def _traffic(entries) -> tuple[dict, dict[str, float]]:
    intruders, meets = [], {}
    for k, (name, north, keys) in enumerate(entries):
        rec = load_recording(DATA / f"{name}.json.gz")
        enc = place_recording(rec, DATA / f"{name}.json.gz", north, np.random.default_rng(k),
                              **keys)  # fmt: skip
        assert enc is not None, name
        intruders += enc.traffic["intruders"]
        meets[enc.track_id] = enc.meet_s
    return {"times_from": "takeoff", "intruders": intruders}, meets


@pytest.mark.parametrize("flight", FLIGHTS)
def test_real_degraded_aircraft_are_obstacles_in_time_and_avoided(flight, tmp_path: Path):
    traffic, meets = _traffic(FLIGHTS[flight])
    path = tmp_path / "traffic.json"
    path.write_text(json.dumps(traffic))
    cfg = CompanionConfig()
    radius = cfg.planning.protected_radius_m
    sc = DemoScenario(str(path), (0.0, 800.0), "ardupilot", sim_params=("ADSB_LIST_RADIUS=20000",))
    summary, truth, events, _ = run_demo(sc, 20.0, 0, cfg, tmp_path, max_s=400.0)
    confirmed = {}
    for e in events:
        if e["event"] == "track_confirmed":
            confirmed.setdefault(e["track"], e)
    takeoff = next(e["t_vehicle_s"] for e in events if e["event"] == "takeoff")
    closest = closest_approaches(truth)
    lines = []
    for tid in meets:
        conf = confirmed.get(tid) or {"after_s": None, "reports": None}
        lines.append(f"{tid}: confirmed {conf['after_s']} s after its first report "
                     f"({conf['reports']} reports), closest {closest[tid][0]:.0f} m")  # fmt: skip
    print("\n".join(lines))
    for tid in meets:
        conf = confirmed.get(tid)
        assert conf is not None, "\n".join(lines)
        # An obstacle by its third report, before the no-traffic flight would have met it.
        assert conf["reports"] <= 3, "\n".join(lines)
        assert conf["t_vehicle_s"] < takeoff + meets[tid], "\n".join(lines)
        assert closest[tid][0] >= radius, "\n".join(lines)
    assert summary["reached_goal"], summary
    assert_audited(summary["audit"], summary["uploads"], events)
