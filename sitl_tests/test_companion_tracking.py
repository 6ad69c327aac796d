"""The companion's tracker over a real socket against the simulated endpoint's traffic.

The traffic service (intake + tracks, as ``ccrrt track`` runs it) connects to the sim in lock-step
(``sitl_tests/sim/lockstep.py``: sim time advances only as the test lets it, so a loaded machine
changes nothing), tracks four intruders (a straight ADS-B aircraft, a turning ADS-B helicopter at
2 Hz with velocity dropouts and stale repeats, one that appears 15 sim s in, and a MAVLink
vehicle) for 40 sim s, and takes a snapshot every 0.25 sim s. Against the truth file,
interpolated to each snapshot's time_unix:

* every intruder present in the truth at the final instant has a track, and no other track exists;
* in the final snapshot every track's horizontal position is within its 3-sigma ellipse
  (squared Mahalanobis distance <= 11.83, the chi-square(2) 99.73 % point);
* over all snapshots, at least 95 % of (track, snapshot) pairs are within 3 sigma (a consistent
  tracker has 99.73 %; the slack allows for a rare unlucky pair in a few dozen);
* no message counted as malformed or internal error.

The tracker is configured as a user would for this traffic: the per-emitter report noise the
traffic file states, and process noise q = 0.05 m^2/s^3 (the aircraft's white-noise PSD), 0.3 for
the helicopter (its 0.1 PSD plus a 3 deg/s turn at ~11 m/s: 0.59 m/s^2 for 15 s, white-noise
equivalent at 1 s of 0.13, rounded up).

``ccrrt track`` itself runs once in real time, as a user would (the smoke test at the end).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib

import numpy as np
import pymap3d

from companion.config import TrackingConfig, config_from_dict
from companion.mavlink.link import MavLink
from companion.traffic.service import TrafficService
from sitl_tests.conftest import HOME, HOME_ARG, REPO
from sitl_tests.sim.lockstep import LockstepTimebase

CHI2_2DOF_3SIGMA = 11.829  # chi2.ppf(0.9973, 2)

TRAFFIC = {
    "intruders": [
        {"kind": "adsb", "icao": "4840D6", "callsign": "UAM123", "emitter_type": 14,
         "start_enu_m": [400.0, 150.0, 30.0], "vel_enu_mps": [-12.0, 0.0, 0.0],
         "accel_psd": 0.05, "rate_hz": 1.0, "pos_noise_m": 5.0, "alt_noise_m": 5.0,
         "vel_noise_mps": 0.5, "flags_dropout": 0.05, "stale_prob": 0.05},
        {"kind": "adsb", "icao": "7C6DB2", "callsign": "HELI7", "emitter_type": 7,
         "start_enu_m": [-300.0, 400.0, 60.0], "vel_enu_mps": [8.0, -8.0, 0.0],
         "accel_psd": 0.1, "turns": [{"t_s": 15.0, "rate_dps": 3.0, "duration_s": 15.0}],
         "rate_hz": 2.0, "pos_noise_m": 8.0, "alt_noise_m": 10.0, "vel_noise_mps": 1.0,
         "flags_dropout": 0.3, "stale_prob": 0.1},
        {"kind": "adsb", "icao": "A1B2C3", "callsign": "LATE1", "emitter_type": 14,
         "start_lla": [-35.3580, 149.1640, 640.0], "vel_enu_mps": [0.0, -10.0, -0.5],
         "start_s": 15.0, "rate_hz": 1.0, "pos_noise_m": 5.0, "alt_noise_m": 5.0,
         "vel_noise_mps": 0.5},
        {"kind": "mavlink", "sysid": 7, "start_enu_m": [100.0, 300.0, 25.0],
         "vel_enu_mps": [0.0, -6.0, 0.0], "accel_psd": 0.02, "rate_hz": 4.0,
         "pos_noise_m": 1.0, "alt_noise_m": 1.0, "vel_noise_mps": 0.2},
    ]
}  # fmt: skip

CONFIG = """
[intake.adsb_noise.14]
pos_sigma_m = 5.0
alt_sigma_m = 5.0
vel_sigma_mps = 0.5
[intake.adsb_noise.7]
pos_sigma_m = 8.0
alt_sigma_m = 10.0
vel_sigma_mps = 1.0
[intake.mavlink_noise]
pos_sigma_m = 1.0
alt_sigma_m = 1.0
vel_sigma_mps = 0.2
[tracking]
accel_psd_m2ps3 = 0.05
vert_accel_psd_m2ps3 = 0.1
[tracking.accel_psd_by_emitter]
7 = 0.3
"""


def _truth_at(records: list[dict], times: np.ndarray, time_unix: float) -> dict[str, np.ndarray]:
    """Intruder horizontal ENU positions linearly interpolated to ``time_unix``."""
    k = int(np.searchsorted(times, time_unix))
    assert 0 < k < len(times), f"snapshot at {time_unix} outside the truth file"
    a, b = records[k - 1], records[k]
    w = (time_unix - times[k - 1]) / (times[k] - times[k - 1])
    out = {}
    for tid in set(a["intruders"]) & set(b["intruders"]):
        pa = np.array(a["intruders"][tid]["enu_m"][:2])
        pb = np.array(b["intruders"][tid]["enu_m"][:2])
        out[tid] = (1.0 - w) * pa + w * pb
    return out


def _track_en(track: dict) -> np.ndarray:
    e, n, _ = pymap3d.geodetic2enu(track["lat"], track["lon"], 0.0, HOME[0], HOME[1], 0.0)
    return np.array([e, n])


def _nees(track: dict, truth_en: np.ndarray) -> float:
    err = truth_en - _track_en(track)
    return float(err @ np.linalg.solve(np.array(track["cov_en_m2"]), err))


def _lockstep_snapshots(
    sim, config_text: str, seconds: float, every_s: float, on_snapshot=None
) -> list[dict]:
    """Snapshots every ``every_s`` sim seconds for ``seconds``; ``on_snapshot(service, snap)``
    runs after each, in lock-step (the sim waits)."""
    cfg = config_from_dict(tomllib.loads(config_text))
    cfg.link.connect = f"udpout:127.0.0.1:{sim.port}"
    cfg.intake.reference = HOME_ARG
    timebase = LockstepTimebase()
    link = MavLink(cfg.link, timebase)
    timebase.bind(link)
    link.open().start()
    try:
        link.wait_autopilot(10.0)
        service = TrafficService(cfg, link)
        snaps = []
        while timebase.monotonic() < seconds:
            timebase.sleep(every_s)
            snaps.append(service.snapshot())
            if on_snapshot is not None:
                on_snapshot(service, snaps[-1])
        timebase.sleep(0.5)  # the truth file goes on a little past the last snapshot
        return snaps
    finally:
        link.close()


def test_tracks_match_truth_within_three_sigma(start_sim, tmp_path):
    traffic = tmp_path / "traffic.json"
    traffic.write_text(json.dumps(TRAFFIC))
    truth = tmp_path / "truth.jsonl"
    sim = start_sim("--lockstep", "--traffic", str(traffic), "--truth", str(truth),
                    "--seed", "4")  # fmt: skip
    snaps = _lockstep_snapshots(sim, CONFIG, 40.0, 0.25)
    sim.stop()

    records = [json.loads(line) for line in truth.read_text().splitlines()]
    times = np.array([r["time_unix"] for r in records])
    final = snaps[-1]
    assert final["reference"] == {"lat": HOME[0], "lon": HOME[1], "alt": HOME[2]}
    assert final["counters"]["accepted"] > 100
    assert not {"malformed", "internal_error"} & set(final["counters"]["dropped"])

    truth_now = _truth_at(records, times, final["time_unix"])
    ids = {t["id"] for t in final["tracks"]}
    assert ids == set(truth_now) == {"icao:4840D6", "icao:7C6DB2", "icao:A1B2C3", "sysid:7"}
    report = []
    for track in final["tracks"]:
        nees = _nees(track, truth_now[track["id"]])
        err = float(np.linalg.norm(truth_now[track["id"]] - _track_en(track)))
        sigma = float(np.sqrt(np.linalg.eigvalsh(np.array(track["cov_en_m2"])).max()))
        report.append(f"{track['id']}: error {err:.1f} m, 1-sigma {sigma:.1f} m, NEES {nees:.2f}")
        assert track["last_update_unix"] <= final["time_unix"]
    print("\n".join(report))
    for track in final["tracks"]:
        assert _nees(track, truth_now[track["id"]]) <= CHI2_2DOF_3SIGMA, "\n".join(report)

    inside = total = 0
    all_nees = []
    for snap in snaps[8:]:  # from 2 s on: every track has had a few reports
        truth_snap = _truth_at(records, times, snap["time_unix"])
        for track in snap["tracks"]:
            assert track["id"] in truth_snap, f"ghost track {track['id']}"
            nees = _nees(track, truth_snap[track["id"]])
            all_nees.append(nees)
            inside += nees <= CHI2_2DOF_3SIGMA
            total += 1
    print(f"snapshots: {inside}/{total} within 3 sigma, mean NEES {np.mean(all_nees):.2f}")
    assert total >= 400
    assert inside >= 0.97 * total


HOSTILE_TRAFFIC = {
    "intruders": [
        {"kind": "adsb", "icao": "4840D6", "emitter_type": 14, "start_enu_m": [800.0, 750.0, 40.0],
         "vel_enu_mps": [-5.0, 0.0, 0.0], "accel_psd": 0.05, "rate_hz": 1.0, "pos_noise_m": 5.0,
         "alt_noise_m": 5.0, "vel_noise_mps": 0.5, "stale_prob": 0.0},
        {"kind": "adsb", "icao": "7C6DB2", "emitter_type": 14,
         "start_enu_m": [-1000.0, 450.0, 60.0],
         "vel_enu_mps": [0.0, 8.0, 0.0], "accel_psd": 0.05, "rate_hz": 1.0, "pos_noise_m": 5.0,
         "alt_noise_m": 5.0, "vel_noise_mps": 0.5, "stale_prob": 0.0},
        {"kind": "adsb", "icao": "A1B2C3", "emitter_type": 14, "start_enu_m": [0.0, -1100.0, 50.0],
         "vel_enu_mps": [0.0, 10.0, 0.0], "start_s": 8.0, "rate_hz": 1.0, "pos_noise_m": 5.0,
         "alt_noise_m": 5.0, "vel_noise_mps": 0.5, "stale_prob": 0.0},
    ]
}  # fmt: skip
SPOOFED = "icao:4840D6"
SPOOF_START_S, SPOOF_OFFSET_M = 6.0, 500.0


def test_a_flood_and_a_spoof_push_no_real_aircraft_out(start_sim, tmp_path):
    """150 single-shot invented addresses per second within 200 m of the ownship, for 20 sim s,
    and from 6 s a second transmitter claiming one real aircraft's address 500 m east of it.
    Two real aircraft about 1.1 km away, and a third that first reports 8 s into the flood, all
    at 1 Hz (ArduPilot forwards its traffic list at about 1 Hz: the slowest confirmation).
    Every real aircraft is confirmed within 2.5 s of being first seen and keeps its confirmed
    track; in every snapshot no invented address is confirmed or a planning obstacle; the
    tentative pool stays within its bound. The real tracks stay within 3 sigma of the truth; the
    spoofed reports are gated and counted, and the spoofer's own hypothesis (``#2``) sits at the
    place it claims (it is avoided too: nothing tells which transmitter is the aircraft)."""
    traffic = tmp_path / "traffic.json"
    traffic.write_text(json.dumps(HOSTILE_TRAFFIC))
    truth = tmp_path / "truth.jsonl"
    faults = f"flood=150:200,spoof=4840D6:{SPOOF_START_S}:{SPOOF_OFFSET_M}"
    sim = start_sim("--lockstep", "--traffic", str(traffic), "--truth", str(truth),
                    "--seed", "5", "--faults", faults)  # fmt: skip
    pictures = []

    def picture(service, snap):
        pic = service.manager.picture(service.link.clock.now_s(), 60.0, radius_m=50.0)
        pictures.append((snap["time_unix"], pic, len(snap["tentative"])))

    snaps = _lockstep_snapshots(sim, CONFIG, 20.0, 0.5, picture)
    sim.stop()

    records = [json.loads(line) for line in truth.read_text().splitlines()]
    times = np.array([r["time_unix"] for r in records])
    t0 = records[0]["time_unix"] - records[0]["t_sim_s"]
    real = ("icao:4840D6", "icao:7C6DB2", "icao:A1B2C3")
    allowed = set(real) | {SPOOFED + "#2"}
    final = snaps[-1]
    counters = final["counters"]
    print(f"counters: {counters}")
    assert counters["tracks"]["evicted"] > 100  # the flood filled the tentative pool
    assert counters["dropped"].get("gate", 0) >= 12  # 14 spoofed reports in 14 s
    seen_s: dict[str, float] = {}  # first snapshot showing the aircraft, tentative or not
    confirmed_s: dict[str, float] = {}
    checked = inside = 0
    for (time_unix, pic, n_tentative), snap in zip(pictures, snaps, strict=True):
        t_sim = time_unix - t0
        assert n_tentative <= TrackingConfig().max_tentative
        assert pic.track_ids <= allowed, sorted(pic.track_ids - allowed)[:5]
        assert len(pic.obstacles) + len(pic.set_aside) == len(pic.track_ids)
        truth_snap = _truth_at(records, times, time_unix)
        tracks = {t["id"]: t for t in snap["tracks"]}
        shown = set(tracks) | {t["id"] for t in snap["tentative"]}
        for tid in real:
            if tid in shown:
                seen_s.setdefault(tid, t_sim)
            if tid in pic.track_ids:
                confirmed_s.setdefault(tid, t_sim)
            elif tid in confirmed_s:
                raise AssertionError(f"{tid} lost its confirmed track at t={t_sim:.1f} s")
            if tid in confirmed_s:
                checked += 1
                inside += _nees(tracks[tid], truth_snap[tid]) <= CHI2_2DOF_3SIGMA
        if t_sim >= SPOOF_START_S + 3.0:
            fake = tracks[SPOOFED + "#2"]
            offset = _track_en(fake) - truth_snap[SPOOFED]
            assert np.linalg.norm(offset - [SPOOF_OFFSET_M, 0.0]) < 30.0, offset
    delays = {tid: confirmed_s[tid] - seen_s[tid] for tid in real}
    print(f"confirmed after first seen (s, 0.5 s snapshots): {delays}")
    assert all(d <= 2.5 for d in delays.values())  # 3 reports at 1 Hz: 2 s
    print(f"real tracks within 3 sigma: {inside}/{checked}")
    assert checked >= 90
    assert inside >= 0.97 * checked
    truth_now = _truth_at(records, times, final["time_unix"])
    for track in final["tracks"]:
        if track["id"] in real:
            assert _nees(track, truth_now[track["id"]]) <= CHI2_2DOF_3SIGMA


def test_a_recorded_helicopter_replayed_over_mavlink_is_tracked_within_its_bounds(
    start_sim, tmp_path
):
    """A real air-ambulance helicopter (tests/data/adsb/, REGA over Zurich) replayed through the
    sim as ADSB_VEHICLE at its recorded times (the PX4 flavour, which forwards every report;
    ArduPilot's ~1 Hz forwarding drops some of a 1 Hz recording's), placed 1.5 km from home,
    tracked with the default configuration for 120 sim s. It is confirmed within 2.5 s of its
    first report and keeps its track; the planner's prediction of it (the picture's obstacle,
    the calibrated rotorcraft model) holds the recorded position 10 s later inside its 99 %
    ellipse at least 97 % of the time (NIS against the recording, which is itself 10 m noisy:
    report covariance added)."""
    traffic = tmp_path / "traffic.json"
    recording = REPO / "tests" / "data" / "adsb" / "ambulances_rega_zh.json.gz"
    traffic.write_text(json.dumps({"intruders": [
        {"kind": "replay", "recording": str(recording), "from_s": 60.0,
         "start_enu_m": [-1000.0, 1200.0, 40.0], "start_s": 2.0},
    ]}))  # fmt: skip
    truth = tmp_path / "truth.jsonl"
    sim = start_sim("--lockstep", "--flavor", "px4", "--traffic", str(traffic), "--truth",
                    str(truth), "--seed", "6")  # fmt: skip
    pictures = []

    def picture(service, snap):
        now = service.link.clock.now_s()
        # The ownship's band: up to 200 m, so that the altitude rule keeps the helicopter
        # (it climbs 140 m in this window).
        pictures.append((snap["time_unix"], service.manager.picture(now, 30.0, (0.0, 200.0))))

    snaps = _lockstep_snapshots(sim, "", 120.0, 0.5, picture)
    sim.stop()
    records = [json.loads(line) for line in truth.read_text().splitlines()]
    times = np.array([r["time_unix"] for r in records])
    tid = "icao:4B43AC"
    first = next(i for i, s in enumerate(snaps) if any(t["id"] == tid for t in s["tentative"]
                                                       + s["tracks"]))  # fmt: skip
    confirmed = next(i for i, s in enumerate(snaps) if any(t["id"] == tid for t in s["tracks"]))
    print(f"confirmed {0.5 * (confirmed - first):.1f} s after first seen")
    assert confirmed - first <= 5
    inside = total = 0
    r = 10.0**2 * np.eye(2)  # the intake's rotorcraft report noise
    for time_unix, pic in pictures[confirmed:]:
        assert tid in pic.track_ids, f"lost at {time_unix}"
        if time_unix + 10.0 > times[-1]:
            break
        (obstacle,) = [o for o in pic.obstacles if o.name == tid]
        mean, cov = obstacle.predict(np.array([10.0]))
        err = _truth_at(records, times, time_unix + 10.0)[tid] - mean[0]
        inside += float(err @ np.linalg.solve(cov[0] + r, err)) <= 9.21
        total += 1
    print(f"10 s predictions within the 99 % ellipse: {inside}/{total}")
    assert total >= 150 and inside >= 0.97 * total


def test_track_cli_writes_every_track_in_real_time(start_sim, tmp_path):
    """The real-time smoke test: ``ccrrt track`` as a user runs it, against the sim at 5x."""
    traffic = tmp_path / "traffic.json"
    traffic.write_text(json.dumps(TRAFFIC))
    config = tmp_path / "ccrrt.toml"
    config.write_text(CONFIG)
    out_json = tmp_path / "tracks.json"
    sim = start_sim("--speedup", "5", "--traffic", str(traffic), "--seed", "4")
    cmd = [
        sys.executable, "-m", "companion.cli", "track", "--connect",
        f"udpout:127.0.0.1:{sim.port}", "--duration", "4", "--json", str(out_json),
        "--config", str(config), "--reference", HOME_ARG, "--quiet",
    ]  # fmt: skip
    result = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    sim.stop()
    assert result.returncode == 0, result.stderr
    final = json.loads(out_json.read_text())
    assert set(final) == {"reference", "time_unix", "counters", "tracks", "tentative"}
    assert set(final["counters"]) == {"accepted", "dropped", "tracks"}
    assert not {"malformed", "internal_error"} & set(final["counters"]["dropped"])
    assert {t["id"] for t in final["tracks"]} == {
        "icao:4840D6", "icao:7C6DB2", "icao:A1B2C3", "sysid:7"
    }  # fmt: skip
    for track in final["tracks"]:
        assert set(track) == {"id", "lat", "lon", "alt_m", "enu_m", "vel_enu_mps",
                              "cov_en_m2", "last_update_unix"}  # fmt: skip
