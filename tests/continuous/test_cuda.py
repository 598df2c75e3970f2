"""The CUDA path (skipped on machines without a GPU).

A run trained with ``device = cuda`` must finish, checkpoint, resume and evaluate on the
CPU; one TD3 update on the GPU must agree with the same update on the CPU to float
rounding; and lockstep batches must run on the GPU.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from continuous import checkpoint as ckpt
from continuous.config import TD3Config
from continuous.td3 import TD3Batch, make_td3, td3_update
from tests.continuous.test_trainer import tiny

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")

#: GPU vs CPU agreement of one update (TF32 is off in the test; fp32 reductions differ
#: in order only).
CUDA_RTOL = 1e-4


def test_one_td3_update_on_the_gpu_matches_the_cpu():
    torch.backends.cuda.matmul.allow_tf32 = False
    cfg = TD3Config(hidden=(32, 32), batch_size=16, n_relabel=2, policy_delay=1)
    g = torch.Generator().manual_seed(0)
    batch = TD3Batch(torch.randn(16, 8, generator=g), torch.rand(16, 4, generator=g),
                     torch.rand(16, 2, generator=g) * 2 - 1, torch.randn(16, 4, generator=g),
                     torch.randn(16, 8, generator=g), torch.zeros(16))
    extra = torch.rand(16, 2, 4, generator=g)
    cpu = make_td3(8, 4, 2, cfg, torch.Generator().manual_seed(1), "cpu")
    gpu = make_td3(8, 4, 2, cfg, torch.Generator().manual_seed(1), "cuda")
    # the same target-policy noise on both devices: it is drawn from each device's own
    # generator, so it is zeroed here
    cfg = replace(cfg, policy_noise=0.0)
    info_c = td3_update(cpu, batch, extra, cfg, torch.Generator().manual_seed(2))
    info_g = td3_update(gpu, TD3Batch(*(x.cuda() for x in batch)), extra.cuda(), cfg,
                        torch.Generator(device="cuda").manual_seed(2))
    assert info_g["critic_loss"] == pytest.approx(info_c["critic_loss"], rel=CUDA_RTOL)
    assert info_g["actor_loss"] == pytest.approx(info_c["actor_loss"], rel=CUDA_RTOL)
    for a, b in zip(cpu.critic.parameters(), gpu.critic.parameters()):
        np.testing.assert_allclose(b.detach().cpu().numpy(), a.detach().numpy(),
                                   rtol=CUDA_RTOL, atol=1e-6)


def test_a_cuda_run_resumes_and_evaluates_on_the_cpu(tmp_path):
    from continuous.evaluate import evaluate
    from continuous.trainer import train

    cfg = tiny(device="cuda")
    r = train(cfg, tmp_path / "run", stop_at=200)
    assert r.status == "interrupted"
    assert train(cfg, tmp_path / "run", resume=True).status == "done"
    tensors = ckpt.load_checkpoint(ckpt.latest_checkpoint(tmp_path / "run"),
                                   map_location="cpu")[0]
    assert all(torch.isfinite(v).all() for v in tensors["td3"]["actor"].values())
    summary, _ = evaluate(tmp_path / "run", episodes=2, device="cpu")
    assert np.isfinite(summary["task_return"])


def test_lockstep_batch_on_the_gpu(tmp_path):
    from continuous.lockstep import train_batch

    cfgs = [tiny(seed=s, device="cuda") for s in (0, 1)]
    res = train_batch(cfgs, [tmp_path / "a", tmp_path / "b"])
    assert [x.status for x in res] == ["done", "done"]
