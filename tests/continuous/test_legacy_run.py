"""A run directory written before the consolidation (8 presets, 85 config fields, the
one-module trainer) still loads, evaluates and resumes — exactly.

``tests/data/legacy_run`` was written by smorl at commit 088d97d: a small three-stage run
(the cpu preset's features: SiLU, per-channel reward std, the z head, the averaged actor,
the PID aimed under b with its integral clamped) stopped at step 302, in Stage 3, with the
checkpoints that version wrote. ``straight_progress.csv`` is the log of the same config
trained straight to its end (400 steps) by that version. Resumed by this version, the run
must log the same rows: the refactor kept every random stream and every number.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from continuous.config import RETIRED_FIELDS, load_run_config, to_dict
from continuous.logger import read_csv
from continuous.trainer import train
from smorl.cli import main

LEGACY = Path(__file__).parents[1] / "data" / "legacy_run"
#: log columns that measure wall time, not the run
TIMING = {"charts/steps_per_s"}


@pytest.fixture
def legacy(tmp_path):
    run = tmp_path / "run"
    shutil.copytree(LEGACY, run, ignore=shutil.ignore_patterns("straight_progress.csv"))
    return run


def test_a_legacy_run_loads_with_its_fields(legacy):
    recorded = json.loads((legacy / "config.json").read_text())
    cfg = load_run_config(legacy)
    assert cfg.meta.z_head and cfg.pid.integral_cap and cfg.seed == 3
    # the record holds every field this version knows, and the retired ones beside them
    now = to_dict(cfg)
    for section in ("td3", "meta", "pid"):
        assert set(now[section]) <= set(recorded[section])
    retired_in_record = {k for k in RETIRED_FIELDS
                         if k.split(".")[-1] in recorded.get(k.split(".")[0], {})}
    assert retired_in_record == set(RETIRED_FIELDS)


def test_a_legacy_run_evaluates(legacy, tmp_path):
    out = tmp_path / "eval.json"
    assert main(["continuous", "eval", str(legacy), "--episodes", "2", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert np.isfinite(res["task_return"]) and np.isfinite(res["cost"])


def test_a_legacy_run_resumes_exactly(legacy):
    cfg = load_run_config(legacy)
    result = train(cfg, legacy, resume=True)
    assert result.status == "done" and result.step == cfg.total_steps
    got = read_csv(legacy / "progress.csv")
    want = read_csv(LEGACY / "straight_progress.csv")
    assert [r["step"] for r in got] == [r["step"] for r in want]
    for a, b in zip(got, want):
        for key in set(a) - TIMING:
            assert a[key] == b[key] or (np.isnan(a[key]) and np.isnan(b[key])), \
                (a["step"], key, a[key], b[key])
