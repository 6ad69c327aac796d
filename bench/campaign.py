"""Monte Carlo campaign: randomized encounters flown end to end against the simulated autopilot.

Each encounter: the vehicle flies 800 m north; 1-3 ADS-B intruders appear at random times and
cross the route at random angles and speeds, timed to meet the vehicle. The truth file decides:
an encounter has a loss of separation when any true horizontal distance falls below the
protected radius. Reported: that fraction next to the risk bound Delta with its 95 %
Clopper-Pearson interval, goal reached, and the route stretch (flown length over the no-traffic
route's length: the straight line).

    python bench/campaign.py [--runs 30] [--speedup 20] [--seed 0]

Note: Delta bounds the probability per time step (paper Eq. 11) under the tracker's Gaussian
predictions; a whole-encounter loss-of-separation rate is the figure users care about, and the
two are printed side by side, not claimed equal.
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from companion.apps.demo import DemoScenario, run_demo
from companion.config import CompanionConfig

GOAL = (0.0, 800.0)
CRUISE = 10.0
TAKEOFF_S = 14.0


def encounter(rng: np.random.Generator) -> dict:
    intruders = []
    for k in range(int(rng.integers(1, 4))):
        t_meet = TAKEOFF_S + rng.uniform(25.0, 70.0)  # when the vehicle would be there
        meet = np.array([0.0, CRUISE * (t_meet - TAKEOFF_S)])
        heading = rng.uniform(0.0, 2 * np.pi)
        speed = rng.uniform(8.0, 25.0)
        vel = speed * np.array([np.sin(heading), np.cos(heading)])
        lead = rng.uniform(20.0, 40.0)  # seen this long before the meeting
        appear = max(t_meet - lead, 5.0)
        start = meet - vel * t_meet + rng.normal(0.0, 20.0, 2)
        intruders.append(
            {
                "kind": "adsb",
                "icao": f"{0xD00000 + k:06X}",
                "emitter_type": 14,
                "start_enu_m": [float(start[0]), float(start[1]), 30.0],
                "vel_enu_mps": [float(vel[0]), float(vel[1]), 0.0],
                "accel_psd": 0.05,
                "start_s": float(appear),
                "rate_hz": 1.0,
                "pos_noise_m": 5.0,
                "vel_noise_mps": 0.5,
            }
        )
    return {"intruders": intruders}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=30)
    p.add_argument("--speedup", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    logging.basicConfig(level=logging.ERROR)
    rng = np.random.default_rng(args.seed)
    cfg = CompanionConfig()
    losses = reached = 0
    stretches, min_seps, replans = [], [], []
    for run in range(args.runs):
        with tempfile.TemporaryDirectory() as tmp:
            wd = Path(tmp)
            (wd / "traffic.json").write_text(json.dumps(encounter(rng)))
            sc = DemoScenario(str(wd / "traffic.json"), GOAL, "ardupilot")
            summary, truth, _, _ = run_demo(sc, args.speedup, run, cfg, wd, max_s=600.0)
        own = np.array([r["ownship"]["enu_m"][:2] for r in truth if r["ownship"].get("armed")])
        flown = float(np.linalg.norm(np.diff(own, axis=0), axis=1).sum()) if len(own) > 1 else 0
        losses += summary["loss_of_separation"]
        reached += summary["reached_goal"]
        if summary["reached_goal"]:
            stretches.append(flown / np.hypot(*GOAL))
        min_seps.append(min(summary["min_separation_m"].values(), default=np.inf))
        replans.append(summary["replans"])
        print(
            f"run {run:3d}: reached {summary['reached_goal']!s:5} replans {summary['replans']}"
            f" min separation {min_seps[-1]:7.1f} m loss {summary['loss_of_separation']}",
            flush=True,
        )
    ci = binomtest(losses, args.runs).proportion_ci(0.95, method="exact")
    print(
        f"\n{args.runs} encounters: loss of separation in {losses} "
        f"({losses / args.runs:.3f}, 95 % CI {ci.low:.3f} .. {ci.high:.3f}); risk bound Delta "
        f"{cfg.planning.risk_delta} per time step"
    )
    print(
        f"goal reached {reached}/{args.runs}; mean route stretch "
        f"{np.mean(stretches) if stretches else float('nan'):.3f} (flown / straight "
        f"no-traffic route); median replans {np.median(replans):.0f}; smallest separation "
        f"{min(min_seps):.1f} m (protected radius {cfg.planning.protected_radius_m:.0f} m)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
