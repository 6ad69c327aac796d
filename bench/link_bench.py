"""Does planning (or compiling) ever keep the MAVLink receive thread waiting?

    python bench/link_bench.py [--seconds 8] [--rate 2000] [--flood 20000]

A sender process (its own interpreter) plays an autopilot over loopback UDP: HEARTBEAT at 1 Hz,
its GLOBAL_POSITION_INT at 10 Hz, and ADSB_VEHICLE reports of 200 aircraft. The companion side
(this process) runs the link, intake and tracking on the receive thread, as ``ccrrt companion``
does, and records when each message was handled. Measured, for each plan executor
(``planning.executor``: "inline" in this process, "process" in a worker):

* **cold start**: an empty numba cache (``NUMBA_CACHE_DIR`` in a fresh folder), from launch: the
  kernels compile before the link starts, then the executor starts and plans back to back;
* **continuous planning**: a warm cache, 20 intruders crossing the route, plans back to back at
  the companion's full budget (``planning.time_budget_s``), ``--seconds`` long.

Printed per run: the longest gap between two consecutive messages handled by the link (and the
99th percentile) while ``--rate`` messages/s arrive (nominal gap 1/rate), and then the intake
throughput while planning goes on: ``--flood`` ADS-B messages/s sent, the number accepted per
second (as many aircraft as give each a report every 0.2 s, so none is rate-limited).
Targets: longest gap at most 50 ms; at least 5 000 ADS-B messages/s accepted.
Each figure comes from a run of its own (a subprocess), on the wall clock.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import argparse
import json
import math
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HOME = (-35.363261, 149.165230, 584.0)
FLOOD_SPACING_S = 0.2  # each aircraft reported every 0.2 s in the flood (5 Hz, realistic)


def sender(port: int, seconds: float, rate: float) -> None:
    """The autopilot side: sends for ``seconds`` at ``rate`` ADS-B messages/s in all, from as
    many aircraft as it takes to report each every FLOOD_SPACING_S (never rate-limited)."""
    n_aircraft = max(200, int(rate * FLOOD_SPACING_S))
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                      source_component=1)  # fmt: skip
    mav = conn.mav
    rng = np.random.default_rng(0)
    lat0, lon0 = HOME[0] * 1e7, HOME[1] * 1e7
    offs = rng.uniform(-5e4, 5e4, (n_aircraft, 2))
    t0 = time.monotonic()
    n = 0
    next_hb = next_pos = 0.0
    while True:
        now = time.monotonic() - t0
        if now > seconds:
            break
        boot_ms = int(now * 1000)
        if now >= next_hb:
            next_hb += 1.0
            mav.heartbeat_send(2, 3, 0x59, 0, 4)
        if now >= next_pos:
            next_pos += 0.1
            mav.global_position_int_send(boot_ms, int(lat0), int(lon0), int(HOME[2] * 1000),
                                         30000, 0, 0, 0, 0)  # fmt: skip
        due = int(now * rate)
        while n < due:
            i = n % n_aircraft
            k = n // n_aircraft
            # North at 1.67 m/s (30 degE7 per 0.2 s), as its velocity fields say.
            mav.adsb_vehicle_send(0x200000 + i, int(lat0 + offs[i, 0] + 30 * k),
                                  int(lon0 + offs[i, 1]), 1, 614000, 0, 167, 0, b"BENCH",
                                  14, 0, 0x1BF, 1200)  # fmt: skip
            n += 1
        time.sleep(0.0005)
    conn.close()


def crossing_problem(n: int = 20):
    from planner.obstacles import ConstantVelocityObstacle

    rng = np.random.default_rng(1)
    return [
        ConstantVelocityObstacle(
            np.array([rng.uniform(500, 1500), rng.uniform(100, 1500), -15.0, rng.normal(0, 1)]),
            np.eye(4) * 25.0,
            -0.5,
            0.05,
            radius=50.0,
            name=f"x{k}",
            manoeuvre_sigma_mps=3.0,
            manoeuvre_tau_s=10.0,
            cov_cap_s=15.0,
        )  # fmt: skip
        for k in range(n)
    ]


def companion_side(executor: str, seconds: float, rate: float, flood: float) -> dict:
    """This process's part of one run (see the module docstring); returns its figures."""
    t_launch = time.perf_counter()
    from companion.config import CompanionConfig, PlanningConfig
    from companion.guidance.executor import make_executor
    from companion.mavlink.link import MavLink
    from companion.traffic.service import TrafficService
    from companion.traffic.tracking import exercise_kernels
    from planner.warmup import warm_up

    warm = warm_up(announce=None, extra=exercise_kernels)  # before the link, as the companion
    cfg = CompanionConfig()
    cfg.link.connect = "udpin:127.0.0.1:0"
    cfg.intake.reference = ",".join(map(str, HOME))
    cfg.tracking.max_tracks = int(flood * FLOOD_SPACING_S) + 500
    link = MavLink(cfg.link).open()
    handled: list[float] = []
    link.subscribe(None, lambda _m: handled.append(time.perf_counter()))
    service = TrafficService(cfg, link)
    link.start()
    figures: dict = {"executor": executor, "warm_up_s": round(warm, 2)}

    def send(seconds_: float, rate_: float) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, __file__, "--sender", str(link.local_port),
                                 str(seconds_), str(rate_)])  # fmt: skip

    def gaps(t_from: float, t_to: float) -> tuple[float, float]:
        ts = np.array([t for t in handled if t_from <= t <= t_to])
        d = np.diff(ts) if len(ts) > 2 else np.array([math.inf])
        return float(d.max() * 1e3), float(np.percentile(d, 99) * 1e3)

    plans = 0
    stop = threading.Event()

    def planner_loop(ex) -> None:
        nonlocal plans
        pcfg = PlanningConfig()
        obstacles = crossing_problem()
        while not stop.is_set():
            ex.plan(np.zeros(2), np.array([0.0, 1500.0]), [(0.0, obstacles)], pcfg, plans)
            plans += 1

    proc = send(seconds + 3.0, rate)
    t0 = time.perf_counter()
    ex = make_executor(executor)  # the worker process starts (loads the kernels) meanwhile
    figures["executor_start_s"] = round(time.perf_counter() - t0, 2)
    planning = threading.Thread(target=planner_loop, args=(ex,), daemon=True)
    planning.start()
    time.sleep(seconds)
    figures["from_launch_s"] = round(t0 - t_launch, 2)
    figures["max_gap_ms"], figures["p99_gap_ms"] = gaps(t0 + 0.5, t0 + seconds)
    proc.wait()
    before = service.intake.counters.accepted
    t1 = time.perf_counter()
    proc = send(4.0, flood)
    proc.wait()
    time.sleep(0.3)
    figures["intake_per_s"] = round((service.intake.counters.accepted - before) /
                                    (time.perf_counter() - t1 - 0.3))  # fmt: skip
    stop.set()
    planning.join()
    figures["plans"] = plans
    ex.close()
    link.close()
    return figures


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--sender":
        sender(int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]))
        return 0
    if len(sys.argv) > 1 and sys.argv[1] == "--run":
        print(json.dumps(companion_side(sys.argv[2], *map(float, sys.argv[3:6]))))
        return 0
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--rate", type=float, default=2000.0)
    p.add_argument("--flood", type=float, default=20000.0)
    args = p.parse_args()
    rows = []
    for cold in (True, False):
        for executor in ("inline", "process"):
            env = dict(os.environ)
            with tempfile.TemporaryDirectory() as tmp:
                if cold:
                    env["NUMBA_CACHE_DIR"] = str(Path(tmp) / "numba")
                out = subprocess.run(
                    [sys.executable, __file__, "--run", executor, str(args.seconds),
                     str(args.rate), str(args.flood)],
                    env=env, capture_output=True, text=True, timeout=900,
                )  # fmt: skip
            if out.returncode != 0:
                print(out.stderr[-3000:])
                return 1
            fig = json.loads(out.stdout.strip().splitlines()[-1])
            fig["start"] = "cold" if cold else "warm"
            rows.append(fig)
            print(json.dumps(fig), flush=True)
    print()
    print("| start | executor | warm-up s | longest gap ms | p99 gap ms | plans | ADS-B in/s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['start']} | {r['executor']} | {r['warm_up_s']} | {r['max_gap_ms']:.1f} | "
              f"{r['p99_gap_ms']:.2f} | {r['plans']} | {r['intake_per_s']} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
