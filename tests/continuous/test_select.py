"""The deployable policy: Stage-3 snapshots, the selection rule, ``select`` and ``eval``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from continuous.policies import list_policies, policy_dir
from continuous.select import (
    EXIT_NO_FEASIBLE,
    Candidate,
    choose,
    cost_ucb,
    read_selection,
    select_policy,
    selection_seeds,
)
from continuous.trainer import train
from smorl.cli import main
from smorl.errors import InputError
from tests.continuous.test_trainer import tiny


def _cand(step, actor, ret, cost, ucb):
    z = np.zeros(3)
    return Candidate(step, actor, f"policy-{step}.pt", ret, cost, ucb, z, z, np.zeros((3, 2)))


def test_rule_picks_the_best_return_whose_ucb_is_within_b():
    cands = [_cand(100, "online", 9.0, 1.9, 2.3),  # best return but UCB above b
             _cand(100, "averaged", 7.0, 1.5, 1.9),
             _cand(200, "online", 8.0, 1.8, 1.99),  # the pick
             _cand(200, "averaged", 8.0, 1.9, 2.01)]
    assert choose(cands, 2.0) == (2, True)


def test_rule_breaks_ties_by_cost_then_later_step():
    cands = [_cand(100, "online", 8.0, 1.6, 1.9), _cand(200, "online", 8.0, 1.5, 1.9),
             _cand(300, "online", 8.0, 1.5, 1.9)]
    assert choose(cands, 2.0) == (2, True)


def test_rule_reports_infeasibility_with_the_lowest_cost():
    cands = [_cand(100, "online", 9.0, 2.6, 2.9), _cand(200, "averaged", 5.0, 2.2, 2.4),
             _cand(300, "online", 6.0, 2.4, 2.5)]
    assert choose(cands, 2.0) == (1, False)


def test_cost_ucb_is_the_one_sided_t_bound():
    c = np.array([1.0, 2.0, 4.0, 3.0, 2.5])
    want = c.mean() + stats.t.ppf(0.95, 4) * c.std(ddof=1) / np.sqrt(5)
    assert cost_ucb(c, 0.95) == pytest.approx(want, rel=1e-12)
    assert cost_ucb(np.array([1.0]), 0.95) == float("inf")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("sel") / "run"
    cfg = tiny(checkpoint_every=40)
    assert train(cfg, d).status == "done"
    return cfg, d


def test_stage3_snapshots_are_written_and_indexed(run):
    cfg, d = run
    snaps = list_policies(d)
    s3 = cfg.stage1_steps + cfg.stage2_steps
    assert len(snaps) >= 3
    assert all(e["step"] >= s3 for e in snaps)
    assert snaps[-1]["step"] == cfg.stage1_steps + cfg.stage2_steps + cfg.stage3_steps


def test_snapshots_of_a_resumed_run_hold_identical_networks(tmp_path):
    import torch

    from continuous.policies import load_policy

    cfg = tiny(checkpoint_every=40)
    a, b = tmp_path / "a", tmp_path / "b"
    assert train(cfg, a).status == "done"
    assert train(cfg, b, stop_at=cfg.stage1_steps + cfg.stage2_steps + 50).status == "interrupted"
    assert train(cfg, b, resume=True).status == "done"
    ea, eb = list_policies(a), list_policies(b)
    assert [e["step"] for e in ea] == [e["step"] for e in eb]
    for x, y in zip(ea, eb):  # torch.save's bytes carry a random id: compare the tensors
        ta, tb = load_policy(a, x), load_policy(b, y)
        for part in ("td3", "meta"):
            for net, sd in ta[part].items():
                if isinstance(sd, dict):
                    for k, v in sd.items():
                        if torch.is_tensor(v):
                            assert torch.equal(v, tb[part][net][k]), (x["step"], part, net, k)


def test_selection_seeds_avoid_training_seeds(run):
    from continuous.runtime import episode_seed

    cfg, _ = run
    seeds = selection_seeds(cfg, 30, 0, 500)
    assert len(set(seeds)) == 30
    assert not set(seeds) & {episode_seed(cfg.seed, e) for e in range(501)}


def test_select_writes_the_choice_and_eval_uses_it(run, tmp_path):
    _, d = run
    rc = main(["continuous", "select", str(d), "--last", "2", "--episodes", "4"])
    sel = read_selection(d)
    assert rc == (0 if sel["feasible"] else EXIT_NO_FEASIBLE)
    assert len(sel["candidates"]) in (2, 4)  # online (+ averaged where kept) per snapshot
    steps = [e["step"] for e in list_policies(d)][-2:]
    assert {c["step"] for c in sel["candidates"]} == set(steps)
    i, feas = choose([_cand(c["step"], c["actor"], c["task_return"], c["cost"], c["cost_ucb"])
                      for c in sel["candidates"]], sel["threshold"])
    assert feas == sel["feasible"]
    assert (sel["candidates"][i]["step"], sel["candidates"][i]["actor"]) == (
        sel["selected"]["step"], sel["selected"]["actor"])
    assert (policy_dir(d) / "selected.pt").exists()
    out = tmp_path / "e.json"
    assert main(["continuous", "eval", str(d), "--episodes", "2", "--json", str(out)]) == 0
    js = json.loads(out.read_text())
    assert js["policy"] == "selected" and js["step"] == sel["selected"]["step"]
    assert js["actor"] == sel["selected"]["actor"]
    vr = js["vector_return"]
    assert len(vr["mean"]) == len(vr["reward_names"]) == len(js["per_episode"]["vector_return"][0])
    assert np.all(np.array(vr["ci_low"]) <= np.array(vr["mean"]) + 1e-12)


def test_select_is_deterministic(run):
    _, d = run
    a = select_policy(d, last=1, episodes=3, write=False)
    b = select_policy(d, last=1, episodes=3, write=False)
    assert a["candidates"] == b["candidates"]


def test_infeasible_selection_exits_5_with_the_lowest_cost(run):
    _, d = run
    rc = main(["continuous", "select", str(d), "--last", "2", "--episodes", "3",
               "--threshold", "-1"])  # no policy has a negative cost
    sel = read_selection(d)
    assert rc == EXIT_NO_FEASIBLE == 5 and sel["feasible"] is False
    low = min(sel["candidates"], key=lambda c: c["cost"])
    assert sel["selected"]["cost"] == low["cost"]


def test_select_without_stage3_or_damaged_index_exits_2(tmp_path):
    cfg = tiny()
    d = tmp_path / "early"
    assert train(cfg, d, stop_at=cfg.stage1_steps + 40).status == "interrupted"
    assert main(["continuous", "select", str(d), "--episodes", "3"]) == 2
    assert not (d / "selection.json").exists()
    policy_dir(d).mkdir(exist_ok=True)
    (policy_dir(d) / "index.json").write_text("{not json")
    assert main(["continuous", "select", str(d), "--episodes", "3"]) == 2
    assert not (d / "selection.json").exists()
    assert main(["continuous", "select", str(tmp_path / "missing"), "--episodes", "3"]) == 2


@pytest.mark.parametrize("flag", [["--last", "0"], ["--episodes", "1"], ["--level", "1.0"]])
def test_bad_select_flags_exit_2(run, flag):
    _, d = run
    assert main(["continuous", "select", str(d), *flag]) == 2


def test_train_ends_with_selection_summary_and_status(tmp_path, capsys):
    cfg = tiny(checkpoint_every=40, select_episodes=3, select_last=2)
    d = tmp_path / "run"
    res = train(cfg, d)
    assert res.status == "done" and "selected step" in res.message
    sel = read_selection(d)
    assert sel["episodes"] == 3 and len({c["step"] for c in sel["candidates"]}) == 2
    summ = json.loads((d / "summary.json").read_text())
    assert summ["state"] == "done" and [s["stage"] for s in summ["stages"]] == [1, 2, 3]
    assert [s["steps"] for s in summ["stages"]] == [cfg.stage1_steps, cfg.stage2_steps,
                                                     cfg.stage3_steps]
    assert summ["selected"]["step"] == sel["selected"]["step"]
    assert "lambda_end" in summ["stages"][2]
    capsys.readouterr()
    out = tmp_path / "status.json"
    assert main(["continuous", "status", str(d), "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "stage 3" in printed and "selected policy: step" in printed
    assert json.loads(out.read_text())["selected"] == summ["selected"]


def test_status_of_a_run_in_progress_and_of_no_run(tmp_path, capsys):
    cfg = tiny()
    d = tmp_path / "run"
    assert train(cfg, d, stop_at=cfg.stage1_steps + 40).status == "interrupted"
    summ = json.loads((d / "summary.json").read_text())
    assert summ["state"] == "interrupted" and summ["selected"] is None
    assert main(["continuous", "status", str(d)]) == 0
    assert "in progress" in capsys.readouterr().out
    assert main(["continuous", "status", str(tmp_path / "nothing")]) == 2


def test_select_fields_are_validated():
    from continuous.config import validate

    with pytest.raises(InputError):
        validate(tiny(select_episodes=1))
    with pytest.raises(InputError):
        validate(tiny(select_last=0))
