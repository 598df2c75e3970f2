"""A z-space that can express safety: env options, the low level's reward scales, and the
z-response measurement."""

from __future__ import annotations

import json
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch

import continuous  # noqa: F401  (registers the corridor)
from continuous.config import TD3Config, override, parse_env_kwargs, validate
from continuous.logger import read_csv
from continuous.lowlevel import REWARD_STD_FLOOR
from continuous.runtime import make_env
from continuous.trainer import Trainer, train
from continuous.zresponse import axis_sweeps, summarise
from smorl.cli import main
from smorl.errors import InputError
from tests.continuous.test_trainer import _assert_same_state, tiny

CORRIDOR = "smorl/PointObstacleCorridor-v0"


# ---------------------------------------------------------------- env kwargs


def test_env_kwargs_parse_and_reach_the_env():
    assert parse_env_kwargs("") == {}
    assert parse_env_kwargs("collision_mode='per_step', clearance=0.5") == {
        "collision_mode": "per_step", "clearance": 0.5}
    assert parse_env_kwargs("collision_mode=per_step") == {"collision_mode": "per_step"}
    env = make_env(CORRIDOR, "clearance=0.5,n_obstacles=3")
    assert env.unwrapped.n_obstacles == 3 and env.unwrapped.reward_space.shape == (5,)


@pytest.mark.parametrize("text, problem", [
    ("clearance", "expected key=value"),
    ("1x=2", "expected key=value"),
    ("a=1,a=2", "given twice"),
    ("a=(1", "not a literal"),
])
def test_env_kwargs_malformed(text, problem):
    with pytest.raises(InputError, match=problem) as exc:
        validate(override(tiny(), {"env_kwargs": text}))
    assert exc.value.field == "env_kwargs"


def test_env_kwargs_rejected_by_the_env_is_exit_2(tmp_path, capsys):
    code = main(["continuous", "train", "--preset", "smoke", "--env_kwargs", "clearance=-1",
                 "--out", str(tmp_path / "r"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "env_kwargs" in err[-1] and "clearance" in err[-1]
    code = main(["continuous", "train", "--preset", "smoke", "--env_kwargs", "bogus=1",
                 "--out", str(tmp_path / "s"), "--no-progress"])
    assert code == 2 and "bogus" in capsys.readouterr().err


# ---------------------------------------------------------------- clearance channel


def _rollout(env, actions, seed):
    env.reset(seed=seed, options={"start_end": 0, "start_xy": (-3.4, 0.0)})
    out = []
    for a in actions:
        _, r, *_, info = env.step(a)
        out.append((np.asarray(r, dtype=float), info))
    return out


def test_clearance_channel_values_and_paper_channels_unchanged():
    rng = np.random.default_rng(0)
    actions = np.clip(rng.normal([0.6, 0.0], 0.5, (300, 2)), -1, 1).astype(np.float32)
    paper = gym.make(CORRIDOR, disable_env_checker=True).unwrapped
    clear = gym.make(CORRIDOR, clearance=0.5, disable_env_checker=True).unwrapped
    a, b = _rollout(paper, actions, 3), _rollout(clear, actions, 3)
    assert clear.reward_names[-1] == "clearance" and len(b[0][0]) == 5
    seen_contact = seen_near = seen_far = False
    for (ra, _), (rb, info) in zip(a, b):
        np.testing.assert_array_equal(ra, rb[:4])  # the paper's channels are untouched
        c = rb[4]
        assert -1.0 <= c <= 0.0 and np.float32(info["clearance"]) == np.float32(c)
        if info["in_contact"]:
            assert c == pytest.approx(-1.0, abs=0.02)
            seen_contact = True
        elif c < 0:
            seen_near = True
        else:
            seen_far = True
    assert seen_near and seen_far, "the rollout must pass near obstacles and away from them"
    assert seen_contact or seen_near


def test_clearance_gap_matches_geometry():
    env = gym.make(CORRIDOR, clearance=0.5, obstacle_step_std=0.0,
                   disable_env_checker=True).unwrapped
    env.reset(seed=0)
    env.set_obstacles(np.tile([[0.0, 0.0]], (env.n_obstacles, 1)))
    reach = env._agent_radius + env.obstacle_radius
    for gap, want in ((0.0, -1.0), (0.25, -0.5), (0.5, 0.0), (0.8, 0.0)):
        assert env._clearance_reward(reach + gap, 0.0) == pytest.approx(want)


# ---------------------------------------------------------------- reward scales


def _capture_batches(trainer, monkeypatch):
    import continuous.lowlevel as tr

    seen = []
    real = tr.td3_update

    def spy(state, batch, extra, cfg, gen):
        seen.append(batch.rew.clone())
        return real(state, batch, extra, cfg, gen)

    monkeypatch.setattr(tr, "td3_update", spy)
    return seen


def test_reward_norm_std_is_the_buffers_std_and_scales_batches_only(tmp_path, monkeypatch):
    cfg = tiny(stage2_steps=0, stage3_steps=0,
               td3=replace(tiny().td3, reward_norm="std", reward_scale=(1.0, 2.0, 1.0, 3.0)))
    t = Trainer(cfg, tmp_path / "r")
    seen = _capture_batches(t, monkeypatch)
    t.run()
    rew = t.ll_buf.data["rew"][: t.ll_buf.size].astype(np.float64)
    std = rew.std(0, ddof=1)
    np.testing.assert_allclose(t.rew_mean, rew.mean(0), rtol=1e-6, atol=1e-9)
    want = np.array([1.0, 2.0, 1.0, 3.0]) / np.maximum(std, REWARD_STD_FLOOR)
    np.testing.assert_allclose(t.reward_scale(), want, rtol=1e-6)
    # the last update (after the last transition was counted) saw buffer rows times the
    # final scale; the buffer itself stays raw
    last = seen[-1].numpy().astype(np.float64) / t.reward_scale()
    dist = np.abs(last[:, None, :] - rew[None]).max(-1).min(1)
    assert len(last) == cfg.td3.batch_size and dist.max() < 1e-5
    assert not np.allclose(seen[-1].numpy(), last)
    t.close()


def test_reward_norm_changes_learning_and_resumes_exactly(tmp_path):
    cfg = tiny(td3=replace(tiny().td3, reward_norm="std"))
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert train(cfg, a).status == "done"
    assert train(cfg, b, stop_at=130).status == "interrupted"
    assert train(cfg, b, resume=True).status == "done"
    _assert_same_state(a, b)
    train(tiny(), c)  # raw rewards: a different run
    from continuous.checkpoint import latest_checkpoint, load_checkpoint

    ta = load_checkpoint(latest_checkpoint(a))[0]["td3"]["critic"]
    tc = load_checkpoint(latest_checkpoint(c))[0]["td3"]["critic"]
    assert any(not np.array_equal(ta[k].numpy(), tc[k].numpy()) for k in ta)


@pytest.mark.parametrize("updates, field", [
    ({"td3.reward_norm": "minmax"}, "td3.reward_norm"),
    ({"td3.reward_scale": "1,-1,1,1"}, "td3.reward_scale"),
])
def test_reward_scale_bad_values(updates, field):
    with pytest.raises(InputError) as exc:
        validate(override(tiny(), updates))
    assert exc.value.field == field


def test_reward_scale_length_checked_against_env(tmp_path):
    with pytest.raises(InputError, match="reward_scale"):
        Trainer(tiny(td3=replace(TD3Config(), reward_scale=(1.0, 2.0))), tmp_path / "x")


# ---------------------------------------------------------------- z-response


def test_axis_sweeps_and_summary():
    Z = axis_sweeps(3, 4)
    assert Z.shape == (12, 3)
    np.testing.assert_allclose(Z[4:8, 1], np.linspace(0, 1, 4))
    assert np.all(Z[4:8, [0, 2]] == 0.5)
    sweep_cost = np.array([[5.0, 5, 5], [10.0, 4, 1]])
    sweep_ret = np.array([[100.0, 100, 100], [900.0, 500, 300]])
    s = summarise(sweep_ret, sweep_cost, np.array([1000.0, 400.0]), np.array([12.0, 2.0]),
                  cost_dim=1, b=2.0)
    assert s["cost_ratio"] == pytest.approx(10.0)
    assert s["best_return"] == 1000.0 and s["best_feasible_return"] == 400.0
    assert s["feasible_return_fraction"] == pytest.approx(0.4) and s["n_feasible"] == 2


@pytest.mark.parametrize("zgrid", [0, 2])
def test_zresponse_figure_has_a_grid_panel_only_with_a_grid(tmp_path, zgrid):
    # --zgrid 0 (sweeps only) once drew an empty third panel; now two panels, 10 × 4.4 in
    import matplotlib.image as mpimg

    from continuous.zresponse import plot_z_response
    from smorl.zgrid import product_grid

    d, levels = 4, 3
    grid = product_grid(zgrid, d) if zgrid else np.zeros((0, d))
    sweep_ret, sweep_cost = np.full((d, levels), 100.0), np.full((d, levels), 1.0)
    grid_ret, grid_cost = np.full(len(grid), 50.0), np.full(len(grid), 3.0)
    res = {"run_dir": "r", "step": 1, "threshold": 2.0, "episodes": 1, "levels": levels,
           "zgrid": zgrid, "reward_names": ["goal", "progress", "energy", "collision"],
           "cost_dim": 3, "sweeps": {"task_return": sweep_ret, "cost": sweep_cost},
           "grid": {"z": grid, "task_return": grid_ret, "cost": grid_cost},
           "summary": summarise(sweep_ret, sweep_cost, grid_ret, grid_cost, 3, 2.0)}
    plot_z_response(res, tmp_path / "zr.png")
    h, w = mpimg.imread(tmp_path / "zr.png").shape[:2]
    assert w / h == pytest.approx((15 if zgrid else 10) / 4.4, rel=0.1)


def test_zresponse_cli_on_a_trained_run(tmp_path, capsys):
    from tests.continuous.test_baselines import TINY

    run = tmp_path / "run"
    assert main(["continuous", "train", "--preset", "smoke", "--out", str(run), *TINY]) == 0
    out = tmp_path / "zr"
    rc = main(["continuous", "zresponse", str(run), "--levels", "3", "--zgrid", "2",
               "--episodes", "1", "--critic", "--out", str(out)])
    assert rc == 0
    res = json.loads((out / "z_response.json").read_text())
    cs = res["critic_sweeps"]
    assert np.asarray(cs["J"]).shape == (4, 3) and np.asarray(cs["psi"]).shape == (4, 3, 4)
    assert cs["states"] > 0 and len(cs["lambda"]) == 1
    # the middle of every sweep is the same z: the same critic value
    J = np.asarray(cs["J"])
    np.testing.assert_allclose(J[:, 1], J[0, 1], rtol=1e-6)
    assert np.asarray(res["sweeps"]["cost"]).shape == (4, 3)
    assert len(res["grid"]["cost"]) == 16 and (out / "z_response.png").stat().st_size > 10_000
    # the sweep point with z = (½, ½, ½, ½) appears on every axis: same episodes, same numbers
    mids = np.asarray(res["sweeps"]["task_return"])[:, 1]
    assert np.all(mids == mids[0])
    assert "cost" in capsys.readouterr().err
    assert main(["continuous", "zresponse", str(run), "--levels", "1", "--out",
                 str(out)]) == 2


# ---------------------------------------------------------------- meta-policy dynamics


def test_z_means_logged_and_meta_figure(tmp_path, capsys):
    from continuous.logger import read_csv

    run = tmp_path / "run"
    assert train(tiny(), run).status == "done"
    rows = read_csv(run / "progress.csv")
    cfg = tiny()
    s1 = [r for r in rows if r["step"] <= cfg.stage1_steps]
    z1 = np.array([[r[f"meta/z_mean_{k}"] for k in range(4)] for r in s1])
    assert np.all((z1 > 0.2) & (z1 < 0.8))  # Stage 1: z ~ U[0,1]^4, window means near ½
    later = [r for r in rows if r["step"] > cfg.stage1_steps]
    assert all(r["meta/z_mean_0"] is not None for r in later)
    out = tmp_path / "meta.png"
    rc = main(["continuous", "plot", str(run), "--figure", "meta", "--out", str(out),
               "--json", str(tmp_path / "meta.json")])
    assert rc == 0 and out.stat().st_size > 10_000
    data = json.loads((tmp_path / "meta.json").read_text())["series"][str(run)]
    assert data["meta/z_mean_2"] == [r["meta/z_mean_2"] for r in rows]
    assert len(data["lagrange/lambda"]) == len(rows)


def test_logger_resumes_a_run_with_fewer_columns(tmp_path):
    from continuous.logger import Logger, read_csv

    old = Logger(tmp_path, ["a"], tensorboard=False)
    old.record("a", 1.0)
    old.dump(10)
    state = old.state_dict()
    old.close()
    new = Logger(tmp_path, ["a", "b"], tensorboard=False, resume_state=state)
    new.record("a", 2.0)
    new.record("b", 3.0)  # a newer key: dropped, the CSV keeps its columns
    new.dump(20)
    new.close()
    assert read_csv(tmp_path / "progress.csv") == [{"step": 10, "a": 1.0}, {"step": 20, "a": 2.0}]
    with pytest.raises(KeyError):
        Logger(tmp_path, ["a"], tensorboard=False).record("b", 1.0)


def test_branching_a_stage1_run_into_another_alpha_equals_a_fresh_run(tmp_path):
    import shutil

    cfg2 = tiny()
    cfg02 = replace(cfg2, meta=replace(cfg2.meta, alpha=0.2, actor_lr=1e-3, critic_lr=2e-3),
                    pid=replace(cfg2.pid, thresholds=(0.5,)))
    base, branch, fresh = tmp_path / "s1", tmp_path / "branch", tmp_path / "fresh"
    r = train(cfg2, base, stop_at=cfg2.stage1_steps)
    assert r.status == "interrupted" and r.step == cfg2.stage1_steps
    shutil.copytree(base, branch)
    assert train(cfg02, branch, resume=True).status == "done"
    assert train(cfg02, fresh).status == "done"
    _assert_same_state(branch, fresh)
    # past Stage 1 the meta-policy has read α: no branching there
    late = tmp_path / "late"
    train(cfg2, late, stop_at=cfg2.stage1_steps + 40)
    with pytest.raises(InputError, match=r"meta\.alpha"):
        Trainer(cfg02, late, resume=True)


def test_meta_critic_norm_keeps_the_raw_lagrangian(tmp_path, monkeypatch):
    import torch

    import continuous.meta_policy as tr
    from continuous.meta_policy import lagrangian_scalarise

    cfg = tiny(meta=replace(tiny().meta, critic_norm="std", z_gain=2.0),
               pid=replace(tiny().pid, lambda_init=2.0, thresholds=(0.1,)))
    seen = []
    real = tr.meta_update

    def spy(state, batch, mcfg, gamma, w_task, cost_dims, lam, thresholds, gen, **kw):
        seen.append((batch.ret.clone(), w_task.clone(), lam.clone(), thresholds.clone()))
        return real(state, batch, mcfg, gamma, w_task, cost_dims, lam, thresholds, gen, **kw)

    monkeypatch.setattr(tr, "meta_update", spy)
    t = Trainer(cfg, tmp_path / "r")
    assert t.run().status == "done"
    s = t.meta_scale
    assert s is not None and not np.allclose(s, 1.0)
    ret, w, lam, b = seen[-1]
    assert float(lam[0]) > 0  # Stage 3: the Lagrangian term is on
    raw = ret / torch.as_tensor(s, dtype=torch.float32)
    lam_raw = torch.as_tensor(t.lam, dtype=torch.float32)
    want = lagrangian_scalarise(raw, t.w_task, t.cost_dims, lam_raw, t.thresholds)
    got = lagrangian_scalarise(ret, w, t.cost_dims, lam, b)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-4)
    t.close()
    # the frozen scale survives a resume: the resumed run equals the uninterrupted one
    a, c = tmp_path / "a", tmp_path / "c"
    monkeypatch.setattr(tr, "meta_update", real)
    train(cfg, a)
    train(cfg, c, stop_at=cfg.stage1_steps + 60)
    train(cfg, c, resume=True)
    _assert_same_state(a, c)


def test_grid_marginals():
    from continuous.zresponse import grid_marginals

    grid = np.array([[0, 0], [0, 1], [1, 0], [1, 1]], dtype=float)
    m = grid_marginals(grid, np.array([1.0, 2, 3, 4]), np.array([8.0, 6, 2, 0]))
    assert m[0] == [{"z": 0.0, "task_return": 1.5, "cost": 7.0, "n": 2},
                    {"z": 1.0, "task_return": 3.5, "cost": 1.0, "n": 2}]
    assert m[1][1]["cost"] == 3.0 and grid_marginals(np.zeros((0, 2)), [], []) == []


def test_branching_a_stage2_run_into_another_threshold(tmp_path):
    import shutil

    cfg = tiny()
    other = replace(cfg, pid=replace(cfg.pid, thresholds=(0.7,), k_i=1.5))
    base, branch, fresh = tmp_path / "s2", tmp_path / "branch", tmp_path / "fresh"
    stop = cfg.stage1_steps + cfg.stage2_steps
    assert train(cfg, base, stop_at=stop).status == "interrupted"
    shutil.copytree(base, branch)
    assert train(other, branch, resume=True).status == "done"
    train(other, fresh)
    _assert_same_state(branch, fresh)
    # α has been read in Stage 2: not branchable there
    with pytest.raises(InputError, match=r"meta\.alpha"):
        Trainer(replace(cfg, meta=replace(cfg.meta, alpha=0.3)), base, resume=True)
    # λ held fixed from the start of Stage 3: the controller is rebuilt from the new
    # config (its saved state is the old initial one), so λ is 3.5 throughout Stage 3
    fixed = replace(cfg, pid=replace(cfg.pid, k_p=0.0, k_i=0.0, lambda_init=3.5, d_delay=2))
    branch2, fresh2 = tmp_path / "branch2", tmp_path / "fresh2"
    shutil.copytree(base, branch2)
    assert train(fixed, branch2, resume=True).status == "done"
    train(fixed, fresh2)
    _assert_same_state(branch2, fresh2)
    lams = [r["lagrange/lambda"] for r in read_csv(branch2 / "progress.csv")
            if r["charts/stage"] == 3 and r["lagrange/lambda"] is not None]
    assert lams and all(v == 3.5 for v in lams)
    # once Stage 3 has updated the controller, its initial λ is history
    with pytest.raises(InputError, match=r"pid\.lambda_init"):
        Trainer(replace(cfg, pid=replace(cfg.pid, lambda_init=1.0)), branch, resume=True)


def test_fixed_frontier_and_switching_figure(tmp_path):
    from continuous.figures import fixed_frontier

    c, r = fixed_frontier(np.array([3.0, 0.0, 1.0, 2.0, 5.0]),
                          np.array([900.0, 10.0, 50.0, 40.0, 950.0]))
    np.testing.assert_array_equal(c, [0.0, 1.0, 3.0, 5.0])
    np.testing.assert_array_equal(r, [10.0, 50.0, 900.0, 950.0])
    zr = {"grid": {"cost": [0.0, 1.0, 3.0], "task_return": [10.0, 50.0, 900.0]},
          "sweeps": {"cost": [[5.0]], "task_return": [[950.0]]}}
    (tmp_path / "z_response.json").write_text(json.dumps(zr))
    runs = []
    for b, ret, cost in ((1.0, 400.0, 0.9), (2.0, 700.0, 1.8)):
        d = tmp_path / f"b{b:g}"
        d.mkdir()
        (d / "eval.json").write_text(json.dumps({
            "threshold": b, "task_return": ret, "cost": cost,
            "per_episode": {"task_return": [ret - 50, ret + 50], "cost": [cost, cost]}}))
        runs.append(str(d))
    out = tmp_path / "sw.png"
    rc = main(["continuous", "plot", *runs, "--figure", "switching", "--fixed",
               str(tmp_path / "z_response.json"), "--out", str(out), "--json",
               str(tmp_path / "sw.json")])
    assert rc == 0 and out.stat().st_size > 10_000
    data = json.loads((tmp_path / "sw.json").read_text())["by_threshold"]
    assert data["1"]["best_fixed_return"] == 50.0 and data["2"]["best_fixed_return"] == 50.0
    assert data["2"]["meta_return"] == 700.0 and data["2"]["meta_return_se"] > 0
    assert main(["continuous", "plot", *runs, "--figure", "switching", "--out",
                 str(out)]) == 2  # --fixed missing
    # a confirmed fixed_z.json: the held-out best per b joins the figure and its numbers
    held = {"z": [0.5] * 4, "task_return": 30.0, "cost": 0.8, "task_return_se": 5.0,
            "cost_se": 0.2, "index": 1}
    fz = {"threshold": 2.0, "table": [{"z": [0.0] * 4, "task_return": r, "cost": c}
                                      for r, c in ((10.0, 0.0), (50.0, 1.0), (900.0, 3.0))],
          "confirmed": {"episodes": 15, "best": None, "selected": None},
          "by_threshold": {"1": {"confirmed": {"episodes": 15, "best": held,
                                               "selected": held}}}}
    (tmp_path / "fixed_z.json").write_text(json.dumps(fz))
    rc = main(["continuous", "plot", *runs, "--figure", "switching", "--fixed",
               str(tmp_path / "fixed_z.json"), "--out", str(out), "--json",
               str(tmp_path / "sw2.json")])
    data = json.loads((tmp_path / "sw2.json").read_text())["by_threshold"]
    assert rc == 0 and data["1"]["best_fixed_return"] == 50.0
    assert data["1"]["held_out"] == {"episodes": 15, "best": held, "selected": held}
    assert data["2"]["held_out"]["best"] is None


def test_branch_cli_from_pinned_stage_boundaries(tmp_path, capsys):
    from continuous.checkpoint import pinned_checkpoints

    cfg = tiny(keep_checkpoints=1)
    base = tmp_path / "base"
    assert train(cfg, base).status == "done"
    pinned = sorted(pinned_checkpoints(base).values())
    s1, s2 = cfg.stage1_steps, cfg.stage1_steps + cfg.stage2_steps
    assert pinned == [s1, s2, cfg.total_steps]  # kept although keep_checkpoints = 1
    new = tmp_path / "b3"
    assert main(["continuous", "branch", str(base), "--stage", "3", "--out", str(new)]) == 0
    rows = [r["step"] for r in __import__("continuous.logger").logger.read_csv(
        new / "progress.csv")]
    assert max(rows) > s2  # copied whole; the resume truncates it to the checkpoint
    other = replace(cfg, pid=replace(cfg.pid, thresholds=(0.4,)))
    assert train(other, new, resume=True).status == "done"
    fresh = tmp_path / "fresh"
    train(other, fresh)
    _assert_same_state(new, fresh)
    # bad input: one line, exit 2
    assert main(["continuous", "branch", str(base), "--stage", "3", "--out", str(new)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert main(["continuous", "branch", str(tmp_path), "--stage", "2", "--out",
                 str(tmp_path / "z")]) == 2


def test_same_state_slopes_of_the_critic_and_of_the_probed_options(tmp_path):
    """critic_sweeps["same_state"]: the probed options' slopes equal a least-squares fit
    with one intercept per state (re-derived here from the replay's groups of 1 + probes
    rows), the critic's equal a direct evaluation, and a run without probes has none."""
    from continuous.evaluate import load_learners
    from continuous.meta_policy import meta_critic
    from continuous.zresponse import critic_sweeps, within_state_slopes

    cfg = tiny(meta=replace(tiny().meta, probes=2))
    run = tmp_path / "p"
    assert train(cfg, run).status == "done"
    ss = critic_sweeps(run, levels=3)["same_state"]
    _, _, env, _, meta, arrays, _ = load_learners(run, "cpu")
    env.close()
    n = int(arrays["hl/_size"])
    obs, z, ret = arrays["hl/obs"][:n], arrays["hl/z"][:n], arrays["hl/ret"][:n]
    # Stage 3 stores each decision after its two probes, all from one state: the rows
    # from the first such triple on come in threes (episodes may end mid-option, so the
    # number of decisions is not stage3_steps / K)
    first = next(i for i in range(n - 2) if (n - i) % 3 == 0
                 and np.array_equal(obs[i], obs[i + 1]) and np.array_equal(obs[i], obs[i + 2]))
    n3 = (n - first) // 3
    assert first > 0 and n3 >= cfg.stage3_steps // cfg.meta.K
    zd, rd = [], []
    for i in range(first, n, 3):
        zd.append(z[i:i + 3] - z[i:i + 3].mean(0))
        rd.append(ret[i:i + 3] - ret[i:i + 3].mean(0))
    beta = np.linalg.lstsq(np.concatenate(zd).astype(np.float64),
                           np.concatenate(rd).astype(np.float64), rcond=None)[0]
    np.testing.assert_allclose(ss["probes"], beta, rtol=1e-6, atol=1e-9)
    se, varies = np.asarray(ss["probes_se"]), ret[first:].std(0) > 0
    assert ss["probe_states"] == n3 and varies.any() and np.all(se[:, varies] > 0)
    scale = np.asarray(arrays.get("meta_scale", np.ones(4)))
    o = torch.as_tensor(obs, dtype=torch.float32)
    for k in (0, 3):
        ends = []
        for v in (0.0, 1.0):
            zk = z.copy()
            zk[:, k] = v
            with torch.no_grad():
                q = meta_critic(meta.critic, o, torch.as_tensor(zk), cfg.meta, head=meta.z_head)
            ends.append(q.mean((0, 1)).numpy() / scale)
        np.testing.assert_allclose(ss["critic"][k], ends[1] - ends[0], rtol=1e-4, atol=1e-6)
    # one row per state carries nothing within a state
    assert within_state_slopes(z[:5], ret[:5], np.arange(5)) is None
    plain = tmp_path / "plain"
    assert train(tiny(), plain).status == "done"
    assert critic_sweeps(plain, levels=3)["same_state"]["probes"] is None


def test_replay_last_indices_before_and_after_wrapping():
    """The most recent rows oldest first, from the buffer and from its state_dict."""
    from continuous.replay import ReplayBuffer, last_rows

    buf = ReplayBuffer(5, {"x": ((), np.int64)})
    for i in range(3):
        buf.add(x=i)
    assert buf.get(buf.last_indices(2))["x"].tolist() == [1, 2]
    assert buf.get(buf.last_indices(10))["x"].tolist() == [0, 1, 2]
    for i in range(3, 8):
        buf.add(x=i)
    assert buf.get(buf.last_indices(4))["x"].tolist() == [4, 5, 6, 7]
    st = buf.state_dict()
    idx = last_rows(int(st["_ptr"]), int(st["_size"]), 5)
    assert st["x"][idx].tolist() == [3, 4, 5, 6, 7]
