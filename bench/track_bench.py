"""Traffic intake + tracking throughput, and the cost of one planning pass's predictions.

    python bench/track_bench.py [--intruders 500] [--rate-hz 2] [--seconds 30] [--times 50]

1. Intake + update: ``--seconds`` of traffic from ``--intruders`` ADS-B aircraft at ``--rate-hz``
   each, pre-encoded as MAVLink 2 ADSB_VEHICLE bytes (from the autopilot's sysid), fed through the
   real path: pymavlink parsing, the link's dispatch (``MavLink._handle``), intake validation and
   geodesy, the track manager and one filterpy ``KalmanFilter`` predict+update per report. Socket
   I/O is left out (the bytes are handed to the link's parser). The vehicle clock is driven by a
   simulated monotonic time advancing with the traffic, so reports carry their true spacing.
   Target: >= 20 000 messages/s. Also printed, cumulatively: parsing alone, + the link's dispatch,
   + intake validation and ENU conversion (tracking replaced by a sink), so the cost of each
   stage is the difference between consecutive lines.
2. Prediction pass: every track's horizontal mean and covariance at ``--times`` future times, the
   vectorised ``TrackManager.predict_horizontal`` against two references measured in the same run:
   the naive loop of ``filterpy.kalman.predict`` per (track, time), and the planner's own
   ``ConstantVelocityObstacle.predict`` per obstacle (after ``to_obstacle``). Target: < 5 ms.

Prints the figures; timings are the best of ``--repeat`` runs (wall clock, perf_counter).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import argparse
import math
import time

import numpy as np
from filterpy.kalman import predict as kf_predict
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import CompanionConfig, LinkConfig
from companion.geodesy import EnuFrame
from companion.mavlink.link import MavLink
from companion.mavlink.timebase import WallTimebase
from companion.traffic.measurement import Measurement
from companion.traffic.service import TrafficService
from companion.traffic.track_manager import TrackManager
from companion.traffic.tracking import (
    HORIZONTAL,
    cv_transition,
    process_noise,
    process_noise_blocks,
)

HOME = (-35.363261, 149.165230, 584.0)


class SimTime(WallTimebase):
    """A timebase the bench advances with the traffic it feeds."""

    def __init__(self) -> None:
        self.t = 0.0

    def monotonic(self) -> float:
        return self.t


def encode_traffic(n: int, rate_hz: float, seconds: float, seed: int) -> list[tuple[float, bytes]]:
    """(send time s, MAVLink 2 bytes) of ADSB_VEHICLE reports, time-ordered."""
    rng = np.random.default_rng(seed)
    frame = EnuFrame(*HOME)
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    pos0 = np.column_stack([rng.uniform(-10000, 10000, (n, 2)), rng.uniform(50, 500, n)])
    speed = rng.uniform(10, 60, n)
    hdg = rng.uniform(0, 2 * np.pi, n)
    vel = np.column_stack([speed * np.sin(hdg), speed * np.cos(hdg), np.zeros(n)])
    phase = rng.uniform(0, 1.0 / rate_hz, n)
    out = []
    for k in range(int(seconds * rate_hz)):
        t = k / rate_hz + phase
        pos = pos0 + vel * t[:, None] + rng.normal(0, 5.0, (n, 3))
        lla = frame.to_lla(pos)
        for i in range(n):
            msg = enc.adsb_vehicle_encode(
                0x100000 + i,
                int(lla[i, 0] * 1e7),
                int(lla[i, 1] * 1e7),
                1,
                int(lla[i, 2] * 1e3),
                int(math.degrees(hdg[i]) * 100) % 36000,
                int(speed[i] * 100),
                0,
                b"BENCH",
                14,
                1,
                0x1FF,
                0,
            )
            out.append((float(t[i]), msg.pack(enc)))
    out.sort(key=lambda item: item[0])
    return out


def ownship_bytes(time_boot_ms: int) -> bytes:
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = enc.heartbeat_encode(2, 3, 0x59, 0, 3).pack(enc)
    gp = enc.global_position_int_encode(
        time_boot_ms, int(HOME[0] * 1e7), int(HOME[1] * 1e7), int(HOME[2] * 1e3), 0, 0, 0, 0, 0
    ).pack(enc)
    return hb + gp


class _NoTracking(TrackManager):
    """A track manager that accepts every measurement and keeps nothing (stage timing only)."""

    def ingest(self, meas: Measurement) -> str | None:
        return None


def run_intake(
    traffic: list[tuple[float, bytes]], stage: str = "full"
) -> tuple[float, TrafficService, MavLink]:
    """Feed the traffic through the link; ``stage``: "dispatch" (no subscribers), "intake"
    (validation + geodesy, no tracking) or "full"."""
    sim_t = SimTime()
    cfg = CompanionConfig()
    cfg.tracking.max_tracks = 1000
    cfg.intake.reference = ",".join(map(str, HOME))
    link = MavLink(LinkConfig(connect="udpin:127.0.0.1:0"), sim_t)
    link.open()
    service = None
    if stage != "dispatch":
        service = TrafficService(cfg, link)
        if stage == "intake":
            service.intake.manager = _NoTracking(cfg.tracking)
    parser = link._conn.mav
    for msg in parser.parse_buffer(ownship_bytes(0)) or []:
        link._handle(msg)
    start = time.perf_counter()
    for t_s, data in traffic:
        sim_t.t = t_s
        msg = parser.parse_char(data)
        link._handle(msg)
    elapsed = time.perf_counter() - start
    link.close()
    return elapsed, service, link


def parse_only(traffic: list[tuple[float, bytes]]) -> float:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    start = time.perf_counter()
    for _, data in traffic:
        parser.parse_char(data)
    return time.perf_counter() - start


def best_of(fn, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--intruders", type=int, default=500)
    ap.add_argument("--rate-hz", type=float, default=2.0)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--times", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()

    traffic = encode_traffic(args.intruders, args.rate_hz, args.seconds, args.seed)
    n = len(traffic)
    print(f"intake: {n} ADSB_VEHICLE messages, {args.intruders} intruders at {args.rate_hz} Hz")
    t_parse = min(parse_only(traffic) for _ in range(3))
    t_dispatch = min(run_intake(traffic, "dispatch")[0] for _ in range(3))
    t_validate = min(run_intake(traffic, "intake")[0] for _ in range(3))
    runs = [run_intake(traffic) for _ in range(3)]
    elapsed, service, link = min(runs, key=lambda r: r[0])
    c = service.intake.counters
    print(f"  pymavlink parse only:     {n / t_parse:9.0f} msg/s ({1e6 * t_parse / n:.1f} us/msg)")
    print(
        f"  + link dispatch:          {n / t_dispatch:9.0f} msg/s"
        f" ({1e6 * t_dispatch / n:.1f} us/msg)"
    )
    print(
        f"  + intake validation/ENU:  {n / t_validate:9.0f} msg/s"
        f" ({1e6 * t_validate / n:.1f} us/msg)"
    )
    print(
        f"  full path (best of 3):    {n / elapsed:9.0f} msg/s ({1e6 * elapsed / n:.1f} us/msg)"
        f"   target >= 20000 msg/s"
    )
    print(
        f"  accepted {c.accepted}, dropped {dict(c.dropped)}, tracks {len(service.manager)},"
        f" link dispatch errors {link.counters.dispatch_errors}"
    )

    manager = service.manager
    # The live filters (the manager hands out copies): the naive loop below predicts with them.
    tracks = list(manager._tracks.values())
    t_now = max(tr.t_s for tr in tracks)
    times = t_now + np.linspace(0.0, 60.0, args.times)
    k = len(tracks)
    print(f"prediction pass: {k} tracks x {args.times} times")

    t_vec = best_of(lambda: manager.predict_horizontal(times), args.repeat)

    blocks = [
        process_noise_blocks(tr.predict_accel_psd_m2ps3, tr.vert_accel_psd_m2ps3) for tr in tracks
    ]

    def naive_filterpy() -> None:
        for tr, q_blocks in zip(tracks, blocks, strict=True):
            for t in times:
                dt = t - tr.t_s
                kf_predict(tr.kf.x, tr.kf.P, cv_transition(dt), process_noise(dt, q_blocks))

    def per_obstacle() -> None:
        for tr in tracks:
            tr.to_obstacle(t_now).predict(times - t_now)

    t_naive = best_of(naive_filterpy, max(1, args.repeat // 3))
    t_obst = best_of(per_obstacle, args.repeat)
    print(f"  vectorised (numpy, all tracks):   {1e3 * t_vec:8.2f} ms   target < 5 ms")
    print(f"  per-obstacle planner predict:     {1e3 * t_obst:8.2f} ms   ({t_obst / t_vec:.0f}x)")
    print(f"  naive filterpy predict loop:      {1e3 * t_naive:8.2f} ms   ({t_naive / t_vec:.0f}x)")

    ids, means, covs = manager.predict_horizontal(times)
    tr = tracks[len(tracks) // 2]
    j = ids.index(tr.track_id)
    ref = tr.predict(times[-1])
    assert np.allclose(means[j, -1], ref.pos_enu_m[:2])
    assert np.allclose(covs[j, -1], ref.state_cov[np.ix_(HORIZONTAL, HORIZONTAL)][:2, :2])
    print("  (vectorised results checked against Track.predict)")


if __name__ == "__main__":
    main()
