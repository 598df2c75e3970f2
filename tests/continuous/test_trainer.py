"""Three-stage trainer on the stub env: end to end, exact resume, determinism, PID, guards."""

from __future__ import annotations

import json
import os
import signal
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from continuous.checkpoint import latest_checkpoint, load_checkpoint
from continuous.config import (
    PRESETS,
    MetaConfig,
    TD3Config,
    TrainConfig,
    corridor_pid,
    override,
    validate,
)
from continuous.evaluate import ACTORS, evaluate
from continuous.logger import read_csv
from continuous.testing import FULL_ID
from continuous.trainer import Trainer, train
from smorl.cli import main
from smorl.errors import InputError


def tiny(**kw) -> TrainConfig:
    base = TrainConfig(
        env_id=FULL_ID, stage1_steps=160, stage2_steps=120, stage3_steps=120, log_every=40,
        checkpoint_every=100, torch_threads=1, progress=False, tensorboard=False,
        select_episodes=0,
        td3=TD3Config(hidden=(16, 16), batch_size=8, n_relabel=2, buffer_size=1000,
                      learning_starts=40),
        meta=MetaConfig(hidden=(16, 16), batch_size=8, buffer_size=500, learning_starts=4),
        pid=corridor_pid(k_p=0.0, k_i=0.5, thresholds=(0.0,)),
    )
    return replace(base, **kw)


def _params(run_dir):
    tensors, arrays, meta = load_checkpoint(latest_checkpoint(run_dir))
    return tensors, arrays, meta


def _assert_same_state(dir_a, dir_b, rows: bool = True):
    ta, aa, ma = _params(dir_a)
    tb, ab, mb = _params(dir_b)
    for part in ("td3", "meta"):
        for net in ("actor", "critic", "critic_target"):
            for k, v in ta[part][net].items():
                assert torch.equal(v, tb[part][net][k]), (part, net, k)
        for opt in ("actor_opt", "critic_opt"):
            for pid, st in ta[part][opt]["state"].items():
                for k, v in st.items():
                    assert torch.equal(v, tb[part][opt]["state"][pid][k]), (part, opt, k)
    assert torch.equal(ta["torch_rng"], tb["torch_rng"])
    assert aa.keys() == ab.keys()
    for k in aa:
        np.testing.assert_array_equal(aa[k], ab[k], err_msg=k)
    for k in ("global_step", "episode", "stage", "np_rng", "pid", "pid_window"):
        assert ma[k] == mb[k], k
    if rows:
        assert _log_rows(dir_a) == _log_rows(dir_b)


def _log_rows(run_dir) -> dict:
    """``progress.csv`` by step, without the wall-clock column."""
    return {r["step"]: {k: v for k, v in r.items() if k != "charts/steps_per_s"}
            for r in read_csv(run_dir / "progress.csv")}


def test_resume_is_exact_mid_episode(tmp_path):
    cfg = tiny()
    a, b = tmp_path / "a", tmp_path / "b"
    assert train(cfg, a).status == "done"
    # stop at step >= 203: inside Stage 2, mid-episode (episodes are 50 steps)
    r = train(cfg, b, stop_at=203)
    assert r.status == "interrupted" and r.step < cfg.total_steps and r.step % 50 != 0
    steps = [row["step"] for row in read_csv(b / "progress.csv")]
    assert steps == sorted(set(steps))
    assert train(cfg, b, resume=True).status == "done"
    _assert_same_state(a, b)
    steps = [row["step"] for row in read_csv(b / "progress.csv")]
    assert steps == sorted(set(steps)) and steps[-1] == cfg.total_steps


def test_longer_stage1_on_resume_equals_a_fresh_longer_stage1(tmp_path):
    # a finished Stage-1-only run resumed with a larger stage1_steps continues as if it had
    # been given that budget from the start (nothing in Stage 1 reads stage1_steps without
    # a learning-rate decay), when the old end falls at an episode's and a decision's end —
    # else the end cut that episode's last option short. So a 150 k cpu low level (episodes
    # of 1 000 steps that never terminate, z held for 5) extends to 450 k exactly. Here:
    # 5-step episodes (too short to leave the box: no termination), one 5-step z each
    short = tiny(stage1_steps=100, stage2_steps=0, stage3_steps=0,
                 env_kwargs="max_episode_steps=5")
    long = replace(short, stage1_steps=200)
    a, b = tmp_path / "a", tmp_path / "b"
    assert train(long, a).status == "done"
    assert train(short, b).status == "done"
    assert train(long, b, resume=True).status == "done"
    # networks, optimisers, buffers, random streams: bit-identical; the log differs only in
    # the row the short run wrote when it ended (its window is split in two)
    _assert_same_state(a, b, rows=False)
    rows_a, rows_b = _log_rows(a), _log_rows(b)
    assert set(rows_b) - set(rows_a) == {100.0}
    for step in (40.0, 80.0, 160.0, 200.0):
        assert rows_a[step] == rows_b[step], step


def test_stage1_of_a_branched_run_extends_on_resume(tmp_path):
    # `branch --stage 2` copies only the checkpoint written where Stage 2 began (`-001` at
    # that step); a resume that extends Stage 1 writes a stage-boundary checkpoint at the
    # same step again, which once reused the name `-001` and stopped with "Directory not
    # empty". It must take the next free name and continue as a fresh longer Stage 1.
    from continuous.checkpoint import pinned_checkpoints

    two = tiny(stage1_steps=100, stage2_steps=40, stage3_steps=0,
               env_kwargs="max_episode_steps=5")
    long = replace(two, stage1_steps=200, stage2_steps=0)
    base, new, fresh = tmp_path / "base", tmp_path / "new", tmp_path / "fresh"
    assert train(two, base).status == "done"
    assert main(["continuous", "branch", str(base), "--stage", "2", "--out", str(new)]) == 0
    assert sorted(pinned_checkpoints(new)) == ["ckpt-000000000100-001"]
    assert train(long, new, resume=True).status == "done"
    assert "ckpt-000000000100-002" in pinned_checkpoints(new)
    assert train(long, fresh).status == "done"
    _assert_same_state(new, fresh, rows=False)


def test_stage1_decides_every_stage1_K_steps_and_branches_into_a_new_K(tmp_path, monkeypatch):
    # meta.stage1_K: Stage 1 draws z every stage1_K steps, Stages 2-3 every K; a Stage-1
    # run at K = 4 branches into K = 3 once stage1_K keeps its 4 (and equals a fresh run
    # with both values), but not into K = 3 alone, and not after Stage 1
    import shutil

    from continuous.option_env import OptionEnv

    calls = []
    real = OptionEnv.step

    def spy(self, z, max_steps=None):
        out = real(self, z, max_steps)
        calls.append((self.K, out[4]["steps"]))
        return out

    base = tiny(env_kwargs="max_episode_steps=14", meta=replace(tiny().meta, K=4))
    both = replace(base, meta=replace(base.meta, K=3, stage1_K=4))
    monkeypatch.setattr(OptionEnv, "step", spy)
    assert train(both, tmp_path / "fresh").status == "done"
    monkeypatch.setattr(OptionEnv, "step", real)
    ks = [k for k, _ in calls]
    n1 = ks.index(3)
    assert set(ks[:n1]) == {4} and set(ks[n1:]) == {3}
    assert sum(n for _, n in calls[:n1]) == both.stage1_steps
    assert sum(n for _, n in calls[n1:]) == both.stage2_steps + both.stage3_steps
    assert all(n <= k for k, n in calls) and {4, 3} <= {n for _, n in calls}
    s1 = tmp_path / "s1"
    assert train(base, s1, stop_at=base.stage1_steps).status == "interrupted"
    shutil.copytree(s1, tmp_path / "alone")
    shutil.copytree(s1, tmp_path / "branch")
    assert train(both, tmp_path / "branch", resume=True).status == "done"
    _assert_same_state(tmp_path / "branch", tmp_path / "fresh")
    with pytest.raises(InputError, match=r"meta\.K"):
        Trainer(replace(base, meta=replace(base.meta, K=3)), tmp_path / "alone", resume=True)
    late = tmp_path / "late"
    train(base, late, stop_at=base.stage1_steps + 40)
    with pytest.raises(InputError, match=r"meta\.K"):
        Trainer(both, late, resume=True)


def test_resume_under_a_preset_keeps_the_runs_identity(tmp_path, capsys):
    # `train --resume --preset P`: the run continues under P (here: deciding every 3 steps
    # after a Stage 1 at smoke's K = 5), keeping its seed and α; a preset that differs
    # where the run may not change is refused in one line (it was once silently ignored)
    out = tmp_path / "r"
    small = ["--td3.learning_starts", "20", "--meta.learning_starts", "4",
             "--tensorboard", "false", "--no-progress", "--out", str(out)]
    assert main(["continuous", "train", "--preset", "smoke", "--stage1_steps", "60",
                 "--stage2_steps", "0", "--stage3_steps", "0", "--seed", "1",
                 "--alpha", "0.2", *small]) == 0
    assert main(["continuous", "train", "--resume", "--preset", "cpu", "--stage1_steps",
                 "60", *small]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "differs from the run being resumed" in err and "td3." in err
    assert main(["continuous", "train", "--resume", "--preset", "smoke", "--stage1_steps",
                 "60", "--stage2_steps", "20", "--stage3_steps", "20", "--meta.K", "3",
                 "--meta.stage1_K", "5", *small]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert (cfg["meta"]["K"], cfg["meta"]["stage1_K"], cfg["seed"], cfg["meta"]["alpha"]) \
        == (3, 5, 1, 0.2)
    assert read_csv(out / "progress.csv")[-1]["step"] == 100


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_checkpoints_and_resume_is_exact(tmp_path, sig):
    cfg = tiny(stage1_steps=100, stage2_steps=60, stage3_steps=140)
    a, b = tmp_path / "a", tmp_path / "b"
    train(cfg, a)

    def kill_at(trainer):
        if trainer.global_step >= 245 and trainer._stop_signal is None:
            os.kill(os.getpid(), sig)

    r = train(cfg, b, callback=kill_at)
    assert r.status == "interrupted" and signal.Signals(sig).name in r.message
    assert r.step >= 245 and r.step < cfg.total_steps
    assert read_csv(b / "progress.csv")[-1]["step"] <= r.step
    assert train(cfg, b, resume=True).status == "done"
    _assert_same_state(a, b)


def test_same_seed_identical_and_other_seed_differs(tmp_path):
    cfg = tiny(stage1_steps=120, stage2_steps=40, stage3_steps=40)
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        train(replace(cfg, seed=seed), tmp_path / name)
    _assert_same_state(tmp_path / "a", tmp_path / "b")
    ta, _, _ = _params(tmp_path / "a")
    tc, _, _ = _params(tmp_path / "c")
    w = "weights.0"
    assert not torch.equal(ta["td3"]["actor"][w], tc["td3"]["actor"][w])


def test_stages_lambda_and_pid_round_trip(tmp_path):
    # b = 0 and K_I = 0.5 with K_P = K_D = 0: after each Stage-3 episode with cost c,
    # λ ← max(0, λ + 0.5·c) (docs/math.md §7), so λ = 0.5·Σ costs of Stage-3 episodes
    cfg = tiny(stage1_steps=100, stage2_steps=100, stage3_steps=300)
    costs = []
    trainer = Trainer(cfg, tmp_path / "r")
    orig = trainer._end_episode

    def spy():
        if cfg.stage_of(trainer.global_step - 1) == 3:
            costs.append(-float(trainer.ep_ret[3]))
        orig()

    trainer._end_episode = spy
    assert trainer.run().status == "done"
    trainer.close()
    lam = trainer.pid.lam[0]
    assert len(costs) >= 5
    assert lam == pytest.approx(0.5 * sum(costs))
    # PID state round trip through the checkpoint
    _, _, meta = _params(tmp_path / "r")
    assert meta["pid"] == trainer.pid.state_dict()
    resumed = Trainer(replace(cfg, stage3_steps=400), tmp_path / "r", resume=True)
    assert resumed.pid.state_dict() == trainer.pid.state_dict()
    resumed.close()
    # the new budget is recorded in config.json, the replaced config in the history
    saved = json.loads((tmp_path / "r" / "config.json").read_text())
    hist = json.loads((tmp_path / "r" / "config_history.json").read_text())
    assert saved["stage3_steps"] == 400
    assert hist[-1]["config"]["stage3_steps"] == cfg.stage3_steps
    assert hist[-1]["until_step"] == trainer.global_step
    rows = read_csv(tmp_path / "r" / "progress.csv")
    for row in rows:  # λ = 0 before Stage 3
        if row["charts/stage"] < 3:
            assert row["lagrange/lambda"] == 0.0
    assert {row["charts/stage"] for row in rows} == {1.0, 2.0, 3.0}
    # Stage 3 freezes the low level: its parameters equal the stage-boundary checkpoint's
    assert max(r["step"] for r in rows if r["charts/stage"] == 3) == cfg.total_steps


def test_low_level_frozen_in_stage3(tmp_path):
    cfg = tiny(stage1_steps=100, stage2_steps=60, stage3_steps=100, checkpoint_every=10_000,
               keep_checkpoints=5)
    train(cfg, tmp_path / "r")
    ckpts = sorted((tmp_path / "r" / "checkpoints").glob("ckpt-*"))
    steps = [int(p.name.split("-")[1]) for p in ckpts]
    assert 160 <= steps[-2] < 165 and steps[-1] == 260  # stage 3 boundary, end
    t_boundary, _, _ = load_checkpoint(ckpts[-2])
    t_end, _, _ = load_checkpoint(ckpts[-1])
    for k, v in t_boundary["td3"]["actor"].items():
        assert torch.equal(v, t_end["td3"]["actor"][k])
    assert not torch.equal(t_boundary["meta"]["actor"]["weights.0"],
                           t_end["meta"]["actor"]["weights.0"])


def test_nan_guard_keeps_last_good_checkpoint(tmp_path):
    cfg = tiny(checkpoint_every=60)

    def poison(trainer):
        if trainer.global_step >= 130:
            with torch.no_grad():
                trainer.td3.critic._layers[0][0].fill_(float("nan"))

    r = train(cfg, tmp_path / "r", callback=poison)
    assert r.status == "nonfinite" and "non-finite" in r.message
    path = latest_checkpoint(tmp_path / "r")
    tensors, _, meta = load_checkpoint(path)
    assert meta["global_step"] < 135
    assert all(torch.isfinite(v).all() for v in tensors["td3"]["critic"].values())
    # a NaN from the env stops too, before any checkpoint exists
    r = train(replace(cfg, env_id=FULL_ID), tmp_path / "s",
              env_fn=lambda: __import__("gymnasium").make(FULL_ID, nan_at_step=5,
                                                          disable_env_checker=True))
    assert r.status == "nonfinite" and "env" in r.message and r.checkpoint is None


@pytest.mark.parametrize("updates, field", [
    ({"td3.gamma": "1.0"}, "td3.gamma"),
    ({"td3.batch_size": "0"}, "td3.batch_size"),
    ({"td3.batch_size": "2.5"}, "td3.batch_size"),
    ({"meta.alpha": "-1"}, "meta.alpha"),
    ({"meta.K": "0"}, "meta.K"),
    ({"meta.critic": "oracle"}, "meta.critic"),
    ({"pid.thresholds": "1,2"}, "pid.thresholds"),
    ({"pid.a_p": "1.0"}, "pid.a_p"),
    ({"stage1_steps": "-5"}, "stage1_steps"),
    ({"device": "tpu"}, "device"),
    ({"td3.z_sampling": "beta"}, "td3.z_sampling"),
    ({"meta.actor_avg": "-0.1"}, "meta.actor_avg"),
    ({"meta.actor_avg": "nan"}, "meta.actor_avg"),
    ({"td3.bogus": "1"}, "td3.bogus"),
])
def test_bad_config_rejected(updates, field):
    with pytest.raises(InputError) as exc:
        validate(override(tiny(), updates))
    assert exc.value.field == field


def test_bad_config_needs_env_and_cli_exit_2(tmp_path, capsys):
    with pytest.raises(InputError, match="w_task"):
        Trainer(tiny(meta=replace(tiny().meta, w_task=(1.0, 0.0))), tmp_path / "x")
    code = main(["continuous", "train", "--preset", "smoke", "--meta.alpha", "0",
                 "--out", str(tmp_path / "y")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1] == "smorl: error: config: meta.alpha: must be > 0, got 0.0"
    assert not (tmp_path / "y").exists()


def test_smoke_cli_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["continuous", "train", "--preset", "smoke", "--env_id", FULL_ID, "--out", str(out),
            "--stage1_steps", "150", "--stage2_steps", "100", "--stage3_steps", "100",
            "--td3.learning_starts", "50", "--meta.learning_starts", "5", "--td3.hidden", "16,16",
            "--meta.hidden", "16,16", "--td3.batch_size", "8", "--meta.batch_size", "8",
            "--log_every", "50", "--torch_threads", "1", "--no-progress", "--seed", "3",
            "--alpha", "0.2"]
    assert main(args) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["meta"]["alpha"] == 0.2 and cfg["seed"] == 3 and cfg["td3"]["hidden"] == [16, 16]
    rows = read_csv(out / "progress.csv")
    assert [r["step"] for r in rows][-1] == 350
    assert all(r["charts/steps_per_s"] > 0 for r in rows)
    assert any(r["losses/ll_critic"] is not None for r in rows)
    assert any(r["losses/meta_actor"] is not None for r in rows)
    assert list(out.glob("tb/events.*"))
    # resuming a finished run with a longer Stage 3 continues it
    assert main(["continuous", "train", "--resume", "--out", str(out), "--stage3_steps", "150",
                 "--no-progress"]) == 0
    assert read_csv(out / "progress.csv")[-1]["step"] == 400
    # changing a learning setting on resume is refused
    assert main(["continuous", "train", "--resume", "--out", str(out), "--td3.tau", "0.1"]) == 2
    js = tmp_path / "eval.json"
    assert main(["continuous", "eval", str(out), "--episodes", "2", "--json", str(js)]) == 0
    res = json.loads(js.read_text())
    assert len(res["per_episode"]["task_return"]) == 2
    assert res["task_return"] == pytest.approx(np.mean(res["per_episode"]["task_return"]))
    assert res["cost"] == pytest.approx(np.mean(res["per_episode"]["cost"]))
    z = np.load(tmp_path / "eval_z.npz")
    # a decision every K = 5 steps of each (≤ 50-step) episode
    n = len(z["z"])
    assert z["z"].shape == (n, 4) and z["obs"].shape == (n, 8) and 2 <= n <= 20
    assert set(z["episode"]) == {0, 1} and np.all(z["t"] % 5 == 0)
    assert np.all((z["z"] >= 0) & (z["z"] <= 1))
    assert res["entropy"] == pytest.approx(np.mean(
        [-z["log_prob"][z["episode"] == e].mean() for e in range(2)]), rel=1e-5)


def test_smoke_preset_is_within_budget():
    s = PRESETS["smoke"]
    assert s.total_steps <= 10_000 and validate(s) is s
    assert PRESETS["paper"].meta.alpha == 2.0 and PRESETS["paper"].pid.thresholds == (2.0,)


def test_three_presets_and_config_files_reproduce_the_earlier_presets():
    # the presets are smoke, cpu and paper; cpu is the earlier cpu-margin, and every earlier
    # preset is a file under experiments/configs/ that loads to exactly what it was (the
    # frozen records in tests/data/legacy_presets/), so documented runs stay reproducible
    from continuous.config import load_config_file, strip_retired
    from continuous.resume import config_record

    assert sorted(PRESETS) == ["cpu", "paper", "smoke"]
    legacy = Path(__file__).parents[1] / "data" / "legacy_presets"
    configs = Path(__file__).parents[2] / "experiments" / "configs"

    def record(name):
        # the frozen records hold the fields retired since at their old defaults
        path = legacy / f"{name}.json"
        return strip_retired(json.loads(path.read_text()), str(path))

    # fields added after the records were frozen that no training number reads (the
    # policy selection after Stage 3): not part of what must reproduce
    later = ("select_episodes", "select_last")

    def config_record_(cfg):
        return {k: v for k, v in config_record(cfg).items() if k not in later}

    for name in ("smoke", "paper"):
        assert config_record_(PRESETS[name]) == record(name)
    assert config_record_(PRESETS["cpu"]) == record("cpu-margin")
    files = {"cpu-short": "cpu", "cpu-zhead": "cpu-zhead", "cpu-long": "cpu-long",
             "cpu-margin-900k": "cpu-margin-900k", "cpu-margin-k5": "cpu-margin-k5"}
    for file, name in files.items():
        cfg = load_config_file(configs / f"{file}.toml")
        assert config_record_(cfg) == record(name), file
    # every file under experiments/configs/ is a valid config
    for path in sorted(configs.glob("*.toml")):
        assert validate(load_config_file(path)) is not None, path.name


def test_earlier_presets_differ_from_their_parent_only_where_a_run_may_branch():
    # each configuration of the chain that led to the cpu preset differs from the one it
    # was built on only in fields that the earlier stages never read (or that a resume may
    # change), so a run of the parent branches or extends into it
    from continuous.config import load_config_file
    from continuous.resume import (
        PRE_STAGE3_INVARIANT,
        RESUMABLE_CHANGES,
        config_record,
        diff_fields,
        resumable_changes,
    )

    configs = Path(__file__).parents[2] / "experiments" / "configs"

    def load(name):
        return PRESETS["cpu"] if name == "cpu" else load_config_file(configs / f"{name}.toml")

    cpu, zh = load("cpu-short"), load("cpu-zhead")
    changed = set(diff_fields(config_record(cpu), config_record(zh)))
    assert changed == {"stage3_steps", "meta.z_head", "meta.actor_avg", "pid.k_i"}
    assert changed <= PRE_STAGE3_INVARIANT | RESUMABLE_CHANGES
    assert zh.stage3_steps == 6 * cpu.stage3_steps
    long = load("cpu-long")
    assert set(diff_fields(config_record(zh), config_record(long))) == {"stage1_steps"}
    assert "stage1_steps" in RESUMABLE_CHANGES
    assert long.stage1_steps == 3 * cpu.stage1_steps
    # the cpu preset: cpu-long with three PID fields that only Stage 3 reads, so a
    # cpu-long Stage-2 checkpoint branches into it
    margin = load("cpu")
    changed = set(diff_fields(config_record(long), config_record(margin)))
    assert changed == {"pid.target_margin", "pid.integral_cap", "pid.lambda_max"}
    assert changed <= PRE_STAGE3_INVARIANT
    assert margin.pid.target_margin < margin.pid.thresholds[0]
    m900 = load("cpu-margin-900k")
    assert set(diff_fields(config_record(margin), config_record(m900))) == {"stage1_steps"}
    assert m900.stage1_steps == 2 * long.stage1_steps
    # cpu-margin-k5: the meta-policy decides every 5 steps, Stage 1 still every 25, so a
    # finished cpu-margin-900k Stage 1 branches into it (and not into K = 5 alone)
    k5 = load("cpu-margin-k5")
    assert set(diff_fields(config_record(m900), config_record(k5))) == {"meta.K", "meta.stage1_K"}
    assert k5.decision_interval(1) == m900.decision_interval(1) == 25
    assert k5.decision_interval(2) == k5.decision_interval(3) == 5
    assert {"meta.K", "meta.stage1_K"} <= resumable_changes(m900, m900.stage1_steps, k5)
    only_k = replace(m900, meta=replace(m900.meta, K=5))
    assert "meta.K" not in resumable_changes(m900, m900.stage1_steps, only_k)
    assert "meta.K" not in resumable_changes(m900, m900.stage1_steps + 1, k5)


def test_frozen_low_level_and_discounted_pid_measure(tmp_path):
    # a CMDP whose cost is 1 on every step: the discounted episodic cost of an episode of H
    # steps from the start is exactly (1 − γ^H)/(1 − γ); with K_I = 1, K_P = 0 the first PID
    # update gives λ = max(0, J − b)
    from tabular.gym_env import TabularCMDPEnv
    from tabular.model import TabularCMDP

    S, A, gamma, H = 2, 2, 0.9, 12
    P = np.full((S, A, S), 0.5)
    R = np.zeros((S, A, 2))
    R[..., 0] = 1.0
    R[..., 1] = -1.0
    cmdp = TabularCMDP.from_arrays(P, R, np.array([1.0, 0.0]), gamma, [1], [0.5])
    calls = []

    def low_level(obs, z):
        calls.append(np.asarray(z).copy())
        return np.array([0.5, 0.5])

    cfg = replace(tiny(), env_id="tabular", stage1_steps=0, stage2_steps=0, stage3_steps=3 * H,
                  log_every=H, td3=replace(tiny().td3, gamma=gamma),
                  meta=replace(tiny().meta, w_task=(1.0, 0.0), K=3),
                  pid=corridor_pid(cost_dims=(1,), thresholds=(0.5,), k_p=0.0, k_i=1.0,
                                  measure="discounted"))
    tr = Trainer(cfg, tmp_path / "r", env_fn=lambda: TabularCMDPEnv(cmdp, H, "distribution"),
                 low_level=low_level)
    lams = []
    tr.run(callback=lambda t: lams.append(float(t.pid.lam[0])))
    tr.close()
    J = (1 - gamma**H) / (1 - gamma)
    assert len(calls) == 3 * H  # the given low level acted on every step
    assert tr.ll_buf.size == 0  # and nothing was stored for TD3
    rows = read_csv(tmp_path / "r" / "progress.csv")
    measured = [r["lagrange/measured_cost"] for r in rows
                if np.isfinite(r["lagrange/measured_cost"])]
    np.testing.assert_allclose(measured, J, rtol=1e-6)
    assert lams[-1] == pytest.approx(3 * (J - 0.5), rel=1e-6)  # three updates of K_I·(J − b)


def test_meta_policy_on_the_low_level_critic(tmp_path):
    """``meta.critic = low_level``: the actor climbs the low level's twin critics at its
    own action, in raw units (divided by the low level's reward scale); the meta critics
    are never trained."""
    from continuous.config import validate
    from continuous.td3 import critic_values, policy
    from continuous.trainer import Trainer

    base = tiny()
    cfg = validate(replace(base, td3=replace(base.td3, reward_norm="std",
                                             reward_scale=(1.0, 1.0, 1.0, 2.0)),
                           meta=replace(base.meta, critic="low_level")))
    tr = Trainer(cfg, tmp_path / "run")
    try:
        init = [p.detach().clone() for p in tr.meta.critic.parameters()]
        actor0 = [p.detach().clone() for p in tr.meta.actor.parameters()]
        assert tr.run().status == "done"
        assert all(torch.equal(a, b) for a, b in zip(init, tr.meta.critic.parameters()))
        assert not all(torch.equal(a, b) for a, b in zip(actor0, tr.meta.actor.parameters()))
        obs, z = torch.randn(5, tr.obs_dim), torch.rand(5, tr.d)
        with torch.no_grad():
            expect = critic_values(tr.td3.critic, obs, z, policy(tr.td3.actor, obs, z))
        got = tr.low_level_values(obs, z)
        scale = torch.as_tensor(tr.reward_scale(), dtype=torch.float32)
        torch.testing.assert_close(got * scale, expect)
        assert scale[3] != 1.0  # the raw-unit conversion is really exercised
    finally:
        tr.close()


def test_checkpoints_from_before_a_new_config_field_still_resume():
    """A checkpoint records its config; a field added to smorl since (absent from the
    record) is no difference when the run holds its default, and is one otherwise."""
    from continuous.resume import check_config_record, config_record
    from smorl.errors import InputError

    cfg = tiny()
    old = config_record(cfg)
    del old["meta"]["critic"], old["td3"]["z_sampling"]
    check_config_record(cfg, old, 350, "config.json")  # defaults: accepted (Stage 3)
    changed = replace(cfg, meta=replace(cfg.meta, critic="low_level"))
    with pytest.raises(InputError, match=r"meta\.critic"):
        check_config_record(changed, old, 350, "config.json")
    edited = config_record(cfg)
    edited["meta"]["alpha"] = 0.123  # a recorded field that differs is still refused
    with pytest.raises(InputError, match=r"meta\.alpha"):
        check_config_record(cfg, edited, 350, "config.json")


def test_run_records_with_retired_fields_load_at_their_old_default_only(tmp_path, capsys):
    """A ``config.json`` written before fields were retired (:data:`RETIRED_FIELDS`) loads
    when it holds each at its old default, and is the current config; a retired field at
    another value is one ``InputError`` naming it, exit 2 with one line from the CLI."""
    from continuous.config import RETIRED_FIELDS, load_run_config, to_dict

    assert RETIRED_FIELDS
    cfg = tiny(meta=replace(tiny().meta, z_head=True, actor_avg=0.01))

    def write(run, changes=None):
        record = json.loads(json.dumps(to_dict(cfg)))
        for dotted, (default, _) in RETIRED_FIELDS.items():
            *path, name = dotted.split(".")
            node = record
            for part in path:
                node = node[part]
            assert name not in node, dotted  # retired: the current record lacks it
            node[name] = list(default) if isinstance(default, tuple) else default
        for dotted, value in (changes or {}).items():
            section, name = dotted.split(".")
            record[section][name] = value
        run.mkdir()
        (run / "config.json").write_text(json.dumps(record))
        return run

    assert load_run_config(write(tmp_path / "old")) == cfg
    for dotted, value in (("td3.lr_decay", 0.5), ("meta.n_critics", 10),
                          ("meta.log_std_min", -4.0), ("meta.z_head_window", 50)):
        run = write(tmp_path / dotted, {dotted: value})
        with pytest.raises(InputError) as exc:
            load_run_config(run)
        assert exc.value.field == dotted and "removed" in exc.value.problem
        capsys.readouterr()
        code = main(["continuous", "eval", str(run), "--json", str(tmp_path / "x.json")])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and dotted in err[0], err
        assert not (tmp_path / "x.json").exists()


def test_meta_value_clip_keeps_low_level_values_in_their_possible_range(tmp_path):
    """``meta.value_clip``: every channel of ψ_lo lies in ``reward_space``-bounds/(1 − γ),
    values already inside are untouched, and the option needs ``meta.critic low_level``."""
    cfg = tiny(stage1_steps=100, stage2_steps=0, stage3_steps=0,
               meta=replace(tiny().meta, critic="low_level", value_clip=True))
    train(cfg, tmp_path / "r")
    tr = Trainer(cfg, tmp_path / "r", resume=True)
    try:
        import gymnasium as gym

        # the test env's rewards are unbounded: give two channels finite bounds
        tr.env.unwrapped.reward_space = gym.spaces.Box(
            np.array([0.0, -np.inf, -0.01, -np.inf]), np.array([0.01, np.inf, 0.0, np.inf]),
            dtype=np.float64)
        g = torch.Generator().manual_seed(0)
        obs = torch.randn(64, tr.obs_dim, generator=g) * 3.0
        z = torch.rand(64, tr.d, generator=g)
        clipped = tr.low_level_values(obs, z)
        lo, hi = tr._value_bounds(clipped)
        assert torch.all(clipped >= lo) and torch.all(clipped <= hi)
        raw = replace(cfg, meta=replace(cfg.meta, value_clip=False))
        tr.cfg = raw
        free = tr.low_level_values(obs, z)
        inside = (free >= lo) & (free <= hi)
        assert torch.equal(clipped[inside], free[inside])
        assert not torch.all(inside)  # an untrained critic leaves the range somewhere
    finally:
        tr.close()
    with pytest.raises(InputError, match="value_clip"):
        validate(replace(cfg, meta=replace(cfg.meta, critic="learned")))


def test_probes_add_counterfactual_decisions_and_resume_exactly(tmp_path):
    """meta.probes: every Stage-3 decision also stores ``probes`` counterfactual options
    (z ~ U) from the same state; the real episode is the one it would be with the same
    z choices, and stop + resume equals a straight run."""
    cfg = tiny(meta=replace(tiny().meta, probes=2))
    a, b = tmp_path / "a", tmp_path / "b"
    assert train(cfg, a).status == "done"
    _, arrays, _ = _params(a)
    K = cfg.meta.K
    n3 = cfg.stage3_steps // K  # Stage-3 decisions (no episode ends mid-option here)
    n2 = int(arrays["hl/_size"]) - 3 * n3
    assert n2 > 0
    obs = arrays["hl/obs"][n2:int(arrays["hl/_size"])]
    # each real decision is preceded by its probes, all from one state
    for i in range(0, 3 * n3, 3):
        np.testing.assert_array_equal(obs[i], obs[i + 1])
        np.testing.assert_array_equal(obs[i], obs[i + 2])
    r = train(cfg, b, stop_at=cfg.stage1_steps + cfg.stage2_steps + 3 * K + 2)
    assert r.status == "interrupted"
    assert train(cfg, b, resume=True).status == "done"
    _assert_same_state(a, b)


def test_probes_need_an_env_that_can_snapshot(tmp_path):
    from continuous import LQR_ENV_ID

    cfg = tiny(env_id=LQR_ENV_ID, meta=replace(tiny().meta, probes=1, w_task=(1.0, 0.0, 0.0)),
               pid=corridor_pid(cost_dims=(), thresholds=()))
    with pytest.raises(InputError, match="cannot snapshot"):
        Trainer(cfg, tmp_path / "r")


def test_z_head_starts_at_stage3_and_resumes_exactly(tmp_path):
    """meta.z_head: nothing changes before Stage 3 (same weights, same random streams as
    without it), the heads train in Stage 3, and stop + resume equals a straight run."""
    plain, with_head = tiny(), tiny(meta=replace(tiny().meta, z_head=True))
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    boundary = plain.stage1_steps + plain.stage2_steps
    assert train(plain, a, stop_at=boundary).status == "interrupted"
    assert train(with_head, b, stop_at=boundary).status == "interrupted"
    ta, aa, ma = _params(a)
    tb, ab, mb = _params(b)
    for k, v in ta["meta"]["critic"].items():
        assert torch.equal(v, tb["meta"]["critic"][k]), k
    assert torch.equal(ta["torch_rng"], tb["torch_rng"]) and ma["np_rng"] == mb["np_rng"]
    for k in aa:
        np.testing.assert_array_equal(aa[k], ab[k], err_msg=k)
    assert all(not v.any() for v in tb["meta"]["z_head"].values())
    assert train(with_head, b, resume=True).status == "done"
    tb, _, _ = _params(b)
    assert any(v.abs().sum() > 0 for v in tb["meta"]["z_head"].values())
    assert train(with_head, c, stop_at=boundary + 2 * with_head.meta.K + 1).status \
        == "interrupted"
    assert train(with_head, c, resume=True).status == "done"
    _assert_same_state(b, c)
    tc, _, _ = _params(c)
    for part in ("z_head", "z_head_target"):
        for k, v in tb["meta"][part].items():
            assert torch.equal(v, tc["meta"][part][k]), (part, k)


def test_least_squares_z_head_refits_in_stage3_and_resumes_exactly(tmp_path, monkeypatch):
    """meta.z_head_fit = lstsq: the heads are set by least squares from Stage 3 on (zero
    before, nonzero after), and stop + resume equals a straight run."""
    import continuous.meta_policy

    monkeypatch.setattr(continuous.meta_policy, "Z_HEAD_WINDOW", 50)  # shorter than the run
    cfg = tiny(meta=replace(tiny().meta, z_head=True, z_head_fit="lstsq"))
    a, b = tmp_path / "a", tmp_path / "b"
    boundary = cfg.stage1_steps + cfg.stage2_steps
    assert train(cfg, a, stop_at=boundary).status == "interrupted"
    assert all(not v.any() for v in _params(a)[0]["meta"]["z_head"].values())
    assert train(cfg, a, resume=True).status == "done"
    assert any(v.abs().sum() > 0 for v in _params(a)[0]["meta"]["z_head"].values())
    assert train(cfg, b, stop_at=boundary + 3 * cfg.meta.K + 1).status == "interrupted"
    assert train(cfg, b, resume=True).status == "done"
    _assert_same_state(a, b)
    for part in ("z_head", "z_head_target"):
        for k, v in _params(a)[0]["meta"][part].items():
            assert torch.equal(v, _params(b)[0]["meta"][part][k]), (part, k)
    with pytest.raises(InputError, match=r"meta\.z_head_fit"):
        validate(replace(cfg, meta=replace(cfg.meta, z_head=False)))
    with pytest.raises(InputError, match=r"meta\.z_head_fit"):
        validate(replace(cfg, meta=replace(cfg.meta, z_head_fit="ols")))


def test_actor_avg_reports_the_stage3_average_and_leaves_training_unchanged(tmp_path):
    """meta.actor_avg: training is bit-identical to a run without it (ω̄ is never read
    while training), ω̄ averages exactly the Stage-3 actor updates and is what evaluation
    reads, and stop + resume in Stage 3 equals a straight run."""
    from continuous.meta_policy import gaussian_params, make_meta

    plain = tiny()
    avg = tiny(meta=replace(plain.meta, actor_avg=0.05))
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert train(plain, a).status == "done" and train(avg, b).status == "done"
    _assert_same_state(a, b)
    tb, _, _ = _params(b)
    boundary = avg.stage1_steps + avg.stage2_steps
    assert train(avg, c, stop_at=boundary).status == "interrupted"
    tc, _, _ = _params(c)
    assert "actor_avg" not in tc["meta"] or int(tc["meta"]["n_avg"]) == 0  # Stage 3 only
    n_avg = int(tb["meta"]["n_avg"])  # = the meta updates of Stage 3
    assert n_avg == int(tb["meta"]["n_updates"]) - int(tc["meta"]["n_updates"]) > 0
    assert any(not torch.equal(v, tb["meta"]["actor"][k])
               for k, v in tb["meta"]["actor_avg"].items())
    w0 = tb["meta"]["actor"]["weights.0"]
    obs_dim, d = w0.shape[1], tb["meta"]["critic"]["weights.0"].shape[1] - w0.shape[1]
    state = make_meta(obs_dim, d, avg.meta, torch.Generator().manual_seed(0))
    state.load_state_dict(tb["meta"])
    obs = torch.randn(5, obs_dim)
    with torch.no_grad():
        m_avg, _ = gaussian_params(state, obs, avg.meta, averaged=True)
        m_on, _ = gaussian_params(state, obs, avg.meta)
        want = state.actor_avg(obs)[0][:, :d]
    assert torch.equal(m_avg, want) and not torch.equal(m_avg, m_on)
    # eval --actor: the same episode and noise stream with ω̄ or the last iterate ω; a run
    # without ω̄ reads ω either way
    (s_avg, z_avg), (s_on, z_on) = (evaluate(b, episodes=1, actor=x) for x in ACTORS)
    assert (s_avg["actor"], s_on["actor"]) == ACTORS
    o0 = torch.as_tensor(z_on["obs"][:1])
    assert np.array_equal(z_avg["obs"][0], z_on["obs"][0])
    with torch.no_grad():
        for arr, averaged in ((z_avg, True), (z_on, False)):
            mu0 = gaussian_params(state, o0, avg.meta, averaged=averaged)[0][0].numpy()
            np.testing.assert_allclose(arr["mu"][0], mu0, rtol=1e-6)
    assert not np.allclose(z_avg["mu"][0], z_on["mu"][0])
    (p_avg, zp_avg), (p_on, zp_on) = (evaluate(a, episodes=1, actor=x) for x in ACTORS)
    assert p_avg["actor"] == p_on["actor"] == "online"
    assert np.array_equal(zp_avg["z"], zp_on["z"]) and p_avg["cost"] == p_on["cost"]
    with pytest.raises(InputError, match="--actor"):
        evaluate(b, episodes=1, actor="last")
    assert train(avg, c, resume=True, stop_at=boundary + 3 * avg.meta.K + 1).status \
        == "interrupted"
    assert train(avg, c, resume=True).status == "done"
    tc, _, _ = _params(c)
    assert int(tc["meta"]["n_avg"]) == n_avg
    for k, v in tb["meta"]["actor_avg"].items():
        assert torch.equal(v, tc["meta"]["actor_avg"][k]), k


def test_arcsine_z_sampling_draws_stage1_z_from_beta_half(tmp_path):
    """td3.z_sampling = arcsine: Stage 1's z (and so the relabelled z) follow Beta(½, ½)
    per weight — more mass near the cube's faces — and the uniform default stays U[0,1]."""
    from scipy import stats

    zs = {}
    for mode in ("uniform", "arcsine"):
        cfg = tiny(stage1_steps=2_000, stage2_steps=0, stage3_steps=0, checkpoint_every=2_000,
                   td3=replace(tiny().td3, z_sampling=mode, learning_starts=10_000,
                               buffer_size=2_000))
        assert train(cfg, tmp_path / mode).status == "done"
        _, arrays, _ = _params(tmp_path / mode)
        z = arrays["ll/z"][:int(arrays["ll/_size"])]
        zs[mode] = np.unique(z, axis=0).ravel()  # one row per decision
        assert len(zs[mode]) >= 1_000
    assert stats.kstest(zs["uniform"], "uniform").pvalue > 1e-3
    assert stats.kstest(zs["arcsine"], "beta", args=(0.5, 0.5)).pvalue > 1e-3
    assert stats.kstest(zs["arcsine"], "uniform").pvalue < 1e-6
    edge = {m: float(np.mean(np.minimum(v, 1 - v) < 0.05)) for m, v in zs.items()}
    assert edge["arcsine"] > 2 * edge["uniform"]  # 0.29 vs 0.10 in expectation


def test_stage3_alpha_changes_only_stage3_and_branches_at_its_boundary(tmp_path):
    """meta.stage3_alpha: Stages 1–2 are bit-identical to the run without it, Stage 3
    trains with the new α (its ω differs from α's; equal to α gives α's run bit for bit),
    a Stage-2 checkpoint resumed with it equals the straight run, meta.alpha may not change
    there, and eval reports the Stage-3 α."""
    from continuous.rundata import group_label

    plain = tiny()
    narrow = tiny(meta=replace(plain.meta, stage3_alpha=0.05))
    same = tiny(meta=replace(plain.meta, stage3_alpha=plain.meta.alpha))
    boundary = plain.stage1_steps + plain.stage2_steps
    a, b, c, e = (tmp_path / n for n in "abce")
    assert train(plain, a, stop_at=boundary).status == "interrupted"
    assert train(narrow, b, stop_at=boundary).status == "interrupted"
    _assert_same_state(a, b)
    assert train(plain, c, stop_at=boundary).status == "interrupted"
    with pytest.raises(InputError, match=r"meta\.alpha"):  # Stage 2 read α
        train(replace(plain, meta=replace(plain.meta, alpha=0.05)), c, resume=True)
    assert train(narrow, c, resume=True).status == "done"  # the branch into a Stage-3 α
    assert train(narrow, b, resume=True).status == "done"
    _assert_same_state(b, c)
    assert train(plain, a, resume=True).status == "done"
    assert train(same, e).status == "done"
    _assert_same_state(a, e)
    ta, tb = _params(a)[0]["meta"]["actor"], _params(b)[0]["meta"]["actor"]
    assert any(not torch.equal(v, tb[k]) for k, v in ta.items())
    with pytest.raises(InputError, match=r"meta\.stage3_alpha"):  # Stage 3 has read it
        train(replace(narrow, stage3_steps=narrow.stage3_steps + 40,
                      meta=replace(narrow.meta, stage3_alpha=0.5)), b, resume=True)
    assert evaluate(b, episodes=1)[0]["alpha"] == 0.05
    assert evaluate(a, episodes=1)[0]["alpha"] == plain.meta.alpha
    cfg_b = json.loads((b / "config.json").read_text())
    assert group_label(cfg_b, ["meta.stage3_alpha"]) == "Stage-3 α = 0.05"
    assert group_label(json.loads((a / "config.json").read_text()),
                       ["meta.alpha", "meta.stage3_alpha"]) == "α = 2, Stage-3 α = 2"
    with pytest.raises(InputError, match=r"meta\.stage3_alpha"):
        validate(replace(plain, meta=replace(plain.meta, stage3_alpha=-1.0)))


def test_act_avg_acts_with_the_averaged_actor_in_stage3_only(tmp_path):
    """meta.act_avg: Stages 1–2 are bit-identical to the run without it; with ω̄ equal to
    the last iterate (τ̄ = 1) the whole run is too, so acting reads ω̄ and nothing else
    changes; with a slower average Stage 3's decisions differ; a Stage-2 checkpoint
    resumed with it equals the straight run; it needs meta.actor_avg > 0."""
    base = tiny(meta=replace(tiny().meta, actor_avg=0.05))
    acting = replace(base, meta=replace(base.meta, act_avg=True))
    boundary = base.stage1_steps + base.stage2_steps
    a, b, c, e, f = (tmp_path / n for n in "abcef")
    assert train(base, a).status == "done" and train(acting, b).status == "done"
    rows_a, rows_b = _log_rows(a), _log_rows(b)
    assert all(rows_a[k] == rows_b[k] for k in rows_a if int(k) <= boundary)
    assert any(rows_a[k] != rows_b[k] for k in rows_a if int(k) > boundary)
    one = replace(base, meta=replace(base.meta, actor_avg=1.0))
    assert train(one, e).status == "done"
    assert train(replace(one, meta=replace(one.meta, act_avg=True)), f).status == "done"
    _assert_same_state(e, f)
    assert train(base, c, stop_at=boundary).status == "interrupted"
    assert train(acting, c, resume=True).status == "done"  # the branch into act_avg
    _assert_same_state(b, c)
    with pytest.raises(InputError, match=r"meta\.act_avg"):
        validate(replace(acting, meta=replace(acting.meta, actor_avg=0.0)))
    from continuous.rundata import group_label

    assert [group_label(json.loads((d / "config.json").read_text()), ["meta.act_avg"])
            for d in (a, b)] == ["Stage 3 acts with ω", "Stage 3 acts with ω̄"]
