"""Real recorded aircraft as intruders, degraded as real feeds degrade, each placed on a
collision course with the ownship's no-traffic flight, flown end to end.

    python bench/real_encounters.py [--recording NAME ...] [--degradation NAME ...] [--json F]

Every recording of tests/data/adsb/ is replayed through ``ccrrt sim`` (its ``replay``
intruder: the real reports at their recorded times and values) as it was recorded and in each
degraded variant of ``DEGRADATIONS`` (velocity frozen, decimated to 0.1 and 0.2 Hz, times
jittered by up to 2 s, position only, a 25 s dropout ending 10 s before the meeting,
barometric altitude, no emitter category, and a ground-network feed combining 0.1 Hz, jitter
and no category). The recording is placed (shifted, not rotated) so that at one of its reports
it is where the ownship, flying straight north to the goal at cruise speed, is at that time,
at the route's altitude: without avoidance every flight is a collision. It is reported from
the ownship's take-off on. The companion flies as ``bench/campaign.py`` flies it (lock-step).

Measured from the sim's truth and the companion's event log: goal reached, time and route
stretch against the no-traffic flight, smallest true separation against the protected radius,
and when the aircraft became an obstacle ("track_confirmed"): the seconds after its first
report the companion heard and the number of its reports by then (the README's bound: the third
report, the second when two velocities agree with their displacement; the time also holds the
2 s jitter). The simulated ArduPilot forwards no aircraft beyond its ADSB_LIST_RADIUS, as the
real one does; it is set to 20 km here (2 km by default: a 90 m/s aircraft would first be
heard 22 s before the meeting).
An aircraft "invisible" is one not confirmed before its closest approach. A recording's
placement is seeded with its place among all the recordings: ``--recording`` flies it as the
full run does.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests/ is not installed

from campaign import CRUISE, GOAL, fly  # noqa: E402

from companion.apps.campaign.flights import MISSION as CAMPAIGN_MISSION  # noqa: E402
from companion.config import CompanionConfig  # noqa: E402
from sitl_tests.sim.encounters.pairing import StraightMission  # noqa: E402
from sitl_tests.sim.encounters.recorded import place_recording  # noqa: E402
from sitl_tests.sim.recording import Recording, load_recording  # noqa: E402

DATA = Path(__file__).resolve().parent.parent / "tests" / "data" / "adsb"
AFTER_S = 60.0  # of the recording kept after the meeting
DROPOUT_S = 25.0
# A user who flies near manned traffic raises ArduPilot's ADSB_LIST_RADIUS (2 km by default):
# the recordings' aircraft fly at up to 100 m/s.
SIM_PARAMS = ("ADSB_LIST_RADIUS=20000",)
# Cruising from 15.15 s after the take-off command, as the sim flies it (the campaign's
# measured MISSION); CLIMB_S's 8 s put the flown ownship 72 m behind every placed meeting.
MISSION = StraightMission(
    alt_m=30.0, north_m=GOAL[1], speed_mps=CRUISE, climb_s=CAMPAIGN_MISSION.climb_s
)

DEGRADATIONS: dict[str, dict] = {
    "as recorded": {},
    "velocity frozen": {"freeze_velocity": [0.0, 1e9]},
    "0.1 Hz": {"decimate_s": 10.0},
    "0.2 Hz": {"decimate_s": 5.0},
    "jitter 2 s": {"time_jitter_s": 2.0, "seed": 1},
    "position only": {"position_only": True},
    "dropout 25 s": {"dropouts": "before the meeting"},
    "barometric": {"barometric_offset_m": 30.0},
    "no category": {"emitter_type": 0},
    "network feed": {"decimate_s": 10.0, "time_jitter_s": 2.0, "seed": 2, "emitter_type": 0},
}


def encounter(rec: Recording, spec: dict, seed: int):
    """One encounter (module docstring) of ``rec`` degraded as ``spec`` says, or None; its
    placement drawn from a Generator seeded with ``seed`` (``selected``)."""
    rng = np.random.default_rng([seed, 7])
    keys = {k: v for k, v in spec.items() if k != "dropouts"}
    dropout = DROPOUT_S if spec.get("dropouts") == "before the meeting" else None
    # A dropout ends 10 s before the meeting: meet further along the route, so that the
    # aircraft is heard for 35 s or more before it (a 0.1 Hz source: three reports).
    north = float(rng.uniform(550.0, 700.0) if dropout else rng.uniform(300.0, 500.0))
    return place_recording(rec, DATA / f"{rec.name}.json.gz", north, rng, MISSION, AFTER_S,
                           dropout, **keys)  # fmt: skip


def selected(recs: list[Recording], names: list[str] | None) -> list[tuple[int, Recording]]:
    """The recordings named (all of ``recs`` when None), each with its encounter's seed: its
    index among all of ``recs``, not among those named, so that a recording flown alone or
    with others meets the ownship where it does in the full run."""
    unknown = sorted(set(names or ()) - {r.name for r in recs})
    if unknown:
        raise ValueError(f"--recording: no recording {', '.join(unknown)} in {DATA}")
    return [(i, r) for i, r in enumerate(recs) if names is None or r.name in names]


def score(enc: dict, run: dict) -> dict:
    """Confirmation (s after the first report heard, reports that made the track by then) and
    whether it came before the closest approach."""
    conf = run["confirmed"].get(enc.track_id)
    closest = run["closest_t_s"].get(enc.track_id)
    if conf is None:
        return {"confirmed": False, "after_s": None, "reports": None, "invisible": True}
    return {
        "confirmed": True,
        "after_s": conf["after_s"],
        "reports": conf["reports"],
        "invisible": closest is not None and conf["t_s"] > closest,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--recording", nargs="*", default=None, help="names (file stems)")
    p.add_argument("--degradation", nargs="*", choices=sorted(DEGRADATIONS), default=None)
    p.add_argument("--max-s", type=float, default=400.0, help="sim seconds per flight")
    p.add_argument("--json", help="write every run's figures here")
    args = p.parse_args()
    logging.basicConfig(level=logging.ERROR)
    cfg = CompanionConfig()
    radius = cfg.planning.protected_radius_m
    try:
        flights = selected([load_recording(f) for f in sorted(DATA.glob("*.json.gz"))],
                           args.recording or None)  # fmt: skip
    except ValueError as exc:
        p.error(str(exc))
    ref = fly(None, 0, cfg, args.max_s)
    print(f"no traffic: {ref['time_s']:.1f} s, {ref['flown_m']:.0f} m flown", flush=True)
    runs: dict[str, list[dict]] = {}
    for name in args.degradation or DEGRADATIONS:
        runs[name] = []
        for i, rec in flights:
            enc = encounter(rec, DEGRADATIONS[name], i)
            if enc is None:
                print(f"  {name:15s} {rec.name}: no window to meet at", flush=True)
                continue
            run = fly(enc.traffic, 0, cfg, args.max_s, SIM_PARAMS)
            r = {"recording": rec.name, **run, **score(enc, run)}
            runs[name].append(r)
            sep = r["min_sep_by_id_m"].get(enc.track_id, float("inf"))
            after = "-" if r["after_s"] is None else f"{r['after_s']:.1f}"
            print(
                f"  {name:15s} {rec.name:32s} reached {r['reached']!s:5} "
                f"time {r['time_s'] or float('nan'):6.1f} s flown {r['flown_m']:5.0f} m "
                f"sep {sep:7.1f} m confirmed {after} s ({r['reports']} reports)"
                f"{' INVISIBLE' if r['invisible'] else ''}",
                flush=True,
            )
    print(f"\n| degradation | flights | reached | time / no-traffic: median (max) | stretch: "
          f"median (max) | smallest separation / {radius:.0f} m | losses | confirmed after: "
          f"median (max) s | reports by then (max) | invisible |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, rs in runs.items():
        if not rs:
            continue
        ok = [r for r in rs if r["reached"]]
        tr = [r["time_s"] / ref["time_s"] for r in ok]
        st = [r["flown_m"] / ref["flown_m"] for r in ok]
        seps = [min(r["min_sep_by_id_m"].values(), default=np.inf) for r in rs]
        after = [r["after_s"] for r in rs if r["after_s"] is not None]
        reports = [r["reports"] for r in rs if r["reports"] is not None]
        print(
            f"| {name} | {len(rs)} | {len(ok)}/{len(rs)} | "
            f"{np.median(tr):.2f} ({max(tr):.2f}) | {np.median(st):.2f} ({max(st):.2f}) | "
            f"{min(seps) / radius:.2f} | {sum(s < radius for s in seps)} | "
            f"{np.median(after):.1f} ({max(after):.1f}) | {max(reports)} | "
            f"{sum(r['invisible'] for r in rs)} |"
        )
    if args.json:
        Path(args.json).write_text(json.dumps({"reference": ref, "runs": runs}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
