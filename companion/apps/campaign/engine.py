"""Running a campaign: encounter pairs as Ray tasks, one record per pair appended as it comes.

``DIR/results.jsonl`` holds one JSON line per finished pair (``pair.record``); a campaign run
again with the same ``DIR`` flies only the pairs it lacks, so a run that stopped is resumed by
running it again (a line cut short by the stop is ignored and flown again).
``DIR/campaign.json`` holds what the records depend on (models, the companion's configuration,
the flight limit): a second run with other settings is refused rather than mixed in. A pair
whose task failed is written to ``DIR/errors.jsonl`` (and flown again next time).

Ray (``ray.init()``): on this machine's cores by default (``workers`` of them), or on a running
cluster with ``address`` (``ray start --head`` / ``ray start --address``, README). One task per
pair, one CPU each, spread over the nodes; a worker process flies many pairs, so it imports and
loads the planner's compiled kernels once.
``run_in_process`` flies the same pairs in this process, one after the other, without Ray.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from companion.apps.campaign.metrics import weighted_ratio
from companion.apps.campaign.pair import MODELS, fly_pair
from companion.config import CompanionConfig

log = logging.getLogger(__name__)
RESULTS = "results.jsonl"
SETTINGS = "campaign.json"


def read_results(folder: Path) -> list[dict[str, Any]]:
    """The records in ``folder/results.jsonl`` (a last line cut short is skipped)."""
    path = folder / RESULTS
    if not path.exists():
        return []
    out = []
    with path.open() as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                log.warning("%s line %d is not a whole record: flown again", path, n)
    return out


def check_settings(folder: Path, settings: dict[str, Any]) -> None:
    """Write the campaign's settings, or refuse (ValueError) when ``folder`` has other ones."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / SETTINGS
    if path.exists():
        old = json.loads(path.read_text())
        if old != settings:
            diff = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
            raise ValueError(f"{folder} holds a campaign with other settings ({', '.join(diff)}: "
                             f"{ {k: old.get(k) for k in diff} }); use another --out")  # fmt: skip
    else:
        path.write_text(json.dumps(settings, indent=1) + "\n")


def todo(folder: Path, n: int) -> list[int]:
    """The campaign's encounters 0..n-1 without a record in ``folder``."""
    done = {r["i"] for r in read_results(folder)}
    return [i for i in range(n) if i not in done]


class Progress:
    """A progress bar (tqdm) with the pairs' rate, the time left and the estimates so far."""

    def __init__(self, total: int, done: list[dict[str, Any]]) -> None:
        from tqdm import tqdm

        self.records = list(done)
        self.bar = tqdm(total=total + len(done), initial=len(done), unit="pair", smoothing=0.1,
                        dynamic_ncols=True)  # fmt: skip

    def add(self, rec: dict[str, Any]) -> None:
        self.records.append(rec)
        rs = self.records
        w = [r["weight"] for r in rs]
        strata = [r["model"] for r in rs]
        parts = {}
        for key, name in (("nmac", "RR"), ("lowc", "LoWC")):
            ratio = weighted_ratio(w, [r[f"eq_{key}"] for r in rs],
                                   [r[f"uneq_{key}"] for r in rs], strata, n_boot=0)  # fmt: skip
            parts[name] = f"{ratio.value:.3f}" if ratio.value != float("inf") else "-"
        parts["cpu/pair"] = f"{sum(r['cpu_s'] for r in rs[-20:]) / min(len(rs), 20):.1f}s"
        self.bar.set_postfix(parts, refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def _append(folder: Path, name: str, rec: dict[str, Any]) -> None:
    with (folder / name).open("a") as f:
        f.write(json.dumps(rec) + "\n")
        f.flush()


def run_in_process(folder: Path, ids: Iterable[int], models: tuple[str, ...],
                   cfg: CompanionConfig, max_s: float,
                   on_record: Callable[[dict], None] | None = None) -> int:  # fmt: skip
    """Fly ``ids`` here, one after the other; returns the number of failed pairs."""
    failed = 0
    for i in ids:
        try:
            rec = fly_pair(i, models, cfg, max_s)
        except Exception as exc:
            log.exception("encounter %d failed", i)
            rec = exc
        failed += not _keep(folder, i, rec, on_record)
    return failed


def _keep(folder: Path, i: int, rec: dict | Exception,
          on_record: Callable[[dict], None] | None) -> bool:  # fmt: skip
    """Write a finished pair's record, or its error (flown again next time); True for a record."""
    if isinstance(rec, Exception):
        _append(folder, "errors.jsonl", {"i": i, "error": repr(rec)})
        return False
    _append(folder, RESULTS, rec)
    if on_record is not None:
        on_record(rec)
    return True


def _quiet_worker() -> None:
    logging.basicConfig(level=logging.ERROR)
    logging.getLogger().setLevel(logging.ERROR)


def run_on_ray(folder: Path, ids: list[int], models: tuple[str, ...], cfg: CompanionConfig,
               max_s: float, address: str | None = None, workers: int | None = None,
               on_record: Callable[[dict], None] | None = None) -> int:  # fmt: skip
    """Fly ``ids`` as Ray tasks (module docstring); returns the number of failed pairs."""
    import ray

    t0 = time.monotonic()
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    log.info("ray.init: %.1f s, %s CPUs", time.monotonic() - t0,
             ray.cluster_resources().get("CPU"))  # fmt: skip

    @ray.remote(num_cpus=1, max_retries=0, scheduling_strategy="SPREAD")
    def task(i: int) -> dict[str, Any]:
        _quiet_worker()
        rec = fly_pair(i, models, cfg, max_s)
        return rec | {"ray_node": ray.get_runtime_context().get_node_id()}

    failed = 0
    try:
        pending = {task.remote(i): i for i in ids}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                i = pending.pop(ref)
                try:
                    rec = ray.get(ref)
                except Exception as exc:  # the task's error
                    log.error("encounter %d failed: %s", i, exc)
                    rec = exc
                failed += not _keep(folder, i, rec, on_record)
    finally:
        ray.shutdown()
    return failed


def settings_of(models: tuple[str, ...], cfg: CompanionConfig, max_s: float) -> dict[str, Any]:
    """What a campaign's records depend on: the models, the companion's whole configuration
    (a digest of it: a file edited between two runs is another campaign), the flight limit."""
    digest = hashlib.sha256(repr(cfg).encode()).hexdigest()[:16]
    return {"models": list(models), "config_sha256": digest, "max_s": max_s}


__all__ = ["MODELS", "Progress", "check_settings", "read_results", "run_in_process",
           "run_on_ray", "settings_of", "todo"]  # fmt: skip
