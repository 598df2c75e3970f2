"""Training that survives faults: damaged checkpoints, SIGKILL at any moment (inside a
checkpoint write too), a full disk. Every recovery must end bit-identical to a run that
was never interrupted (CPU), with no duplicated or missing log rows."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from continuous import checkpoint as ckpt
from continuous.config import to_dict
from continuous.logger import read_csv
from continuous.trainer import train
from smorl.cli import main
from tests.continuous.test_trainer import _assert_same_state, tiny

#: The child process: train (or resume) the config in argv[1] into the run dir argv[2].
CHILD = """
import json, sys
from continuous.config import TrainConfig, from_dict
from continuous.trainer import train
from continuous import checkpoint as ckpt
cfg = from_dict(TrainConfig, json.loads(open(sys.argv[1]).read()))
resume = bool(ckpt.checkpoints_newest_first(sys.argv[2]))
r = train(cfg, sys.argv[2], resume=resume)
print(r.status, r.step)
"""


def _cfg():
    # 3 stages, checkpoints every 60 steps (kept: the newest 2 plus the pinned ones)
    return tiny(stage1_steps=120, stage2_steps=90, stage3_steps=150, checkpoint_every=60)


def _child(cfg_file, run_dir, env=None):
    return subprocess.Popen([sys.executable, "-c", CHILD, str(cfg_file), str(run_dir)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **(env or {})})


def _steps(run_dir):
    return [int(r["step"]) for r in read_csv(Path(run_dir) / "progress.csv")]


def _flip_byte(path: Path, offset_fraction: float = 0.5) -> None:
    data = bytearray(path.read_bytes())
    i = int(len(data) * offset_fraction)
    data[i] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One uninterrupted run of the config (in-process)."""
    d = tmp_path_factory.mktemp("faults") / "ref"
    assert train(_cfg(), d).status == "done"
    return d


def test_sigkill_at_random_moments_and_inside_a_checkpoint_write(reference, tmp_path):
    cfg = _cfg()
    cfg_file = tmp_path / "cfg.json"
    cfg_file.write_text(json.dumps(to_dict(cfg)))
    run = tmp_path / "run"
    rng = np.random.default_rng(0)
    kills = 0
    # 1) killed inside the 2nd and (after resuming) the 3rd checkpoint write
    for n in (2, 3):
        p = _child(cfg_file, run, {"SMORL_FAULT": f"checkpoint_write:{n}"})
        p.wait(timeout=300)
        assert p.returncode == -signal.SIGKILL, p.stderr.read()
        kills += 1
        # the half-written checkpoint is a hidden temporary directory, never a candidate
        for c in ckpt.checkpoints_newest_first(run):
            assert ckpt.verify_checkpoint(c) is None
    # 2) killed after a random number of decisions (in any stage, mid-episode or not)
    for n in rng.integers(1, 40, size=4):
        p = _child(cfg_file, run, {"SMORL_FAULT": f"decision:{int(n)}"})
        p.wait(timeout=300)
        if p.returncode == 0:  # fewer decisions were left than n
            break
        assert p.returncode == -signal.SIGKILL, p.stderr.read()
        kills += 1
    # 3) killed at random wall-clock moments (start-up, imports, writes: anything)
    for delay in rng.uniform(0.3, 3.0, size=4):
        p = _child(cfg_file, run)
        try:
            p.wait(timeout=float(delay))
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGKILL)
            p.wait(timeout=60)
            kills += 1
    p = _child(cfg_file, run)  # finish undisturbed
    assert p.wait(timeout=300) == 0, p.stderr.read()
    assert kills >= 6
    _assert_same_state(reference, run)
    steps = _steps(run)
    assert steps == sorted(set(steps)) == _steps(reference)


def test_damaged_checkpoints_fall_back_and_are_set_aside(reference, tmp_path, capsys):
    import shutil

    run = tmp_path / "run"
    cfg = _cfg()
    assert train(cfg, run, stop_at=250).status == "interrupted"
    newest = ckpt.checkpoints_newest_first(run)
    assert len(newest) >= 2
    _flip_byte(newest[0] / "arrays.npz")
    # eval takes the newest that verifies and says which one it skipped (one line each)
    out = tmp_path / "eval.json"
    assert main(["continuous", "eval", str(run), "--episodes", "1", "--json", str(out)]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if "skipped" in ln]
    assert len(err) == 1 and newest[0].name in err[0] and "SHA-256" in err[0]
    assert newest[0].is_dir()  # eval leaves the run as it is
    # resume: the same fallback; the damaged one is moved aside, the run ends identical
    assert train(cfg, run, resume=True).status == "done"
    assert not newest[0].exists()
    assert (run / "checkpoints" / f"corrupt-{newest[0].name}").is_dir()
    _assert_same_state(reference, run)
    assert _steps(run) == _steps(reference)
    # a truncated file and a missing manifest are caught as well; none left → exit 2
    bad = tmp_path / "bad"
    shutil.copytree(run, bad)
    for c in ckpt.checkpoints_newest_first(bad):
        with open(c / "state.pt", "r+b") as fh:
            fh.truncate(100)
    capsys.readouterr()
    assert main(["continuous", "eval", str(bad), "--episodes", "1",
                 "--json", str(tmp_path / "e2.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"smorl: error: {bad}") and "no checkpoint verifies" in err[-1]
    assert all("bytes, the manifest says" in ln for ln in err[:-1]) and len(err) >= 2
    assert not (tmp_path / "e2.json").exists()
    assert main(["continuous", "train", "--resume", "--out", str(bad)]) == 2
    assert "no checkpoint verifies" in capsys.readouterr().err


def test_legacy_checkpoint_without_manifest_still_loads(tmp_path):
    run = tmp_path / "run"
    cfg = _cfg()
    assert train(cfg, run, stop_at=130).status == "interrupted"
    for c in ckpt.checkpoints_newest_first(run):
        (c / ckpt.MANIFEST).unlink()
    path, loaded, skipped = ckpt.newest_valid_checkpoint(run)
    assert path is not None and not skipped and loaded[2]["global_step"] >= 130


def test_disk_full_during_a_checkpoint_stops_cleanly_and_resumes(reference, tmp_path,
                                                                 monkeypatch):
    run = tmp_path / "run"
    cfg = _cfg()
    real = np.savez
    calls = {"n": 0}

    def full_disk(fh, **arrays):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(fh.name))
        return real(fh, **arrays)

    monkeypatch.setattr(ckpt.np, "savez", full_disk)
    r = train(cfg, run)
    assert r.status == "io_error" and "No space left on device" in r.message
    assert "resume" in r.message and len(r.message.splitlines()) == 1
    # the previous checkpoint is intact; no temporary directory is left behind
    kept = ckpt.checkpoints_newest_first(run)
    assert kept and all(ckpt.verify_checkpoint(c) is None for c in kept)
    assert not [p for p in (run / "checkpoints").iterdir() if p.name.startswith(".")]
    monkeypatch.setattr(ckpt.np, "savez", real)  # space is back
    assert train(cfg, run, resume=True).status == "done"
    _assert_same_state(reference, run)
    assert _steps(run) == _steps(reference)


def test_torn_csv_row_is_dropped_on_resume(reference, tmp_path):
    run = tmp_path / "run"
    cfg = _cfg()
    assert train(cfg, run, stop_at=130).status == "interrupted"
    with open(run / "progress.csv", "a") as fh:  # a crash mid-row after the checkpoint
        fh.write("9999,1.5,")
    time.sleep(0.01)
    assert train(cfg, run, resume=True).status == "done"
    assert _steps(run) == _steps(reference)


def test_a_second_trainer_on_the_same_run_is_refused(tmp_path):
    from continuous.trainer import Trainer
    from smorl.errors import InputError

    run = tmp_path / "run"
    first = Trainer(_cfg(), run)
    try:
        with pytest.raises(InputError, match="in use by another training process"):
            Trainer(_cfg(), run, resume=True)
    finally:
        first.close()
    # released on close: the run can be resumed now (it has no checkpoint yet: fresh)
    Trainer(_cfg(), run).close()


def test_killed_sweep_driver_takes_its_workers_down_and_the_rerun_resumes(tmp_path):
    """SIGKILL the sweep driver mid-run: its local workers get SIGTERM (checkpoint, stop),
    no training goes on behind its back, and rerunning the sweep finishes every run with
    the numbers of an undisturbed sweep."""
    from tests.continuous.test_sweep import TINY

    def argv(out):
        args = ["continuous", "sweep", "--preset", "smoke", "--seeds", "0", "--alpha", "2,0.2",
                "--out", str(out), "--episodes", "1", "--workers", "2"]
        for s in [*TINY, "stage3_steps=600", "checkpoint_every=50"]:
            args += ["--" + s.split("=", 1)[0], s.split("=", 1)[1]]
        return args

    code = "import sys; from smorl.cli import main; sys.exit(main(sys.argv[1:]))"
    ref = tmp_path / "ref"
    r = subprocess.run([sys.executable, "-c", code, *argv(ref)], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "sw"
    driver = subprocess.Popen([sys.executable, "-c", code, *argv(out)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    runs = [out / "runs" / "alpha2-seed0", out / "runs" / "alpha0.2-seed0"]
    deadline = time.time() + 300
    while time.time() < deadline:  # both runs past their first checkpoints
        if all(len(ckpt.checkpoints_newest_first(rd)) >= 2 for rd in runs):
            break
        time.sleep(0.2)
    driver.send_signal(signal.SIGKILL)
    driver.wait(timeout=60)
    # the workers stop on their own (SIGTERM from the kernel when the driver died)
    deadline = time.time() + 120
    from continuous.runtime import lock_run_dir as _lock_run_dir

    free = False
    while time.time() < deadline and not free:
        try:
            for rd in runs:
                _lock_run_dir(rd).close()
            free = True
        except Exception:
            time.sleep(0.2)
    assert free, "a worker kept training after its driver was killed"
    def status(rd):
        return json.loads((rd / "result.json").read_text())["status"] \
            if (rd / "result.json").exists() else None

    assert any(status(rd) != "done" for rd in runs)  # interrupted for real
    r = subprocess.run([sys.executable, "-c", code, *argv(out)], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    for rd in runs:
        _assert_same_state(ref / "runs" / rd.name, rd)
        assert _steps(rd) == _steps(ref / "runs" / rd.name)


def test_ray_sweep_with_killed_workers_reports_them_and_the_rerun_resumes(tmp_path):
    """On a local Ray instance: every worker is SIGKILLed mid-training (a fault point in
    the workers' environment); the sweep reports each run failed with why, and rerunning
    it without the fault resumes them from their checkpoints to the numbers of a sweep
    that was never disturbed (here: the local pool's)."""
    pytest.importorskip("ray")
    from tests.continuous.test_sweep import TINY

    def argv(out, *extra):
        args = ["continuous", "sweep", "--preset", "smoke", "--seeds", "0", "--alpha", "2,0.2",
                "--out", str(out), "--episodes", "1", *extra]
        for s in [*TINY, "checkpoint_every=50"]:
            args += ["--" + s.split("=", 1)[0], s.split("=", 1)[1]]
        return args

    code = "import sys; from smorl.cli import main; sys.exit(main(sys.argv[1:]))"

    def sweep(out, *extra, env=None):
        return subprocess.run([sys.executable, "-c", code, *argv(out, *extra)],
                              capture_output=True, text=True, timeout=600,
                              env={**os.environ, **(env or {})})

    ref = tmp_path / "ref"
    assert sweep(ref, "--workers", "2").returncode == 0
    out = tmp_path / "sw"
    r = sweep(out, "--ray", "local", "--ray-cpus", "2", env={"SMORL_FAULT": "decision:40"})
    assert r.returncode == 1, r.stderr
    state = json.loads((out / "sweep.json").read_text())
    assert [x["status"] for x in state["runs"]] == ["failed", "failed"]
    assert all(x["message"] for x in state["runs"])
    r = sweep(out, "--ray", "local", "--ray-cpus", "2")
    assert r.returncode == 0, r.stderr
    for name in ("alpha2-seed0", "alpha0.2-seed0"):
        _assert_same_state(ref / "runs" / name, out / "runs" / name)
        assert _steps(out / "runs" / name) == _steps(ref / "runs" / name)
