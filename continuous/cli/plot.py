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

from continuous.rundata import (
    expand_dirs,
    load_curves,
    load_fixed_held_out,
    load_fixed_points,
    load_reference,
    load_zsamples,
    unwrapped_env,
)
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


def _run_switching(args: argparse.Namespace, dirs: list[Path]) -> int:
    from continuous.figures import figure_fixed_vs_switching
    from smorl.io import write_json

    if args.fixed is None:
        raise InputError("--figure switching needs --fixed JSON", "--fixed", "argument")
    cost, ret = load_fixed_points(Path(args.fixed))
    held_out = load_fixed_held_out(Path(args.fixed))
    meta = []
    for d in dirs:
        path = d / "eval.json" if d.is_dir() else d
        if not path.exists():
            raise InputError("no eval.json (run smorl continuous eval DIR --json DIR/eval.json)",
                             "DIR", str(d))
        meta.append(json.loads(path.read_text()))
    data = figure_fixed_vs_switching(cost, ret, meta, args.out, title=args.title,
                                     held_out=held_out)
    print(f"smorl continuous plot: wrote {args.out} (fixed vs switching, {len(meta)} "
          f"thresholds)", file=sys.stderr)
    if args.json:
        write_json(args.json, {"figure": "switching", "out": args.out, "by_threshold": data})
    return 0


# ---------------------------------------------------------------- run


def run(args: argparse.Namespace) -> int:
    """Check the options, sort the dirs into runs and fixed-``z`` results, draw one figure."""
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
        return _run_meta(args, runs_, group_by)
    if str(args.figure) == "3":
        return _run_figure3(args, runs_, fixed, group_by)
    return _run_figure4(args, runs_, group_by)


def _run_meta(args: argparse.Namespace, runs_: list[Path], group_by: list[str]) -> int:
    """``--figure meta``: the meta-policy's dynamics over training."""
    from continuous.figures import figure_meta_dynamics
    from smorl.io import write_json

    curves = [load_curves(d, group_by) for d in runs_]
    if not curves:
        raise InputError("needs at least one run with progress.csv", "DIR",
                         ",".join(args.dirs))
    cfg0 = json.loads((runs_[0] / "config.json").read_text())
    names = tuple(getattr(unwrapped_env(cfg0["env_id"], cfg0.get("env_kwargs", "")),
                          "reward_names", ())) or None
    data = figure_meta_dynamics(curves, args.out, names, smooth=args.smooth,
                                title=args.title)
    print(f"smorl continuous plot: wrote {args.out} (meta-policy dynamics, {len(curves)} "
          f"runs)", file=sys.stderr)
    if args.json:
        write_json(args.json, {"figure": "meta", "out": args.out, "series": data})
    return 0


def _run_figure3(args: argparse.Namespace, runs_: list[Path], fixed: list[Path],
                 group_by: list[str]) -> int:
    """``--figure 3``: training curves (with the best fixed ``z`` over Stage 3)."""
    from continuous.figures import figure3
    from smorl.io import write_json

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
        write_json(args.json, _figure3_json(args, curves, data))
    return 0


def _figure3_json(args: argparse.Namespace, curves: list, data) -> dict:
    """The numbers behind Figure 3: per-run Q1 statistics, references and bands."""
    from continuous.figures import q1_stats

    per_run = {}
    for c in curves:
        if c.stage_bounds is not None:
            per_run[c.name] = {"group": c.group, **q1_stats(c, args.last_frac)}
    return {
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
    }


def _run_figure4(args: argparse.Namespace, runs_: list[Path], group_by: list[str]) -> int:
    """``--figure 4``: ``z`` marginals before / after the obstacles."""
    from continuous.figures import figure4
    from smorl.io import write_json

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
