"""How a run went, in one block per stage: ``summary.json`` and ``smorl continuous status``.

Read from the run directory alone (``config.json``, ``progress.csv``, ``selection.json``,
the checkpoint index), so it describes a run in progress as well as a finished one:

* per stage: steps done of the budget, wall time and steps/s (from the log rows' own
  rates), and the task return and cost of the last :data:`WINDOW_ROWS` log rows of the
  stage with a 95 % t-interval *over those rows* (each row is already a mean over the
  episodes that ended since the previous row, so the interval is a band of the
  training-time averages, not of single episodes);
* at the end of Stage 3: λ and the meta-policy's entropy of the last row;
* the selected policy and whether it is feasible (``selection.json``), and where the
  files are.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from smorl.errors import InputError

SUMMARY_FILE = "summary.json"
#: Log rows at the end of each stage that the return/cost window averages.
WINDOW_ROWS = 20


def _num(row: dict, key: str) -> float:
    try:
        v = float(row.get(key, "nan"))
    except (TypeError, ValueError):
        return float("nan")
    return v


def _band(vals: list[float]) -> dict:
    from continuous.evaluate import mean_ci

    x = np.array([v for v in vals if math.isfinite(v)])
    if x.size == 0:
        return {"mean": None, "ci_low": None, "ci_high": None, "rows": 0}
    m, lo, hi = mean_ci(x)
    return {"mean": m, "ci_low": lo, "ci_high": hi, "rows": int(x.size)}


def run_summary(run_dir: str | os.PathLike, result=None) -> dict:
    """The summary record of a run directory (``result``: the :class:`TrainResult` that
    just ended it, if any)."""
    from continuous import checkpoint as ckpt
    from continuous.config import load_run_config
    from continuous.logger import read_csv
    from continuous.policies import list_policies, policy_dir
    from continuous.select import SELECTION_FILE, read_selection

    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    log = run_dir / "progress.csv"
    rows = read_csv(log) if log.exists() else []
    budgets = (cfg.stage1_steps, cfg.stage2_steps, cfg.stage3_steps)
    starts = (0, budgets[0], budgets[0] + budgets[1])
    stages, prev_step = [], 0
    for s in (1, 2, 3):
        mine = [r for r in rows if _num(r, "charts/stage") == s]
        wall = 0.0
        for r in mine:
            step = int(_num(r, "step"))
            sps = _num(r, "charts/steps_per_s")
            if math.isfinite(sps) and sps > 0:
                wall += (step - prev_step) / sps
            prev_step = step
        done = (int(_num(mine[-1], "step")) - starts[s - 1]) if mine else 0
        window = mine[-WINDOW_ROWS:]
        block = {
            "stage": s, "budget": budgets[s - 1], "steps": max(0, min(done, budgets[s - 1])),
            "wall_s": wall, "steps_per_s": (done / wall) if wall > 0 else None,
            "task_return": _band([_num(r, "charts/episodic_task_return") for r in window]),
            "cost": _band([_num(r, "charts/episodic_cost") for r in window]),
        }
        if s == 3 and mine:
            block["lambda_end"] = _num(mine[-1], "lagrange/lambda")
            block["meta_entropy_end"] = _num(mine[-1], "charts/meta_entropy")
        stages.append(block)
    last_step = int(_num(rows[-1], "step")) if rows else 0
    sel = read_selection(run_dir)
    files = {"config": "config.json", "log": "progress.csv", "checkpoints": ckpt.CKPT_DIR,
             "policies": str(policy_dir(run_dir).relative_to(run_dir))}
    if sel is not None:
        files["selection"] = SELECTION_FILE
    latest = ckpt.latest_checkpoint(run_dir)
    return {
        "run_dir": str(run_dir),
        "state": (result.status if result is not None else
                  ("finished" if last_step >= cfg.total_steps else "in progress")),
        "message": result.message if result is not None else None,
        "step": last_step, "total_steps": cfg.total_steps,
        "threshold": float(cfg.pid.thresholds[0]) if len(cfg.pid.thresholds) else None,
        "stages": stages,
        "selected": None if sel is None else {**sel["selected"], "feasible": sel["feasible"]},
        "policy_snapshots": len(list_policies(run_dir, verify=False)),
        "latest_checkpoint": None if latest is None else str(latest.relative_to(run_dir)),
        "files": files,
    }


def write_summary(run_dir: str | os.PathLike, result=None) -> dict:
    """Write ``RUN/summary.json`` (atomically) and print its block on stderr."""
    import sys

    from smorl.io import write_json

    rec = run_summary(run_dir, result)
    write_json(Path(run_dir) / SUMMARY_FILE, rec)
    print(format_summary(rec), file=sys.stderr)
    return rec


def _fmt_band(b: dict) -> str:
    if b["mean"] is None:
        return "—"
    return f"{b['mean']:.2f} [{b['ci_low']:.2f}, {b['ci_high']:.2f}]"


def format_summary(rec: dict) -> str:
    """The human-readable block of a summary record."""
    out = [f"run {rec['run_dir']}: {rec['state']}, step {rec['step']:,} of "
           f"{rec['total_steps']:,}" + (f" (b = {rec['threshold']:g})"
                                         if rec["threshold"] is not None else "")]
    for s in rec["stages"]:
        sps = f"{s['steps_per_s']:.0f}" if s["steps_per_s"] else "—"
        line = (f"  stage {s['stage']}: {s['steps']:,}/{s['budget']:,} steps, "
                f"{s['wall_s'] / 60:.1f} min, {sps} steps/s; last {WINDOW_ROWS} rows: "
                f"return {_fmt_band(s['task_return'])}, cost {_fmt_band(s['cost'])}")
        if "lambda_end" in s:
            line += f"; λ {s['lambda_end']:.3g}, meta entropy {s['meta_entropy_end']:.3g}"
        out.append(line)
    sel = rec["selected"]
    if sel is None:
        out.append("  selected policy: none yet (smorl continuous select RUN)")
    else:
        out.append(f"  selected policy: step {sel['step']} ({sel['actor']} actor), return "
                   f"{sel['task_return']:.2f}, cost {sel['cost']:.3f} (UCB {sel['cost_ucb']:.3f}"
                   f"), {'feasible' if sel['feasible'] else 'NOT feasible'}")
    out.append(f"  files: {', '.join(f'{k} {v}' for k, v in rec['files'].items())}; "
               f"latest checkpoint {rec['latest_checkpoint']}")
    return "\n".join(out)


def status(run_dir: str | os.PathLike) -> dict:
    """The summary of a run directory for ``smorl continuous status`` (InputError if it is
    not one)."""
    if not (Path(run_dir) / "config.json").exists():
        raise InputError("not a run directory (no config.json)", None, str(run_dir))
    return run_summary(run_dir)
