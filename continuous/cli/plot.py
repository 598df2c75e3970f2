"""``smorl continuous plot DIR… --out FIG.png [--figure 4]``: the paper's Figures 3 and 4.

Each ``DIR`` is one of

* a training run (``config.json`` + ``progress.csv`` from ``smorl continuous train``),
  grouped by ``--group-by`` (default ``meta.alpha``: one colour per α, seeds pooled);
* a flat baseline run (``baseline.json`` + ``progress.csv`` from ``smorl continuous
  baseline td3-lagrangian``), one group per baseline label;
* a best-fixed-``z`` result (``fixed_z.json`` from ``smorl continuous baseline fixed-z``),
  drawn as a horizontal line over Stage 3 (mean over such dirs);
* a sweep directory (``sweep.json``): every run in it.

Figure 4 reads each training run's eval samples (``DIR/eval_z.npz``, as written by
``smorl continuous eval DIR --json DIR/eval.json``; or the ``z_samples`` path named in
``DIR/eval.json``). ``--json OUT`` also writes the numbers behind the figure: per run
the Q1 statistics (Figure 3) or per group the Q2 statistics (Figure 4).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from smorl.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "dirs", nargs="+", metavar="DIR", help="run, baseline, fixed-z or sweep directories"
    )
    parser.add_argument("--out", required=True, metavar="FIG.png", help="PNG to write")
    parser.add_argument(
        "--figure",
        choices=("3", "4", "meta", "switching"),
        default="3",
        help="3: training curves (default); 4: z marginals before/after the obstacles; "
        "meta: λ, cost, meta-policy entropy and mean chosen z over training; switching: "
        "every fixed z (--fixed) against the meta-policy of each run (its eval.json)",
    )
    parser.add_argument(
        "--smooth",
        type=int,
        default=1,
        metavar="N",
        help="Figure 3: trailing mean over N log rows per seed (default 1)",
    )
    parser.add_argument(
        "--group-by",
        default="meta.alpha",
        metavar="FIELDS",
        help="comma-separated dotted config fields that define a group (default meta.alpha)",
    )
    parser.add_argument("--bins", type=int, default=20, help="Figure 4: histogram bins")
    parser.add_argument(
        "--last-frac",
        type=float,
        default=0.2,
        help="Figure 3 --json: fraction of each stage used for the Q1 numbers",
    )
    parser.add_argument(
        "--fixed",
        default=None,
        metavar="JSON",
        help="--figure switching: a z_response.json or fixed_z.json of the same low level",
    )
    parser.add_argument("--title", default=None, help="figure title")
    parser.add_argument(
        "--json", default=None, metavar="OUT", help="also write the numbers behind the figure"
    )


# ---------------------------------------------------------------- loading


def expand_dirs(dirs: list[str]) -> list[Path]:
    """Sweep directories expand to their runs (and baselines); others pass through."""
    out: list[Path] = []
    for d in dirs:
        p = Path(d)
        if not p.is_dir():
            raise InputError("no such directory", "DIR", str(p))
        sweep = p / "sweep.json"
        if sweep.exists() and not (p / "progress.csv").exists():
            info = json.loads(sweep.read_text())
            for r in info.get("runs", []):
                rd = p / r["dir"]
                if (rd / "progress.csv").exists() or (rd / "fixed_z.json").exists():
                    out.append(rd)
            continue
        out.append(p)
    return out


def _field(cfg_dict: dict, dotted: str):
    v = cfg_dict
    for part in dotted.split("."):
        if not isinstance(v, dict) or part not in v:
            raise InputError("unknown config field", "--group-by", dotted)
        v = v[part]
    return v


def group_label(cfg_dict: dict, fields: list[str]) -> str:
    parts = []
    for f in fields:
        v = _field(cfg_dict, f)
        shown = (
            ",".join(map(str, v))
            if isinstance(v, list)
            else f"{v:g}"
            if isinstance(v, float)
            else str(v)
        )
        parts.append(f"α = {shown}" if f == "meta.alpha" else f"{f}={shown}")
    return ", ".join(parts)


def load_curves(d: Path, group_by: list[str]):
    """A :class:`continuous.figures.RunCurves` (training or flat-baseline run dir)."""
    import numpy as np

    from continuous.figures import RunCurves, series_from_rows
    from continuous.logger import read_csv

    csv_path = d / "progress.csv"
    if not csv_path.exists():
        raise InputError("no progress.csv: not a run directory", "DIR", str(d))
    try:
        rows = read_csv(csv_path)
    except (ValueError, KeyError) as exc:
        raise InputError(f"unreadable progress.csv ({exc})", "DIR", str(d)) from None
    if not rows or "step" not in rows[0]:
        raise InputError("progress.csv has no rows", "DIR", str(d))
    keys = [k for k in rows[0] if k != "step"]
    series = {k: series_from_rows(rows, k) for k in keys}
    series = {k: v for k, v in series.items() if v[0].size}
    episodes = series.get("charts/episodes")
    if (d / "baseline.json").exists():
        info = json.loads((d / "baseline.json").read_text())
        return RunCurves(
            str(d),
            info.get("label", info.get("method", "baseline")),
            series,
            None,
            info.get("total_steps"),
            info.get("threshold"),
            episodes,
        )
    cfg_path = d / "config.json"
    if not cfg_path.exists():
        raise InputError("no config.json or baseline.json next to progress.csv", "DIR", str(d))
    cfg = json.loads(cfg_path.read_text())
    bounds, total = stage_bounds(cfg, series.get("charts/stage"))
    thr = cfg.get("pid", {}).get("thresholds", [None])
    return RunCurves(
        str(d),
        group_label(cfg, group_by),
        series,
        bounds,
        total,
        float(thr[0]) if thr and thr[0] is not None else None,
        episodes if episodes is None else (np.asarray(episodes[0]), np.asarray(episodes[1])),
    )


def stage_bounds(cfg: dict, stage_series=None) -> tuple[tuple[int, int], int]:
    """``((start of Stage 2, start of Stage 3), total steps)`` of a run.

    From the config's budgets, checked against the logged ``charts/stage`` column: a run
    resumed with other budgets keeps its original ``config.json``, so where a budget
    boundary does not fall between the last row of one stage and the first row of the
    next, the boundary is taken from the log (the last row of the earlier stage); the
    total is the larger of the budget sum and the last logged step.
    """
    import numpy as np

    s1, s2, s3 = (int(cfg[f"stage{i}_steps"]) for i in (1, 2, 3))
    b2, b3, total = s1, s1 + s2, s1 + s2 + s3
    if stage_series is None or not len(stage_series[0]):
        return (b2, b3), total
    steps, st = np.asarray(stage_series[0]), np.asarray(stage_series[1])

    def fix(boundary: int, before: int) -> int:
        earlier, later = steps[st <= before], steps[st > before]
        if not later.size:
            return boundary
        lo = earlier.max() if earlier.size else 0
        return boundary if lo <= boundary < later.min() else int(lo)

    return (fix(b2, 1), fix(b3, 2)), max(total, int(steps.max()))


def load_reference(paths: list[Path]):
    """One :class:`Reference` averaging the best-fixed-``z`` results in ``paths``."""
    import numpy as np

    from continuous.figures import Reference

    rets, costs = [], []
    for p in paths:
        info = json.loads((p / "fixed_z.json").read_text())
        best = info.get("best")
        if best is None:
            continue
        rets.append(best["task_return"])
        costs.append(best["cost"])
    if not rets:
        return None
    return Reference(
        f"best fixed z, frozen low level ({len(rets)} run{'s' * (len(rets) > 1)})",
        {
            "charts/episodic_task_return": float(np.mean(rets)),
            "charts/episodic_cost": float(np.mean(costs)),
        },
    )


def eval_samples_path(d: Path) -> Path:
    p = d / "eval_z.npz"
    if p.exists():
        return p
    ej = d / "eval.json"
    if ej.exists():
        z = json.loads(ej.read_text()).get("z_samples")
        if z and Path(z).exists():
            return Path(z)
    raise InputError(
        "no eval samples (run `smorl continuous eval DIR --json DIR/eval.json`)", "DIR", str(d)
    )


def load_zsamples(dirs: list[Path], group_by: list[str]):
    """Per group, the pooled eval decisions of its runs with their obstacle phase."""
    import numpy as np

    from continuous.figures import ZSamples
    from smorl.conventions import CORRIDOR_REWARD_NAMES

    pooled: dict[str, dict[str, list]] = {}
    meta: dict[str, tuple] = {}
    envs: dict[tuple[str, str], object] = {}
    for d in dirs:
        cfg_path = d / "config.json"
        if not cfg_path.exists():
            raise InputError("Figure 4 needs training runs (no config.json)", "DIR", str(d))
        cfg = json.loads(cfg_path.read_text())
        label = group_label(cfg, group_by)
        with np.load(eval_samples_path(d), allow_pickle=False) as f:
            arr = {k: f[k] for k in ("obs", "z", "mu", "log_std")}
        env_key = (cfg["env_id"], cfg.get("env_kwargs", ""))
        if env_key not in envs:
            envs[env_key] = _make_env(*env_key)
        env = envs[env_key]
        if not hasattr(env, "phase"):
            raise InputError(
                "Figure 4 needs an env with phase() and near_obstacles() (the corridor)",
                "env_id",
                str(cfg_path),
            )
        xy = arr["obs"][:, :2].astype(float)
        goal = xy + arr["obs"][:, 4:6].astype(float)
        phase = np.asarray(env.phase(xy, goal))
        near = np.asarray(env.near_obstacles(xy))
        g = pooled.setdefault(label, {"z": [], "phase": [], "near": [], "mu": [], "log_std": []})
        for k, v in (
            ("z", arr["z"]),
            ("phase", phase),
            ("near", near),
            ("mu", arr["mu"]),
            ("log_std", arr["log_std"]),
        ):
            g[k].append(v)
        names = tuple(getattr(env, "reward_names", CORRIDOR_REWARD_NAMES))
        meta[label] = (names, int(cfg["pid"]["cost_dims"][0]))
    out = []
    for label, g in pooled.items():
        cat = {k: np.concatenate(v) for k, v in g.items()}
        out.append(
            ZSamples(
                label,
                cat["z"],
                cat["phase"].astype(int),
                cat["near"].astype(bool),
                cat["mu"],
                cat["log_std"],
                *meta[label],
            )
        )
    return out


def load_fixed_points(path: Path):
    """``(cost, return)`` arrays of the fixed ``z`` in a z_response.json or fixed_z.json."""
    import numpy as np

    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"unreadable ({exc})", "--fixed", str(path)) from None
    if "grid" in data:
        cost = list(data["grid"]["cost"]) + list(np.ravel(data["sweeps"]["cost"]))
        ret = list(data["grid"]["task_return"]) + list(np.ravel(data["sweeps"]["task_return"]))
    elif "table" in data:
        cost = [row["cost"] for row in data["table"]]
        ret = [row["task_return"] for row in data["table"]]
    else:
        raise InputError("neither a z_response.json nor a fixed_z.json", "--fixed", str(path))
    return np.asarray(cost, dtype=float), np.asarray(ret, dtype=float)


def _run_switching(args: argparse.Namespace, dirs: list[Path]) -> int:
    from continuous.figures import figure_fixed_vs_switching
    from smorl.io import write_json

    if args.fixed is None:
        raise InputError("--figure switching needs --fixed JSON", "--fixed", "argument")
    cost, ret = load_fixed_points(Path(args.fixed))
    meta = []
    for d in dirs:
        path = d / "eval.json" if d.is_dir() else d
        if not path.exists():
            raise InputError("no eval.json (run smorl continuous eval DIR --json DIR/eval.json)",
                             "DIR", str(d))
        meta.append(json.loads(path.read_text()))
    data = figure_fixed_vs_switching(cost, ret, meta, args.out, title=args.title)
    print(f"smorl continuous plot: wrote {args.out} (fixed vs switching, {len(meta)} "
          f"thresholds)", file=sys.stderr)
    if args.json:
        write_json(args.json, {"figure": "switching", "out": args.out, "by_threshold": data})
    return 0


def _make_env(env_id: str, env_kwargs: str):
    from continuous.trainer import make_env

    env = make_env(env_id, env_kwargs)
    return env.unwrapped


# ---------------------------------------------------------------- run


def run(args: argparse.Namespace) -> int:
    from smorl.io import write_json

    if args.smooth < 1:
        raise InputError(f"must be >= 1, got {args.smooth}", "--smooth", "argument")
    if not 0.0 < args.last_frac <= 1.0:
        raise InputError(f"must lie in (0, 1], got {args.last_frac}", "--last-frac", "argument")
    group_by = [f.strip() for f in args.group_by.split(",") if f.strip()]
    dirs = expand_dirs(args.dirs)
    if not dirs:
        raise InputError("no runs found", "DIR", ",".join(args.dirs))
    fixed = [d for d in dirs if (d / "fixed_z.json").exists()]
    runs_ = [d for d in dirs if d not in fixed]
    if str(args.figure) == "switching":
        return _run_switching(args, dirs)
    if str(args.figure) == "meta":
        from continuous.figures import figure_meta_dynamics

        curves = [load_curves(d, group_by) for d in runs_]
        if not curves:
            raise InputError("needs at least one run with progress.csv", "DIR",
                             ",".join(args.dirs))
        cfg0 = json.loads((runs_[0] / "config.json").read_text())
        names = tuple(getattr(_make_env(cfg0["env_id"], cfg0.get("env_kwargs", "")),
                              "reward_names", ())) or None
        data = figure_meta_dynamics(curves, args.out, names, smooth=args.smooth,
                                    title=args.title)
        print(f"smorl continuous plot: wrote {args.out} (meta-policy dynamics, {len(curves)} "
              f"runs)", file=sys.stderr)
        if args.json:
            write_json(args.json, {"figure": "meta", "out": args.out, "series": data})
        return 0
    if str(args.figure) == "3":
        from continuous.figures import figure3, q1_stats

        curves = [load_curves(d, group_by) for d in runs_]
        if not curves:
            raise InputError(
                "Figure 3 needs at least one run with progress.csv", "DIR", ",".join(args.dirs)
            )
        ref = load_reference(fixed) if fixed else None
        data = figure3(
            curves, args.out, smooth=args.smooth, references=[ref] if ref else [], title=args.title
        )
        print(
            f"smorl continuous plot: wrote {args.out} (Figure 3, {len(curves)} runs in "
            f"{len({c.group for c in curves})} groups)",
            file=sys.stderr,
        )
        if args.json:
            per_run = {}
            for c in curves:
                if c.stage_bounds is not None:
                    per_run[c.name] = {"group": c.group, **q1_stats(c, args.last_frac)}
            write_json(
                args.json,
                {
                    "figure": 3,
                    "out": args.out,
                    "smooth": args.smooth,
                    "stage_bounds": data.stage_bounds,
                    "threshold": data.threshold,
                    "q1": per_run,
                    "references": [{"label": r.label, **r.values} for r in data.references],
                    "bands": {
                        k: [
                            {
                                "group": b.group,
                                "runs": list(b.runs),
                                "steps": b.steps,
                                "mean": b.mean,
                                "min": b.lo,
                                "max": b.hi,
                            }
                            for b in v
                        ]
                        for k, v in data.bands.items()
                    },
                },
            )
        return 0
    from continuous.figures import figure4

    samples = load_zsamples(runs_, group_by)
    data = figure4(samples, args.out, bins=args.bins, title=args.title)
    print(
        f"smorl continuous plot: wrote {args.out} (Figure 4, {len(samples)} groups)",
        file=sys.stderr,
    )
    if args.json:
        write_json(
            args.json,
            {
                "figure": 4,
                "out": args.out,
                "edges": data.edges,
                "counts": data.counts,
                "q2": data.stats,
                "hist": data.hist,
            },
        )
    return 0
