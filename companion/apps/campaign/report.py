"""`ccrrt campaign report DIR`: the table and the plots of a campaign's records.

The table (Markdown, on stdout): per model and over all, the encounters, NMAC / LoWC / loss of
the protected radius unequipped and equipped (counts), the weighted risk ratio, LoWC ratio and
radius ratio with their 95 % paired-bootstrap intervals (``metrics``), the time cost (equipped
time to the goal over the unequipped flight's, weighted mean with its interval, and the median),
the stretch, the equipped outcomes, the audit of every equipped upload, and the cost of the
campaign (CPU seconds per pair, pairs per core-hour). The plots (``DIR/report.png``): the ratios
with their intervals, the horizontal miss distance equipped against unequipped, the separation
histograms, and the time cost. ``DIR/results.parquet`` is the records as a table (pyarrow).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from companion.apps.campaign import metrics as mx

EVENTS = (("nmac", "NMAC"), ("lowc", "LoWC"), ("loss_radius", "loss of radius"))
TOP = 1.5  # the ratio plot's top


def _groups(records: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    models = sorted({r["model"] for r in records})
    out = {m: [r for r in records if r["model"] == m] for m in models}
    if len(models) > 1:
        out["all"] = records
    return out


def ratios(rs: list[dict[str, Any]], n_boot: int = 2000) -> dict[str, mx.Ratio]:
    w, strata = [r["weight"] for r in rs], [r["model"] for r in rs]
    return {key: mx.weighted_ratio(w, [r[f"eq_{key}"] for r in rs],
                                   [r[f"uneq_{key}"] for r in rs], strata, n_boot)
            for key, _ in EVENTS}  # fmt: skip


def summary(records: list[dict[str, Any]], n_boot: int = 2000) -> dict[str, dict[str, Any]]:
    """Per group (each model, "all"): the ratios, the time cost and stretch, the outcomes."""
    out = {}
    for name, rs in _groups(records).items():
        both = [r for r in rs if r["time_ratio"] is not None]
        stretch = [r for r in rs if r["stretch"] is not None]
        out[name] = {
            "n": len(rs),
            "ratios": ratios(rs, n_boot),
            "time": mx.weighted_mean_ci([r["weight"] for r in both],
                                        [r["time_ratio"] for r in both], n_boot),
            "time_median": float(np.median([r["time_ratio"] for r in both])) if both else np.nan,
            "extra_s_median": float(np.median([r["extra_time_s"] for r in both]))
            if both else np.nan,
            "stretch": mx.weighted_mean_ci([r["weight"] for r in stretch],
                                           [r["stretch"] for r in stretch], n_boot),
            "outcomes": Counter(r["eq_outcome"] for r in rs),
            "uneq_reached": sum(r["uneq_reached"] for r in rs),
            "audit": (sum(r["eq_audit_passed"] for r in rs), sum(r["eq_audit_failed"] for r in rs)),
            "replans_median": float(np.median([r["eq_replans"] for r in rs])),
        }  # fmt: skip
    return out


def table(records: list[dict[str, Any]], n_boot: int = 2000) -> str:
    """The Markdown table of the module docstring."""
    s = summary(records, n_boot)
    lines = [
        "| set | pairs | NMAC uneq / eq | risk ratio (95 % CI) | LoWC uneq / eq | LoWC ratio "
        "(95 % CI) | loss of radius uneq / eq | radius ratio (95 % CI) | time / unequipped: "
        "weighted mean (95 % CI), median | stretch (95 % CI) | equipped outcomes | audit "
        "passed / failed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, g in s.items():
        cells = [name, str(g["n"])]
        for key, _ in EVENTS:
            r = g["ratios"][key]
            cells.append(f"{r.n_unequipped} / {r.n_equipped}")
            cells.append(_ratio_text(r))
        t, st = g["time"], g["stretch"]
        cells.append(f"{t[0]:.3f} ({t[1]:.3f}-{t[2]:.3f}), {g['time_median']:.3f}")
        cells.append(f"{st[0]:.3f} ({st[1]:.3f}-{st[2]:.3f})")
        cells.append(", ".join(f"{k} {v}" for k, v in sorted(g["outcomes"].items())))
        cells.append(f"{g['audit'][0]} / {g['audit'][1]}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _ratio_text(r: mx.Ratio) -> str:
    if not np.isfinite(r.value):
        return "- (no unequipped event)"
    high = "inf" if not np.isfinite(r.high) else f"{r.high:.3f}"
    return f"{r.value:.3f} ({r.low:.3f}-{high})"


def cost_text(records: list[dict[str, Any]]) -> str:
    """CPU and wall seconds per pair and pairs per core-hour (CPU-time based, as the machine is
    shared), sim seconds flown per CPU second."""
    if not records:
        return "no records"
    cpu = np.array([r["cpu_s"] for r in records])
    wall = np.array([r["wall_s"] for r in records])
    sim = np.array([r["uneq_sim_s"] + r["eq_sim_s"] for r in records])
    return (f"cost: {cpu.mean():.2f} CPU s per pair (unequipped "
            f"{np.mean([r['uneq_cpu_s'] for r in records]):.2f}, equipped "
            f"{np.mean([r['eq_cpu_s'] for r in records]):.2f}), {wall.mean():.2f} wall s per pair "
            f"in its task; {3600.0 / cpu.mean():.0f} pairs per core-hour; "
            f"{sim.sum() / cpu.sum():.0f} sim s flown per CPU s")  # fmt: skip


def plot(records: list[dict[str, Any]], path: Path, n_boot: int = 2000) -> None:
    """The four panels of the module docstring, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = summary(records, n_boot)
    fig, ax = plt.subplots(2, 2, figsize=(13, 10))
    a = ax[0, 0]
    names = list(s)
    for k, (key, _) in enumerate(EVENTS):
        for j, name in enumerate(names):
            r = s[name]["ratios"][key]
            x = k + (j - (len(names) - 1) / 2) * 0.18
            if np.isfinite(r.value):
                hi = min(r.high, TOP)  # an interval open above is drawn to the top, marked
                a.errorbar(x, r.value, yerr=[[r.value - r.low], [hi - r.value]], fmt="o",
                           color=f"C{j}", capsize=4, label=name if k == 0 else None)  # fmt: skip
                if r.high > TOP:
                    a.annotate("", (x, TOP), (x, TOP - 0.08), color=f"C{j}",
                               arrowprops={"arrowstyle": "->", "color": f"C{j}"})  # fmt: skip
    a.axhline(1.0, color="grey", lw=0.8, ls="--")
    a.set_xticks(range(len(EVENTS)), [label for _, label in EVENTS])
    a.set_ylabel("equipped / unequipped (weighted), 95 % CI")
    a.set_title("risk ratios")
    a.set_ylim(0.0, TOP)
    if a.get_legend_handles_labels()[0]:
        a.legend()
    a = ax[0, 1]
    for j, m in enumerate(sorted({r["model"] for r in records})):
        rs = [r for r in records if r["model"] == m and r["eq_hmd_m"] is not None
              and r["uneq_hmd_m"] is not None]  # fmt: skip
        a.scatter([max(r["uneq_hmd_m"], 1.0) for r in rs], [max(r["eq_hmd_m"], 1.0) for r in rs],
                  s=12, color=f"C{j}", label=m, alpha=0.7)  # fmt: skip
    lim = [1.0, 3000.0]
    a.plot(lim, lim, color="grey", lw=0.8)
    for v, label in ((mx.NMAC_M[0], "NMAC"), (mx.LOWC_M[0], "LoWC")):
        a.axvline(v, color="red", lw=0.6, ls=":")
        a.axhline(v, color="red", lw=0.6, ls=":")
        a.text(v, lim[1] * 0.7, f" {label}", color="red", fontsize=8)
    a.set_xscale("log")
    a.set_yscale("log")
    a.set_xlim(lim)
    a.set_ylim(lim)
    a.set_xlabel("unequipped: horizontal miss distance (m; under 1 m drawn at 1)")
    a.set_ylabel("equipped: horizontal miss distance (m)")
    a.set_title("miss distance, per encounter")
    a.legend()
    a = ax[1, 0]
    bins = np.linspace(0.0, 1200.0, 41)
    for key, label in (("uneq", "unequipped"), ("eq", "equipped")):
        a.hist([r[f"{key}_hmd_m"] for r in records if r[f"{key}_hmd_m"] is not None], bins,
               histtype="step", lw=1.5, label=label,
               weights=[r["weight"] for r in records if r[f"{key}_hmd_m"] is not None])  # fmt: skip
    for v in (mx.NMAC_M[0], mx.LOWC_M[0]):
        a.axvline(v, color="red", lw=0.6, ls=":")
    a.set_xlabel("horizontal miss distance (m)")
    a.set_ylabel("weighted count")
    a.set_title("separation (weighted)")
    a.legend()
    a = ax[1, 1]
    tr = [r["time_ratio"] for r in records if r["time_ratio"] is not None]
    a.hist(tr, np.linspace(0.9, max(2.0, max(tr, default=2.0)), 45))
    a.set_xlabel("equipped time to the goal / unequipped")
    a.set_ylabel("encounters")
    a.set_title("time cost")
    fig.suptitle(f"ccrrt campaign: {len(records)} encounter pairs")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_parquet(records: list[dict[str, Any]], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.Table.from_pylist(records), path)
