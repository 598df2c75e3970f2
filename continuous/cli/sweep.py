"""``smorl continuous sweep``: seeds × α (× config fields) as a local pool or on Ray.

The library part (planning, running, executors) lives in :mod:`continuous.sweep`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from continuous.sweep import (
    _floats,
    _ints,
    plan,
    run_local,
    run_ray,
)
from smorl.config import add_config_arguments, config_grid
from smorl.errors import InputError

#: fields with their own sweep flags (--seeds, --alpha)
_AXES = ("seed", "meta.alpha")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from continuous.config import PRESETS, TrainConfig

    parser.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default=None,
        help="base configuration of every run (default paper; with --config: replaces the "
        "file's preset)",
    )
    parser.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="a TOML config file every run starts from (see experiments/configs/); the "
        "config-field flags apply on top of it",
    )
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (default 0,1,2)")
    parser.add_argument(
        "--alpha", default="2,0.2", help="comma-separated entropy coefficients α (default 2,0.2)"
    )
    ex = parser.add_mutually_exclusive_group()
    ex.add_argument(
        "--workers", type=int, default=None, help="local processes at a time (default: CPU count)"
    )
    ex.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run on Ray: 'local' (start a local instance), 'auto' or an address",
    )
    parser.add_argument(
        "--ray-cpus", type=int, default=None, help="CPUs of a --ray local instance (default: all)"
    )
    parser.add_argument(
        "--batch",
        type=int,
        default=1,
        help="local runs per process, trained in lockstep with one batched low-level "
        "update (continuous.lockstep; runs must share the td3 settings and budgets, others "
        "are grouped apart; default 1)",
    )
    parser.add_argument(
        "--out", default=None, help="sweep directory (default runs/sweeps/<preset>-<time>)"
    )
    parser.add_argument(
        "--episodes", type=int, default=10, help="evaluation episodes per run (default 10)"
    )
    parser.add_argument("--smooth", type=int, default=1, help="Figure 3 smoothing (log rows)")
    parser.add_argument("--dry-run", action="store_true", help="print the plan and exit")
    group = parser.add_argument_group(
        "config fields (docs/config.md): one value = a fixed override, several = a grid "
        "axis; values of tuple fields are separated by ';', e.g. --td3.hidden '64,64;128,128'")
    from continuous.config import ADVANCED_FIELDS

    add_config_arguments(group, TrainConfig, PRESETS["paper"],
                         skip=_AXES + tuple(ADVANCED_FIELDS), grid=True, base_name="paper")
    advanced = parser.add_argument_group(
        "advanced config fields (beyond the paper; docs/config.md#advanced-fields)")
    add_config_arguments(advanced, TrainConfig, PRESETS["paper"], only=tuple(ADVANCED_FIELDS),
                         grid=True, base_name="paper")


def _check_args(args: argparse.Namespace) -> tuple[list[int], list[float]]:
    """The seeds and α of the sweep, after checking every option that has a range."""
    seeds = _ints(args.seeds, "--seeds")
    alphas = _floats(args.alpha, "--alpha")
    if len(set(seeds)) != len(seeds) or len(set(alphas)) != len(alphas):
        raise InputError("repeated values", "--seeds/--alpha", "argument")
    if args.episodes < 1:
        raise InputError(f"must be >= 1, got {args.episodes}", "--episodes", "argument")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"must be >= 1, got {args.workers}", "--workers", "argument")
    if args.batch < 1:
        raise InputError(f"must be >= 1, got {args.batch}", "--batch", "argument")
    if args.batch > 1 and args.ray:
        raise InputError("lockstep batches run in local processes only", "--batch", "argument")
    return seeds, alphas


def _plan(args: argparse.Namespace, seeds: list[int], alphas: list[float]):
    """``(specs, grid axes)`` of the sweep: the preset or config file, then the flags."""
    from continuous.config import TrainConfig

    sets = config_grid(args, TrainConfig, skip=_AXES)
    base: dict[str, Any] = {}
    if args.config is not None:
        from continuous.config import config_file_overrides

        args.preset, base = config_file_overrides(args.config, args.preset)
    args.preset = args.preset or "paper"
    return plan(args.preset, seeds, alphas, sets, base), sets


def run(args: argparse.Namespace) -> int:
    seeds, alphas = _check_args(args)
    specs, sets = _plan(args, seeds, alphas)
    out = (
        Path(args.out)
        if args.out
        else Path("runs/sweeps") / (f"{args.preset}-{time.strftime('%Y%m%d-%H%M%S')}")
    )
    executor = f"ray:{args.ray}" if args.ray else f"local:{args.workers or os.cpu_count()}"
    if args.batch > 1:
        executor += f", batch {args.batch}"
    if args.dry_run:
        for s in specs:
            print(f"{s['name']}: {s['overrides']}")
        print(f"{len(specs)} runs into {out} ({executor})", file=sys.stderr)
        return 0
    return _execute(args, specs, sets, seeds, alphas, out, executor)


def _execute(args, specs, sets, seeds, alphas, out: Path, executor: str) -> int:
    """Run the sweep's unfinished runs, keeping ``sweep.json`` current, then its figures."""
    from smorl.io import write_json

    out.mkdir(parents=True, exist_ok=True)
    state: dict[str, Any] = {
        "preset": args.preset,
        "config": args.config,
        "seeds": seeds,
        "alpha": alphas,
        "set": {n: v for n, v in sets},
        "executor": executor,
        "episodes": args.episodes,
        "group_by": ["meta.alpha", *(n for n, v in sets if len(v) > 1)],
        "runs": [],
    }
    old = {}
    if (out / "sweep.json").exists():
        with_prev = json.loads((out / "sweep.json").read_text())
        old = {r["name"]: r for r in with_prev.get("runs", [])}
    jobs = []
    for s in specs:
        rel = f"runs/{s['name']}"
        prev = old.get(s["name"], {})
        entry = {"name": s["name"], "dir": rel, "grid": s["grid"], "status": "pending"}
        res_path = out / rel / "result.json"
        if prev.get("status") == "done" and res_path.exists():
            entry.update({k: prev[k] for k in ("status", "message", "eval") if k in prev})
        else:
            jobs.append({**s, "run_dir": str((out / rel).resolve()), "episodes": args.episodes})
        state["runs"].append(entry)
    write_json(out / "sweep.json", state)
    skipped = len(specs) - len(jobs)
    print(
        f"smorl continuous sweep: {len(jobs)} runs ({skipped} already done) into {out} "
        f"on {executor}",
        file=sys.stderr,
    )
    by_name = {r["name"]: r for r in state["runs"]}

    def on_done(job: dict, res: dict) -> None:
        e = by_name[job["name"]]
        e["status"] = res.get("status", "failed")
        e["message"] = res.get("message", "")
        for k in ("eval", "log_tail", "seconds"):
            if k in res:
                e[k] = res[k]
        write_json(out / "sweep.json", state)
        tail = "" if e["status"] == "done" else f": {e['message']}"
        print(f"  [{e['status']}] {job['name']}{tail}", file=sys.stderr)

    if jobs:
        if args.ray:
            run_ray(jobs, args.ray, args.ray_cpus, on_done)
        else:
            run_local(jobs, args.workers or os.cpu_count() or 1, on_done, args.batch)
    failed = [r for r in state["runs"] if r["status"] != "done"]
    _print_table(state["runs"])
    done_dirs = [str(out / r["dir"]) for r in state["runs"] if r["status"] == "done"]
    if done_dirs:
        _plots(out, done_dirs, state["group_by"], args.smooth)
    if failed:
        print(
            f"smorl continuous sweep: {len(failed)} of {len(state['runs'])} runs failed "
            f"(see {out / 'sweep.json'})",
            file=sys.stderr,
        )
        return 1
    return 0


def _print_table(runs: list[dict]) -> None:
    print(f"{'run':<40} {'status':<8} {'return':>9} {'cost':>7} {'entropy':>8}")
    for r in runs:
        ev = r.get("eval") or {}
        f = lambda k, ev=ev: f"{ev[k]:.2f}" if k in ev else "-"  # noqa: E731
        print(
            f"{r['name']:<40} {r['status']:<8} {f('task_return'):>9} {f('cost'):>7} "
            f"{f('entropy'):>8}"
        )


def _plots(out: Path, dirs: list[str], group_by: list[str], smooth: int) -> None:
    """Figure 3 (and 4 where possible) of the finished runs, plus their numbers."""
    import warnings

    from continuous.figures import figure3, figure4, q1_stats
    from continuous.rundata import load_curves, load_zsamples
    from smorl.io import write_json

    paths = [Path(d) for d in dirs]
    curves = [load_curves(p, group_by) for p in paths]
    figure3(curves, str(out / "figure3.png"), smooth=smooth)
    summary: dict[str, Any] = {"q1": {c.name: {"group": c.group, **q1_stats(c)} for c in curves}}
    try:
        samples = load_zsamples(paths, group_by)
    except InputError as exc:
        warnings.warn(f"Figure 4 skipped: {exc.line()}", stacklevel=2)
    else:
        data = figure4(samples, str(out / "figure4.png"))
        summary["q2"] = data.stats
    write_json(out / "summary.json", summary)
    print(f"smorl continuous sweep: figures in {out}", file=sys.stderr)

