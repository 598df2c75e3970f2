"""The paper's Figures 3 and 4, and the numbers behind them (no torch, no MuJoCo).

Everything here takes plain data (parsed ``progress.csv`` rows, eval ``z`` samples) and
returns the numbers it drew, so tests can compare a figure with its inputs.

**Figure 3** (paper §4.1): three stacked panels over environment steps — episodic task
return, episodic cost with the threshold ``b`` dashed, meta-policy differential entropy
— one colour per group of runs (``α = 2``, ``α = 0.2``, a baseline), the mean over the
group's seeds as a line and the min–max range over seeds shaded; stage boundaries are
dotted verticals. A series is the log rows where the key has a value (episodic keys are
empty in windows where no episode ended), optionally smoothed by a trailing mean over
``smooth`` rows, and interpolated onto the union of the group's log steps inside the
range every seed covers. Fixed-``z`` baselines (one number each) are drawn as horizontal
dash-dotted lines over Stage 3.

**Figure 4** (paper §4.2): per group, the marginal histograms of each ``z_k`` sampled by
the meta-policy at decisions taken *before* the obstacle zone (on the way to the goal)
vs *after* it (:meth:`PointObstacleCorridorEnv.phase`), with the exact marginal
entropies of the two sets in the legend.

**Exact entropies.** The meta-policy is ``z_i = (1 + tanh u_i)/2``, ``u_i ~ N(μ_i, σ_i²)``
independently, so per state ``H(ω(·|s)) = Σ_i H(z_i)`` with::

    H(z_i) = ½ log(2πe σ_i²) + E_{u~N(μ_i, σ_i²)}[ log((1 − tanh² u)/2) ]

(change of variables), the expectation by Gauss–Hermite quadrature. ``H(z_k)`` on the
collision dimension ``k`` is the entropy "along the collision weight".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: Figure 3's panels: (CSV key, y label).
FIG3_PANELS: tuple[tuple[str, str], ...] = (
    ("charts/episodic_task_return", "episodic task return"),
    ("charts/episodic_cost", "episodic cost"),
    ("charts/meta_entropy", "meta-policy entropy (nats)"),
)

PHASE_NAMES = ("before", "among", "after")
#: A stage narrower than this fraction of the x axis is labelled "S1" instead of "Stage 1".
STAGE_LABEL_MIN_SPAN = 0.1
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf")


# ---------------------------------------------------------------- Figure 3 data


@dataclass(frozen=True)
class RunCurves:
    """One run's log: ``series[key] = (steps, values)`` with the empty cells dropped.

    ``group`` is the legend label (e.g. ``"α = 2"``); ``stage_bounds`` the env steps where
    Stages 2 and 3 begin (``None`` for a flat baseline); ``threshold`` the cost ``b``.
    ``episodes`` is ``(steps, cumulative finished episodes)`` when logged.
    """

    name: str
    group: str
    series: dict[str, tuple[np.ndarray, np.ndarray]]
    stage_bounds: tuple[int, int] | None = None
    total_steps: int | None = None
    threshold: float | None = None
    episodes: tuple[np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True)
class Band:
    """A group's curve on one panel: the common ``steps`` grid, the mean over seeds, the
    min and max over seeds, and the per-seed interpolated values ``(n_seeds, n_steps)``."""

    group: str
    key: str
    steps: np.ndarray
    mean: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    per_run: np.ndarray
    runs: tuple[str, ...]


@dataclass(frozen=True)
class Reference:
    """A single-number baseline (best fixed ``z``): drawn as a horizontal line."""

    label: str
    values: dict[str, float]


@dataclass
class Figure3Data:
    """What :func:`figure3` drew: ``bands[panel key]`` lists one :class:`Band` per group."""

    bands: dict[str, list[Band]] = field(default_factory=dict)
    stage_bounds: tuple[int, int] | None = None
    threshold: float | None = None
    references: list[Reference] = field(default_factory=list)


def series_from_rows(rows: Sequence[dict], key: str) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, values)`` of the rows where ``key`` has a finite value."""
    steps, vals = [], []
    for r in rows:
        v = r.get(key)
        if v is not None and math.isfinite(v):
            steps.append(r["step"])
            vals.append(v)
    return np.asarray(steps, dtype=float), np.asarray(vals, dtype=float)


def trailing_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values at each index (fewer at the start)."""
    x = np.asarray(x, dtype=float)
    if window <= 1 or x.size == 0:
        return x.copy()
    c = np.concatenate([[0.0], np.cumsum(x)])
    idx = np.arange(1, x.size + 1)
    start = np.maximum(0, idx - window)
    return (c[idx] - c[start]) / (idx - start)


def band(runs: Sequence[RunCurves], key: str, smooth: int = 1) -> Band | None:
    """Mean and min–max over ``runs`` (one group) of ``key``; ``None`` if no run logs it."""
    have = [r for r in runs if key in r.series and r.series[key][0].size > 0]
    if not have:
        return None
    sm = [(r.series[key][0], trailing_mean(r.series[key][1], smooth)) for r in have]
    start = max(s[0] for s, _ in sm)
    stop = min(s[-1] for s, _ in sm)
    grid = np.unique(np.concatenate([s for s, _ in sm]))
    grid = grid[(grid >= start) & (grid <= stop)]
    if grid.size == 0:  # the seeds' ranges do not overlap: fall back to the union
        grid = np.unique(np.concatenate([s for s, _ in sm]))
    per = np.stack([np.interp(grid, s, v) for s, v in sm])
    return Band(
        have[0].group,
        key,
        grid,
        per.mean(0),
        per.min(0),
        per.max(0),
        per,
        tuple(r.name for r in have),
    )


def group_runs(runs: Sequence[RunCurves]) -> dict[str, list[RunCurves]]:
    """Runs by group label, in order of first appearance."""
    out: dict[str, list[RunCurves]] = {}
    for r in runs:
        out.setdefault(r.group, []).append(r)
    return out


def figure3(
    runs: Sequence[RunCurves],
    out: str,
    smooth: int = 1,
    references: Sequence[Reference] = (),
    title: str | None = None,
    dpi: int = 150,
) -> Figure3Data:
    """Draw Figure 3 into ``out`` (PNG); returns the arrays drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = group_runs(runs)
    hier = [r for r in runs if r.stage_bounds is not None]
    data = Figure3Data(
        stage_bounds=hier[0].stage_bounds if hier else None,
        threshold=next((r.threshold for r in runs if r.threshold is not None), None),
        references=list(references),
    )
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.2), sharex=True)
    for ax, (key, ylabel) in zip(axes, FIG3_PANELS):
        data.bands[key] = _fig3_bands(ax, key, groups, smooth)
        _fig3_references(ax, key, references, data.stage_bounds, hier, len(groups))
        if key == "charts/episodic_cost" and data.threshold is not None:
            ax.axhline(
                data.threshold,
                color="k",
                ls="--",
                lw=1.1,
                label=f"threshold b = {data.threshold:g}",
            )
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if data.stage_bounds is not None:
            for x in data.stage_bounds:
                ax.axvline(x, color="0.35", ls=":", lw=1.1)
    if data.stage_bounds is not None:
        _fig3_stage_names(axes[0], data.stage_bounds, hier)
    labels = _fig3_legend(fig, axes)
    axes[-1].set_xlabel("environment steps")
    sm = f"; trailing mean over {smooth} log rows" if smooth > 1 else ""
    fig.suptitle(
        title or f"Training curves (line: mean, shaded: min–max over seeds{sm})",
        fontsize=10,
        y=0.995,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.965 if len(labels) <= 3 else 0.945))
    _save(fig, out, dpi)
    plt.close(fig)
    return data


def _fig3_bands(ax, key: str, groups: dict[str, list[RunCurves]], smooth: int) -> list[Band]:
    """One panel's group curves (mean line, min–max shaded); returns the bands drawn."""
    bands = []
    for g, (label, members) in enumerate(groups.items()):
        b = band(members, key, smooth)
        if b is None:
            continue
        bands.append(b)
        color = _COLORS[g % len(_COLORS)]
        n = len(b.runs)
        ax.plot(
            b.steps,
            b.mean,
            color=color,
            lw=1.6,
            label=f"{label} ({n} seed{'s' if n != 1 else ''})",
        )
        ax.fill_between(b.steps, b.lo, b.hi, color=color, alpha=0.22, lw=0)
    return bands


def _fig3_references(ax, key: str, references: Sequence[Reference],
                     stage_bounds: tuple[int, int] | None, hier: Sequence[RunCurves],
                     n_groups: int) -> None:
    """The fixed-``z`` references that have ``key``, as horizontal lines over Stage 3."""
    for j, ref in enumerate(references):
        if key in ref.values and stage_bounds is not None:
            x0 = stage_bounds[1]
            x1 = max((r.total_steps or x0) for r in hier)
            ax.hlines(
                ref.values[key],
                x0,
                x1,
                colors=_COLORS[(n_groups + j) % len(_COLORS)],
                linestyles="-.",
                lw=1.4,
                label=ref.label,
            )


def _fig3_stage_names(ax0, stage_bounds: tuple[int, int], hier: Sequence[RunCurves]) -> None:
    """``Stage k`` (``Sk`` where it is narrow) above the top panel, centred on each stage."""
    s2, s3 = stage_bounds
    end = max((r.total_steps or s3) for r in hier)
    for k, (x0, x1) in enumerate(((0, s2), (s2, s3), (s3, end)), start=1):
        if x1 > x0:
            # a stage too narrow for its full name gets the short one
            name = f"S{k}" if x1 - x0 < STAGE_LABEL_MIN_SPAN * end else f"Stage {k}"
            ax0.text(
                (x0 + x1) / 2,
                1.02,
                name,
                transform=ax0.get_xaxis_transform(),
                ha="center",
                va="bottom",
                fontsize=9,
                color="0.25",
            )


def _fig3_legend(fig, axes) -> list[str]:
    """One legend for all panels (each label once), above them; returns its labels."""
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        fig.legend(
            handles,
            labels,
            loc="upper center",
            ncol=min(len(labels), 3),
            fontsize=8,
            frameon=False,
            bbox_to_anchor=(0.5, 0.976),
        )
    return labels


# ---------------------------------------------------------------- Q1 numbers


def _window(steps: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The rows logged at steps in ``(lo, hi]`` (the one window rule of the Q1 numbers)."""
    return (steps > lo) & (steps <= hi)


def window_mean(
    steps: np.ndarray, values: np.ndarray, lo: float, hi: float, weights: np.ndarray | None = None
) -> float:
    """Mean of the values logged at steps in ``(lo, hi]`` (weighted if given); NaN if none."""
    m = _window(steps, lo, hi)
    if not np.any(m):
        return float("nan")
    if weights is None:
        return float(np.mean(values[m]))
    w = weights[m]
    return float(np.sum(w * values[m]) / np.sum(w)) if np.sum(w) > 0 else float("nan")


def window_sd(steps: np.ndarray, values: np.ndarray, lo: float, hi: float) -> float:
    """Standard deviation of the values logged at steps in ``(lo, hi]``; NaN if none."""
    m = _window(steps, lo, hi)
    return float(np.std(values[m])) if np.any(m) else float("nan")


def episode_weights(run: RunCurves, key: str) -> np.ndarray | None:
    """Episodes that finished in the log window of each of ``key``'s rows.

    ``charts/episodes`` is the cumulative count at every dump, so the window ending at
    row ``j`` holds ``E_j − E_{j−1}`` episodes (``E_{−1} = 0``).
    """
    if run.episodes is None:
        return None
    es, ev = run.episodes
    per_window = np.diff(np.concatenate([[0.0], ev]))
    idx = np.searchsorted(es, run.series[key][0])
    ok = (idx < es.size) & (es[np.clip(idx, 0, es.size - 1)] == run.series[key][0])
    return np.where(ok, per_window[np.clip(idx, 0, es.size - 1)], 1.0)


def q1_stats(run: RunCurves, frac: float = 0.2) -> dict[str, Any]:
    """Per-run Q1 numbers over the last ``frac`` of Stages 2 and 3 (episode-weighted).

    ``stage3_cost`` vs ``threshold``; ``return_ratio = stage3_return / stage2_return``;
    ``stage3_entropy``, ``stage3_lambda`` (row means); ``stage3_z_mean`` (one entry per
    reward dimension: the mean chosen ``z``, row means) and ``stage3_z_sd`` (its standard
    deviation over the window's rows: how much the meta-policy's mean choice drifts);
    ``stage2_*`` the same over Stage 2's window.
    """
    if run.stage_bounds is None or run.total_steps is None:
        raise ValueError("q1_stats needs a three-stage run")
    s2, s3 = run.stage_bounds
    end = run.total_steps
    w3 = (end - frac * (end - s3), end)
    w2 = (s3 - frac * (s3 - s2), s3)
    out: dict[str, float] = {
        "threshold": run.threshold if run.threshold is not None else float("nan")
    }
    for name, key in (("return", "charts/episodic_task_return"), ("cost", "charts/episodic_cost")):
        if key not in run.series:
            out[f"stage2_{name}"] = out[f"stage3_{name}"] = float("nan")
            continue
        s, v = run.series[key]
        w = episode_weights(run, key)
        out[f"stage2_{name}"] = window_mean(s, v, *w2, w)
        out[f"stage3_{name}"] = window_mean(s, v, *w3, w)
    r2, r3 = out["stage2_return"], out["stage3_return"]
    out["return_ratio"] = r3 / r2 if r2 and math.isfinite(r2) else float("nan")
    for name, key in (("entropy", "charts/meta_entropy"), ("lambda", "lagrange/lambda")):
        if key in run.series:
            s, v = run.series[key]
            out[f"stage3_{name}"] = window_mean(s, v, *w3)
            out[f"stage2_{name}"] = window_mean(s, v, *w2)
    zkeys = sorted((k for k in run.series if k.startswith("meta/z_mean_")),
                   key=lambda k: int(k.rsplit("_", 1)[1]))
    if zkeys:
        for stage, (lo, hi) in (("stage2", w2), ("stage3", w3)):
            out[f"{stage}_z_mean"] = [window_mean(*run.series[k], lo, hi) for k in zkeys]
            out[f"{stage}_z_sd"] = [window_sd(*run.series[k], lo, hi) for k in zkeys]
    out["cost_ok"] = float(out["stage3_cost"] <= out["threshold"])
    return out


#: Two-sided 95 % quantile of the standard normal: a 95 % interval is mean ± Z95 · se.
Z95 = 1.959963984540054


def fixed_z_verdict(
    meta_return: float,
    meta_cost: float,
    fz_return: float | None,
    fz_se: float | None,
    fz_cost: float | None,
    b: float,
    z95: float = Z95,
) -> dict[str, bool]:
    """Q1's decision on the meta-policy against the best tested fixed ``z``.

    The rule: the meta-policy is at least level with the best tested fixed ``z`` (inside
    its 95 % interval on 200 held-out episodes, ``fz_return ± z95 · fz_se``), and above
    it where a position-dependent rule shows switching has room. Here ``level`` means
    ``meta_return ≥ fz_return − z95 · fz_se`` and ``above`` means
    ``meta_return > fz_return + z95 · fz_se``, both only with ``meta_cost ≤ b``; where
    there is no fixed ``z`` (``fz_return is None``) or its cost is over ``b``, there is
    nothing to be level with, and both hold iff ``meta_cost ≤ b``. Whether ``above`` is
    asked (a rule showed room) is the caller's to decide.
    """
    meta_ok = bool(meta_cost <= b)
    if fz_return is None:
        return {"level": meta_ok, "above": meta_ok}
    if fz_se is None or fz_cost is None:
        raise ValueError("fixed_z_verdict: a fixed z needs its standard error and cost")
    if fz_cost > b:
        return {"level": meta_ok, "above": meta_ok}
    half = z95 * fz_se
    return {
        "level": meta_ok and bool(meta_return >= fz_return - half),
        "above": meta_ok and bool(meta_return > fz_return + half),
    }


# ---------------------------------------------------------------- entropies (exact)

_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(48)
_GH_W = _GH_W / _GH_W.sum()


def log_dz_du(u: np.ndarray) -> np.ndarray:
    """``log((1 − tanh² u)/2)``, stable: ``log 2 − 2u − 2 softplus(−2u)``."""
    return math.log(2.0) - 2.0 * u - 2.0 * np.logaddexp(0.0, -2.0 * u)


def marginal_entropy(mu: np.ndarray, log_std: np.ndarray) -> np.ndarray:
    """Exact ``H(z_i | s)`` (nats) of ``z_i = (1 + tanh u_i)/2``, ``u_i ~ N(μ_i, σ_i²)``.

    Elementwise over ``mu``/``log_std`` (same shape); see the module docstring.
    """
    mu = np.asarray(mu, dtype=float)
    log_std = np.asarray(log_std, dtype=float)
    u = mu[..., None] + np.exp(log_std)[..., None] * _GH_X
    e = (log_dz_du(u) * _GH_W).sum(-1)
    return 0.5 * math.log(2.0 * math.pi * math.e) + log_std + e


# ---------------------------------------------------------------- Figure 4 / Q2


@dataclass(frozen=True)
class ZSamples:
    """One group's eval decisions: ``z (N, d)``, ``phase (N,)`` (0 before, 1 among,
    2 after the obstacle zone), ``near (N,)`` (in the zone), ``mu``/``log_std (N, d)``."""

    group: str
    z: np.ndarray
    phase: np.ndarray
    near: np.ndarray
    mu: np.ndarray
    log_std: np.ndarray
    names: tuple[str, ...]
    cost_dim: int


def q2_stats(s: ZSamples) -> dict[str, float]:
    """Mean exact entropies (total and per dimension) and mean ``z`` by region and phase."""
    h = marginal_entropy(s.mu, s.log_std)  # (N, d)
    total = h.sum(-1)
    k = s.cost_dim
    out: dict[str, float] = {"n": len(s.z)}
    masks = {"near": s.near, "open": ~s.near}
    masks.update({p: s.phase == i for i, p in enumerate(PHASE_NAMES)})
    for name, m in masks.items():
        out[f"n_{name}"] = int(m.sum())
        out[f"H_{name}"] = float(total[m].mean()) if m.any() else float("nan")
        out[f"H_collision_{name}"] = float(h[m, k].mean()) if m.any() else float("nan")
        out[f"z_collision_{name}"] = float(s.z[m, k].mean()) if m.any() else float("nan")
        for i, nm in enumerate(s.names):
            if i != k:
                out[f"H_{nm}_{name}"] = float(h[m, i].mean()) if m.any() else float("nan")
    out["H_all"] = float(total.mean())
    return out


@dataclass
class Figure4Data:
    """What :func:`figure4` drew: per group, per phase, the histogram of each ``z_k``
    (``hist[group][phase]`` of shape ``(d, bins)``, densities) and the bin edges."""

    edges: np.ndarray
    hist: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    stats: dict[str, dict[str, float]] = field(default_factory=dict)


def figure4(
    samples: Sequence[ZSamples], out: str, bins: int = 20, title: str | None = None, dpi: int = 150
) -> Figure4Data:
    """Draw Figure 4 into ``out``: rows = groups, columns = ``z`` dimensions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.linspace(0.0, 1.0, bins + 1)
    data = Figure4Data(edges)
    d = samples[0].z.shape[1]
    fig, axes = plt.subplots(
        len(samples), d, figsize=(2.6 * d, 2.5 * len(samples) + 0.6), squeeze=False, sharex=True
    )
    styles = {
        "before": ("#1f77b4", "before the obstacles"),
        "after": ("#ff7f0e", "after the obstacles"),
    }
    for row, s in enumerate(samples):
        h = marginal_entropy(s.mu, s.log_std)
        data.hist[s.group], data.counts[s.group] = {}, {}
        data.stats[s.group] = q2_stats(s)
        notes = [[] for _ in range(d)]
        for phase, (color, _label) in styles.items():
            m = s.phase == PHASE_NAMES.index(phase)
            data.counts[s.group][phase] = int(m.sum())
            hs = np.zeros((d, bins))
            for k in range(d):
                ax = axes[row, k]
                if m.any():
                    hs[k], _ = np.histogram(s.z[m, k], bins=edges, density=True)
                    ax.axvline(float(s.z[m, k].mean()), color=color, ls="--", lw=1.0)
                ax.stairs(hs[k], edges, color=color, fill=True, alpha=0.3)
                ax.stairs(hs[k], edges, color=color, lw=1.4)
                hk = float(h[m, k].mean()) if m.any() else float("nan")
                notes[k].append(f"H {phase} {hk:.2f}")
            data.hist[s.group][phase] = hs
        nb, na = data.counts[s.group]["before"], data.counts[s.group]["after"]
        for k in range(d):
            ax = axes[row, k]
            nm = s.names[k] if k < len(s.names) else f"z{k}"
            star = " (cost)" if k == s.cost_dim else ""
            ax.set_title(f"{s.group}: z[{nm}]{star}", fontsize=9)
            ax.text(
                0.03,
                0.96,
                "\n".join(notes[k]),
                transform=ax.transAxes,
                ha="left",
                va="top",
                fontsize=7,
                bbox={"fc": "white", "ec": "0.8", "alpha": 0.85},
            )
            ax.grid(alpha=0.25)
            if k == 0:
                ax.set_ylabel(f"density\n(n: {nb} before, {na} after)", fontsize=8)
            if row == len(samples) - 1:
                ax.set_xlabel(f"z[{nm}]")
            ax.set_xlim(0, 1)
            top = max(float(np.max(data.hist[s.group][p][k])) for p in styles)
            ax.set_ylim(0, 1.45 * top if top > 0 else 1.0)
    from matplotlib.patches import Patch

    handles = [
        Patch(fc=c, ec=c, alpha=0.5, label=f"{lab} (dashed: mean)") for c, lab in styles.values()
    ]
    fig.legend(
        handles=handles,
        loc="lower center",
        ncol=2,
        fontsize=8,
        frameon=False,
        bbox_to_anchor=(0.5, 0.0),
    )
    fig.suptitle(
        title
        or "Meta-policy scalarisations before vs after the obstacle zone "
        "(eval decisions; H: exact marginal entropy, nats)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    _save(fig, out, dpi)
    plt.close(fig)
    return data


def _save(fig, out: str, dpi: int) -> None:
    from smorl.io import atomic_path

    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")


# ---------------------------------------------------------------- meta-policy dynamics


def figure_meta_dynamics(
    runs: Sequence[RunCurves],
    out: str,
    names: Sequence[str] | None = None,
    smooth: int = 1,
    title: str | None = None,
    dpi: int = 130,
) -> dict[str, dict[str, list[float]]]:
    """Does the meta-policy answer λ? Four panels over env steps, one line style per run:
    λ; episodic cost with the threshold; the meta-policy's entropy (single-sample
    ``−log ω(z|s)`` averaged per log window); the mean chosen ``z_k`` per dimension.
    Returns the series drawn (``{run: {key: values}}``, steps under ``"step/<key>"``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = ("-", "--", ":", "-.")
    fig, axes = plt.subplots(4, 1, figsize=(8.5, 10.5), sharex=True)
    drawn: dict[str, dict[str, list[float]]] = {}
    panels = (("lagrange/lambda", "λ (Lagrange multiplier)"),
              ("charts/episodic_cost", "episodic cost"),
              ("charts/meta_entropy", "meta-policy entropy (nats)"))
    unique = len({r.group for r in runs}) == len(runs)
    for r_i, run in enumerate(runs):
        ls = styles[r_i % len(styles)]
        label = run.group if unique else f"{run.group}: {Path(run.name).name}"
        mine = drawn.setdefault(run.name, {})
        for ax, (key, _) in zip(axes[:3], panels):
            if key not in run.series:
                continue
            s, v = run.series[key]
            v = trailing_mean(v, smooth)
            ax.plot(s, v, ls, color=_COLORS[r_i % len(_COLORS)], lw=1.5, label=label)
            mine[key], mine["step/" + key] = v.tolist(), s.tolist()
        zkeys = sorted(k for k in run.series if k.startswith("meta/z_mean_"))
        for k in zkeys:
            j = int(k.rsplit("_", 1)[1])
            s, v = run.series[k]
            v = trailing_mean(v, smooth)
            nm = names[j] if names is not None and j < len(names) else f"z_{j}"
            axes[3].plot(s, v, ls, color=_COLORS[j % len(_COLORS)], lw=1.5,
                         label=f"z_{nm}" if r_i == 0 else None)
            mine[k], mine["step/" + k] = v.tolist(), s.tolist()
    thr = next((r.threshold for r in runs if r.threshold is not None), None)
    if thr is not None:
        axes[1].axhline(thr, color="k", ls="--", lw=1, label=f"threshold b = {thr:g}")
    for ax, (_, ylabel) in zip(axes[:3], panels):
        ax.set_ylabel(ylabel)
    axes[3].set_ylabel("mean chosen z_k")
    axes[3].set_ylim(-0.02, 1.02)
    axes[3].set_xlabel("environment steps")
    bounds = next((r.stage_bounds for r in runs if r.stage_bounds is not None), None)
    for ax in axes:
        if bounds is not None:
            for x in bounds:
                ax.axvline(x, color="0.4", ls=":", lw=1)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
    axes[0].set_title(title or "meta-policy dynamics: λ, cost, entropy and chosen z "
                      "(dotted: stage boundaries)", fontsize=10)
    fig.tight_layout()
    _save(fig, out, dpi)
    plt.close(fig)
    return drawn


# ---------------------------------------------------------------- fixed vs switching


def fixed_frontier(cost: np.ndarray, ret: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The best return of a fixed ``z`` at each cost budget: the upper-left staircase of
    the points ``(cost, ret)`` (sorted by cost, running maximum of the return)."""
    order = np.argsort(cost, kind="stable")
    c, r = np.asarray(cost, dtype=float)[order], np.asarray(ret, dtype=float)[order]
    best = np.maximum.accumulate(r)
    keep = np.concatenate([[True], best[1:] > best[:-1]])
    return c[keep], best[keep]


def figure_fixed_vs_switching(
    fixed_cost: np.ndarray,
    fixed_ret: np.ndarray,
    meta: Sequence[dict],
    out: str,
    title: str | None = None,
    dpi: int = 130,
    held_out: dict[str, dict] | None = None,
) -> dict:
    """Every fixed ``z`` of a grid (grey) with its best-at-each-budget staircase, against
    the meta-policy trained for each threshold ``b`` (``meta``: dicts with ``threshold``,
    ``task_return``, ``cost`` and per-episode lists), one colour per ``b``. Returns, per
    ``b``, the meta-policy's numbers and the best fixed ``z`` with cost ≤ b.

    The staircase is a maximum over few-episode means and overstates what a fixed ``z``
    achieves. ``held_out`` (``f"{b:g}"`` → a ``baseline fixed-z --confirm`` record at that
    ``b``) adds, per ``b``, the best candidate re-measured on fresh episodes (hollow
    diamond with its standard errors; its ``--test`` numbers where it was tested), and
    its numbers to the summary."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fixed_cost, fixed_ret = np.asarray(fixed_cost, float), np.asarray(fixed_ret, float)
    fig, ax = plt.subplots(figsize=(8.2, 5.6))
    ax.scatter(fixed_cost, fixed_ret, s=18, color="0.6", alpha=0.8,
               label="fixed z (grid, search episodes)")
    fc, fr = fixed_frontier(fixed_cost, fixed_ret)
    summary = {}
    xmax = float(fixed_cost.max())  # grown to every point and error bar below
    for i, m in enumerate(sorted(meta, key=lambda m: m["threshold"])):
        b = float(m["threshold"])
        color = _COLORS[i % len(_COLORS)]
        pe = m.get("per_episode", {})
        n = len(pe.get("task_return", [])) or 1
        se_r = float(np.std(pe.get("task_return", [0.0])) / math.sqrt(n))
        se_c = float(np.std(pe.get("cost", [0.0])) / math.sqrt(n))
        xmax = max(xmax, float(m["cost"]) + se_c, b)
        ax.errorbar(m["cost"], m["task_return"], xerr=se_c, yerr=se_r, fmt="*", ms=14,
                    color=color, mec="k", label=f"meta-policy, b = {b:g}")
        ax.axvline(b, color=color, ls="--", lw=1)
        feas = fixed_cost <= b
        best = float(fixed_ret[feas].max()) if feas.any() else None
        summary[f"{b:g}"] = {"meta_return": float(m["task_return"]), "meta_cost": float(m["cost"]),
                             "meta_return_se": se_r, "meta_cost_se": se_c,
                             "best_fixed_return": best, "episodes": n}
        conf = (held_out or {}).get(f"{b:g}")
        if conf is not None:
            hb, tb = conf.get("best"), conf.get("test")
            summary[f"{b:g}"]["held_out"] = {
                "episodes": conf.get("episodes"),
                "best": hb,
                "selected": conf.get("selected"),
                **({"test": tb} if "test" in conf else {}),
            }
            # the tested numbers where the choice was tested (unbiased), else held out
            shown, how = ((tb, f"tested on {tb['episodes']} more episodes") if tb is not None
                          else (hb, f"held out ({conf.get('episodes')} episodes)"))
            if shown is not None:
                xmax = max(xmax, float(shown["cost"]) + float(shown.get("cost_se") or 0.0))
                ax.errorbar(shown["cost"], shown["task_return"], xerr=shown.get("cost_se"),
                            yerr=shown.get("task_return_se"), fmt="D", ms=9, mfc="white",
                            mew=1.8, color=color, label=f"best fixed z {how}, b = {b:g}")
            else:
                ax.plot([], [], " ", label=f"b = {b:g}: no candidate fixed z feasible held out")
    xmax = 1.05 * xmax + 0.3
    ax.step(np.append(fc, xmax), np.append(fr, fr[-1]), where="post", color="0.3", lw=1.4,
            label="best fixed z at each cost (search)")
    ax.set_xlabel("episodic cost (collisions / episode)")
    ax.set_ylabel("episodic task return")
    ax.set_xlim(left=-0.3, right=xmax)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(title or "fixed vs switching scalarisations on the corridor (one low level; "
                 "dashed: each b)", fontsize=10)
    fig.tight_layout()
    _save(fig, out, dpi)
    plt.close(fig)
    return summary
