"""Figures for the exact meta-policy (plots (a)–(d) of docs/tabular.md).

(a) :func:`plot_meta_policy` top row — the corridor with the per-state entropy of
    ``ω_λ*`` as a heat map (one panel per active goal) and each state's most likely ``z``
    written in its cell.
(b) :func:`plot_meta_policy` bottom row — the marginal of each ``z`` dimension at a cell
    just before the obstacle cluster vs a cell in open space (the tabular twin of the
    paper's Figure 4).
(c) :func:`plot_compare` — ``F_LP``, ``F_switch``, ``F_fixed`` overlaid in 2-D projections.
(d) :func:`plot_alpha_sweep` — entropy, cost and λ* against α.

``python -m experiments.meta_figures --out docs/figures`` draws all four on the default corridor.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np
from matplotlib.gridspec import GridSpec

from smorl.io import atomic_path
from tabular.model import TabularCMDP

GOAL_NAMES = {0: "heading left (goal x = 0)", 1: "heading right (goal x = L−1)"}


def _save(fig: plt.Figure, path: str | os.PathLike, dpi: int = 120) -> None:
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format="png")
    plt.close(fig)


def _fmt(v: float) -> str:
    s = f"{v:.2f}".rstrip("0").rstrip(".")
    return s[1:] if s.startswith("0.") else s


def _state_index(cmdp: TabularCMDP) -> np.ndarray:
    """``(2, width, length)`` state id of each (goal, cell), −1 on obstacles."""
    W, L = np.asarray(cmdp.extras["layout"]).shape
    xy = np.asarray(cmdp.extras["state_xy"], int)
    g = np.asarray(cmdp.extras["state_goal"], int)
    idx = -np.ones((2, W, L), dtype=int)
    idx[g, xy[:, 1], xy[:, 0]] = np.arange(cmdp.S)
    return idx


def marginal_cells(cmdp: TabularCMDP, entropy: np.ndarray | None = None) -> dict[str, int]:
    """The two states of plot (b), both heading right (towards the obstacle cluster).

    ``"before obstacles"``: among the free cells one or two columns left of the left-most
    obstacle column, the one where ``ω`` is most contracted (least ``entropy``; without
    ``entropy``, the cell on the left-most obstacle's row). ``"open space"``: the free cell
    of the same column farthest (Manhattan) from every obstacle.
    """
    layout = np.asarray(cmdp.extras["layout"], bool)
    idx = _state_index(cmdp)
    W, L = layout.shape
    ys, xs = np.nonzero(layout)
    if not xs.size:
        return {"open space": int(idx[1, W // 2, min(1, L - 1)])}
    x0 = int(xs.min())
    cand = [(y, x) for x in (x0 - 2, x0 - 1) if x >= 0 for y in range(W) if idx[1, y, x] >= 0]
    if entropy is not None and cand:
        y_b, x_b = min(cand, key=lambda c: entropy[idx[1, c[0], c[1]]])
    else:
        y_b, x_b = int(ys[np.argmin(xs)]), max(x0 - 1, 0)
    dist = [(min(abs(y - yo) + abs(x_b - xo) for yo, xo in zip(ys, xs)), y)
            for y in range(W) if idx[1, y, x_b] >= 0]
    y_o = max(dist)[1]
    return {"before obstacles": int(idx[1, y_b, x_b]), "open space": int(idx[1, y_o, x_b])}


def _marginals(Z: np.ndarray, omega_s: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    vals, inv = np.unique(np.round(Z[:, dim], 12), return_inverse=True)
    if vals.size > 24:  # a free-form grid: histogram on 12 bins
        edges = np.linspace(0, 1, 13)
        inv = np.clip(np.digitize(Z[:, dim], edges) - 1, 0, 11)
        vals = 0.5 * (edges[1:] + edges[:-1])
    return vals, np.bincount(inv, weights=omega_s, minlength=vals.size)


def plot_meta_policy(cmdp: TabularCMDP, sol, path: str | os.PathLike,
                     title: str | None = None) -> None:
    """Plots (a) and (b) for a :class:`tabular.exact.meta.MetaSolution` on a corridor gridworld."""
    layout = np.asarray(cmdp.extras["layout"], bool)
    W, L = layout.shape
    idx = _state_index(cmdp)
    Z = np.asarray(sol.z)
    names = list(cmdp.reward_names)
    hmax = float(np.log(len(Z)))
    cells = marginal_cells(cmdp, sol.entropy)
    fig_w = max(11.0, 0.95 * L + 1.5)
    map_h = 0.8 * fig_w * W / L + 0.8
    fig = plt.figure(figsize=(fig_w, 2 * map_h + 3.0))
    gs = GridSpec(3, 4, figure=fig, height_ratios=[map_h, map_h, 2.6], hspace=0.42,
                  wspace=0.3, top=1 - 0.75 / (2 * map_h + 3.0), bottom=0.06)
    cmap = plt.get_cmap("viridis").with_extremes(bad="#202020")
    im = None
    for row, g in enumerate((1, 0)):
        ax = fig.add_subplot(gs[row, :])
        ent = np.full((W, L), np.nan)
        free = idx[g] >= 0
        ent[free] = sol.entropy[idx[g][free]]
        im = ax.imshow(np.ma.masked_invalid(ent), origin="lower", cmap=cmap, vmin=0, vmax=hmax,
                       aspect="equal", extent=(-0.5, L - 0.5, -0.5, W - 0.5))
        for y in range(W):
            for x in range(L):
                s = idx[g, y, x]
                if s < 0:
                    ax.text(x, y, "obstacle", ha="center", va="center", fontsize=5.5,
                            color="#bbbbbb")
                    continue
                zbest = Z[int(np.argmax(sol.omega[s]))]
                half = (len(zbest) + 1) // 2
                txt = " ".join(_fmt(v) for v in zbest[:half]) + "\n" + " ".join(
                    _fmt(v) for v in zbest[half:])
                colour = "black" if sol.entropy[s] > 0.6 * hmax else "white"
                ax.text(x, y, txt, ha="center", va="center", fontsize=6, color=colour,
                        family="monospace")
        for label, s in cells.items():
            if np.asarray(cmdp.extras["state_goal"])[s] == g:
                x, y = np.asarray(cmdp.extras["state_xy"])[s]
                ax.add_patch(plt.Rectangle((x - 0.5, y - 0.5), 1, 1, fill=False,
                                           ec="#ff4040" if label.startswith("before") else
                                           "#40a0ff", lw=2.2))
        ax.set_xticks(range(L))
        ax.set_yticks(range(W))
        ax.set_xlabel("x (cell)")
        ax.set_ylabel("y (cell)")
        ax.set_title(f"(a) entropy of ω_λ*(·|s), {GOAL_NAMES[g]}; text: most likely z = "
                     f"[{', '.join(names[: (len(names) + 1) // 2])} / "
                     f"{', '.join(names[(len(names) + 1) // 2:])}]", fontsize=9.5)
        cb = fig.colorbar(im, ax=ax, fraction=0.025, pad=0.01)
        cb.set_label("entropy (nats)")
    colours = {"before obstacles": "#ff4040", "open space": "#40a0ff"}
    for dim in range(min(4, Z.shape[1])):
        ax = fig.add_subplot(gs[2, dim])
        width = 0.8 / max(1, len(cells))
        for j, (label, s) in enumerate(cells.items()):
            vals, marg = _marginals(Z, sol.omega[s], dim)
            step = np.min(np.diff(vals)) if vals.size > 1 else 1.0
            x, y = np.asarray(cmdp.extras["state_xy"])[s]
            ax.bar(vals + (j - (len(cells) - 1) / 2) * width * step, marg, width=width * step,
                   color=colours.get(label), label=f"{label} (x={x}, y={y})", edgecolor="k",
                   linewidth=0.4)
        ax.set_xlabel(f"z_{names[dim]}")
        ax.set_ylim(0, 1)
        if dim == 0:
            ax.set_ylabel("marginal probability")
        if dim == 0:
            fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=8.5,
                       frameon=False)
        ax.set_title(f"(b) marginal of z_{names[dim]}", fontsize=9.5)
        ax.grid(alpha=0.3, axis="y")
    lam = ", ".join(f"{v:.4g}" for v in np.atleast_1d(sol.lam))
    fig.suptitle(title or f"Exact {sol.backup} meta-policy over {len(Z)} scalarizations: "
                 f"K = {sol.K}, α = {sol.alpha:g}, λ* = {lam}, cost C(ω) = "
                 f"{', '.join(f'{c:.4g}' for c in sol.costs)} (b = "
                 f"{', '.join(f'{b:.4g}' for b in cmdp.thresholds)})", fontsize=11,
                 y=1 - 0.12 / (2 * map_h + 3.0))
    _save(fig, path)


def plot_alpha_sweep(cmdp: TabularCMDP, Z: np.ndarray, K: int, path: str | os.PathLike,
                     alphas: np.ndarray | None = None, backup: str = "soft",
                     sweep: dict | None = None) -> dict:
    """Plot (d): entropy, cost and λ* of ``ω_λ*`` against α. Returns the sweep numbers."""
    from tabular.exact.meta import alpha_sweep

    if sweep is None:
        alphas = np.logspace(-2, np.log10(30), 12) if alphas is None else np.asarray(alphas)
        sweep = alpha_sweep(cmdp, Z, K, alphas, backup=backup)
    a = sweep["alpha"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    ax = axes[0]
    ax.fill_between(a, sweep["entropy_min"], sweep["entropy_max"], alpha=0.25, color="C0",
                    label="min–max over states")
    ax.plot(a, sweep["entropy_mean"], "o-", color="C0", label="mean (decision occupancy)")
    ax.axhline(np.log(len(Z)), color="grey", ls="--", lw=1, label=f"log nz = {np.log(len(Z)):.2f}")
    ax.set_ylabel("entropy of ω_λ*(·|s) (nats)")
    ax.set_title("entropy")
    ax.legend(fontsize=7.5)
    ax = axes[1]
    if cmdp.m:
        if "cost_lambda0" in sweep:
            ax.plot(a, sweep["cost_lambda0"], "v--", color="C4", ms=4,
                    label="C(ω_0), unconstrained (λ = 0)")
        ax.plot(a, sweep["cost"], "o-", color="C3", label="C(ω_λ*)")
        top = max(np.nanmax(sweep.get("cost_lambda0", sweep["cost"])), 2 * cmdp.thresholds[0])
        ax.set_ylim(0, 1.08 * top)
        b0 = cmdp.thresholds[0]
        ax.axhline(b0, color="k", ls="--", lw=1, label=f"b = {b0:g}")
        ax.set_ylabel(f"discounted {cmdp.reward_names[cmdp.cost_dims[0]]} cost")
        ax2 = ax.twinx()
        ax2.plot(a, sweep["task"], "s:", color="C2", ms=4, label="task return w·V")
        ax2.set_ylabel("task return w_task·V (discounted)", color="C2")
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, fontsize=7.5, loc="center left")
    ax.set_title("cost and task return at λ*")
    ax = axes[2]
    lam = sweep["lambda"]
    ax.plot(a, np.where(lam > 0, lam, np.nan), "o-", color="C1")
    ax.set_yscale("log")
    ax.set_ylabel("λ* (first constraint)")
    ax.set_title("Lagrange multiplier λ*")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("temperature α")
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(f"Exact {backup} meta-policy against α (K = {K}, {len(Z)} scalarizations)",
                 fontsize=11)
    fig.tight_layout()
    _save(fig, path)
    return sweep


def _upper_hull_2d(pts: np.ndarray) -> np.ndarray:
    """The non-dominated (upper-right) part of the convex hull of 2-D points, by x."""
    p = pts[np.lexsort((-pts[:, 1], -pts[:, 0]))]
    hull: list[np.ndarray] = []
    for q in p:  # monotone chain from right to left, keeping right turns
        if hull and q[1] <= hull[-1][1]:
            continue
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            if (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]) >= 0:
                hull.pop()
            else:
                break
        hull.append(q)
    return np.array(hull[::-1])


FRONT_STYLE = {"lp": ("F_LP (all policies)", "o", "#1f77b4"),
               "switch": ("F_switch (switch z every K steps)", "s", "#2ca02c"),
               "fixed": ("F_fixed (one z per episode)", "^", "#d62728")}


def plot_compare(cmdp: TabularCMDP, results, path: str | os.PathLike,
                 units: str = "discounted return") -> None:
    """Plot (c): the three fronts, one panel per comparison (e.g. per K) and per pair of
    objectives; ``results`` is a :class:`tabular.exact.compare.Comparison` or a list of them.

    Markers are the extreme points; lines the non-dominated edge of their convex hull
    (``F_fixed``: the staircase of its points, which cannot be mixed within an episode).
    """
    results = results if isinstance(results, list | tuple) else [results]
    panels = []
    for res in results:
        k = len(res.objectives)
        pairs = [(i, j) for i in range(k) for j in range(i + 1, k)] or [(0, 0)]
        panels += [(res, i, j) for i, j in pairs]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.4), squeeze=False)
    for ax, (res, i, j) in zip(axes[0], panels):
        oi, oj = res.objectives[i], res.objectives[j]
        for name in ("lp", "switch", "fixed"):
            f = getattr(res, name)
            pts = np.asarray(f.points, float)
            if not pts.size:
                continue
            label, marker, colour = FRONT_STYLE[name]
            xy = pts[:, [i, j]]
            ax.scatter(xy[:, 0], xy[:, 1], marker=marker, color=colour,
                       s=60 if name == "fixed" else 30, edgecolor="k", linewidth=0.4,
                       zorder=5 if name == "fixed" else 3, alpha=0.9,
                       label=f"{label}: HV {f.hypervolume:.4g} (hull {f.hypervolume_hull:.4g})")
            if name == "fixed":
                st = xy[np.argsort(-xy[:, 0])]
                ys = np.maximum.accumulate(st[:, 1])
                ax.step(st[:, 0], ys, where="post", color=colour, lw=1, alpha=0.7)
            elif len(xy) > 1:
                h = _upper_hull_2d(xy)
                ax.plot(h[:, 0], h[:, 1], color=colour, lw=1.2, alpha=0.8)
        ax.scatter(*res.reference_point[[i, j]], marker="x", color="grey",
                   label="HV reference point", zorder=2)
        ax.set_xlabel(f"{cmdp.reward_names[oi]} ({units})")
        ax.set_ylabel(f"{cmdp.reward_names[oj]} ({units})")
        ax.set_title(f"K = {res.K}: {len(res.rescued)} z infeasible as fixed but used "
                     f"when switching", fontsize=9.5)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5, loc="lower left")
    b = ", ".join(f"{v:g}" for v in cmdp.thresholds)
    fig.suptitle(f"Feasible fronts (cost ≤ b = {b}) over {len(results[0].fixed_costs)} "
                 f"scalarizations; HV against one shared reference point", fontsize=11)
    fig.tight_layout()
    _save(fig, path)




def plot_interventions(cmdp: TabularCMDP, res, path: str | os.PathLike) -> None:
    """Fractions of ``F_LP`` recovered against the switching period ``K`` (one line per
    grid, ``F_fixed`` dashed) and, when computed, against the switching budget ``B``."""
    grids = list(res.fixed)
    n_panels = 3 if res.budget else 2
    fig, axes = plt.subplots(1, n_panels, figsize=(5.0 * n_panels, 4.2))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for gi, g in enumerate(grids):
        rows = sorted((r for r in res.period if r.grid == g), key=lambda r: r.K)
        c = colors[gi % len(colors)]
        Ks = [r.K for r in rows]
        _, fixed_ratio, fixed_task = res.fixed[g]
        axes[0].plot(Ks, [r.hv_ratio for r in rows], "o-", color=c, label=f"F_switch, Z = {g}")
        axes[0].axhline(fixed_ratio, color=c, ls="--", lw=1, label=f"F_fixed, Z = {g}")
        axes[1].plot(Ks, [r.task_ratio for r in rows], "o-", color=c, label=f"switching, Z = {g}")
        ft = fixed_task / res.lp_task if res.lp_task > 0 and np.isfinite(fixed_task) else 0.0
        axes[1].axhline(ft, color=c, ls="--", lw=1, label=f"best fixed z, Z = {g}")
    names = ", ".join(cmdp.reward_names[i] for i in res.objectives)
    axes[0].set(xlabel="switching period K (steps per decision)",
                ylabel="hull hypervolume / that of F_LP",
                title=f"Front recovered (objectives: {names})")
    axes[1].set(xlabel="switching period K (steps per decision)",
                ylabel="best feasible task return / LP optimum",
                title="Task return recovered under C ≤ b")
    for ax in axes[:2]:
        ax.set_ylim(-0.02, 1.05)
        ax.set_xscale("log")
        ax.set_xticks(sorted({r.K for r in res.period}))
        ax.get_xaxis().set_major_formatter(matplotlib.ticker.ScalarFormatter())
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    if res.budget:
        ax = axes[2]
        rows = res.budget
        xs = np.arange(len(rows))  # budgets at even spacing, labelled
        if any(np.isfinite(r.hv_ratio) for r in rows):  # not with --budget-task-only
            ax.plot(xs, [r.hv_ratio for r in rows], "o-", label="hull hypervolume / F_LP's")
        ax.plot(xs, [r.task_ratio for r in rows], "s-", label="task return / LP optimum")
        ax.set(xlabel="switching budget B (expected discounted switches; ∞: none)",
               ylabel="fraction of F_LP recovered",
               title=f"Switching budget (Z = {rows[0].grid}, K = {rows[0].K})")
        ax.set_ylim(-0.02, 1.05)
        ax.grid(alpha=0.3)
        ax2 = ax.twinx()
        ax2.plot(xs, [r.switches for r in rows], "^:", color="gray",
                 label="switches used by the task optimum")
        ax2.set_ylabel("discounted switches used")
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="lower right")
        ax.set_xticks(xs)
        ax.set_xticklabels([f"{r.budget:g}" if np.isfinite(r.budget) else "∞" for r in rows])
    fig.suptitle(f"How often must the meta-policy intervene? (exact, b = "
                 f"{np.round(cmdp.thresholds, 4).tolist()})")
    fig.tight_layout()
    _save(fig, path)


#: Decision states whose discounted occupancy is below this are drawn as never visited.
VISIT_FLOOR = 1e-9
#: At most this many budgets get a column in the switch map.
MAX_MAP_BUDGETS = 4
#: Obstacle cells of the switch map (outside the colour map's range of colours).
OBSTACLE = "#3b6ea8"


def plot_switch_map(cmdp: TabularCMDP, res, path: str | os.PathLike) -> None:
    """Where the task-optimal switching meta-policy changes its scalarization: for each
    budget (at most :data:`MAX_MAP_BUDGETS`, the smallest that switch at all first, then
    the unconstrained one), the probability of a switch at a decision in each cell, one
    row per heading. Cells the optimum never decides in are hatched."""
    layout = np.asarray(cmdp.extras["layout"], bool)
    W, L = layout.shape
    idx = _state_index(cmdp)
    rows = [r for r in res.budget if r.status == "optimal" and r.switches > 1e-6]
    if not rows:
        rows = [r for r in res.budget if r.status == "optimal"][-1:]
    if len(rows) > MAX_MAP_BUDGETS:
        keep = np.unique(np.linspace(0, len(rows) - 1, MAX_MAP_BUDGETS).round().astype(int))
        rows = [rows[i] for i in keep]
    n = len(rows)
    panel_w = max(4.0, 0.42 * L)
    fig, axes = plt.subplots(2, n, figsize=(panel_w * n + 1.2, 2 * (panel_w * W / L) + 1.6),
                             squeeze=False, layout="constrained")
    cmap = plt.get_cmap("magma").with_extremes(bad="#d9d9d9")
    im = None
    for j, r in enumerate(rows):
        for i, g in enumerate((1, 0)):
            ax = axes[i, j]
            val = np.full((W, L), np.nan)
            free = idx[g] >= 0
            sid = idx[g][free]
            shown = np.where(r.visits[sid] > VISIT_FLOOR, r.switch_map[sid], np.nan)
            val[free] = shown
            im = ax.imshow(np.ma.masked_invalid(val), origin="lower", cmap=cmap, vmin=0,
                           vmax=1, aspect="equal", extent=(-0.5, L - 0.5, -0.5, W - 0.5))
            for y in range(W):
                for x in range(L):
                    s = idx[g, y, x]
                    if s < 0:
                        ax.add_patch(plt.Rectangle((x - 0.5, y - 0.5), 1, 1, color=OBSTACLE))
                    elif r.visits[s] <= VISIT_FLOOR:
                        ax.add_patch(plt.Rectangle((x - 0.5, y - 0.5), 1, 1, fill=False,
                                                   hatch="///", ec="#a0a0a0", lw=0))
            ax.set_xticks(range(0, L, max(1, L // 6)))
            ax.set_yticks(range(W))
            if i == 1:
                ax.set_xlabel("x (cell)")
            if j == 0:
                ax.set_ylabel(f"{GOAL_NAMES[g].split(' (')[0]}\ny (cell)")
            b = "∞" if not np.isfinite(r.budget) else f"{r.budget:g}"
            if i == 0:
                ax.set_title(f"B = {b}: {r.switches:.2f} discounted switches,\n"
                             f"task return {r.task_ratio:.3f} of the LP's", fontsize=9.5)
    cb = fig.colorbar(im, ax=axes, fraction=0.02, pad=0.02)
    cb.set_label("P(switch scalarization | decision in this cell)")
    fig.suptitle(f"Where the least-switching task optimum changes scalarization (exact; Z = "
                 f"{rows[0].grid}, K = {rows[0].K}, b = {np.round(cmdp.thresholds, 4).tolist()})"
                 f"\nblue: obstacle; hatched: never a decision state", fontsize=11)
    _save(fig, path)
