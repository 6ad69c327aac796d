"""Encounter suite: named traffic geometries, each over several seeds, flown end to end.

Every run is a whole companion flight (``ccrrt demo``'s machinery: the simulated autopilot in
lock-step, ADS-B or MAVLink traffic, the companion planning, uploading and flying) from home
to a goal 800 m north at 10 m/s, protected radius 50 m. The sim's truth file decides
everything measured: no figure comes from the companion's own belief.

Per geometry: goal reached (of the seeds), time to goal (from the first plan, so a wait on
the ground counts) over the no-traffic flight's, route
stretch (horizontal distance flown over the no-traffic flight's), smallest true horizontal
separation over the protected radius, loss-of-separation runs with the 95 % Clopper-Pearson
interval of the rate, and the time spent without a checked route.

    python bench/campaign.py [--seeds 5] [--geometry NAME ...] [--json out.json]
                             [--risk-model ellipse|halfplane] [--emitter TYPE]

``--emitter`` reports every ADS-B intruder with that emitter type (the geometries' own are
UAVs, 14, and one helicopter, 7): 1 flies them as light aircraft, 0 as traffic without a
category, as most real targets are.

What the risk bound promises (README, "The guarantee"): at each plan, P(a loss of separation
within the committed horizon) <= Delta under the tracker's predictions. A whole flight spans
many plans, so its loss rate is not bounded by Delta by that argument alone; both are printed.
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from companion.apps.campaign.metrics import closest_approaches, no_route_s
from companion.apps.demo import DemoScenario, run_demo
from companion.config import CompanionConfig, PlanningConfig
from planner.chance import RISK_MODELS

GOAL = (0.0, 800.0)
CRUISE = 10.0
CLIMB_S = 8.0  # from take-off to cruising at 30 m (the sim's measured climb-out)


def _adsb(icao: int, start, vel, emitter: int = 14, **kw) -> dict:
    return {
        "kind": "adsb", "icao": f"{icao:06X}", "emitter_type": emitter,
        "start_enu_m": [float(start[0]), float(start[1]), 30.0],
        "vel_enu_mps": [float(vel[0]), float(vel[1]), 0.0],
        "accel_psd": 0.02, "rate_hz": 1.0, "pos_noise_m": 5.0, "alt_noise_m": 5.0,
        "vel_noise_mps": 0.5, **kw,
    }  # fmt: skip


def _mavlink(sysid: int, start, vel, **kw) -> dict:
    return {
        "kind": "mavlink", "sysid": sysid,
        "start_enu_m": [float(start[0]), float(start[1]), 30.0],
        "vel_enu_mps": [float(vel[0]), float(vel[1]), 0.0],
        "accel_psd": 0.02, "rate_hz": 4.0, "pos_noise_m": 1.0, "alt_noise_m": 1.0,
        "vel_noise_mps": 0.2, **kw,
    }  # fmt: skip


def _meeting(y_m: float) -> float:
    """Time after take-off (s) the vehicle, flying straight, is at y_m north."""
    return CLIMB_S + y_m / CRUISE


def _crossing_at(rng, y_m: float, speed: float, heading_deg: float) -> tuple[np.ndarray, list]:
    """Start (at take-off) and velocity of an intruder that meets the straight route at y_m."""
    h = np.radians(heading_deg)
    vel = speed * np.array([np.sin(h), np.cos(h)])
    meet = np.array([0.0, y_m]) + rng.normal(0.0, 15.0, 2)
    return meet - vel * _meeting(y_m), vel


def parked(rng) -> dict:
    """A drone (ADS-B, emitter type 14: UAV) hovering on the route 300 m ahead, there from
    the start."""
    at = [rng.normal(0.0, 10.0), 300.0 + rng.normal(0.0, 20.0)]
    return {"times_from": "boot", "intruders": [_adsb(0xC00001, at, [0, 0])]}


def parked_mavlink(rng) -> dict:
    """Another MAVLink vehicle hovering on the route 300 m ahead."""
    at = [rng.normal(0.0, 10.0), 300.0 + rng.normal(0.0, 20.0)]
    return {"times_from": "boot", "intruders": [_mavlink(7, at, [0, 0])]}


def parked_helicopter(rng) -> dict:
    """A helicopter (emitter type 7) hovering on the route 300 m ahead: its model is the one
    calibrated on real helicopters in flight (15 m/s manoeuvres), whatever its speed."""
    at = [rng.normal(0.0, 10.0), 300.0 + rng.normal(0.0, 20.0)]
    return {"times_from": "boot", "intruders": [_adsb(0xC00006, at, [0, 0], emitter=7)]}


def head_on(rng) -> dict:
    """An 8 m/s intruder flying south along the route."""
    speed = rng.uniform(7.0, 9.0)
    start = [rng.normal(0.0, 10.0), 1000.0 + rng.normal(0.0, 30.0)]
    return {"times_from": "takeoff", "intruders": [_adsb(0xC00002, start, [0, -speed])]}


def overtaking(rng) -> dict:
    """A 2 m/s intruder ahead on the route, flying the same way."""
    speed = rng.uniform(1.5, 2.5)
    start = [rng.normal(0.0, 10.0), 200.0 + rng.normal(0.0, 20.0)]
    return {"times_from": "takeoff", "intruders": [_adsb(0xC00003, start, [0, speed])]}


def from_behind(rng) -> dict:
    """A 20 m/s intruder from behind, over home about when the vehicle takes off (seen from
    the companion's start: times from boot)."""
    speed = rng.uniform(18.0, 22.0)
    start = [rng.normal(0.0, 10.0), -speed * (25.0 + rng.uniform(-3.0, 3.0))]
    return {"times_from": "boot", "intruders": [_adsb(0xC00004, start, [0, speed])]}


def crossing(rng) -> dict:
    """One intruder crossing at a random angle and speed, timed to meet the vehicle."""
    heading = rng.uniform(60.0, 120.0) * rng.choice([-1, 1])
    start, vel = _crossing_at(rng, rng.uniform(250.0, 550.0), rng.uniform(10.0, 20.0), heading)
    return {"times_from": "takeoff", "intruders": [_adsb(0xC00005, start, vel)]}


def lane(rng) -> dict:
    """Six aircraft crossing west to east in a lane at 12 m/s, 300 m apart (a gap of 200 m
    between protected discs, which a pilot would cross)."""
    y = 400.0 + rng.normal(0.0, 20.0)
    offset = rng.uniform(0.0, 300.0)
    out = []
    for k in range(6):
        start = [-600.0 - 300.0 * k - offset, y + rng.normal(0.0, 5.0)]
        out.append(_adsb(0xC00100 + k, start, [12.0, 0.0]))
    return {"times_from": "takeoff", "intruders": out}


def converging(rng) -> dict:
    """Two intruders from either side at 45 degrees, meeting on the route with the vehicle."""
    y = rng.uniform(350.0, 500.0)
    out = []
    for k, heading in enumerate((135.0, -135.0)):
        start, vel = _crossing_at(rng, y, rng.uniform(10.0, 14.0), heading)
        out.append(_adsb(0xC00200 + k, start, vel))
    return {"times_from": "takeoff", "intruders": out}


def mixed(rng) -> dict:
    """An ADS-B aircraft crossing and a MAVLink vehicle head-on, at once."""
    start, vel = _crossing_at(rng, rng.uniform(300.0, 450.0), rng.uniform(12.0, 18.0), 90.0)
    other = [rng.normal(0.0, 10.0), 900.0 + rng.normal(0.0, 30.0)]
    return {
        "times_from": "takeoff",
        "intruders": [_adsb(0xC00300, start, vel), _mavlink(8, other, [0.0, -6.0])],
    }


GEOMETRIES: dict[str, Callable[[np.random.Generator], dict]] = {
    f.__name__.replace("_", "-"): f
    for f in (
        parked,
        parked_mavlink,
        parked_helicopter,
        head_on,
        overtaking,
        from_behind,
        crossing,
        lane,
        converging,
        mixed,
    )  # fmt: skip
}


def flown_m(truth: list[dict]) -> float:
    """Horizontal distance flown while armed (m)."""
    own = np.array([r["ownship"]["enu_m"][:2] for r in truth if r["ownship"].get("armed")])
    return float(np.linalg.norm(np.diff(own, axis=0), axis=1).sum()) if len(own) > 1 else 0.0


def loss_samples(truth: list[dict], radius_m: float) -> tuple[int, int]:
    """(samples with some intruder within the protected radius, samples) while armed (on the
    ground before take-off too): a per-instant rate, beside the per-instant bound over each
    plan's committed horizon."""
    lost = n = 0
    for r in truth:
        if not r["ownship"].get("armed"):
            continue
        own = np.asarray(r["ownship"]["enu_m"][:2])
        d = [np.hypot(*(np.asarray(i["enu_m"][:2]) - own)) for i in r["intruders"].values()]
        n += 1
        lost += int(bool(d) and min(d) < radius_m)
    return lost, n


def time_to_goal_s(truth: list[dict], events: list[dict], cfg: CompanionConfig) -> float | None:
    """Sim seconds from the companion's first plan (ready to go: a wait on the ground counts)
    to the vehicle within reach of the goal; None if it never got there."""
    ready = next((e["t_vehicle_s"] for e in events if e["event"] == "plan"), None)
    reach = cfg.planning.goal_radius_m + cfg.mission.acceptance_radius_m + 1.0
    for r in truth:
        if np.hypot(*(np.asarray(r["ownship"]["enu_m"][:2]) - GOAL)) <= reach:
            return r["t_sim_s"] - ready if ready is not None else None
    return None


def fly(
    traffic: dict | None, seed: int, cfg: CompanionConfig, max_s: float,
    sim_params: tuple[str, ...] = (),
) -> dict:  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        wd = Path(tmp)
        path = None
        if traffic is not None:
            path = wd / "traffic.json"
            path.write_text(json.dumps(traffic))
        sc = DemoScenario(str(path) if path else None, GOAL, "ardupilot", sim_params=sim_params)
        summary, truth, events, _ = run_demo(sc, 20.0, seed, cfg, wd, max_s=max_s)
    seps = summary["min_separation_m"].values()
    return {
        "reached": summary["reached_goal"],
        "time_s": time_to_goal_s(truth, events, cfg),
        "flown_m": flown_m(truth),
        "min_sep_m": min(seps, default=float("inf")),
        "loss": summary["loss_of_separation"],
        "no_route_s": no_route_s(events),
        "replans": summary["replans"],
        "loss_samples": loss_samples(truth, cfg.planning.protected_radius_m),
        "min_sep_by_id_m": summary["min_separation_m"],
        "confirmed": {
            e["track"]: {"t_s": e["t_vehicle_s"], "after_s": e["after_s"], "reports": e["reports"]}
            for e in reversed(events)
            if e["event"] == "track_confirmed"
        },  # the first confirmation of each track
        "closest_t_s": {tid: t for tid, (_, t) in closest_approaches(truth).items()},
        "takeoff_s": next(
            (r["t_sim_s"] - r["traffic_t_s"] for r in truth if r.get("traffic_t_s") is not None),
            None,
        ),  # fmt: skip
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--geometry", nargs="*", choices=sorted(GEOMETRIES), default=None)
    p.add_argument("--max-s", type=float, default=400.0, help="sim seconds per flight")
    p.add_argument("--json", help="write every run's figures here")
    p.add_argument("--risk-model", choices=RISK_MODELS, default=PlanningConfig.risk_model,
                   help="planning.risk_model (planner/chance.py)")  # fmt: skip
    p.add_argument(
        "--emitter",
        type=int,
        default=None,
        help="report every ADS-B intruder with this emitter type instead of the geometry's "
        "(1: light aircraft, 0: no category, 7: rotorcraft, 14: UAV)",
    )
    args = p.parse_args()
    logging.basicConfig(level=logging.ERROR)
    cfg = CompanionConfig()
    cfg = replace(cfg, planning=replace(cfg.planning, risk_model=args.risk_model))
    radius = cfg.planning.protected_radius_m
    ref = fly(None, 0, cfg, args.max_s)
    print(f"no traffic: {ref['time_s']:.1f} s, {ref['flown_m']:.0f} m flown", flush=True)
    runs: dict[str, list[dict]] = {}
    for name in args.geometry or GEOMETRIES:
        runs[name] = []
        for seed in range(args.seeds):
            rng = np.random.default_rng([seed, sorted(GEOMETRIES).index(name)])
            traffic = GEOMETRIES[name](rng)
            if args.emitter is not None:
                for intruder in traffic["intruders"]:
                    if intruder["kind"] == "adsb":
                        intruder["emitter_type"] = args.emitter
            r = fly(traffic, seed, cfg, args.max_s)
            runs[name].append(r)
            print(
                f"  {name:15s} seed {seed}: reached {r['reached']!s:5} time "
                f"{r['time_s'] or float('nan'):6.1f} s flown {r['flown_m']:5.0f} m "
                f"min sep {r['min_sep_m']:6.1f} m no route {r['no_route_s']:5.1f} s "
                f"replans {r['replans']}",
                flush=True,
            )
    print(
        f"\n| encounter | reached | time / no-traffic: median (max) | stretch: median (max) "
        f"| min separation / {radius:.0f} m | loss of separation (95 % CI) | no route: median s |"
    )
    print("|---|---|---|---|---|---|---|")
    losses = total = 0
    for name, rs in runs.items():
        ok = [r for r in rs if r["reached"]]
        tr = [r["time_s"] / ref["time_s"] for r in ok]
        st = [r["flown_m"] / ref["flown_m"] for r in ok]
        lo = sum(r["loss"] for r in rs)
        losses, total = losses + lo, total + len(rs)
        ci = binomtest(lo, len(rs)).proportion_ci(0.95, method="exact")
        ratios = "- | -"
        if ok:
            ratios = f"{np.median(tr):.2f} ({max(tr):.2f}) | {np.median(st):.2f} ({max(st):.2f})"
        print(
            f"| {name} | {len(ok)}/{len(rs)} | {ratios}"
            f" | {min(r['min_sep_m'] for r in rs) / radius:.2f} | {lo}/{len(rs)} "
            f"({ci.low:.2f}-{ci.high:.2f}) | {np.median([r['no_route_s'] for r in rs]):.1f} |"
        )
    ok = [r for rs in runs.values() for r in rs if r["reached"]]
    closest = min(r["min_sep_m"] for rs in runs.values() for r in rs)
    if ok:
        print(
            f"\nover all flights: reached {len(ok)}/{total}; of those, time / no-traffic median "
            f"{np.median([r['time_s'] / ref['time_s'] for r in ok]):.2f} (max "
            f"{max(r['time_s'] / ref['time_s'] for r in ok):.2f}), stretch median "
            f"{np.median([r['flown_m'] / ref['flown_m'] for r in ok]):.2f}; smallest separation "
            f"{closest / radius:.2f} x {radius:.0f} m"
        )
    ci = binomtest(losses, total).proportion_ci(0.95, method="exact")
    lost = sum(r["loss_samples"][0] for rs in runs.values() for r in rs)
    samples = sum(r["loss_samples"][1] for rs in runs.values() for r in rs)
    ci_t = binomtest(lost, samples).proportion_ci(0.95, method="exact")
    print(
        f"\nper instant (0.1 s truth samples while armed): loss of separation in {lost} of "
        f"{samples} (95 % CI {ci_t.low:.5f}-{ci_t.high:.5f}; samples of one flight are not "
        f"independent, so this interval is optimistic)"
    )
    print(
        f"\nall: loss of separation in {losses} of {total} flights (95 % CI {ci.low:.3f}-"
        f"{ci.high:.3f}); the bound: Delta = {cfg.planning.risk_delta} per plan over its "
        f"committed horizon ({cfg.planning.committed_horizon_s:.0f} s)"
    )
    if args.json:
        Path(args.json).write_text(json.dumps({"reference": ref, "runs": runs}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
