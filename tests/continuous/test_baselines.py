"""Baselines: flat TD3-Lagrangian and the best fixed ``z`` (smoke runs on tiny configs)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from continuous.baselines import best_fixed_z
from continuous.flat import z_lambda
from smorl.cli import main
from smorl.errors import InputError

TINY = [
    "--env_id",
    "continuous.testing:VectorPoint-v0",
    "--stage1_steps",
    "120",
    "--stage2_steps",
    "60",
    "--stage3_steps",
    "120",
    "--log_every",
    "50",
    "--checkpoint_every",
    "300",
    "--tensorboard",
    "false",
    "--no-progress",
    "--td3.hidden",
    "16,16",
    "--td3.batch_size",
    "16",
    "--td3.learning_starts",
    "40",
    "--meta.hidden",
    "16,16",
    "--meta.batch_size",
    "16",
    "--meta.learning_starts",
    "5",
    "--pid.k_i",
    "0.5",
]


def test_z_lambda_scalarises_to_the_lagrangian():
    # z_λ·[q, −c] = (q − λ c)/(1 + λ): same argmax as the Lagrangian q − λ c
    lam = 3.0
    z = z_lambda(lam)
    assert np.allclose(z, [0.25, 0.75]) and z.sum() == pytest.approx(1.0)
    q, negc = np.array([5.0, 2.0]), np.array([-1.0, -0.2])
    lagr = q + lam * negc
    assert np.allclose(z[0] * q + z[1] * negc, lagr / (1 + lam))
    assert np.allclose(z_lambda(0.0), [1.0, 0.0])


def test_td3_lagrangian_smoke(tmp_path):
    out = tmp_path / "flat"
    rc = main(
        [
            "continuous",
            "baseline",
            "td3-lagrangian",
            "--preset",
            "smoke",
            "--seed",
            "0",
            "--out",
            str(out),
            *TINY,
        ]
    )
    assert rc == 0
    info = json.loads((out / "baseline.json").read_text())
    assert info["total_steps"] == 300 and info["threshold"] == 2.0
    res = json.loads((out / "result.json").read_text())
    assert res["steps"] == 300
    # 50-step episodes, VectorPoint terminates early only if it leaves the box
    assert res["episodes"] >= 6
    from continuous.logger import read_csv

    rows = read_csv(out / "progress.csv")
    assert rows[-1]["step"] == 300 and rows[-1]["charts/episodes"] == res["episodes"]
    # λ follows the PID on the logged episodic costs: integral of k_i (J − b), projected
    costs = res["costs"]
    integral = 0.0
    for c in costs:
        integral = max(0.0, integral + 0.5 * (c - 2.0))
    lam = max(0.0, 0.1 * (costs[-1] - 2.0) + integral)  # smoke: k_p 0.1, a_p 0
    assert res["final_lambda"] == pytest.approx(min(lam, 100.0))
    # the same seed twice gives identical numbers
    out2 = tmp_path / "flat2"
    assert (
        main(
            [
                "continuous",
                "baseline",
                "td3-lagrangian",
                "--preset",
                "smoke",
                "--seed",
                "0",
                "--out",
                str(out2),
                *TINY,
            ]
        )
        == 0
    )
    res2 = json.loads((out2 / "result.json").read_text())
    assert res2["returns"] == res["returns"] and res2["costs"] == res["costs"]


def test_td3_lagrangian_train_weights_shape_the_learner_not_the_reported_return(tmp_path):
    """--train-weights: the default is w_task (an explicit w_task gives the same run to
    the bit); other weights change what is learned, while the reported episodic task
    return is still w_task·r of the episodes actually played; cost weights and a wrong
    length are one line and exit 2, with nothing written."""
    import argparse

    import gymnasium as gym

    from continuous.cli.train import add_arguments, build_config
    from continuous.flat import train_td3_lagrangian

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    cfg, _ = build_config(parser.parse_args(["--preset", "smoke", "--out", "x", *TINY]))
    sums: list[np.ndarray] = []

    class Recorder(gym.Wrapper):
        def reset(self, **kw):
            sums.append(np.zeros(4))
            return self.env.reset(**kw)

        def step(self, a):
            out = self.env.step(a)
            sums[-1] += out[1]
            return out

    def env_fn():
        return Recorder(gym.make("continuous.testing:VectorPoint-v0", disable_env_checker=True))

    base = train_td3_lagrangian(cfg, tmp_path / "a", env_fn=env_fn)
    sums.clear()
    same = train_td3_lagrangian(cfg, tmp_path / "b", env_fn=env_fn,
                                train_weights=list(cfg.meta.w_task))
    assert same["returns"] == base["returns"] and same["costs"] == base["costs"]
    sums.clear()
    shaped = train_td3_lagrangian(cfg, tmp_path / "c", env_fn=env_fn,
                                  train_weights=[1.0, 10.0, 0.0, 0.0])
    assert shaped["costs"] != base["costs"]  # another learner
    w = np.asarray(cfg.meta.w_task)
    played = [float(w @ t) for t in sums[: shaped["episodes"]]]
    assert shaped["returns"] == pytest.approx(played)
    info = json.loads((tmp_path / "c" / "baseline.json").read_text())
    assert info["train_weights"] == [1.0, 10.0, 0.0, 0.0]
    args = ["continuous", "baseline", "td3-lagrangian", "--preset", "smoke", *TINY]
    for bad in ("1,0,0,1", "1,0", "1,x,0,0"):
        assert main([*args, "--train-weights", bad, "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


def test_td3_lagrangian_pid_start_holds_lambda_until_then(tmp_path):
    """--pid-start S: no PID measurement or update from episodes ending by step S (λ stays
    at its initial value); after S the PID runs as from the start on the later episodes,
    so a late start gives a different λ path. Negative is one line and exit 2."""
    from continuous.logger import read_csv

    # λ starts at 5 and every episode's cost is below b, so a running PID lowers λ
    args = ["continuous", "baseline", "td3-lagrangian", "--preset", "smoke", "--seed", "0",
            *TINY, "--pid.lambda_init", "5"]
    assert main([*args, "--out", str(tmp_path / "now")]) == 0
    now = read_csv(tmp_path / "now" / "progress.csv")
    assert now[-1]["lagrange/lambda"] < 5.0
    assert main([*args, "--pid-start", "300", "--out", str(tmp_path / "late")]) == 0
    late = json.loads((tmp_path / "late" / "result.json").read_text())
    assert late["final_lambda"] == 5.0
    rows = read_csv(tmp_path / "late" / "progress.csv")
    assert all(r["lagrange/lambda"] == 5.0 for r in rows)
    assert all(r["lagrange/measured_cost"] is None for r in rows)
    info = json.loads((tmp_path / "late" / "baseline.json").read_text())
    assert info["pid_start"] == 300
    assert main([*args, "--pid-start", "150", "--out", str(tmp_path / "mid")]) == 0
    mid = read_csv(tmp_path / "mid" / "progress.csv")
    assert all(r["lagrange/lambda"] == 5.0 for r in mid if r["step"] <= 150)
    assert mid[-1]["lagrange/lambda"] < 5.0
    assert main([*args, "--pid-start", "-1", "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("hier") / "run"
    rc = main(["continuous", "train", "--preset", "smoke", "--seed", "0", "--out", str(out), *TINY])
    assert rc == 0
    return out


def test_fixed_z_smoke_and_best_is_feasible(trained_run, tmp_path):
    out = tmp_path / "fz"
    rc = main(
        [
            "continuous",
            "baseline",
            "fixed-z",
            str(trained_run),
            "--zgrid",
            "2",
            "--episodes",
            "2",
            "--out",
            str(out),
        ]
    )
    data = json.loads((out / "fixed_z.json").read_text())
    assert len(data["table"]) == 16  # 2^4 z
    costs = np.array([r["cost"] for r in data["table"]])
    rets = np.array([r["task_return"] for r in data["table"]])
    assert data["min_cost"] == pytest.approx(costs.min())
    if rc == 0:
        feas = costs <= 2.0
        assert data["best"]["task_return"] == pytest.approx(rets[feas].max())
        assert data["best"]["cost"] <= 2.0
    else:
        assert rc == 3 and data["status"] == "infeasible" and costs.min() > 2.0


def test_fixed_z_confirmation_reevaluates_the_top_candidates_on_fresh_episodes(
    trained_run, tmp_path
):
    """--confirm N: the top K search candidates (by search return among the feasible, or
    the least costly) are re-run on N other episodes; their held-out means equal a direct
    evaluation on the confirmation stream, ``best`` is the best held-out feasible one, and
    the plotted reference takes the held-out numbers."""
    from continuous.baselines import CONFIRM_STREAM, evaluate_fixed_z
    from continuous.rundata import load_reference

    out = tmp_path / "fzc"
    args = ["continuous", "baseline", "fixed-z", str(trained_run), "--zgrid", "2",
            "--episodes", "1", "--confirm", "2", "--confirm-top", "3", "--out", str(out)]
    rc = main(args)
    data = json.loads((out / "fixed_z.json").read_text())
    conf = data["confirmed"]
    rets = np.array([r["task_return"] for r in data["table"]])
    costs = np.array([r["cost"] for r in data["table"]])
    feas = np.flatnonzero(costs <= 2.0)
    expect = (feas[np.argsort(-rets[feas], kind="stable")] if feas.size
              else np.argsort(costs, kind="stable"))[:3]
    assert [r["index"] for r in conf["candidates"]] == expect.tolist()
    assert conf["episodes"] == 2 and conf["stream"] == CONFIRM_STREAM != 55
    Z = np.array([r["z"] for r in conf["candidates"]], np.float32)
    direct = evaluate_fixed_z(trained_run, Z, episodes=2, seed=0, stream=CONFIRM_STREAM)
    for j, r in enumerate(conf["candidates"]):
        assert r["task_return"] == pytest.approx(direct["task_return"][j])
        assert r["cost"] == pytest.approx(direct["cost"][j])
        assert r["search_return"] == pytest.approx(rets[r["index"]])
    ok = [r for r in conf["candidates"] if r["cost"] <= 2.0]
    if ok:
        assert conf["best"]["task_return"] == max(r["task_return"] for r in ok)
        ref = load_reference([out])
        assert ref.values["charts/episodic_task_return"] == conf["best"]["task_return"]
    else:
        assert conf["best"] is None and load_reference([out]) is None
    if rc == 0:
        assert conf["selected"]["index"] == data["best"]["index"]
    assert main([*args[:-2], "--confirm", "-1", "--out", str(out)]) == 2


def test_fixed_z_test_measures_the_held_out_choice_on_episodes_that_chose_nothing(
    trained_run, tmp_path, monkeypatch
):
    """--test M: the confirmation's best (a maximum over the candidates' held-out means,
    so biased by the choice) is re-run on M episodes of a third stream; its numbers equal
    a direct evaluation there, differ from the held-out ones, and are what the plotted
    reference takes. --test without --confirm, or below 0, is one line and exit 2."""
    from continuous.baselines import CONFIRM_STREAM, SEARCH_STREAM, TEST_STREAM, evaluate_fixed_z
    from continuous.rundata import load_reference

    assert len({SEARCH_STREAM, CONFIRM_STREAM, TEST_STREAM}) == 3
    out = tmp_path / "fzT"
    # a budget above every cost, so that some candidate is feasible on any tiny low level
    base = ["continuous", "baseline", "fixed-z", str(trained_run), "--zgrid", "2",
            "--episodes", "1", "--confirm", "2", "--confirm-top", "3"]
    assert main([*base, "--test", "3", "--thresholds", "1e6", "--out", str(out)]) in (0, 3)
    data = json.loads((out / "fixed_z.json").read_text())
    conf = data["by_threshold"]["1e+06"]["confirmed"]
    best, tested = conf["best"], conf["test"]
    assert tested["index"] == best["index"] and tested["z"] == best["z"]
    assert tested["episodes"] == 3 and tested["stream"] == TEST_STREAM
    direct = evaluate_fixed_z(trained_run, np.array([best["z"]], np.float32), episodes=3,
                              seed=0, stream=TEST_STREAM)
    assert tested["task_return"] == pytest.approx(direct["task_return"][0])
    assert tested["cost"] == pytest.approx(direct["cost"][0])
    assert tested["feasible"] == (tested["cost"] <= 1e6)
    per = direct["per_episode"]["task_return"][0]
    assert tested["task_return_se"] == pytest.approx(per.std(ddof=1) / np.sqrt(3))
    # the tiny env's task return is often 0 on every stream: check the streams it ran on
    import continuous.baselines as bl

    calls = []

    def spy(*a, **kw):
        calls.append((kw.get("stream", SEARCH_STREAM), kw["episodes"], np.asarray(a[1]).tolist()))
        return evaluate_fixed_z(*a, **kw)

    import continuous.cli.baseline as cli_bl

    monkeypatch.setattr(bl, "evaluate_fixed_z", spy)
    monkeypatch.setattr(cli_bl, "evaluate_fixed_z", spy)
    assert main([*base, "--test", "3", "--out", str(tmp_path / "spy")]) in (0, 3)
    spied = json.loads((tmp_path / "spy" / "fixed_z.json").read_text())["confirmed"]
    assert [c[:2] for c in calls] == [(SEARCH_STREAM, 1), (CONFIRM_STREAM, 2)] + \
        [(TEST_STREAM, 3)] * (spied["best"] is not None)
    if spied["best"] is not None:
        assert calls[-1][2] == [spied["best"]["z"]]
    # the top-level record is the run's own b; with a test, the reference takes it
    top = data["confirmed"]
    ref = load_reference([out])
    if top["test"] is not None:
        assert ref.values["charts/episodic_task_return"] == top["test"]["task_return"]
        assert "tested" in ref.label
    else:
        assert top["best"] is None and ref is None
    for args in ([*base[:8], "--test", "2"], [*base, "--test", "-1"]):
        assert main([*args, "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


def test_fixed_z_per_threshold_picks_and_confirmations(trained_run, tmp_path):
    """--thresholds: one pick (and, with --confirm, one held-out re-evaluation) per cost
    budget; at the run's own b it equals the top-level record, at a budget above every
    cost it is the unconstrained best, and the same z has the same held-out numbers under
    every budget (one confirmation stream). Bad lists are one line and exit 2."""
    from continuous.rundata import load_fixed_held_out

    out = tmp_path / "fzt"
    args = ["continuous", "baseline", "fixed-z", str(trained_run), "--zgrid", "2",
            "--episodes", "1", "--confirm", "2", "--confirm-top", "2"]
    main([*args, "--thresholds", "1e6,2", "--out", str(out)])
    data = json.loads((out / "fixed_z.json").read_text())
    by = data["by_threshold"]
    assert sorted(by) == ["1e+06", "2"]
    assert by["2"]["best"] == data["best"] and by["2"]["confirmed"] == data["confirmed"]
    rets = np.array([r["task_return"] for r in data["table"]])
    top = by["1e+06"]
    assert top["n_feasible"] == 16 and top["best"]["task_return"] == rets.max()
    assert top["confirmed"]["threshold"] == 1e6
    assert [r["index"] for r in top["confirmed"]["candidates"]] == \
        np.argsort(-rets, kind="stable")[:2].tolist()
    seen = {}
    for rec in by.values():
        for r in rec["confirmed"]["candidates"]:
            assert seen.setdefault(r["index"], (r["task_return"], r["cost"])) == \
                (r["task_return"], r["cost"])
    held = load_fixed_held_out(out / "fixed_z.json")
    assert sorted(held) == ["1e+06", "2"] and held["1e+06"] == top["confirmed"]
    for bad in ("1,x", "-1", "1,1", "inf", ","):
        assert main([*args, "--thresholds", bad, "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


def test_fixed_z_matches_a_direct_rollout(trained_run):
    """Cross-check the lockstep batched evaluation against one plain episode loop."""
    import torch

    from continuous import checkpoint as ckpt
    from continuous.baselines import evaluate_fixed_z
    from continuous.evaluate import load_run
    from continuous.runtime import env_dims, make_env
    from continuous.td3 import make_td3, policy

    z = np.array([[1.0, 0.5, 0.0, 1.0], [0.0, 1.0, 1.0, 0.0]], np.float32)
    res = evaluate_fixed_z(trained_run, z, episodes=2, seed=3)
    cfg, path = load_run(trained_run)
    env = make_env(cfg.env_id)
    o_dim, a_dim, d = env_dims(env)
    td3 = make_td3(o_dim, d, a_dim, cfg.td3, torch.Generator().manual_seed(0))
    td3.load_state_dict(ckpt.load_checkpoint(path)[0]["td3"])
    for i, zi in enumerate(z):
        for ep in range(2):
            obs, _ = env.reset(seed=int(np.random.SeedSequence([3, 55, ep]).generate_state(1)[0]))
            total = np.zeros(d)
            while True:
                with torch.no_grad():
                    a = policy(
                        td3.actor,
                        torch.as_tensor(obs, dtype=torch.float32).view(1, -1),
                        torch.as_tensor(zi).view(1, -1),
                    )[0].numpy()
                obs, r, term, trunc, _ = env.step(a.astype(np.float32))
                total += r
                if term or trunc:
                    break
            assert res["per_episode"]["task_return"][i, ep] == pytest.approx(total[0])
            assert res["per_episode"]["cost"][i, ep] == pytest.approx(-total[3])


def test_fixed_z_in_blocks_equals_one_lockstep_batch(trained_run, monkeypatch):
    """More rows than MAX_LOCKSTEP_ENVS run in blocks (memory), each block's episodes from
    their own seeds and decision clock: the same numbers as one batch."""
    import continuous.baselines as bl

    z = np.array([[1.0, 0.5, 0.0, 1.0], [0.0, 1.0, 1.0, 0.0], [0.5, 0.5, 0.5, 0.5]],
                 np.float32)
    one = bl.evaluate_near_far(trained_run, z, z[::-1].copy(), episodes=2, seed=1,
                               env_fn=_near_point_env)
    monkeypatch.setattr(bl, "MAX_LOCKSTEP_ENVS", 3)  # blocks split a z's episodes
    blocks = bl.evaluate_near_far(trained_run, z, z[::-1].copy(), episodes=2, seed=1,
                                  env_fn=_near_point_env)
    for k in ("task_return", "cost"):
        np.testing.assert_allclose(blocks["per_episode"][k], one["per_episode"][k], rtol=1e-9)
    assert blocks["near_fraction"] == one["near_fraction"]


def test_rollouts_reuse_the_process_env_pool_without_changing_numbers(trained_run,
                                                                     monkeypatch):
    """Later rollouts of one process take their envs from a pool instead of building
    (and leaking) new ones; an env that ran other episodes before gives the same numbers."""
    import continuous.baselines as bl

    monkeypatch.setattr(bl, "_ENV_POOL", {})
    z = np.array([[1.0, 0.5, 0.0, 1.0], [0.0, 1.0, 1.0, 0.0], [0.5, 0.5, 0.5, 0.5]],
                 np.float32)
    first = bl.evaluate_fixed_z(trained_run, z, episodes=2, seed=3)
    (pool,) = bl._ENV_POOL.values()
    envs = list(pool)
    assert len(envs) == 5  # 6 rows: the loaded env + 5 from the pool
    bl.evaluate_fixed_z(trained_run, z[::-1].copy(), episodes=1, seed=9, stream=56)
    again = bl.evaluate_fixed_z(trained_run, z, episodes=2, seed=3)
    assert len(pool) == 5 and all(a is b for a, b in zip(pool, envs))
    for k in ("task_return", "cost"):
        np.testing.assert_array_equal(again["per_episode"][k], first["per_episode"][k])


def test_best_fixed_z_rule():
    res = {
        "z": np.eye(3),
        "task_return": np.array([5.0, 9.0, 7.0]),
        "cost": np.array([1.0, 3.0, 2.0]),
        "threshold": 2.0,
    }
    pick = best_fixed_z(res)
    assert pick["best"]["index"] == 2 and pick["n_feasible"] == 2  # z=1 is infeasible
    assert pick["best_unconstrained"]["task_return"] == 9.0
    res["cost"] = np.array([2.5, 3.0, 4.0])
    pick = best_fixed_z(res)
    assert pick["status"] == "infeasible" and pick["best"] is None
    assert pick["min_cost"] == 2.5


def test_baseline_needs_a_method(capsys):
    assert main(["continuous", "baseline"]) == 2


def _flat_rows(path):
    from continuous.logger import read_csv

    return [{k: v for k, v in r.items() if k != "charts/steps_per_s"}
            for r in read_csv(path / "progress.csv")]


def test_td3_lagrangian_resumes_exactly(tmp_path):
    """The flat baseline checkpoints at episode ends; a run stopped part-way (``stop_at``,
    as SIGINT/SIGTERM do at the end of the running episode) or killed after a checkpoint
    (SIGKILL) and resumed gives the episodes, λ, losses and log rows of a straight run,
    bit for bit. --resume takes the recorded train weights / pid start; another value, a
    changed config field, or a directory without a run is one line and exit 2."""
    import argparse
    import os
    import subprocess
    import sys

    from continuous.cli.train import add_arguments, build_config
    from continuous.flat import train_td3_lagrangian

    flags = [*TINY, "--checkpoint_every", "100", "--pid.lambda_init", "1"]
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    cfg, _ = build_config(parser.parse_args(["--preset", "smoke", "--out", "x", *flags]))
    kw = dict(train_weights=[1.0, 10.0, 0.0, 0.0], pid_start=60)
    straight = train_td3_lagrangian(cfg, tmp_path / "a", **kw)
    part = train_td3_lagrangian(cfg, tmp_path / "b", stop_at=130, **kw)
    assert part["status"] == "interrupted" and 130 <= part["steps"] < 300
    assert not (tmp_path / "b" / "result.json").exists()
    resumed = train_td3_lagrangian(cfg, tmp_path / "b", resume=True)  # recorded kw
    for k in ("returns", "costs", "final_lambda", "episodes", "steps"):
        assert resumed[k] == straight[k], k
    assert resumed["status"] == "done"
    assert _flat_rows(tmp_path / "b") == _flat_rows(tmp_path / "a")

    # SIGKILL right after the first periodic checkpoint, then `--resume` on the CLI
    cli = ["continuous", "baseline", "td3-lagrangian", "--preset", "smoke", "--seed", "0",
           *flags, "--train-weights", "1,10,0,0", "--pid-start", "60"]
    code = "import sys; from smorl.cli import main; sys.exit(main(sys.argv[1:]))"
    env = dict(os.environ, SMORL_FAULT="flat_episode:1")
    p = subprocess.run([sys.executable, "-c", code, *cli, "--out", str(tmp_path / "c")],
                       env=env, capture_output=True, text=True)
    assert p.returncode == -9, p.stderr
    assert not (tmp_path / "c" / "result.json").exists()
    assert main(["continuous", "baseline", "td3-lagrangian", "--resume", "--no-progress",
                 "--out", str(tmp_path / "c")]) == 0
    res = json.loads((tmp_path / "c" / "result.json").read_text())
    assert res["returns"] == straight["returns"] and res["costs"] == straight["costs"]
    assert _flat_rows(tmp_path / "c") == _flat_rows(tmp_path / "a")

    resume = ["continuous", "baseline", "td3-lagrangian", "--resume", "--out"]
    assert main([*resume, str(tmp_path / "b"), "--pid-start", "0"]) == 2
    assert main([*resume, str(tmp_path / "b"), "--train-weights", "1,0"]) == 2
    assert main([*resume, str(tmp_path / "b"), "--td3.batch_size", "32"]) == 2
    assert main([*resume, str(tmp_path / "nothing")]) == 2
    assert not (tmp_path / "nothing").exists()
    # a longer budget on resume continues the run and is recorded in baseline.json
    assert main([*resume, str(tmp_path / "c"), "--stage3_steps", "220", "--no-progress"]) == 0
    longer = json.loads((tmp_path / "c" / "result.json").read_text())
    assert longer["steps"] == 400 and longer["returns"][:len(res["returns"])] == res["returns"]
    assert json.loads((tmp_path / "c" / "baseline.json").read_text())["total_steps"] == 400
    # a finished run resumed is already done: nothing changes
    before = (tmp_path / "b" / "result.json").read_text()
    assert main([*resume, str(tmp_path / "b")]) == 0
    assert (tmp_path / "b" / "result.json").read_text() == before


# ---------------------------------------------------------------- near/far switching rule


def _near_point_env():
    """The tiny env with a ``near_obstacles`` that flips every 2 cm of x (shifted by the
    margin), so a rule that switched at every step, or ignored the margin, would differ."""
    import gymnasium as gym

    from continuous.testing import VectorPointEnv

    class NearPoint(VectorPointEnv):
        def near_obstacles(self, xy, margin=0.0):
            return np.floor((np.asarray(xy, float)[..., 0] + margin) * 50) % 2 == 0

    return gym.wrappers.TimeLimit(NearPoint(), max_episode_steps=50)


def test_near_far_rule_matches_a_direct_rollout_that_switches_at_decisions(trained_run):
    """Each rule takes z_near at the meta-policy's decision times (every meta.K steps) where
    the env's near_obstacles(xy, margin) holds, else z_far, and holds it until the next
    decision; one plain episode loop gives the same episodes and share of near decisions.
    A rule (z, z) is the fixed z, episode for episode."""
    import torch

    from continuous.baselines import evaluate_fixed_z, evaluate_near_far
    from continuous.evaluate import load_learners
    from continuous.td3 import policy

    zn = np.array([[1.0, 0.5, 0.0, 1.0], [0.0, 1.0, 1.0, 0.0]], np.float32)
    zf = np.array([[0.0, 1.0, 1.0, 0.0], [0.0, 1.0, 1.0, 0.0]], np.float32)
    got = evaluate_near_far(trained_run, zn, zf, episodes=2, seed=4, margin=0.01,
                            env_fn=_near_point_env, stream=56)
    lr = load_learners(trained_run, env_fn=_near_point_env)
    cfg, actor = lr.cfg, lr.td3.actor
    w, k0 = np.asarray(cfg.meta.w_task), int(cfg.pid.cost_dims[0])
    near_count = decisions = 0
    for i in range(2):
        for ep in range(2):
            env = _near_point_env()
            obs, _ = env.reset(seed=int(np.random.SeedSequence([4, 56, ep]).generate_state(1)[0]))
            total, t = np.zeros(4), 0
            while True:
                if t % cfg.meta.K == 0:
                    near = bool(env.unwrapped.near_obstacles(obs[:2], 0.01))
                    z = zn[i] if near else zf[i]
                    near_count += near
                    decisions += 1
                with torch.no_grad():
                    a = policy(actor, torch.as_tensor(obs, dtype=torch.float32).view(1, -1),
                               torch.as_tensor(z).view(1, -1))[0].numpy()
                obs, r, term, trunc, _ = env.step(a.astype(np.float32))
                total += r
                t += 1
                if term or trunc:
                    break
            assert got["per_episode"]["task_return"][i, ep] == pytest.approx(total @ w)
            assert got["per_episode"]["cost"][i, ep] == pytest.approx(-total[k0])
    assert 0 < near_count < decisions
    assert got["near_fraction"] == pytest.approx(near_count / decisions)
    assert got["K"] == cfg.meta.K and got["margin"] == 0.01
    # deciding every step differs (the 2 cm stripes change within an option)
    fine = evaluate_near_far(trained_run, zn, zf, episodes=2, seed=4, margin=0.01,
                             env_fn=_near_point_env, stream=56, every=1)
    assert fine["K"] == 1 and fine["near_fraction"] != got["near_fraction"]
    fixed = evaluate_fixed_z(trained_run, zf[1:], episodes=2, seed=4, stream=56,
                             env_fn=_near_point_env)
    np.testing.assert_array_equal(got["per_episode"]["task_return"][1],
                                  fixed["per_episode"]["task_return"][0])
    np.testing.assert_array_equal(got["per_episode"]["cost"][1], fixed["per_episode"]["cost"][0])


def test_near_far_candidates_pair_the_safe_best_with_the_fast_best():
    from continuous.baselines import near_far_candidates

    table = [{"z": [float(i), 0.0], "task_return": r, "cost": c}
             for i, (r, c) in enumerate([(10, 1), (30, 5), (20, 2), (5, 0), (40, 9)])]
    Zn, Zf = near_far_candidates(table, b=2.0, near_top=2, far_top=2)
    # near: the 2 best returns with cost <= 2 (z2, z0); far: the 2 best at any cost (z4, z1)
    assert Zn[:, 0].tolist() == [2, 2, 0, 0] and Zf[:, 0].tolist() == [4, 1, 4, 1]
    Zn, Zf = near_far_candidates(table, b=-1.0, near_top=1, far_top=1)
    assert Zn[:, 0].tolist() == [3] and Zf[:, 0].tolist() == [4]  # none feasible: least costly
    # far from the feasible pool: the same list, so the fixed z (z2, z2), (z0, z0) are rules
    Zn, Zf = near_far_candidates(table, b=2.0, near_top=2, far_top=2, far_pool="feasible")
    assert Zn[:, 0].tolist() == [2, 2, 0, 0] and Zf[:, 0].tolist() == [2, 0, 2, 0]


def test_near_far_cli_checks_its_inputs(trained_run, tmp_path, capsys):
    """near-far refuses, in one line with exit 2 and nothing written: an env without
    near_obstacles (the tiny env), a fixed_z.json of another low level or unreadable, and
    bad numbers."""
    fz = tmp_path / "fz"
    main(["continuous", "baseline", "fixed-z", str(trained_run), "--zgrid", "2",
          "--episodes", "1", "--out", str(fz)])
    base = ["continuous", "baseline", "near-far", str(trained_run), "--fixed",
            str(fz / "fixed_z.json"), "--near-top", "1", "--far-top", "1", "--episodes", "1",
            "--confirm", "1", "--test", "1", "--out", str(tmp_path / "nf")]
    capsys.readouterr()
    assert main(base) == 2
    assert "near_obstacles" in capsys.readouterr().err
    other = json.loads((fz / "fixed_z.json").read_text())
    other["checkpoint"] = str(tmp_path / "elsewhere")
    (tmp_path / "other.json").write_text(json.dumps(other))
    (tmp_path / "junk.json").write_text("{")
    for bad in (["--fixed", str(tmp_path / "other.json")], ["--fixed", str(tmp_path / "junk.json")],
                ["--near-top", "0"], ["--margin", "-1"], ["--margin", "nan"], ["--test", "-1"],
                ["--every", "0"]):
        assert main([*base, *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "Traceback" not in err[0]
    assert not (tmp_path / "nf").exists()


def test_a_search_measures_one_checkpoint_while_newer_ones_arrive(trained_run, tmp_path,
                                                                  monkeypatch):
    """Search, confirmation and test of a fixed-z (or near/far) search all load the
    checkpoint that measured the search, even when the run writes a newer one in between
    (training still going on); a checkpoint of another run, or a damaged one, is one line."""
    import shutil

    import continuous.evaluate as ev
    from continuous import checkpoint as ckpt
    from continuous.baselines import (
        best_fixed_z,
        confirm_fixed_z,
        evaluate_fixed_z,
        near_far_search,
    )

    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    Z = np.array([[1, 0, 1, 1], [1, 1, 1, 1], [0.5, 1, 0, 1]], np.float32)
    res = evaluate_fixed_z(run, Z, episodes=1)
    first = Path(res["checkpoint"])
    tensors, arrays, meta = ckpt.load_checkpoint(first)
    newer = ckpt.save_checkpoint(run, int(meta["global_step"]) + 1, tensors, arrays, meta,
                                 keep=10)
    assert ckpt.latest_checkpoint(run) == newer != first
    loaded = []
    real = ev.load_learners

    def spy(*args, **kw):
        got = real(*args, **kw)
        loaded.append(Path(got.path))
        return got

    monkeypatch.setattr(ev, "load_learners", spy)
    confirm_fixed_z(run, res, best_fixed_z(res), top=2, episodes=2, test=2, b=1e9)
    assert len(loaded) == 2 and set(loaded) == {first}
    loaded.clear()
    near_far_search(run, Z[:2], Z[1:], episodes=1, confirm=1, top=1, test=1,
                    env_fn=_near_point_env, checkpoint=first)
    assert len(loaded) >= 2 and set(loaded) == {first}  # + the test when one is feasible
    loaded.clear()
    near_far_search(run, Z[:2], Z[1:], episodes=1, confirm=1, top=1, test=1,
                    env_fn=_near_point_env)
    assert set(loaded) == {newer}  # unpinned: the newest when the search starts
    with pytest.raises(InputError, match="not a checkpoint of"):
        evaluate_fixed_z(trained_run, Z, episodes=1, checkpoint=newer)
    (newer / "arrays.npz").write_bytes(b"damaged")
    with pytest.raises(InputError, match=r"arrays\.npz"):
        evaluate_fixed_z(run, Z, episodes=1, checkpoint=newer)


def test_fixed_z_table_has_vector_returns_and_front_reads_it(trained_run, tmp_path, capsys):
    """Every fixed-z row carries the per-channel mean return and its 95 % interval; their
    task-weighted sum is the row's task return; ``continuous front`` gives the
    non-dominated rows, the hypervolume above the stated reference and the EU."""
    from continuous.cli.front import simplex_lattice
    from smorl.pareto import hypervolume, pareto_mask

    out = tmp_path / "fz"
    main(["continuous", "baseline", "fixed-z", str(trained_run), "--zgrid", "2",
          "--episodes", "3", "--out", str(out)])
    data = json.loads((out / "fixed_z.json").read_text())
    V = np.array([r["vector_return"] for r in data["table"]])
    assert V.shape == (16, len(data["reward_names"]))
    cfg = json.loads((trained_run / "config.json").read_text())
    w = np.array(cfg["meta"]["w_task"])
    np.testing.assert_allclose(V @ w, [r["task_return"] for r in data["table"]], atol=1e-9)
    for r in data["table"]:
        lo, hi = np.array(r["vector_return_ci"])
        assert np.all(lo <= np.array(r["vector_return"]) + 1e-12)
        assert np.all(np.array(r["vector_return"]) <= hi + 1e-12)
    capsys.readouterr()
    res_path = tmp_path / "front.json"
    ref = ",".join(str(x) for x in V.min(axis=0) - 1.0)
    assert main(["continuous", "front", str(out / "fixed_z.json"), f"--reference={ref}",
                 "--json", str(res_path)]) == 0
    res = json.loads(res_path.read_text())
    keep = np.nonzero(pareto_mask(V))[0]
    assert [r["index"] for r in res["non_dominated"]] == keep.tolist()
    assert res["hypervolume"] == pytest.approx(hypervolume(V[keep], V.min(axis=0) - 1.0))
    W = simplex_lattice(V.shape[1], 4)
    assert res["expected_utility"] == pytest.approx(np.mean(np.max(W @ V.T, axis=1)))


def test_front_refuses_other_json(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"task_return": 1.0}))
    assert main(["continuous", "front", str(bad)]) == 2
    bad.write_text("{broken")
    assert main(["continuous", "front", str(bad)]) == 2
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"table": [{"z": [0, 1], "task_return": 1.0, "cost": 0.0}]}))
    assert main(["continuous", "front", str(old)]) == 2
    assert main(["continuous", "front", str(tmp_path / "missing.json")]) == 2
