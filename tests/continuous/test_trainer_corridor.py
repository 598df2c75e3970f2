"""The trainer on the real corridor env (tiny budgets): end to end and exact mid-episode resume."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from continuous.checkpoint import latest_checkpoint, load_checkpoint
from continuous.config import MetaConfig, TD3Config, TrainConfig, corridor_pid

gym = pytest.importorskip("gymnasium")


def _corridor_available() -> bool:
    import continuous

    try:
        gym.make(continuous.ENV_ID, disable_env_checker=True).close()
        return True
    except Exception:
        return False


pytestmark = pytest.mark.skipif(not _corridor_available(), reason="corridor env unavailable")


def corridor_tiny(**kw) -> TrainConfig:
    base = TrainConfig(
        stage1_steps=150, stage2_steps=100, stage3_steps=50, log_every=50,
        checkpoint_every=100, torch_threads=1, progress=False, tensorboard=False,
        td3=TD3Config(hidden=(16, 16), batch_size=8, n_relabel=2, buffer_size=1000,
                      learning_starts=50),
        meta=MetaConfig(hidden=(16, 16), batch_size=8, buffer_size=500, learning_starts=4),
        pid=corridor_pid(),
    )
    return replace(base, **kw)


def test_corridor_resume_mid_episode_is_exact(tmp_path):
    from continuous.trainer import train

    cfg = corridor_tiny()
    a, b = tmp_path / "a", tmp_path / "b"
    assert train(cfg, a).status == "done"
    r = train(cfg, b, stop_at=203)  # inside the first 1000-step episode
    assert r.status == "interrupted"
    _, arrays, meta = load_checkpoint(latest_checkpoint(b))
    assert not meta["need_reset"] and len(arrays["ep_actions"]) == meta["global_step"]
    assert train(cfg, b, resume=True).status == "done"
    ta, aa, _ = load_checkpoint(latest_checkpoint(a))
    tb, ab, _ = load_checkpoint(latest_checkpoint(b))
    for part in ("td3", "meta"):
        for k, v in ta[part]["critic"].items():
            assert torch.equal(v, tb[part]["critic"][k]), (part, k)
        for k, v in ta[part]["actor"].items():
            assert torch.equal(v, tb[part]["actor"][k]), (part, k)
    np.testing.assert_array_equal(aa["obs"], ab["obs"])
    np.testing.assert_array_equal(aa["ll/obs"], ab["ll/obs"])


def test_corridor_cli_smoke_and_eval(tmp_path):
    from smorl.cli import main

    out = tmp_path / "run"
    assert main(["continuous", "train", "--preset", "smoke", "--out", str(out),
                 "--stage1_steps", "150", "--stage2_steps", "100", "--stage3_steps", "50",
                 "--td3.learning_starts", "50", "--meta.learning_starts", "5",
                 "--td3.hidden", "16,16", "--meta.hidden", "16,16", "--no-progress"]) == 0
    js = tmp_path / "e.json"
    assert main(["continuous", "eval", str(out), "--episodes", "1", "--json", str(js)]) == 0
    res = json.loads(js.read_text())
    z = np.load(tmp_path / "e_z.npz")
    assert z["obs"].shape == (200, 70) and z["z"].shape == (200, 4)  # 1000 steps / K = 5
    assert res["cost"] >= 0 and len(res["per_episode"]["entropy"]) == 1
