"""``smorl continuous branch RUN --stage N --out NEW``: a new run that starts where ``RUN``
began Stage ``N`` (``--stage 4``: where it ended).

The trainer keeps (pins) the checkpoint at every stage boundary and at the end of a run.
A branch is a copy of the run's config, its log up to that step and that checkpoint;
``smorl continuous train --resume --out NEW --FIELD VALUE …`` continues it with other
settings. Which settings may still change is checked on resume: before Stage 2 the
meta-policy's learning settings (``meta.alpha``, its learning rates, …) and the PID's,
before Stage 3 the PID's (``pid.thresholds``, gains, cap) and ``meta.stage3_alpha``, always
the budgets. The continuation is then the same as a fresh run with the new settings (Stage 1
does not read the meta-policy's settings, Stages 1–2 do not read the PID's), so one Stage-1
run serves every α, and one Stage-2 run every threshold and every Stage-3 α.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from smorl.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN", help="a training run directory")
    parser.add_argument("--stage", type=int, choices=(2, 3, 4), required=True,
                        help="branch where the run began this stage (4: where it ended)")
    parser.add_argument("--out", required=True, metavar="NEW", help="the new run directory")


def run(args: argparse.Namespace) -> int:
    from continuous.checkpoint import branch_run, pinned_checkpoints

    src = Path(args.run_dir)
    cfg_path = src / "config.json"
    if not cfg_path.exists():
        raise InputError("no config.json: not a run directory", "RUN", str(src))
    cfg = json.loads(cfg_path.read_text())
    s1, s2, s3 = (int(cfg[f"stage{i}_steps"]) for i in (1, 2, 3))
    step = {2: s1, 3: s1 + s2, 4: s1 + s2 + s3}[args.stage]
    if args.stage == 4:
        pinned = pinned_checkpoints(src)
        step = max(pinned.values()) if pinned else step
    try:
        out = branch_run(src, step, args.out)
    except FileNotFoundError as exc:
        raise InputError(str(exc), "--stage", str(src)) from None
    except FileExistsError as exc:
        raise InputError(str(exc), "--out", str(args.out)) from None
    print(f"smorl continuous branch: {out} starts at step {step} of {src}; continue it with "
          f"smorl continuous train --resume --out {out} [--FIELD VALUE …]", file=sys.stderr)
    return 0
