"""The demo's picture: what flew, what the companion believed, and why the route bends.

Drawn from the truth file (ground truth, ENU metres around home) and the companion's event log:

* the flown track (truth) and each intruder's track, with time marks every ``mark_s`` seconds
  of flight on both (the same time on both lines is the same instant);
* every route the companion uploaded (dashed), the replan points;
* for each intruder, the instant of closest approach: both positions, the distance, the
  protected radius, and the intruder's risk domain at that instant as the companion predicted
  it when it planned the route it flew (the plan's risk domain, chi-square ellipse or
  half-plane's, grown by the protected radius): the route bends to stay outside that shape,
  not around the intruder's true position;
* home and the goal.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from companion.guidance.events import obstacle_from_record
from planner.chance import risk_model_named


def _belief_at(events: list[dict], track_id: str, t_s: float, delta: float):
    """(mean, shape k*Sigma, radius, alpha) of ``track_id`` at vehicle time ``t_s`` as predicted
    by the last plan made before ``t_s`` that knew it (alpha = ``delta`` / its obstacles, Eq.
    10); None if none did."""
    plans = [e for e in events if e["event"] == "plan" and e.get("feasible")
             and e["t_vehicle_s"] <= t_s]  # fmt: skip
    for plan in reversed(plans):
        used = plan.get("obstacles_used", [])
        for rec in used:
            if rec["name"] == track_id:
                obs = obstacle_from_record(rec)
                means, covs = obs.predict(np.array([t_s - plan["epochs_tried_s"][0]]))
                alpha = delta / len(used)
                k = risk_model_named(plan.get("risk_model", "ellipse")).threshold(alpha)
                return means[0], k * covs[0], obs.radius, alpha
    return None


def _ellipse(mean: np.ndarray, shape: np.ndarray, grow: float, n: int = 120) -> np.ndarray:
    """Outline of {x : dist(x, ellipse(mean, shape)) <= grow}, approximately (offset curve)."""
    w, v = np.linalg.eigh(shape)
    th = np.linspace(0, 2 * np.pi, n)
    unit = np.column_stack([np.cos(th), np.sin(th)])
    pts = unit * np.sqrt(np.maximum(w, 0.0)) @ v.T
    normals = unit / np.sqrt(np.maximum(w, 1e-12)) @ v.T
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return mean + pts + grow * normals


def plot_demo(
    path: Path,
    truth: list[dict],
    events: list[dict],
    goal_enu: np.ndarray,
    radius: float,
    title: str,
    delta: float,
    show: bool = False,
    mark_s: float = 20.0,
) -> None:
    """Write the picture (module docstring) to ``path``; with ``show`` (and a display) also in
    a window. ``delta``: the risk bound the plans shared among their intruders."""
    import matplotlib

    if not show or not os.environ.get("DISPLAY"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    flying = [r for r in truth if r["ownship"].get("armed")] or truth
    t = np.array([r["t_sim_s"] for r in flying])
    own = np.array([r["ownship"]["enu_m"][:2] for r in flying])
    t0 = t[0]
    fig, ax = plt.subplots(figsize=(8.0, 8.0), dpi=120)
    colors = plt.cm.tab10(np.linspace(0, 1, 10))
    routes = [e for e in events if e["event"] == "upload"]
    for k, e in enumerate(routes):
        p = np.asarray(e["path_enu_m"])
        ax.plot(p[:, 0], p[:, 1], "--", color="gray", lw=1.0, alpha=0.9,
                label="uploaded routes (checked)" if k == 0 else None)  # fmt: skip
    for e in events:
        if e["event"] == "replan":
            q = np.asarray(e["replan_point_enu_m"])
            ax.plot(*q, "s", color="gray", ms=5, label=None)
    airspace = next((e for e in events if e["event"] == "airspace"), {})
    labelled: set[str] = set()
    for z in airspace.get("zones", []):
        label = None if z["kind"] in labelled else f"fence: {z['kind']} zone (the vehicle's)"
        labelled.add(z["kind"])
        if "polygon" in z:
            ring = np.asarray(z["polygon"] + z["polygon"][:1], float)
        else:
            th = np.linspace(0.0, 2.0 * np.pi, 100)
            c, r = np.asarray(z["circle"]["center"]), z["circle"]["radius"]
            ring = c + r * np.column_stack([np.cos(th), np.sin(th)])
        if z["kind"] == "exclusion":
            ax.fill(ring[:, 0], ring[:, 1], facecolor="0.6", edgecolor="0.3", hatch="//",
                    alpha=0.6, label=label)  # fmt: skip
        else:
            ax.plot(ring[:, 0], ring[:, 1], color="tab:blue", lw=1.5, label=label)
    ax.plot(own[:, 0], own[:, 1], "-", color="black", lw=2.0, label="flown (truth)")
    ids = sorted({tid for r in flying for tid in r["intruders"]})
    extent = [own, goal_enu[None, :]]
    for i, tid in enumerate(ids):
        c = colors[(i + 1) % 10]
        rows = [(r["t_sim_s"], r["intruders"][tid]["enu_m"][:2], k)
                for k, r in enumerate(flying) if tid in r["intruders"]]  # fmt: skip
        ti = np.array([x[0] for x in rows])
        pi = np.array([x[1] for x in rows])
        oi = own[[x[2] for x in rows]]
        ax.plot(pi[:, 0], pi[:, 1], "-", color=c, lw=1.3, label=f"intruder {tid} (truth)")
        d = np.hypot(*(pi - oi).T)
        j = int(np.argmin(d))
        belief = _belief_at(events, tid, ti[j], delta)
        if belief is not None:
            mean, shape, grow, alpha = belief
            outline = _ellipse(mean, shape, grow)
            ax.fill(
                outline[:, 0],
                outline[:, 1],
                color=c,
                alpha=0.15,
                lw=0,
                label=f"its risk domain at closest approach, as predicted (alpha {alpha:.3g})",
            )
            ax.plot(outline[:, 0], outline[:, 1], "-", color=c, lw=0.6, alpha=0.6)
            extent.append(outline)
        ax.add_patch(plt.Circle(pi[j], radius, color=c, fill=False, ls=":", lw=0.8))
        ax.plot([pi[j, 0], oi[j, 0]], [pi[j, 1], oi[j, 1]], "-", color=c, lw=0.8)
        ax.plot(*pi[j], "o", color=c, ms=5)
        ax.plot(*oi[j], "o", color="black", ms=5)
        ax.annotate(f"closest {d[j]:.0f} m at {ti[j] - t0:.0f} s", (pi[j] + oi[j]) / 2,
                    fontsize=8, color=c, xytext=(6, -10), textcoords="offset points")  # fmt: skip
        for tm in np.arange(mark_s, ti[-1] - t0, mark_s):
            m = int(np.argmin(np.abs(ti - t0 - tm)))
            ax.plot(*pi[m], ".", color=c, ms=6)
            ax.annotate(f"{tm:.0f}", pi[m], fontsize=7, color=c, xytext=(3, 3),
                        textcoords="offset points")  # fmt: skip
        extent.append(pi[max(j - 5, 0) : j + 6])  # the view covers the encounter, not all
    for tm in np.arange(mark_s, t[-1] - t0, mark_s):
        m = int(np.argmin(np.abs(t - t0 - tm)))
        ax.plot(*own[m], ".", color="black", ms=6)
        ax.annotate(f"{tm:.0f} s", own[m], fontsize=7, xytext=(-18, 3), textcoords="offset points")
    ax.plot(0, 0, "o", color="black")
    ax.annotate("home", (0, 0), fontsize=8, xytext=(5, -12), textcoords="offset points")
    ax.add_patch(plt.Circle(goal_enu, 5.0, color="tab:green", alpha=0.5))
    ax.plot(*goal_enu, "*", color="tab:green", ms=14, label="goal")
    pts = np.vstack([p for p in extent if len(p)] + [np.asarray(e["path_enu_m"]) for e in routes])
    lo, hi = pts.min(axis=0) - 200.0, pts.max(axis=0) + 200.0
    span = max(hi - lo)
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - span / 2, mid[0] + span / 2)
    ax.set_ylim(mid[1] - span / 2, mid[1] + span / 2)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper left", fontsize=7, framealpha=0.85)
    ax.text(0.99, 0.01, f"time marks: seconds since take-off, every {mark_s:.0f} s",
            transform=ax.transAxes, ha="right", va="bottom", fontsize=7)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path)
    if show and os.environ.get("DISPLAY"):
        plt.show()
    plt.close(fig)
