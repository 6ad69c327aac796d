"""Campaign throughput: encounter pairs (unequipped + equipped) per core-hour, 1 to N workers.

Flies the same encounters (ids from ``--first`` on) three or four ways and prints, per way, the
CPU seconds per pair (each task's own ``getrusage`` of the process that flew it: the sim, the
plain client and the companion all run in it), pairs per core-hour from that CPU time, the sim
seconds flown per CPU second, and the wall figures (pairs per wall hour, the speed-up over one
worker). The machine may be shared with other jobs: the CPU figures are the ones to compare, the
wall ones say what this machine gave at the time.

- ``1 worker``: in this process, one pair after another (no Ray);
- ``Ray, K workers``: ``ray.init(num_cpus=K)`` on this machine, K = 1 .. ``--workers``;
- ``Ray, two nodes``: a cluster of two nodes of ``--workers // 2`` CPUs each on this machine
  (Ray's ``cluster_utils.Cluster``, on loopback), as ``ray start --head`` + ``ray start
  --address`` would make.

    python bench/campaign_throughput.py [--pairs 8] [--workers 2] [--first 1000]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault(
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0"
)  # a one-machine cluster on 127.0.0.1

import numpy as np  # noqa: E402

from companion.apps.campaign import engine  # noqa: E402
from companion.apps.campaign.pair import MODELS, fly_pair  # noqa: E402
from companion.config import CompanionConfig  # noqa: E402


def _line(name: str, recs: list[dict], wall_s: float, base_wall: float | None) -> str:
    cpu = np.array([r["cpu_s"] for r in recs])
    sim = sum(r["uneq_sim_s"] + r["eq_sim_s"] for r in recs)
    per_h = 3600.0 * len(recs) / wall_s
    speedup = f"{base_wall / wall_s:.2f}x" if base_wall else "-"
    uneq, eq = (np.mean([r[f"{k}_cpu_s"] for r in recs]) for k in ("uneq", "eq"))
    return (f"| {name} | {len(recs)} | {cpu.mean():.2f} (uneq {uneq:.2f}, eq {eq:.2f}) | "
            f"{3600.0 / cpu.mean():.0f} | "
            f"{sim / cpu.sum():.0f} | {wall_s:.0f} | {per_h:.0f} | {speedup} |")  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=8, help="pairs per way")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--first", type=int, default=1000, help="the first encounter id flown")
    p.add_argument("--skip", nargs="*", default=[], choices=["single", "ray", "cluster"])
    args = p.parse_args()
    cfg = CompanionConfig()
    ids = list(range(args.first, args.first + args.pairs))
    fly_pair(ids[0], MODELS, cfg)  # imports, compiled kernels: once per process, as per worker
    rows, base = [], None
    if "single" not in args.skip:
        t0 = time.monotonic()
        recs = [fly_pair(i, MODELS, cfg) for i in ids]
        base = time.monotonic() - t0
        rows.append(_line("1 worker, no Ray", recs, base, None))
        print(rows[-1], flush=True)
    ways: list[tuple[str, dict]] = []
    if "ray" not in args.skip:
        ways += [(f"Ray, {k} worker{'s' * (k > 1)}", {"workers": k})
                 for k in range(1, args.workers + 1)]  # fmt: skip
    if "cluster" not in args.skip and args.workers >= 2:
        ways.append((f"Ray, two nodes of {args.workers // 2} CPUs", {"cluster": True}))
    for name, how in ways:
        with tempfile.TemporaryDirectory() as tmp:
            cluster = None
            address = None
            if how.get("cluster"):
                from ray.cluster_utils import Cluster

                node = {"num_cpus": args.workers // 2, "include_dashboard": False}
                cluster = Cluster(initialize_head=True, head_node_args=node)
                cluster.add_node(**node)
                cluster.wait_for_nodes()
                address = cluster.address
            t0 = time.monotonic()
            try:
                engine.run_on_ray(Path(tmp), ids, MODELS, cfg, 400.0, address, how.get("workers"))
            finally:
                if cluster is not None:
                    cluster.shutdown()
            wall = time.monotonic() - t0  # with ray.init and its workers' first imports
            recs = engine.read_results(Path(tmp))
        rows.append(_line(name, recs, wall, base))
        print(rows[-1], flush=True)
    print("\n| way | pairs | CPU s per pair | pairs per core-hour (CPU) | sim s per CPU s | wall s "
          "| pairs per wall hour | wall speed-up over 1 worker |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
