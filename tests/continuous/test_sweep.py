"""``smorl continuous sweep``: 2 seeds × 2 α on the smoke preset, local pool and local Ray.

The smoke preset is shrunk further (tiny budgets and networks, the 50-step
``VectorPoint`` test env) so that each run takes seconds; the sweep machinery — plan,
parallel execution, gathering, failure reporting, resuming, plotting — is what is tested.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from continuous.config import TrainConfig
from continuous.sweep import plan
from smorl.cli import main
from smorl.config import grid_values
from smorl.errors import InputError

TINY = [
    "env_id=continuous.testing:VectorPoint-v0",
    "stage1_steps=150",
    "stage2_steps=150",
    "stage3_steps=150",
    "log_every=50",
    "checkpoint_every=150",
    "tensorboard=false",
    "td3.hidden=16,16",
    "td3.batch_size=16",
    "td3.learning_starts=50",
    "meta.hidden=16,16",
    "meta.batch_size=16",
    "meta.learning_starts=10",
]


def sweep_args(out, *extra) -> list[str]:
    args = [
        "continuous",
        "sweep",
        "--preset",
        "smoke",
        "--seeds",
        "0,1",
        "--alpha",
        "2,0.2",
        "--out",
        str(out),
        "--episodes",
        "2",
    ]
    for s in TINY:
        args += ["--" + s.split("=", 1)[0], s.split("=", 1)[1]]
    return args + list(extra)


def parse_sets(items):
    """``["td3.batch_size=32,64"]`` → ``[("td3.batch_size", ["32", "64"])]`` as the CLI does."""
    pairs = [s.split("=", 1) for s in items]
    return [(name, grid_values(TrainConfig, name, v)) for name, v in pairs]


def test_plan_is_the_product_and_validates_early():
    specs = plan("smoke", [0, 1], [2.0, 0.2], parse_sets(["td3.batch_size=32,64", "log_every=100"]))
    assert len(specs) == 8
    names = {s["name"] for s in specs}
    assert "alpha2-batch_size32-seed0" in names and "alpha0.2-batch_size64-seed1" in names
    s = next(s for s in specs if s["name"] == "alpha0.2-batch_size64-seed1")
    assert s["overrides"]["log_every"] == "100" and s["overrides"]["meta.alpha"] == "0.2"
    assert s["grid"] == {"meta.alpha": 0.2, "td3.batch_size": "64"}
    with pytest.raises(InputError, match=r"td3\.batch_sise"):
        parse_sets(["td3.batch_sise=3"])
    with pytest.raises(InputError, match=r"meta\.alpha"):
        plan("smoke", [0], [-1.0], [])
    assert parse_sets(["td3.hidden=64,64;32,32"]) == [("td3.hidden", ["64,64", "32,32"])]
    assert parse_sets(["td3.hidden=16,16"]) == [("td3.hidden", ["16,16"])]  # one tuple value


def check_sweep_dir(out, names):
    state = json.loads((out / "sweep.json").read_text())
    by = {r["name"]: r for r in state["runs"]}
    assert set(by) == set(names)
    for n in names:
        r = by[n]
        assert r["status"] == "done", r
        rd = out / r["dir"]
        for f in ("config.json", "progress.csv", "eval.json", "eval_z.npz", "result.json"):
            assert (rd / f).exists(), (n, f)
        ev = json.loads((rd / "eval.json").read_text())
        assert ev["task_return"] == pytest.approx(r["eval"]["task_return"])
        cfg = json.loads((rd / "config.json").read_text())
        assert cfg["meta"]["alpha"] == pytest.approx(r["grid"]["meta.alpha"])
        assert cfg["seed"] == int(n.rsplit("seed", 1)[1])
        assert cfg["stage1_steps"] == 150 and cfg["td3"]["hidden"] == [16, 16]
    assert (out / "figure3.png").stat().st_size > 10_000
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["q1"]) == {str(out / by[n]["dir"]) for n in names}
    return state


NAMES = ["alpha2-seed0", "alpha2-seed1", "alpha0.2-seed0", "alpha0.2-seed1"]


def test_sweep_local_pool_gathers_and_resumes(tmp_path, capsys):
    out = tmp_path / "sw"
    with pytest.warns(UserWarning, match="Figure 4 skipped"):  # VectorPoint has no obstacles
        assert main(sweep_args(out, "--workers", "2")) == 0
    check_sweep_dir(out, NAMES)
    table = capsys.readouterr().out
    assert all(n in table for n in NAMES)
    # same seed, different α: identical Stage 1 logs (α only acts from Stage 2 on)
    a = np.genfromtxt(out / "runs/alpha2-seed0/progress.csv", delimiter=",", names=True)
    b = np.genfromtxt(out / "runs/alpha0.2-seed0/progress.csv", delimiter=",", names=True)
    s1 = a["step"] <= 150
    assert np.allclose(a["lossesll_critic"][s1], b["lossesll_critic"][s1], equal_nan=True)
    assert not np.allclose(a["lossesmeta_actor"][~s1], b["lossesmeta_actor"][~s1], equal_nan=True)
    # rerunning skips finished runs
    mtime = (out / "runs/alpha2-seed0/result.json").stat().st_mtime
    with pytest.warns(UserWarning, match="Figure 4 skipped"):
        assert main(sweep_args(out, "--workers", "2")) == 0
    assert "0 runs (4 already done)" in capsys.readouterr().err
    assert (out / "runs/alpha2-seed0/result.json").stat().st_mtime == mtime


def test_sweep_batches_equal_the_unbatched_sweep(tmp_path):
    """``--batch 2``: two processes, each training two runs in lockstep; every run ends
    bit-identical to the same run of a plain sweep (networks, buffers, logs)."""
    from tests.continuous.test_lockstep import _same

    plain, batched = tmp_path / "plain", tmp_path / "batched"
    with pytest.warns(UserWarning, match="Figure 4 skipped"):
        assert main(sweep_args(plain, "--workers", "2")) == 0
    with pytest.warns(UserWarning, match="Figure 4 skipped"):
        assert main(sweep_args(batched, "--workers", "2", "--batch", "2")) == 0
    check_sweep_dir(batched, NAMES)
    for n in NAMES:
        _same(plain / "runs" / n, batched / "runs" / n)
        ev_a = json.loads((plain / "runs" / n / "eval.json").read_text())
        ev_b = json.loads((batched / "runs" / n / "eval.json").read_text())
        assert ev_a["task_return"] == ev_b["task_return"] and ev_a["cost"] == ev_b["cost"]
    assert json.loads((batched / "sweep.json").read_text())["executor"] == "local:2, batch 2"


def test_sweep_failed_run_is_reported_and_others_kept(tmp_path, capsys):
    out = tmp_path / "sw"
    args = [
        "continuous",
        "sweep",
        "--preset",
        "smoke",
        "--seeds",
        "0",
        "--alpha",
        "2",
        "--out",
        str(out),
        "--episodes",
        "1",
        "--workers",
        "2",
    ]
    for s in TINY:
        if s.startswith("env_id="):
            s = "env_id=continuous.testing:VectorPoint-v0,continuous.testing:NoSuchEnv-v0"
        args += ["--" + s.split("=", 1)[0], s.split("=", 1)[1]]
    with pytest.warns(UserWarning, match="Figure 4 skipped"):
        assert main(args) == 1
    state = json.loads((out / "sweep.json").read_text())
    st = {r["name"]: r for r in state["runs"]}
    ok = next(n for n in st if "VectorPoint" in n)
    bad = next(n for n in st if "NoSuchEnv" in n)
    assert st[ok]["status"] == "done"
    assert st[bad]["status"] == "failed" and "env_id" in st[bad]["message"]
    assert (out / "figure3.png").exists()  # plotted from the run that finished
    assert "1 of 2 runs failed" in capsys.readouterr().err


def test_sweep_on_local_ray(tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "sw"
    with pytest.warns(UserWarning, match="Figure 4 skipped"):
        assert main(sweep_args(out, "--ray", "local", "--ray-cpus", "2")) == 0
    state = check_sweep_dir(out, NAMES)
    assert state["executor"] == "ray:local"
