"""SIGINT and SIGTERM end ``ccrrt companion`` within 2 s in every phase, and leave the vehicle
as stated (``machine.leave_actions``, README "Stopping the companion"): untouched before it
connected or while on the ground unarmed; disarmed if the companion armed it and it is still on
the ground; holding where it is if it was flying a mission of ours; as it was when the
companion had already held or stopped it. Each test runs the real process against the
simulated autopilot (speedup 5, wall clock: the 2 s is a wall-clock promise), waits for the
phase in the companion's event log, sends the signal and times the exit; the vehicle's state
comes from the sim's truth file."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from companion.geodesy import EnuFrame
from sitl_tests.conftest import HOME, REPO

GOAL_ENU = (0.0, 600.0)


def _events(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _truth(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _wait_for(path: Path, event: str, timeout_s: float, proc) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = [e for e in _events(path) if e["event"] == event]
        if found:
            return found[0]
        assert proc.poll() is None, f"companion exited ({proc.returncode}) before {event!r}"
        time.sleep(0.05)
    raise AssertionError(f"no {event!r} event in {timeout_s:g} s")


def _companion(tmp_path: Path, port: int, config: str, fly: bool) -> subprocess.Popen:
    cfg = tmp_path / "companion.toml"
    cfg.write_text(config)
    lat, lon, _ = EnuFrame(*HOME).to_lla(np.array([*GOAL_ENU, 0.0]))
    cmd = [sys.executable, "-m", "companion.cli", "companion", "--connect",
           f"udpout:127.0.0.1:{port}", "--goal", f"{lat},{lon},30", "--config", str(cfg),
           "--event-log", str(tmp_path / "events.jsonl")] + (["--fly"] if fly else [])  # fmt: skip
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip


def _stop(proc: subprocess.Popen, signum: int) -> tuple[float, str]:
    """Send ``signum``; the wall seconds until the process exited, and its stderr."""
    t0 = time.monotonic()
    proc.send_signal(signum)
    try:
        proc.wait(timeout=10.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    took = time.monotonic() - t0
    return took, proc.stderr.read()


PARKED_ON_GOAL = {"intruders": [{
    "kind": "adsb", "icao": "ABCDEF", "callsign": "PARKED", "emitter_type": 14,
    "start_enu_m": [GOAL_ENU[0], GOAL_ENU[1], 30.0], "vel_enu_mps": [0.0, 0.0, 0.0],
    "start_s": 40.0, "rate_hz": 1.0, "pos_noise_m": 3.0, "alt_noise_m": 3.0,
    "vel_noise_mps": 0.2}]}  # fmt: skip

# phase: (config TOML, fly, traffic, event to wait for, extra wall s after it)
PHASES = {
    "settling": ("[loop]\nsettle_s = 600\n", False, None, "connected", 0.5),
    "planning": ("[loop]\nsettle_s = 0.5\n[planning]\ntime_budget_s = 8.0\n", False, None,
                 "connected", 2.0),
    "ground": ("", False, None, "upload", 1.0),
    "takeoff": ("", True, None, "takeoff", 0.0),
    "cruise": ("", True, None, "mission_started", 2.0),
    "hold": ("", True, "demo_crossing.json", "trigger", 0.0),
    "no_route": ("", True, PARKED_ON_GOAL, "no_path", 1.0),
}  # fmt: skip


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_while_connecting_ends_the_process_within_2_s(tmp_path, signum):
    """No autopilot answers (a port nobody serves): the companion waits for its heartbeat."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = _companion(tmp_path, port, "", False)
    time.sleep(12.0)  # imports, warm-up, the planning worker: then waiting for the autopilot
    assert proc.poll() is None
    took, err = _stop(proc, signum)
    print(f"connecting, {signal.Signals(signum).name}: exit in {took:.2f} s")
    assert took < 2.0
    assert proc.returncode == 128 + signum, err
    assert "untouched" in err and "Traceback" not in err


@pytest.mark.parametrize("phase", list(PHASES))
def test_a_signal_ends_the_companion_within_2_s_and_leaves_the_vehicle_as_stated(
    tmp_path, start_sim, phase
):
    config, fly, traffic, event, after_s = PHASES[phase]
    args = ["--speedup", "5", "--truth", str(tmp_path / "truth.jsonl"), "--seed", "1"]
    if isinstance(traffic, dict):
        path = tmp_path / "traffic.json"
        path.write_text(json.dumps(traffic))
        args += ["--traffic", str(path)]
    elif traffic:
        args += ["--traffic", str(REPO / "sitl_tests" / "sim" / "scenarios" / traffic)]
    sim = start_sim(*args)
    proc = _companion(tmp_path, sim.port, config, fly)
    try:
        _wait_for(tmp_path / "events.jsonl", event, 120.0, proc)
        time.sleep(after_s)
        t_signal = time.monotonic()
        took, err = _stop(proc, signal.SIGTERM)
    finally:
        if proc.poll() is None:
            proc.kill()
    time.sleep(3.0)  # the sim flies on: what the vehicle was left doing shows
    print(f"{phase}: exit in {took:.2f} s; {err.strip().splitlines()[-1]}")
    del t_signal
    assert took < 2.0, err
    assert proc.returncode == 128 + signal.SIGTERM, err
    left = [e for e in _events(tmp_path / "events.jsonl") if e["event"] == "left"]
    assert len(left) == 1 and left[0]["phase"] in (
        phase,
        "ground",
        "depart",
        "cruise",
        "takeoff",
        "hold",
        "no_route",
        "settling",
    )
    last = _truth(tmp_path / "truth.jsonl")[-1]["ownship"]
    what = left[0]["vehicle"]
    if phase in ("settling", "planning", "ground"):
        assert not last["armed"] and what.startswith("disarmed")
    elif what.startswith("disarmed"):  # armed by the companion, still on the ground
        assert not last["armed"]
    else:
        assert what.startswith("holding"), what
        # In flight: holding (GUIDED: where it was, or where the companion had held it), never
        # flying on along the mission unwatched.
        assert last["armed"] and last["mode"] == "GUIDED", (what, last)
        assert np.hypot(*last["vel_enu_mps"][:2]) < 2.0, (what, last)
