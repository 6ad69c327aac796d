"""Replan latency and mission upload time on loopback, against the simulated autopilot.

1. Replan latency: for every replan set off by traffic, from the traffic report that made the
   mission unsafe to the MISSION_ACK of the new, checked mission (wall clock, as the companion
   logs it: ``report_to_ack_ms``, timed from the first report accepted since the last check that
   passed, so it is never shorter than the true figure). The sim flies a 3 km route with 12
   harmless intruders and 8 conflicting ones that appear one after another (20 in all);
   ``--runs`` flights with different random seeds pool their samples. ``--mixtures on off``
   flies each seed with the tracker's straight-and-turning mixtures (``tracking.mixture``) and
   without, in turn; ``--circling`` makes the harmless intruders circle (6 deg/s), so that
   with mixtures on they are mixture obstacles.
2. Upload of a 30-item mission: ccrrt's mission client next to the plain pymavlink test client
   (sitl_tests/mav_client.py) in the same run.

    python bench/replan_bench.py [--speedup 5] [--runs 6] [--seed 0] [--uploads 30] [--events FILE]
                                 [--risk-models halfplane ellipse] [--mixtures on off]
                                 [--circling]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

# The plain pymavlink test client (sitl_tests/mav_client.py) is not installed with the package:
# it is read from the checkout, as `python bench/replan_bench.py` is run from one.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from companion.apps.demo import DEFAULT_HOME, start_sim  # noqa: E402
from companion.config import CompanionConfig, PlanningConfig  # noqa: E402
from companion.geodesy import EnuFrame  # noqa: E402
from companion.guidance.events import event_json  # noqa: E402
from companion.guidance.runner import Companion  # noqa: E402
from companion.mavlink.link import MavLink  # noqa: E402
from companion.mavlink.mission_client import MissionClient  # noqa: E402
from companion.mavlink.mission_items import build_mission  # noqa: E402
from planner.chance import RISK_MODELS  # noqa: E402
from sitl_tests.mav_client import Client, waypoint_items  # noqa: E402

CRUISE_MPS = 10.0
TAKEOFF_S = 14.0
PREDICT_Q = 0.05


def traffic(n_benign: int = 12, n_conflict: int = 8, circling: bool = False) -> dict:
    """Harmless intruders far to the sides (``circling``: in left turns of 6 deg/s, 76 m
    radius, 1.5-2 km to the sides); conflicting ones that appear ahead of the vehicle."""
    intruders = []
    for k in range(n_benign):
        side = 1.0 if k % 2 else -1.0
        intruders.append(
            {
                "kind": "adsb",
                "icao": f"{0xB00000 + k:06X}",
                "emitter_type": 14,
                # Circling ones within the autopilot's ADSB_LIST_RADIUS (2 km), so they are
                # obstacles: far enough to the side to leave the route alone.
                "start_enu_m": [
                    side * ((1500.0 if circling else 5000.0) + 40.0 * k),
                    300.0 * k,
                    30.0,
                ],  # fmt: skip
                "vel_enu_mps": [0.0, 8.0, 0.0],
                "rate_hz": 1.0,
                "pos_noise_m": 5.0,
                **(
                    {"turns": [{"t_s": 0.0, "rate_dps": 6.0, "duration_s": 1e6}]}
                    if circling
                    else {}
                ),
            }
        )
    for k in range(n_conflict):
        # Appears 600 m to one side of the route, 400 m ahead of where the vehicle should be,
        # crossing at 15 m/s: it reaches the route when the vehicle would (40 s later). Sides
        # alternate, so detours do not pile up on one side.
        t_k = 25.0 + 25.0 * k
        side = 1.0 if k % 2 == 0 else -1.0
        north = CRUISE_MPS * (t_k - TAKEOFF_S) + 400.0
        intruders.append(
            {
                "kind": "adsb",
                "icao": f"{0xC00000 + k:06X}",
                "emitter_type": 14,
                "start_enu_m": [side * (600.0 + 15.0 * t_k), north, 30.0],
                "vel_enu_mps": [-side * 15.0, 0.0, 0.0],
                "start_s": t_k,
                "stop_s": t_k + 60.0,
                "rate_hz": 1.0,
                "pos_noise_m": 5.0,
            }
        )
    return {"intruders": intruders}


def replan_latencies(
    speedup: float,
    workdir: Path,
    seed: int,
    risk_model: str,
    events_file: str | None = None,
    mixture: bool = False,
    circling: bool = False,
) -> tuple[list[float], dict]:
    (workdir / "traffic.json").write_text(json.dumps(traffic(circling=circling)))
    home = ",".join(str(x) for x in DEFAULT_HOME)
    sim, port = start_sim(
        [
            "--flavor",
            "ardupilot",
            f"--home={home}",
            "--speedup",
            str(speedup),
            "--traffic",
            str(workdir / "traffic.json"),
            "--seed",
            str(seed),
        ],
        workdir,
    )
    try:
        cfg = CompanionConfig()
        # The bench's intruders fly straight lines: predict them with a small q (m^2/s^3).
        cfg = replace(
            cfg,
            link=replace(cfg.link, connect=f"udpout:127.0.0.1:{port}"),
            tracking=replace(cfg.tracking, predict_accel_psd_m2ps3=PREDICT_Q, mixture=mixture),
            loop=replace(cfg.loop, fly=True, max_duration_s=600.0 / speedup + 20),
            planning=replace(cfg.planning, seed=1000 * seed, risk_model=risk_model),
        )
        lat, lon, _ = EnuFrame(*DEFAULT_HOME).to_lla(np.array([0.0, 3000.0, 0.0]))
        companion = Companion(cfg, (float(lat), float(lon), 30.0))
        stats = companion.run()
        events = companion.events.events
        if events_file:
            Path(events_file).write_text("".join(event_json(e) + "\n" for e in events))
    finally:
        sim.stop()
    replans = [e for e in events if e["event"] == "replan"]
    mixtures = [
        sum(o.get("type") == "mixture" for o in e["obstacles_used"])
        for e in events
        if e["event"] == "plan" and "obstacles_used" in e
    ]
    info = {
        "mixture_obstacles_per_plan": max(mixtures, default=0),
        "replans": stats.replans,
        "reached_goal": stats.reached_goal,
        "no_path": stats.no_path,
        "waits_s": [round(e["wait_s"], 1) for e in replans],
        "trigger_to_ack_ms": [round(e["since_trigger_ms"], 1) for e in replans],
    }
    latencies = list(zip(stats.report_to_ack_ms, stats.report_to_ack_attempts, strict=True))
    return latencies, info


def upload_times(n_uploads: int, workdir: Path) -> tuple[list[float], list[float]]:
    home = ",".join(str(x) for x in DEFAULT_HOME)
    sim, port = start_sim(["--flavor", "ardupilot", f"--home={home}"], workdir)
    ours, ref = [], []
    try:
        cfg = CompanionConfig()
        link = MavLink(replace(cfg.link, connect=f"udpout:127.0.0.1:{port}")).open().start()
        link.wait_autopilot(10.0)
        path = np.column_stack([np.linspace(0, 500, 27), np.linspace(0, 800, 27)])
        mission = build_mission(
            path, EnuFrame(*DEFAULT_HOME), DEFAULT_HOME, 30.0, 10.0, 3.0, "land", "ardupilot", True
        )
        assert len(mission.items) == 30
        client = MissionClient(link)
        for _ in range(n_uploads):
            ours.append(1e3 * client.upload(mission.items).duration_s)
        link.close()
        plain = Client(port)
        plain.connect()
        items = waypoint_items(DEFAULT_HOME, 30)
        for _ in range(n_uploads):
            t0 = time.perf_counter()
            plain.upload(items)
            ref.append(1e3 * (time.perf_counter() - t0))
        plain.close()
    finally:
        sim.stop()
    return ours, ref


def _p(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speedup", type=float, default=5.0)
    p.add_argument("--runs", type=int, default=6)
    p.add_argument("--seed", type=int, default=0, help="seed of the first run (+1 per run)")
    p.add_argument("--uploads", type=int, default=30)
    p.add_argument("--events", metavar="FILE",
                   help="the last run's event log (FILE.<model> with several)")  # fmt: skip
    p.add_argument("--risk-models", nargs="+", choices=RISK_MODELS,
                   default=[PlanningConfig.risk_model],
                   help="planning.risk_model; several: each run flown with each, in turn, "
                        "so the figures are side by side on the same machine load")  # fmt: skip
    p.add_argument("--mixtures", nargs="+", choices=("off", "on"), default=["off"],
                   help="tracking.mixture; both: each run flown with each, in turn")  # fmt: skip
    p.add_argument(
        "--circling",
        action="store_true",
        help="the harmless intruders circle (mixture obstacles with mixtures on)",
    )
    args = p.parse_args()
    import logging

    logging.basicConfig(level=logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:
        ours, ref = upload_times(args.uploads, Path(tmp))
        print(
            f"30-item upload, {args.uploads} runs: ccrrt median {statistics.median(ours):.1f} ms,"
            f" p95 {_p(ours, 95):.1f} ms | plain pymavlink client median "
            f"{statistics.median(ref):.1f} ms, p95 {_p(ref, 95):.1f} ms | ratio "
            f"{statistics.median(ours) / statistics.median(ref):.2f} (target < 100 ms)"
        )
    flown = [(m, x) for m in args.risk_models for x in args.mixtures]
    lat: dict[str, list[tuple[float, int]]] = {f"{m}, mixtures {x}": [] for m, x in flown}
    for run in range(args.runs):
        for model, mix in flown:
            label = f"{model}, mixtures {mix}"
            with tempfile.TemporaryDirectory() as tmp:
                events = args.events
                if events and len(flown) > 1:
                    events = f"{events}.{model}.{mix}"
                run_lat, info = replan_latencies(
                    args.speedup, Path(tmp), args.seed + run, model, events, mix == "on",
                    args.circling,
                )  # fmt: skip
            lat[label] += run_lat
            samples = [(round(x), a) for x, a in run_lat]
            print(f"  run {run} ({label}): samples (ms, attempts) {samples}  {info}")
    print(
        f"replan latency, report -> MISSION_ACK, 20 intruders, speedup {args.speedup:g}, "
        f"{args.runs} runs, planning budget {CompanionConfig().planning.time_budget_s:g} s "
        f"(target p95 < 250 ms):"
    )
    for model, got in lat.items():
        first = [x for x, a in got if a == 1]
        every = [x for x, _ in got]
        print(
            f"  {model}: a route found at the first attempt: {len(first)} samples, median "
            f"{_p(first, 50):.0f} ms, p95 {_p(first, 95):.0f} ms, max "
            f"{max(first, default=float('nan')):.0f} ms\n"
            f"  {model}: every replan (no route at first: the vehicle holds, retries at later "
            f"ticks): {len(every)} samples, median {_p(every, 50):.0f} ms, p95 "
            f"{_p(every, 95):.0f} ms, max {max(every, default=float('nan')):.0f} ms"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
