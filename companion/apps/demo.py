"""`ccrrt demo`: simulated autopilot with traffic, the companion against it, a summary, a picture.

Starts ``python -m sitl_tests.sim`` (its own process, on a free loopback port) with a traffic
scenario and its ground-truth file, runs the companion against it over UDP with ``fly`` on, and
when the vehicle is at the goal (or the time is up) prints and writes a summary whose separations
come from the sim's truth file, not from the companion's belief, with the audit of every upload
from the flight's event log (``companion.guidance.audit``).
"""

from __future__ import annotations

import argparse
import importlib.resources
import json
import logging
import os
import selectors
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from companion.apps.demo_plot import plot_demo
from companion.config import CompanionConfig, ConfigError, load_config
from companion.guidance.audit import AuditReport, audit_file
from companion.guidance.machine import Stats
from companion.guidance.runner import Companion
from companion.mavlink.link import MavLink
from sitl_tests.sim.autopilots import AutopilotUnavailable, autopilot_build
from sitl_tests.sim.lockstep import LockstepTimebase

log = logging.getLogger(__name__)

SCENARIO_DIR = Path(str(importlib.resources.files("sitl_tests.sim") / "scenarios"))
DEFAULT_HOME = (-35.363261, 149.165230, 584.0)  # ArduPilot's default SITL home
NOMINAL_WORK_RATE_HZ = 50_000.0  # planner iterations per nominal second, in lock-step


@dataclass(frozen=True)
class DemoScenario:
    """Traffic file (in sitl_tests/scenarios), goal as ENU offset from home (m), flavor."""

    traffic: str | None
    goal_enu_m: tuple[float, float]
    flavor: str = "ardupilot"
    description: str = ""
    fence: str | None = None  # the simulated autopilot's geofence (sitl_tests/sim/fence.py)
    fence_change: tuple[float, str] | None = None  # sim only: (sim s, file) a new fence
    sim_params: tuple[str, ...] = ()  # sim only: NAME=VALUE parameters it starts with


SCENARIOS = {
    "crossing": DemoScenario(
        "demo_crossing.json",
        (0.0, 800.0),
        "ardupilot",
        "an ADS-B intruder appears and crosses the route",
    ),
    "crossing-px4": DemoScenario(
        "demo_crossing.json", (0.0, 800.0), "px4", "the crossing scenario against the PX4 flavor"
    ),
    "busy": DemoScenario(
        "multi_traffic.json",
        (100.0, 700.0),
        "ardupilot",
        "three ADS-B aircraft and another MAVLink vehicle",
    ),
    "empty": DemoScenario(None, (300.0, 600.0), "ardupilot", "no traffic"),
    "fenced": DemoScenario(
        "demo_crossing.json",
        (0.0, 800.0),
        "ardupilot",
        "the crossing intruder, and a fence with a no-fly wall across the route",
        fence="fence_wall.json",
    ),
}


class ChildProgram:
    """A program of the bench as a child process, ready once it prints its READY line; stopped
    with SIGTERM (killed if it lingers). Its stderr goes to a temporary file, quoted when it
    fails to start (an argument it refused, an import error) and removed when it stops."""

    def __init__(self, cmd: list[str], name: str, ready_timeout_s: float = 20.0) -> None:
        self.name = name
        self.stderr = tempfile.TemporaryFile(prefix="ccrrt-child-")
        try:
            self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self.stderr, text=True)
        except Exception:
            self.stderr.close()
            raise
        try:
            self.ready = self._ready_line(ready_timeout_s)
            if not self.ready.startswith("READY"):
                raise RuntimeError(f"{name} did not start: {self.ready!r}; {self._said()}")
        except Exception:
            self.stop()
            raise

    def _ready_line(self, timeout_s: float) -> str:
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        try:
            if sel.select(timeout_s):
                return self.proc.stdout.readline().strip()
        finally:
            sel.close()
        raise RuntimeError(f"{self.name} gave no READY line in {timeout_s:g} s; {self._said()}")

    def _said(self) -> str:
        tail = self.stderr_tail()
        if tail:
            return f"it said: {tail}"
        status = self.proc.poll()
        return "it said nothing" + ("" if status is None else f" (exit status {status})")

    def stderr_tail(self, lines: int = 5) -> str:
        """The last ``lines`` lines the program wrote to stderr, joined with " | " (read at
        offset 0 without moving the file's offset, which the running child shares)."""
        fd = self.stderr.fileno()
        text = os.pread(fd, os.fstat(fd).st_size, 0).decode("utf-8", errors="replace")
        return " | ".join([ln.strip() for ln in text.splitlines() if ln.strip()][-lines:])

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.stderr.close()


def start_sim(args: list[str], workdir: Path) -> tuple[ChildProgram, int]:
    """The simulated autopilot (``python -m sitl_tests.sim``) on a free loopback UDP port."""
    cmd = [
        sys.executable, "-m", "sitl_tests.sim", "--listen", "udpin:127.0.0.1:0",
        "--port-file", str(workdir / "sim.port"), "--log", str(workdir / "sim.log"), *args,
    ]  # fmt: skip
    sim = ChildProgram(cmd, "the simulated autopilot")
    return sim, int(sim.ready.rsplit(":", 1)[1])


def read_truth(path: Path) -> list[dict]:
    with path.open() as f:
        return [json.loads(line) for line in f if line.strip()]


def summarize(
    truth: list[dict],
    stats: Stats,
    goal_enu: np.ndarray,
    cfg: CompanionConfig,
    audit: AuditReport,
) -> dict:
    """The demo summary, separations and flight time from the sim's truth (ENU m, sim s), and
    the audit of the uploads (``companion.guidance.audit``, from the event log)."""
    radius = cfg.planning.protected_radius_m
    own = np.array([r["ownship"]["enu_m"][:2] for r in truth])
    t = np.array([r["t_sim_s"] for r in truth])
    armed = np.array([bool(r["ownship"].get("armed")) for r in truth])
    reach = cfg.planning.goal_radius_m + cfg.mission.acceptance_radius_m + 1.0
    at_goal = np.flatnonzero(np.hypot(*(own - goal_enu).T) <= reach)
    flying = np.flatnonzero(armed)
    reached = bool(at_goal.size)
    flight_time = float(t[at_goal[0]] - t[flying[0]]) if reached and flying.size else None
    seps: dict[str, float] = {}
    for k, rec in enumerate(truth):
        for tid, intr in rec["intruders"].items():
            if not armed[k]:
                continue
            d = float(np.hypot(*(np.asarray(intr["enu_m"][:2]) - own[k])))
            seps[tid] = min(seps.get(tid, np.inf), d)
    return {
        "reached_goal": reached,
        "flight_time_s": flight_time,
        "replans": stats.replans,
        "replan_latency_ms": [round(x, 1) for x in stats.replan_latency_ms],
        "uploads": stats.uploads,
        "audit": audit.summary(),
        "protected_radius_m": radius,
        "min_separation_m": {k: round(v, 1) for k, v in sorted(seps.items())},
        "loss_of_separation": any(v < radius for v in seps.values()),
        "upload_failures": stats.upload_failures,
        "no_path_events": stats.no_path,
    }


AUTOPILOTS = ("sim", "ardupilot-sitl", "px4-sitl")


def run_demo(
    scenario: str | DemoScenario,
    speedup: float,
    seed: int,
    cfg: CompanionConfig,
    workdir: Path,
    faults: str | None = None,
    rerequest_s: float | None = None,
    max_s: float = 600.0,
    on_done: Callable[[int], None] | None = None,
    lockstep: bool = True,
    autopilot: str = "sim",
    pace: bool = False,
    on_start: Callable[[int], None] | None = None,
) -> tuple[dict, list[dict], list[dict], np.ndarray]:
    """Run one flight: a named scenario, or a DemoScenario whose ``traffic`` is a file name in
    sitl_tests/sim/scenarios or a path. Returns (summary, truth records, events, goal ENU).

    ``autopilot``: "sim" (the simulated autopilot; in lock-step unless ``lockstep`` is False)
    or a real one, "ardupilot-sitl" / "px4-sitl" (``sitl_tests.sim.autopilots``, at
    ``speedup``; traffic and truth from ``sitl_tests.sim.inject``). ``max_s``: timebase
    seconds (sim seconds in lock-step, else wall). ``on_done(port)`` runs after a flight on the
    simulated autopilot, before it stops (to inspect the vehicle); ``on_start(port)`` once it
    listens, before the companion starts (in lock-step the sim has not moved yet: to listen
    to it beside the companion). ``pace``: in lock-step, no faster than ``speedup`` (to watch
    it; the flight is the same at any pace).
    """
    if autopilot not in AUTOPILOTS:
        raise ValueError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
    sc = SCENARIOS[scenario] if isinstance(scenario, str) else scenario
    traffic = None if sc.traffic is None else SCENARIO_DIR / sc.traffic
    truth_path = workdir / "truth.jsonl"
    cfg = replace(
        cfg,
        loop=replace(
            cfg.loop,
            fly=True,
            max_duration_s=max_s,
            event_log=cfg.loop.event_log or str(workdir / "events.jsonl"),
        ),
    )
    goal = tuple(sc.goal_enu_m)  # east, north of the vehicle's home
    log_path = Path(cfg.loop.event_log)
    first_line = _line_count(log_path) + 1  # the log may hold earlier flights: audit this one
    if autopilot == "sim":
        stats, events = _fly_sim(sc, traffic, truth_path, speedup, seed, cfg, workdir, faults,
                                 rerequest_s, on_done, lockstep, goal, pace, on_start)  # fmt: skip
    else:
        stats, events = _fly_real(autopilot.removesuffix("-sitl"), traffic, truth_path, speedup,
                                  seed, cfg, workdir, goal, sc.fence)  # fmt: skip
    truth = read_truth(truth_path)
    goal = np.asarray(sc.goal_enu_m)
    audit = audit_file(log_path, first_line)
    return summarize(truth, stats, goal, cfg, audit), truth, events, goal


def _line_count(path: Path) -> int:
    if not path.exists():
        return 0
    with path.open() as f:
        return sum(1 for _ in f)


def _fly_sim(sc, traffic, truth_path, speedup, seed, cfg, workdir, faults, rerequest_s, on_done,
             lockstep, goal, pace, on_start=None) -> tuple[Stats, list[dict]]:  # fmt: skip
    home = ",".join(str(x) for x in DEFAULT_HOME)
    args = ["--flavor", sc.flavor, f"--home={home}", "--speedup", str(speedup), "--seed",
            str(seed), "--truth", str(truth_path)]  # fmt: skip
    if traffic is not None:
        args += ["--traffic", str(traffic)]
    if sc.fence is not None:
        args += ["--fence", str(SCENARIO_DIR / sc.fence)]
    if sc.fence_change is not None:
        args += ["--fence-change", f"{sc.fence_change[0]}:{SCENARIO_DIR / sc.fence_change[1]}"]
    for item in sc.sim_params:
        args += ["--param", item]
    if faults:
        args += ["--faults", faults]
    if rerequest_s is not None:
        args += ["--rerequest-s", str(rerequest_s)]
    if lockstep:
        args += ["--lockstep"]
    sim, port = start_sim(args, workdir)
    link = None
    try:
        if on_start is not None:
            on_start(port)
        cfg = replace(cfg, link=replace(cfg.link, connect=f"udpout:127.0.0.1:{port}"))
        if lockstep:
            # Budgets in planner work (the same route on any machine); planned inline: the
            # simulation waits for the planner anyway, so nothing is gained by a worker.
            work = cfg.planning.work_rate_hz or NOMINAL_WORK_RATE_HZ
            cfg = replace(cfg, planning=replace(cfg.planning, work_rate_hz=work, executor="inline"))
        timebase = LockstepTimebase(speedup=speedup if pace else None) if lockstep else None
        link = MavLink(cfg.link, timebase)
        if timebase is not None:
            timebase.bind(link)
        companion = Companion(cfg, None, link, goal_offset_enu_m=goal)
        stats = companion.run()
        if on_done is not None:
            if timebase is not None:
                with timebase.free_running():
                    on_done(port)
            else:
                on_done(port)
        time.sleep(0.2)
    finally:
        if link is not None:
            link.close()
        sim.stop()
    return stats, companion.events.events


def _fly_real(flavor, traffic, truth_path, speedup, seed, cfg, workdir, goal, fence=None):
    """A flight against a real autopilot's SITL, with traffic injected on its second link
    (and the scenario's fence, if any, installed on the autopilot first)."""
    from sitl_tests.sim.autopilots import start_autopilot

    sitl = start_autopilot(flavor, workdir / flavor, speedup, home=DEFAULT_HOME)
    injector = None
    try:
        if fence is not None:
            install_fence(sitl.companion_url, flavor, str(SCENARIO_DIR / fence), cfg)
        cmd = [sys.executable, "-m", "sitl_tests.sim.inject", "--connect", sitl.harness_url,
               "--truth", str(truth_path), "--seed", str(seed)]  # fmt: skip
        if traffic is not None:
            cmd += ["--traffic", str(traffic)]
        injector = ChildProgram(cmd, "the traffic injector", ready_timeout_s=60.0)
        cfg = replace(cfg, link=replace(cfg.link, connect=sitl.companion_url))
        companion = Companion(cfg, None, goal_offset_enu_m=goal)
        stats = companion.run()
        time.sleep(2.0)  # the truth file sees the autopilot disarm after its landing
    finally:
        if injector is not None:
            injector.stop()
        sitl.stop()
    return stats, companion.events.events


def install_fence(url: str, flavor: str, fence_path: str, cfg: CompanionConfig) -> None:
    """Upload a fence file (``sitl_tests/sim/fence.py``'s ENU zones around DEFAULT_HOME) to a
    real autopilot as its FENCE mission and enable it: ArduCopter FENCE_TYPE 4 (polygons and
    the fence items' circles only: its default 7 also has a FENCE_RADIUS circle round home,
    150 m) and FENCE_ENABLE 1, breach action its default RTL; PX4 GF_ACTION 3 (RTL). The
    file's rally points, if any, go up as the RALLY mission, and its ``alt_max`` (m above home)
    as the altitude fence: ArduCopter FENCE_TYPE 5 and FENCE_ALT_MAX, PX4 GF_MAX_VER_DIST."""
    from companion.airspace import fence_items, rally_items
    from companion.geodesy import EnuFrame
    from companion.mavlink.link import mavlink
    from companion.mavlink.mission_client import MissionClient
    from companion.mavlink.params import set_param
    from planner.scenario import zone_from_dict

    doc = json.loads(Path(fence_path).read_text())
    zones = [zone_from_dict(z, i) for i, z in enumerate(doc["zones"])]
    link = MavLink(replace(cfg.link, connect=url)).start()
    try:
        link.wait_autopilot(60.0)
        items = fence_items(zones, EnuFrame(*DEFAULT_HOME))
        MissionClient(link).upload(items, mavlink.MAV_MISSION_TYPE_FENCE)
        if doc.get("rally"):
            rally = rally_items(doc["rally"], EnuFrame(*DEFAULT_HOME), cfg.planning.alt_rel_m)
            MissionClient(link).upload(rally, mavlink.MAV_MISSION_TYPE_RALLY)
        int8, real = mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_REAL32
        alt_max = doc.get("alt_max")
        if flavor == "ardupilot":
            set_param(link, "FENCE_TYPE", 4 if alt_max is None else 5, int8)
            if alt_max is not None:
                set_param(link, "FENCE_ALT_MAX", float(alt_max), real)
            set_param(link, "FENCE_ENABLE", 1, int8)
        else:
            set_param(link, "GF_ACTION", 3, mavlink.MAV_PARAM_TYPE_INT32)
            if alt_max is not None:
                set_param(link, "GF_MAX_VER_DIST", float(alt_max), real)
    finally:
        link.close()


def main(argv: list[str] | None = None, prog: str | None = None, command: str | None = None) -> int:
    p = argparse.ArgumentParser(prog=prog or "ccrrt demo", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", choices=sorted(SCENARIOS), default="crossing")
    p.add_argument("--speedup", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument(
        "--autopilot",
        choices=AUTOPILOTS,
        default="sim",
        help="the simulated autopilot, or a real one's SITL build (CCRRT_ARDUPILOT_SITL, "
        "CCRRT_PX4_SITL)",
    )
    p.add_argument("--headless", action="store_true", help="never open a window")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    p.add_argument("--plot", metavar="FILE", default="demo.png", help="picture (PNG)")
    p.add_argument("--config", metavar="FILE", help="companion TOML configuration")
    p.add_argument(
        "--workdir",
        metavar="DIR",
        default="ccrrt-demo",
        help="where the event log, the ground truth and the logs go (default ./ccrrt-demo)",
    )
    p.add_argument("-v", "--verbose", action="store_true")
    args = p.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        cfg = load_config(args.config)
        if args.autopilot != "sim":
            autopilot_build(args.autopilot.removesuffix("-sitl"))
    except (ConfigError, AutopilotUnavailable) as exc:
        print(f"{p.prog}: {exc}", file=sys.stderr)
        return 2
    workdir = Path(args.workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    for stale in ("events.jsonl", "truth.jsonl"):
        (workdir / stale).unlink(missing_ok=True)
    summary, truth, events, goal = run_demo(
        args.scenario, args.speedup, args.seed, cfg, workdir, autopilot=args.autopilot,
        pace=True,
    )  # fmt: skip
    p_cfg = cfg.planning
    plot_demo(
        Path(args.plot), truth, events, goal, summary["protected_radius_m"],
        f"ccrrt demo '{args.scenario}' ({args.autopilot}): "
        f"{SCENARIOS[args.scenario].description}",
        p_cfg.risk_delta * p_cfg.plan_risk_fraction, show=not args.headless,
    )  # fmt: skip
    print(
        f"reached goal: {summary['reached_goal']}, flight time "
        f"{summary['flight_time_s'] or float('nan'):.1f} s (sim)"
    )
    audit = summary["audit"]
    print(
        f"replans: {summary['replans']} (latency ms: {summary['replan_latency_ms']}), uploads: "
        f"{summary['uploads']}, audited: {audit['passed']} passed, {audit['failed']} failed"
    )
    for failure in audit["failures"]:
        print(f"AUDIT FAILED: {failure}")
    for tid, d in summary["min_separation_m"].items():
        flag = "LOSS OF SEPARATION" if d < summary["protected_radius_m"] else "ok"
        print(
            f"min separation from {tid}: {d:.1f} m (protected radius "
            f"{summary['protected_radius_m']:.0f} m) {flag}"
        )
    print(f"picture: {args.plot}")
    print(f"event log: {workdir / 'events.jsonl'}; ground truth: {workdir / 'truth.jsonl'}")
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")
        print(f"summary: {args.json}")
    ok = summary["reached_goal"] and not summary["loss_of_separation"] and not audit["failed"]
    return 0 if ok else 1
