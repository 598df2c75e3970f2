"""Runs trained in lockstep (``continuous.lockstep``): each run is the run trained alone."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from continuous import checkpoint as ckpt
from continuous.config import MetaConfig, TD3Config
from continuous.lockstep import train_batch
from continuous.trainer import train
from tests.continuous.test_trainer import _assert_same_state, tiny


def _same(a, b) -> None:
    _assert_same_state(a, b)
    ta = ckpt.load_checkpoint(ckpt.latest_checkpoint(a))[0]["td3"]
    tb = ckpt.load_checkpoint(ckpt.latest_checkpoint(b))[0]["td3"]
    for net in ("actor_target", "critic_target"):
        for k, v in ta[net].items():
            assert torch.equal(v, tb[net][k]), (net, k)
    assert int(ta["n_updates"]) == int(tb["n_updates"])


def _cfgs(seeds, **kw):
    return [tiny(seed=s, **kw) for s in seeds]


def test_changing_one_runs_seed_leaves_the_others_bit_identical(tmp_path):
    a = train_batch(_cfgs((0, 1, 2)), [tmp_path / f"a{i}" for i in range(3)])
    b = train_batch(_cfgs((0, 7, 2)), [tmp_path / f"b{i}" for i in range(3)])
    assert [r.status for r in a + b] == ["done"] * 6
    _same(tmp_path / "a0", tmp_path / "b0")
    _same(tmp_path / "a2", tmp_path / "b2")
    with pytest.raises(AssertionError):  # the changed run really is another run
        _same(tmp_path / "a1", tmp_path / "b1")


def test_a_batched_run_equals_the_run_trained_alone(tmp_path):
    """On this CPU build the batched matrix products round as the unbatched ones do, so a
    run's numbers do not even depend on being batched (networks, Adam moments, buffers,
    random streams and every log row)."""
    cfgs = _cfgs((0, 1), meta=replace(tiny().meta, alpha=0.5))
    cfgs[1] = replace(cfgs[1], meta=replace(cfgs[1].meta, alpha=0.1, K=3))  # may differ
    res = train_batch(cfgs, [tmp_path / "b0", tmp_path / "b1"])
    assert [r.status for r in res] == ["done", "done"]
    for i, cfg in enumerate(cfgs):
        assert train(cfg, tmp_path / f"alone{i}").status == "done"
        _same(tmp_path / f"b{i}", tmp_path / f"alone{i}")


def test_batch_interrupted_at_different_decisions_resumes_exactly(tmp_path):
    """K = 3 and K = 5 stop at different decision boundaries: the run still training
    continues alone (the ensemble is rebuilt), and on resume the two runs, now at
    different steps, are trained as two groups. Each ends as if never interrupted."""
    cfgs = _cfgs((0, 1))
    cfgs = [replace(c, meta=replace(c.meta, K=k)) for c, k in zip(cfgs, (3, 5))]
    dirs = [tmp_path / "r0", tmp_path / "r1"]
    res = train_batch(cfgs, dirs, stop_at=203)  # inside Stage 2
    assert [r.status for r in res] == ["interrupted"] * 2
    assert res[0].step != res[1].step
    res = train_batch(cfgs, dirs, resume=True)
    assert [r.status for r in res] == ["done", "done"]
    for i, cfg in enumerate(cfgs):
        assert train(cfg, tmp_path / f"alone{i}").status == "done"
        _same(dirs[i], tmp_path / f"alone{i}")


def test_runs_with_other_low_level_settings_train_as_separate_groups(tmp_path):
    cfgs = _cfgs((0, 1))
    cfgs[1] = replace(cfgs[1], td3=replace(cfgs[1].td3, batch_size=16))
    res = train_batch(cfgs, [tmp_path / "g0", tmp_path / "g1"])
    assert [r.status for r in res] == ["done", "done"]
    assert train(cfgs[1], tmp_path / "alone").status == "done"
    _same(tmp_path / "g1", tmp_path / "alone")


def test_batch_refuses_two_runs_in_one_directory(tmp_path):
    from smorl.errors import InputError

    with pytest.raises(InputError, match="share a directory"):
        train_batch(_cfgs((0, 1)), [tmp_path / "x", tmp_path / "x"])


def test_batch_refuses_runs_whose_meta_policy_reads_the_low_level_critic(tmp_path):
    from smorl.errors import InputError

    cfgs = [tiny(seed=s, meta=replace(tiny().meta, critic="low_level")) for s in (0, 1)]
    with pytest.raises(InputError, match="low_level"):
        train_batch(cfgs, [tmp_path / "a", tmp_path / "b"])


def test_tiny_configs_differ_only_where_batches_allow():
    # the test configs above must vary only fields outside SHARED_FIELDS (or be grouped)
    from continuous.lockstep import batch_key

    a, b = tiny(seed=0), tiny(seed=5, meta=MetaConfig(hidden=(16, 16), alpha=0.1))
    assert batch_key(a) == batch_key(b)
    assert batch_key(a) != batch_key(replace(a, td3=TD3Config(hidden=(8, 8))))
