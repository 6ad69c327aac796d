"""The campaign's encounters against the real ArduCopter SITL: unequipped, AP_Avoidance, companion.

Encounter ``i`` is the sim campaign's (``ccrrt campaign``: model ``rotorcraft`` for even ``i``,
``fwse`` for odd), flown three ways (``companion/apps/campaign/real.py``), each flight with an
ArduCopter of its own; ``--workers`` flights side by side, each worker with its own SITL
instance (``-I N``). Records go to ``OUT/real.jsonl`` as they come (run it again to resume),
each flight's truth and event log to ``OUT/truth/``.

    CCRRT_ARDUPILOT_SITL=../shared/ardupilot/arducopter \\
        python bench/real_campaign.py [--encounters 30] [--workers 2] [--out real-campaign]
        [--speedup 5] [--report-only]

The table: per way, NMAC / LoWC / loss of the protected radius (counts, and the weighted ratio
to the unequipped flights with its paired-bootstrap interval), the time cost (flight time from
take-off to the goal over the unequipped flight's of the same encounter: weighted mean with its
interval, median), the goal reached, AP_Avoidance's entries into AVOID_ADSB, the companion's
replans and audit. Truth from the autopilot's own GLOBAL_POSITION_INT.
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from companion.apps.campaign.metrics import weighted_mean_ci, weighted_ratio
from companion.apps.campaign.pair import MODELS
from companion.apps.campaign.real import WAYS, fly_real

_INSTANCE: int | None = None


def _init(instances) -> None:
    global _INSTANCE
    _INSTANCE = instances.get()
    logging.basicConfig(level=logging.ERROR)


def _task(i: int, way: str, speedup: float, keep: Path) -> dict:
    return fly_real(i, way, MODELS, speedup=speedup, instance=_INSTANCE, keep=keep)


def read(path: Path) -> list[dict]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def flight_time(r: dict) -> float | None:
    if r["real_goal_s"] is None or r["real_takeoff_s"] is None:
        return None
    return r["real_goal_s"] - r["real_takeoff_s"]


def table(records: list[dict], n_boot: int = 2000) -> str:
    by = {(r["i"], r["way"]): r for r in records}
    ids = sorted({i for i, _ in by if all((i, w) in by for w in WAYS)})
    lines = [
        f"{len(ids)} encounters flown all three ways (of {len({i for i, _ in by})} started)",
        "",
        "| way | NMAC | LoWC | loss of radius | NMAC ratio (95 % CI) | LoWC ratio (95 % CI) | "
        "radius ratio (95 % CI) | flight time / unequipped: weighted mean (95 % CI), median | "
        "reached | smallest HMD (m) | AVOID_ADSB entries (encounters) | replans, audit |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for way in WAYS:
        rs = [by[(i, way)] for i in ids]
        un = [by[(i, "unequipped")] for i in ids]
        w = [r["weight"] for r in rs]
        strata = [r["model"] for r in rs]
        cells = [way]
        for key in ("nmac", "lowc", "loss_radius"):
            cells.append(f"{sum(r[f'real_{key}'] for r in rs)}/{len(rs)}")
        for key in ("nmac", "lowc", "loss_radius"):
            if way == "unequipped":
                cells.append("1")
                continue
            ra = weighted_ratio(w, [r[f"real_{key}"] for r in rs], [u[f"real_{key}"] for u in un],
                                strata, n_boot)  # fmt: skip
            cells.append("-" if not np.isfinite(ra.value) else
                         f"{ra.value:.2f} ({ra.low:.2f}-{ra.high:.2f})")  # fmt: skip
        pairs = [(r["weight"], flight_time(r) / flight_time(u)) for r, u in zip(rs, un, strict=True)
                 if flight_time(r) and flight_time(u)]  # fmt: skip
        m = weighted_mean_ci([p[0] for p in pairs], [p[1] for p in pairs], n_boot)
        med = np.median([p[1] for p in pairs]) if pairs else np.nan
        cells.append(f"{m[0]:.3f} ({m[1]:.3f}-{m[2]:.3f}), {med:.3f}")
        cells.append(f"{sum(r['real_reached'] for r in rs)}/{len(rs)}")
        hmd = [r["real_hmd_m"] for r in rs if r["real_hmd_m"] is not None]
        cells.append(f"{min(hmd):.0f}" if hmd else "-")
        cells.append(f"{sum(r['avoid_entries'] for r in rs)} "
                     f"({sum(r['avoid_entries'] > 0 for r in rs)})")  # fmt: skip
        if way == "companion":
            cells.append(f"median {np.median([r['replans'] for r in rs]):.0f}, "
                         f"{sum(r['audit_passed'] for r in rs)} passed / "
                         f"{sum(r['audit_failed'] for r in rs)} failed")  # fmt: skip
        else:
            cells.append("-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--encounters", type=int, default=30)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default="real-campaign")
    p.add_argument("--speedup", type=float, default=5.0)
    p.add_argument("--report-only", action="store_true")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "real.jsonl"
    done = {(r["i"], r["way"]) for r in read(path)}
    todo = [(i, w) for i in range(args.encounters) for w in WAYS if (i, w) not in done]
    if todo and not args.report_only:
        print(f"{len(done)} flights on record, {len(todo)} to fly, {args.workers} side by side",
              flush=True)  # fmt: skip
        instances = multiprocessing.Manager().Queue()
        for n in range(args.workers):
            instances.put(n + 1)  # -I 1.., leaving 0 (port 5760) to other users
        t0 = time.monotonic()
        with ProcessPoolExecutor(args.workers, initializer=_init, initargs=(instances,)) as ex:
            futures = {ex.submit(_task, i, w, args.speedup, out / "truth"): (i, w)
                       for i, w in todo}  # fmt: skip
            for n, fut in enumerate(as_completed(futures), 1):
                i, w = futures[fut]
                try:
                    r = fut.result()
                except Exception as exc:  # written down; flown again on the next run
                    print(f"  encounter {i} {w}: FAILED {exc!r}", flush=True)
                    continue
                with path.open("a") as f:
                    f.write(json.dumps(r) + "\n")
                print(f"  [{n}/{len(todo)} {time.monotonic() - t0:.0f} s] encounter {i} "
                      f"({r['model']}) {w}: HMD {r['real_hmd_m']:.0f} m, reached "
                      f"{r['real_reached']}, AVOID_ADSB {r['avoid_entries']}, wall "
                      f"{r['real_wall_s']:.0f} s", flush=True)  # fmt: skip
    records = [r for r in read(path) if r["i"] < args.encounters]
    print(table(records))
    return 0


if __name__ == "__main__":
    sys.exit(main())
