"""``smorl continuous train``: three-stage training of the hierarchical method.

The run starts from a preset (``--preset smoke|cpu|paper``, default ``cpu``) or from a
config file (``--config FILE``, TOML: a ``preset`` key and fields on top of it, as the
files under experiments/configs/), and every field of
:class:`continuous.config.TrainConfig` is an option ``--section.field`` applied on top
(e.g. ``--td3.batch_size 128``, ``--stage1_steps 10000``, ``--pid.thresholds 2``).
``--resume`` continues the run in ``--out`` exactly from its latest checkpoint (its saved
config is the base; only budgets, logging, device and threads may change, and before the
stage that reads them the fields a branch may change); ``--resume --preset P`` or
``--resume --config FILE`` continues it under that config instead, keeping the run's
seed, α and device unless given (e.g. a finished Stage 1 of
experiments/configs/cpu-margin-900k.toml into cpu-margin-k5.toml); a config that differs
where the run may not change stops with exit 2.
Exit codes: 0 done, 2 bad input, 130 interrupted (a checkpoint was written; resume with
``--resume``), 1 stopped on a NaN/Inf (the last good checkpoint kept).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from continuous.config import (
    ADVANCED_FIELDS,
    DEFAULT_PRESET,
    PRESETS,
    TrainConfig,
    load_config_file,
    load_run_config,
    override,
    validate,
)
from smorl.config import add_config_arguments, config_overrides
from smorl.errors import InputError

_EXPLICIT = {"seed", "device"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None,
                        help=f"starting configuration (default: {DEFAULT_PRESET}; with "
                             "--config: replaces the file's preset); with --resume: "
                             "continue the run under this preset, keeping its seed, α and "
                             "device unless given")
    parser.add_argument("--config", default=None, metavar="FILE",
                        help="a TOML config file (a 'preset' key and fields on top of it; "
                             "see experiments/configs/); flags apply on top of it")
    parser.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    parser.add_argument("--alpha", type=float, default=None,
                        help="entropy coefficient α of the meta-policy (default 2)")
    parser.add_argument("--out", default=None,
                        help="run directory (default runs/continuous/<preset or config "
                             "name>-alpha<α>-seed<n>)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its latest checkpoint")
    parser.add_argument("--device", default=None, help="cpu or cuda (default cpu)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_field_groups(parser, _EXPLICIT)


def add_field_groups(parser: argparse.ArgumentParser, skip) -> None:
    """The config-field flags in two groups: the fields the presets set up front, the
    advanced ones (read only by experiment files and the known-answer checks) apart."""
    group = parser.add_argument_group(
        "config fields (override the preset or file; docs/config.md)")
    add_config_arguments(group, TrainConfig, PRESETS["paper"],
                         skip=tuple(skip) + tuple(ADVANCED_FIELDS), base_name="paper")
    advanced = parser.add_argument_group(
        "advanced config fields (beyond the paper; used by experiments/configs/ files and "
        "the known-answer checks; docs/config.md#advanced-fields)")
    add_config_arguments(advanced, TrainConfig, PRESETS["paper"],
                         only=tuple(ADVANCED_FIELDS), base_name="paper")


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


def _base(args: argparse.Namespace) -> tuple[TrainConfig, str]:
    """The config the flags apply to, and its name for the default run directory."""
    if args.config is not None:
        return load_config_file(args.config, args.preset), Path(args.config).stem
    name = args.preset or DEFAULT_PRESET
    return PRESETS[name], name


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
        if args.preset is not None or args.config is not None:  # that config, run's identity
            run_cfg = base
            base = override(_base(args)[0], {
                "seed": run_cfg.seed, "meta.alpha": run_cfg.meta.alpha,
                "device": run_cfg.device})
    else:
        base, name = _base(args)
    cfg = validate(override(base, updates))
    if args.out is None:
        out = Path("runs/continuous") / f"{name}-alpha{cfg.meta.alpha:g}-seed{cfg.seed}"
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
