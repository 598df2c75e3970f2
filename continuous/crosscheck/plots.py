"""Figures of the known-answer checks (``smorl continuous crosscheck … --plot``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _lqr_label(r, short: bool = False) -> str:
    """Legend label of one LQR run: seed, critic target, relabeling, training episodes, and
    the Stage-1 z draw and target smoothing where they are not the uniform / none."""
    if short:
        target, episodes = r.target, f"ep. {r.horizon}"
    else:
        target = "twin-min target (TD3)" if r.target == "min" else f"{r.target} target"
        episodes = f"episodes of {r.horizon}"
    parts = [f"seed {r.seed}", target] + ([] if r.n_relabel else ["no relabel"]) + [episodes]
    parts += [] if r.z_sampling == "uniform" else [f"{r.z_sampling} z"]
    parts += [f"σ {r.policy_noise:g}"] if r.policy_noise else []
    return ("learned, " if short else "") + ", ".join(parts)


def plot_lqr(results, path: str | Path) -> None:
    """The LQR check per held-out z: discounted cost of the learned greedy low level vs the
    LQR optimum, the return ratio, and the critic's error against the exact value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from continuous.crosscheck.lqr import THRESHOLDS
    from smorl.io import atomic_path

    z = results[0].z
    n = len(z)
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6))
    x = np.arange(n)
    ticks = ["(" + ", ".join(f"{v:g}" for v in zz) + ")" for zz in z]
    markers = "os^vDP*X"
    ax = axes[0]
    ax.plot(x, results[0].cost_opt, "k_", ms=22, mew=2.5, label="LQR optimum $x^TP_zx$")
    ax.plot(x, results[0].cost_fixed, "s", mfc="none", color="0.5", ms=8,
            label="best z-blind gain (LQR of z=(½,½,½))")
    for i, r in enumerate(results):
        ax.plot(x, r.cost_learned, markers[i % len(markers)], alpha=0.8,
                label=_lqr_label(r, short=True))
    ax.set_xticks(x, ticks, rotation=25, fontsize=8)
    ax.set_xlabel("held-out z = (position, velocity, effort)")
    ax.set_ylabel("discounted cost from the start states (lower is better)")
    ax.set_title("TD3 low level vs closed-form LQR")
    top = max(float(np.max(results[0].cost_fixed)), *(float(r.cost_learned.max()) for r in results))
    ax.set_ylim(0, top * 2.3)
    ax.legend(fontsize=6.5, loc="upper left")
    ax = axes[1]
    for i, r in enumerate(results):
        ax.plot(x, r.return_ratio, markers[i % len(markers)] + "-", label=_lqr_label(r))
    ax.axhline(THRESHOLDS["return_ratio"], color="r", ls="--",
               label=f"pass: {THRESHOLDS['return_ratio']}")
    ax.set_xticks(x, ticks, rotation=25, fontsize=8)
    ax.set_xlabel("held-out z")
    ax.set_ylabel("optimal cost / learned cost")
    lo = min(float(min(r.return_ratio.min() for r in results)), THRESHOLDS["return_ratio"])
    ax.set_ylim(lo - 0.02, 1.005)
    ax.set_title(f"return ratio after {results[0].steps} steps")
    ax.legend(fontsize=7)
    ax = axes[2]
    for i, r in enumerate(results):
        ax.plot(x, 100 * r.critic_error, markers[i % len(markers)] + "-", label=_lqr_label(r))
    ax.axhline(100 * THRESHOLDS["critic_error"], color="r", ls="--",
               label=f"pass: {100 * THRESHOLDS['critic_error']:.0f} %")
    ax.set_xticks(x, ticks, rotation=25, fontsize=8)
    ax.set_xlabel("held-out z")
    ax.set_ylabel("critic error |E[z·ψ] − E[−xᵀPx]| (% of the optimal cost)")
    top = max(float(max(r.critic_error.max() for r in results)), THRESHOLDS["critic_error"])
    ax.set_ylim(0, 100 * top * 1.8)  # head room: the legend sits above the curves
    ax.set_title("vector critic vs the exact value")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def plot_meta_densities(runs, path: str | Path, states: tuple[int, ...] | None = None) -> None:
    """Learned vs exact meta-policy densities ω(z|s) on [0,1]² for 3 visited states.

    ``runs`` are ``(MetaCheck, theta_learned, ExactReference)``; columns: learned (first run
    of each backup), the in-family target, the soft optimum over all densities.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    from continuous.crosscheck.meta import decision_occupancy, soft_optimum
    from smorl.io import atomic_path

    r0, th0, ref0 = runs[0]
    occ = decision_occupancy(ref0.fam, ref0.theta_star)
    if states is None:
        states = tuple(int(s) for s in np.argsort(-occ)[:3])
    soft = soft_optimum(ref0.opts, ref0.lam_star, r0.alpha)["omega"]
    N = ref0.opts.n_fine
    fig, axes = plt.subplots(len(states), 3, figsize=(11, 3.4 * len(states)), squeeze=False,
                             layout="constrained")
    with torch.no_grad():
        learned, _ = ref0.fam.parts(th0)
        target, _ = ref0.fam.parts(ref0.theta_star)
    cols = [(learned.numpy(), f"learned ({r0.backup} backup, λ = λ*, seed {r0.seed})"),
            (target.numpy(), "best squashed Gaussian (exact)"),
            (soft, "soft optimum over all densities (exact)")]
    for i, s in enumerate(states):
        vmax = max(c[0][s].max() for c in cols) * N * N
        for j, (om, title) in enumerate(cols):
            ax = axes[i, j]
            im = ax.imshow(om[s].reshape(N, N).T * N * N, origin="lower", extent=(0, 1, 0, 1),
                           vmin=0, vmax=vmax, cmap="viridis", aspect="equal")
            if i == 0:
                ax.set_title(title, fontsize=9)
            ax.set_xlabel("$z_{goal}$")
            ax.set_ylabel(f"state {s}\n$z_{{collision}}$" if j == 0 else "$z_{collision}$")
        fig.colorbar(im, ax=axes[i, :].tolist(), shrink=0.9, label="density ω(z|s)")
    fig.suptitle(f"meta-policy densities in the 3 most visited states (λ* = {ref0.lam_star:.3g},"
                 f" α = {r0.alpha}, K = {r0.K})")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
