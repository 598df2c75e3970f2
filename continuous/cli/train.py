"""``smorl continuous train``: three-stage training of the hierarchical method.

Every field of :class:`continuous.config.TrainConfig` is an option ``--section.field``
(e.g. ``--td3.batch_size 128``, ``--stage1_steps 10000``, ``--pid.thresholds 2``),
applied on top of the preset. ``--resume`` continues the run in ``--out`` exactly from
its latest checkpoint (its saved config is the base; only budgets, logging, device and
threads may change, and before the stage that reads them the fields a branch may change);
``--resume --preset P`` continues it under preset ``P`` instead, keeping the run's seed, α
and device unless given (e.g. a finished ``cpu-margin-900k`` Stage 1 into
``cpu-margin-k5``); a preset that differs where the run may not change stops with exit 2.
Exit codes: 0 done, 2 bad input, 130 interrupted (a checkpoint was written; resume with
``--resume``), 1 stopped on a NaN/Inf (the last good checkpoint kept).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from continuous.config import PRESETS, TrainConfig, load_run_config, override, validate
from smorl.config import add_config_arguments, config_overrides
from smorl.errors import InputError

_EXPLICIT = {"seed", "device"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None,
                        help="starting configuration (default: paper; see continuous/config.py); "
                             "with --resume: continue the run under this preset, keeping its "
                             "seed, α and device unless given")
    parser.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    parser.add_argument("--alpha", type=float, default=None,
                        help="entropy coefficient α of the meta-policy (default 2)")
    parser.add_argument("--out", default=None,
                        help="run directory (default runs/continuous/<preset>-alpha<α>-seed<n>)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its latest checkpoint")
    parser.add_argument("--device", default=None, help="cpu or cuda (default cpu)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    group = parser.add_argument_group("config fields (override the preset; docs/config.md)")
    add_config_arguments(group, TrainConfig, PRESETS["paper"], skip=tuple(_EXPLICIT),
                         base_name="paper")


def _overrides(args: argparse.Namespace) -> dict[str, object]:
    out: dict[str, object] = dict(config_overrides(args, TrainConfig, skip=tuple(_EXPLICIT)))
    if args.seed is not None:
        out["seed"] = args.seed
    if args.alpha is not None:
        out["meta.alpha"] = args.alpha
    if args.device is not None:
        out["device"] = args.device
    if args.no_progress:
        out["progress"] = False
    return out


def build_config(args: argparse.Namespace) -> tuple[TrainConfig, Path]:
    """The resolved config and run directory of a ``train`` invocation."""
    updates = _overrides(args)
    if args.resume:
        if args.out is None:
            raise InputError("--resume needs --out DIR", "--resume", "argument")
        out = Path(args.out)
        if not (out / "config.json").exists():
            raise InputError("no config.json: not a run directory", "--out", str(out))
        base = load_run_config(out)
        if args.preset is not None:  # the preset, with the run's identity
            run_cfg = base
            base = override(PRESETS[args.preset], {
                "seed": run_cfg.seed, "meta.alpha": run_cfg.meta.alpha,
                "device": run_cfg.device})
    else:
        base = PRESETS[args.preset or "paper"]
    cfg = validate(override(base, updates))
    if args.out is None:
        out = (Path("runs/continuous")
               / f"{args.preset or 'paper'}-alpha{cfg.meta.alpha:g}-seed{cfg.seed}")
    else:
        out = Path(args.out)
    return cfg, out


def run(args: argparse.Namespace) -> int:
    cfg, out = build_config(args)
    from continuous.trainer import train  # torch is imported here, not at module level

    alpha = f"α={cfg.meta.alpha:g}" + (f" (Stage 3: {cfg.meta.stage3_alpha:g})"
                                       if cfg.meta.stage3_alpha else "")
    banner = (f"smorl continuous train: {out} (stages {cfg.stage1_steps}/{cfg.stage2_steps}/"
              f"{cfg.stage3_steps} steps, {alpha}, seed {cfg.seed}, {cfg.device})")
    # the banner follows the checks of the run directory, so bad input stays one line
    result = train(cfg, out, resume=args.resume,
                   on_start=lambda: print(banner, file=sys.stderr, flush=True))
    print(f"smorl continuous train: {result.status}: {result.message}", file=sys.stderr)
    return {"done": 0, "interrupted": 130, "nonfinite": 1, "io_error": 1}[result.status]
