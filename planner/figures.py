"""The paper's figures (section 5): Fig. 1 the standard 2-D Gaussian PDF, Figs. 2-5 trees and paths.

All plots are in metres with equal aspect. Risk domains are drawn at their obstacle's alpha
(Eq. 9); with a radius r > 0 the grown region (points within r of the ellipse) is drawn too.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from planner.obstacles import risk_domains  # noqa: E402
from planner.rrt import PlanResult  # noqa: E402
from planner.scenario import Scenario  # noqa: E402


def ellipse_outline(mean: np.ndarray, shape: np.ndarray, radius: float = 0.0, n: int = 200):
    """Boundary (n, 2) of {x : dist(x, ellipse(mean, shape)) <= radius}, metres."""
    th = np.linspace(0.0, 2.0 * np.pi, n)
    circle = np.stack([np.cos(th), np.sin(th)], axis=1)
    pts = mean + circle @ np.linalg.cholesky(shape).T
    if radius > 0.0:
        # Offset each boundary point along its outward normal S^-1 (x - mu).
        normals = (pts - mean) @ np.linalg.inv(shape)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        pts = pts + radius * normals
    return pts


def draw_zones(ax, zones) -> None:
    """Exclusion zones hatched grey, inclusion zones outlined in blue (ENU m)."""
    seen: set[str] = set()
    for z in zones:
        if z.polygon is not None:
            ring = np.vstack([z.polygon, z.polygon[:1]])
        else:
            th = np.linspace(0.0, 2.0 * np.pi, 200)
            ring = z.center + z.radius_m * np.column_stack([np.cos(th), np.sin(th)])
        label = None if z.kind in seen else f"{z.kind} zone"
        seen.add(z.kind)
        if z.kind == "exclusion":
            ax.fill(ring[:, 0], ring[:, 1], facecolor="0.6", edgecolor="0.3", hatch="//",
                    alpha=0.6, label=label)  # fmt: skip
        else:
            ax.plot(ring[:, 0], ring[:, 1], color="tab:blue", lw=1.5, label=label)


def draw_scenario(ax, scenario: Scenario, t_s: float = 0.0) -> None:
    """Risk ellipses (at time t_s for moving obstacles), start, goal region, bounds."""
    first = True
    for obs, a in zip(scenario.obstacles, scenario.alphas, strict=True):
        for means, shapes in risk_domains(obs, a, scenario.risk, np.array([t_s])):
            mean, shape = means[0], shapes[0]
            ring = ellipse_outline(mean, shape)
            label = "risk domain" if first else None
            ax.fill(ring[:, 0], ring[:, 1], color="tab:red", alpha=0.25, lw=0, label=label)
            ax.plot(ring[:, 0], ring[:, 1], color="tab:red", lw=1.2)
            if obs.radius > 0.0:
                grown = ellipse_outline(mean, shape, obs.radius)
                ax.plot(grown[:, 0], grown[:, 1], color="tab:red", lw=0.8, ls="--",
                        label="grown by radius" if first else None)  # fmt: skip
            ax.plot(*mean, "x", color="darkred", ms=5)
            first = False
    draw_zones(ax, scenario.zones)
    goal = plt.Circle(
        scenario.goal, scenario.goal_radius, color="tab:green", alpha=0.4, label="goal region"
    )
    ax.add_patch(goal)
    ax.plot(*scenario.start, "o", color="black", ms=6, label="start")
    ax.plot(*scenario.goal, "*", color="tab:green", ms=10)
    (x0, x1), (y0, y1) = scenario.bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3, alpha=0.5)


def draw_tree(ax, result: PlanResult) -> None:
    tree = result.tree
    if tree is None or len(tree.pos) < 2:
        return
    child = np.flatnonzero(tree.parent >= 0)
    segs = np.stack([tree.pos[tree.parent[child]], tree.pos[child]], axis=1)
    ax.add_collection(
        LineCollection(
            segs,
            colors="tab:blue",
            linewidths=0.3,
            alpha=0.5,
            label=f"tree ({len(tree.pos)} nodes)",
        )
    )


def draw_path(ax, result: PlanResult, label: str) -> None:
    if result.feasible:
        ax.plot(
            result.path[:, 0],
            result.path[:, 1],
            "-",
            color="black",
            lw=2.0,
            label=f"{label} ({result.cost:.3f} m)",
        )


def plot_plan(
    scenario: Scenario,
    result: PlanResult,
    path: str | Path,
    title: str,
    show_tree: bool = True,
    show_path: bool = True,
) -> None:
    """Write one tree/path figure as PNG."""
    fig, ax = plt.subplots(figsize=(6, 7.2), dpi=130)
    draw_scenario(ax, scenario)
    if show_tree:
        draw_tree(ax, result)
    if show_path:
        draw_path(ax, result, "planned path")
    ax.set_title(title)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3, fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_gaussian_pdf(path: str | Path) -> None:
    """Fig. 1: the PDF of a standard 2-D Gaussian (Eq. 3 with mu = 0, Sigma = I)."""
    x = np.linspace(-3.5, 3.5, 121)
    xx, yy = np.meshgrid(x, x)
    pdf = np.exp(-0.5 * (xx**2 + yy**2)) / (2.0 * np.pi)
    fig = plt.figure(figsize=(6.5, 5), dpi=130)
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(xx, yy, pdf, cmap="viridis", linewidth=0, antialiased=True)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("f(x, y)")
    ax.set_title("Fig. 1: PDF of a standard 2-D Gaussian")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_paper_figures(
    directory: str | Path, star: PlanResult, plain: PlanResult, scenario: Scenario
) -> list[Path]:
    """Figs. 1-5 of the paper into ``directory``; returns the files written."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / f"fig{i}.png" for i in range(1, 6)]
    plot_gaussian_pdf(files[0])
    plot_plan(scenario, star, files[1], "Fig. 2: tree of CC-RRT*", show_path=False)
    plot_plan(scenario, star, files[2], "Fig. 3: path planned by CC-RRT*")
    plot_plan(scenario, plain, files[3], "Fig. 4: tree of CC-RRT", show_path=False)
    plot_plan(scenario, plain, files[4], "Fig. 5: path planned by CC-RRT")
    return files
