"""Plots for the tabular sandbox: fronts (2-D projections + a 3-D view) and gridworlds.

All functions write a PNG atomically and close their figure. Matplotlib's Agg backend
is selected, so they run headless.
"""

from __future__ import annotations

import itertools
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap, PowerNorm

from smorl.io import atomic_path
from tabular.gridworld import MOVES
from tabular.model import TabularCMDP

FRONT_STYLES = {  # name → (marker, colour)
    "LP": ("o", "#1f77b4"),
    "lp": ("o", "#1f77b4"),
    "switch": ("s", "#2ca02c"),
    "fixed": ("^", "#d62728"),
}


def _save(fig: plt.Figure, path: str | os.PathLike) -> None:
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=130, bbox_inches="tight", format="png")
    plt.close(fig)


def _hull_order_2d(p: np.ndarray) -> np.ndarray:
    """Points of a 2-D Pareto front ordered by the first objective (for drawing the edges)."""
    return p[np.argsort(p[:, 0])]


def plot_fronts(
    fronts: dict[str, np.ndarray],
    names: list[str],
    path: str | os.PathLike,
    title: str = "Pareto front (extreme points)",
    units: str = "discounted return",
    reference_point: np.ndarray | None = None,
) -> None:
    """Every pair of objectives as a 2-D projection, plus a 3-D view when ``k ≥ 3``.

    Args:
        fronts: name → ``(n, k)`` extreme points (several fronts are overlaid).
        names: the ``k`` objective names.
        reference_point: drawn as a cross in each projection if given.
    """
    k = len(names)
    pairs = list(itertools.combinations(range(k), 2)) if k >= 2 else []
    n_panels = max(1, len(pairs)) + (1 if k >= 3 else 0)
    cols = min(3, n_panels)
    rows = int(np.ceil(n_panels / cols))
    fig = plt.figure(figsize=(4.6 * cols, 4.0 * rows))
    for idx, (i, j) in enumerate(pairs or [(0, 0)]):
        ax = fig.add_subplot(rows, cols, idx + 1)
        for name, pts in fronts.items():
            pts = np.asarray(pts, float).reshape(-1, k)
            if not len(pts):
                continue
            marker, colour = FRONT_STYLES.get(name, ("o", None))
            if k == 1:
                ax.scatter(pts[:, 0], np.zeros(len(pts)), marker=marker, color=colour, label=name)
                continue
            ax.scatter(
                pts[:, i],
                pts[:, j],
                marker=marker,
                color=colour,
                s=36,
                alpha=0.85,
                label=f"{name} ({len(pts)} pts)",
                edgecolor="k",
                linewidth=0.4,
                zorder=3,
            )
            if k == 2:
                o = _hull_order_2d(pts)
                ax.plot(o[:, 0], o[:, 1], color=colour, lw=1, alpha=0.7)
        if reference_point is not None and k >= 2:
            ax.scatter(
                [reference_point[i]],
                [reference_point[j]],
                marker="x",
                color="grey",
                label="reference point",
                zorder=2,
            )
        ax.set_xlabel(f"{names[i]} ({units})")
        ax.set_ylabel(f"{names[j]} ({units})" if k >= 2 else "")
        ax.grid(alpha=0.3)
        if idx == 0:
            ax.legend(fontsize=8, loc="best")
        if k > 2:
            ax.set_title(f"projection: {names[i]} vs {names[j]}", fontsize=10)
    if k >= 3:
        ax = fig.add_subplot(rows, cols, n_panels, projection="3d")
        for name, pts in fronts.items():
            pts = np.asarray(pts, float).reshape(-1, k)
            if len(pts):
                marker, colour = FRONT_STYLES.get(name, ("o", None))
                ax.scatter(
                    pts[:, 0],
                    pts[:, 1],
                    pts[:, 2],
                    marker=marker,
                    color=colour,
                    label=name,
                    depthshade=False,
                    edgecolor="k",
                    linewidth=0.3,
                )
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.set_zlabel(names[2])
        ax.set_title(f"3-D view ({names[0]}, {names[1]}, {names[2]})", fontsize=10)
    fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)


def plot_corridor_policy(
    cmdp: TabularCMDP,
    policy: np.ndarray,
    occupancy: np.ndarray,
    path: str | os.PathLike,
    title: str = "CMDP policy on the corridor",
) -> None:
    """The corridor with obstacles and goals, the policy as mean-displacement arrows and
    the discounted state occupancy as a heat map; one panel per active goal."""
    ex = cmdp.extras
    if "layout" not in ex or "state_xy" not in ex:
        raise ValueError("this CMDP carries no grid layout (extras 'layout', 'state_xy')")
    layout = np.asarray(ex["layout"], dtype=bool)
    W, L = layout.shape
    xy = np.asarray(ex["state_xy"], dtype=int)
    goal = np.asarray(ex["state_goal"], dtype=int)
    occ_s = np.asarray(occupancy).sum(axis=1)
    disp = np.asarray(policy) @ MOVES  # expected (dx, dy) of the commanded action
    vmax = max(occ_s.max(), 1e-12)
    fig, axes = plt.subplots(
        1,
        2,
        figsize=(max(8.0, 0.55 * L * 2 + 1.5), 0.55 * W + 2.0),
        squeeze=False,
        layout="constrained",
    )
    norm = PowerNorm(gamma=0.5, vmin=0.0, vmax=vmax)
    for g, ax in zip((1, 0), axes[0]):
        heat = np.full((W, L), np.nan)
        sel = goal == g
        heat[xy[sel, 1], xy[sel, 0]] = occ_s[sel]
        im = ax.imshow(
            heat, origin="lower", cmap="viridis", norm=norm, extent=(-0.5, L - 0.5, -0.5, W - 0.5)
        )
        ax.imshow(
            np.where(layout, 1.0, np.nan),
            origin="lower",
            cmap=ListedColormap(["#444444"]),
            extent=(-0.5, L - 0.5, -0.5, W - 0.5),
        )
        gx = L - 1 if g == 1 else 0
        ax.add_patch(
            plt.Rectangle(
                (gx - 0.5, -0.5),
                1,
                W,
                fill=False,
                ec="gold",
                lw=2.5,
                hatch="//",
                label="active goal",
            )
        )
        ax.quiver(
            xy[sel, 0],
            xy[sel, 1],
            disp[sel, 0],
            disp[sel, 1],
            angles="xy",
            scale_units="xy",
            scale=1.6,
            color="white",
            width=0.006,
            pivot="middle",
        )
        stay = sel & (np.asarray(policy)[:, 4] > 0.5)
        ax.scatter(
            xy[stay, 0],
            xy[stay, 1],
            s=40,
            facecolor="none",
            edgecolor="white",
            marker="o",
            linewidth=1.5,
            label="mostly stay",
        )
        ax.set_xticks(range(L))
        ax.set_yticks(range(W))
        ax.set_xlabel("x (cell)")
        ax.set_ylabel("y (cell)")
        ax.set_title(f"goal at the {'right' if g == 1 else 'left'} end")
        ax.legend(
            loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=2, fontsize=8, facecolor="#888888"
        )
    cb = fig.colorbar(im, ax=axes[0].tolist(), shrink=0.9)
    cb.set_label("discounted state occupancy (sqrt scale)")
    fig.suptitle(title + "\ngrey: obstacles; arrows: mean commanded move")
    _save(fig, path)
