"""Several runs in one process (``continuous.lockstep``) against the same runs one by one.

``python -m benchmarks.bench_lockstep [--runs N] [--steps S] [--preset cpu] [--json OUT]``

Both sides are the real trainer on the corridor at the preset's sizes, on one core
(``torch_threads = 1``), ``N`` seeds:

1. **separate** — the ``N`` runs one after another, each alone (what ``N`` processes
   sharing one core would do at best: no context switches counted);
2. **lockstep** — the same ``N`` runs as one batch (one batched action per env step,
   one batched TD3 update per env step, everything else per run).

The figure is the aggregate env steps/s in Stage 1 after ``learning_starts`` (the
medians of the runs' logged ``charts/steps_per_s`` windows), and in Stage 3 (low level
frozen: batched actions only, meta-policy per run). The ratio lockstep / separate is the
speed-up of one core; a second core adds a second process either way. The runs are
checked bit-identical between the two sides (the lockstep guarantee), so both did the
same work.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path


def _sps(run_dir: Path, stage: int) -> list[float]:
    with open(run_dir / "progress.csv") as fh:
        rows = list(csv.DictReader(fh))
    return [float(r["charts/steps_per_s"]) for r in rows
            if r["charts/stage"] and int(float(r["charts/stage"])) == stage]


def _median(xs: list[float]) -> float:
    xs = sorted(xs)
    return xs[len(xs) // 2] if xs else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--steps", type=int, default=4000, help="Stage-1 steps after learning starts")
    ap.add_argument("--stage3", type=int, default=4000, help="Stage-3 steps")
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    import torch

    from continuous.config import PRESETS, override
    from continuous.lockstep import train_batch
    from continuous.trainer import train

    torch.set_num_threads(1)
    base = PRESETS[args.preset]
    starts = 1000
    log = 500
    cfg = override(base, {
        "stage1_steps": str(starts + args.steps), "stage2_steps": "0",
        "stage3_steps": str(args.stage3), "td3.learning_starts": str(starts),
        "log_every": str(log), "checkpoint_every": "10000000", "progress": "false",
        "tensorboard": "false", "torch_threads": "1"})
    cfgs = [override(cfg, {"seed": str(s)}) for s in range(args.runs)]
    tmp = Path(tempfile.mkdtemp(prefix="bench_lockstep_"))
    try:
        t = time.perf_counter()
        for i, c in enumerate(cfgs):
            assert train(c, tmp / f"alone{i}").status == "done"
        wall_sep = time.perf_counter() - t
        t = time.perf_counter()
        res = train_batch(cfgs, [tmp / f"batch{i}" for i in range(args.runs)])
        wall_lock = time.perf_counter() - t
        assert all(r.status == "done" for r in res)
        from tests.continuous.test_lockstep import _same

        for i in range(args.runs):
            _same(tmp / f"alone{i}", tmp / f"batch{i}")
        out = {"preset": args.preset, "runs": args.runs, "hidden": list(cfg.td3.hidden),
               "batch_size": cfg.td3.batch_size, "n_relabel": cfg.td3.n_relabel,
               "wall_separate_s": wall_sep, "wall_lockstep_s": wall_lock}
        print(f"{args.runs} runs, preset {args.preset} (hidden {cfg.td3.hidden}, batch "
              f"{cfg.td3.batch_size} x {1 + cfg.td3.n_relabel} pairs), one core")
        print(f"{'stage':<8} {'separate steps/s':>17} {'lockstep steps/s':>17} {'ratio':>6}")
        for stage in (1, 3):
            sep = sum(_median(_sps(tmp / f"alone{i}", stage)[1:]) for i in range(args.runs))
            lock = sum(_median(_sps(tmp / f"batch{i}", stage)[1:]) for i in range(args.runs))
            sep /= args.runs  # runs one after another: the aggregate is the mean rate
            out[f"stage{stage}"] = {"separate": sep, "lockstep": lock, "ratio": lock / sep}
            print(f"{stage:<8} {sep:>17.0f} {lock:>17.0f} {lock / sep:>6.2f}")
        print(f"whole runs: separate {wall_sep:.1f} s, lockstep {wall_lock:.1f} s "
              f"(ratio {wall_sep / wall_lock:.2f}); every run bit-identical on both sides")
        out["whole_run_ratio"] = wall_sep / wall_lock
        if args.json:
            Path(args.json).write_text(json.dumps(out, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
