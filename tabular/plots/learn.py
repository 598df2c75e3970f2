"""Learning curves of the tabular Algorithm 1 against the exact answer (docs/math.md §6).

Four panels over environment steps: the multiplier ``λ`` with the exact ``λ*``; the
sampled discounted cost with the threshold ``b``; the visitation-weighted entropy of the
meta-policy with the exact one; the visitation-weighted TV distance to the exact ``ω*``.
Stage changes are drawn as vertical lines.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from smorl.io import atomic_path


def _stage_lines(ax, steps: np.ndarray, stages: np.ndarray) -> None:
    if len(stages):
        ax.text(steps[0], 1.0, f" stage {stages[0]}", transform=ax.get_xaxis_transform(),
                va="top", ha="left", fontsize=7, color="0.4")
    for k, i in enumerate(np.flatnonzero(np.diff(stages)) + 1):
        ax.axvline(steps[i - 1], color="0.6", lw=0.8, ls=":")
        ax.text(steps[i - 1], 0.995 - 0.05 * ((k + 1) % 2), f" stage {stages[i]}",
                transform=ax.get_xaxis_transform(), va="top", ha="left", fontsize=7,
                color="0.4")


def plot_learning_curves(
    history: list[dict],
    path: str | os.PathLike,
    lam_exact: np.ndarray | None = None,
    thresholds: np.ndarray | None = None,
    entropy_exact: float | None = None,
    lam_exact_own: np.ndarray | None = None,
    title: str = "Algorithm 1 (tables) vs the exact meta-policy",
) -> None:
    """Write the four learning-curve panels (module docstring) to ``path`` (PNG).

    Args:
        history: :attr:`tabular.learn.algorithm.LearnResult.history` rows.
        lam_exact: ``(m,)`` exact ``λ*`` (dashed).
        thresholds: ``(m,)`` ``b`` (dashed).
        entropy_exact: the exact ``ω*``'s entropy (weighted by its decision occupancy).
        lam_exact_own: ``(m,)`` exact ``λ*`` over the frozen *learned* options (dotted);
            with it, the Stage-3 TV is measured against the exact ω* over those options.
    """
    steps = np.array([h["step"] for h in history], dtype=float)
    stages = np.array([h["stage"] for h in history])
    lam = np.array([h["lambda"] for h in history], dtype=float).reshape(len(history), -1)
    cost = np.array([h["cost"] for h in history], dtype=float).reshape(len(history), -1)
    ent = np.array([h["entropy"] for h in history], dtype=float)
    tv = np.array([h.get("tv", np.nan) for h in history], dtype=float)
    m = lam.shape[1]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    ax = axes[0, 0]
    for i in range(m):
        ax.plot(steps, lam[:, i], color=colours[i % 10], label=f"learned λ{i + 1}")
        if lam_exact is not None:
            ax.axhline(lam_exact[i], color=colours[i % 10], ls="--",
                       label=f"exact λ*{i + 1}" + (" (canonical options)"
                                                   if lam_exact_own is not None else ""))
        if lam_exact_own is not None:
            ax.axhline(lam_exact_own[i], color="k", ls=":",
                       label=f"exact λ*{i + 1} (learned options)")
    ax.set_ylabel("Lagrange multiplier λ")
    ax.set_title("λ (PID, Stage 3) vs λ*")

    ax = axes[0, 1]
    for i in range(m):
        ax.plot(steps, cost[:, i], color=colours[i % 10], lw=0.8, alpha=0.5,
                label=f"sampled cost {i + 1} (per round)")
        k = max(1, len(cost) // 30)
        smooth = np.convolve(cost[:, i], np.ones(k) / k, mode="valid")
        ax.plot(steps[k - 1:], smooth, color=colours[i % 10], lw=1.8,
                label=f"running mean ({k} rounds)")
        if thresholds is not None:
            ax.axhline(thresholds[i], color="k", ls="--", label=f"threshold b{i + 1}")
    ax.set_ylabel("discounted episode cost")
    ax.set_title("cost vs b")

    ax = axes[1, 0]
    ax.plot(steps, ent, label="learned ω (visit-weighted)")
    if entropy_exact is not None:
        ax.axhline(entropy_exact, color="k", ls="--", label="exact ω*")
    ax.set_ylabel("entropy H(ω(·|s)) [nats]")
    ax.set_xlabel("environment steps")
    ax.set_title("meta-policy entropy")

    ax = axes[1, 1]
    if np.any(np.isfinite(tv)):
        ax.plot(steps, tv, label="TV(learned ω, exact ω*)" if lam_exact_own is None else
                "TV to exact ω* (canonical options;\nStage 3: the learned options)")
        ax.axhline(0.05, color="k", ls="--", label="0.05 (test threshold)")
        ax.set_yscale("log")
    ax.set_ylabel("visit-weighted TV distance")
    ax.set_xlabel("environment steps")
    ax.set_title("distance to the exact meta-policy")

    for ax in axes.ravel():
        _stage_lines(ax, steps, stages)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
