"""TD3 low level: twin-min on the scalarised value, relabelled targets, delayed actor."""

from __future__ import annotations

import numpy as np
import torch

from continuous.config import TD3Config
from continuous.td3 import (
    TD3Batch,
    make_td3,
    policy,
    relabel,
    td3_update,
    twin_min_vector,
    vector_target,
)

OBS, D, A = 5, 4, 2


def _state(cfg: TD3Config | None = None, seed: int = 0):
    cfg = cfg or TD3Config(hidden=(8, 8))
    return make_td3(OBS, D, A, cfg, torch.Generator().manual_seed(seed)), cfg


def _batch(B: int, seed: int = 1) -> TD3Batch:
    g = torch.Generator().manual_seed(seed)
    return TD3Batch(torch.randn(B, OBS, generator=g), torch.rand(B, D, generator=g),
                    torch.rand(B, A, generator=g) * 2 - 1, torch.randn(B, D, generator=g),
                    torch.randn(B, OBS, generator=g), torch.zeros(B))


def _constant_critic(critic, values):
    """Zero every weight and set the output bias of member i to values[i]: ψ_i ≡ values[i]."""
    with torch.no_grad():
        for w, b in critic._layers:
            w.zero_()
            b.zero_()
        critic._layers[-1][1][:, 0, :] = torch.tensor(values, dtype=torch.float32)


def test_twin_min_picks_lower_scalarised_critic_and_keeps_its_vector():
    q = torch.tensor([[[1.0, 0.0], [0.0, 3.0], [0.0, 0.0]],
                      [[0.0, 2.0], [2.0, 0.0], [1.0, 1.0]]])
    z = torch.tensor([[1.0, 0.0], [0.5, 0.5], [1.0, 1.0]])
    # row 0: z·ψ = 1 vs 0 → critic 1, vector [0, 2] (not the elementwise min [0, 0])
    # row 1: 1.5 vs 1.0 → critic 1, [2, 0];  row 2: 0 vs 2 → critic 0, [0, 0]
    out = twin_min_vector(q, z)
    assert torch.equal(out, torch.tensor([[0.0, 2.0], [2.0, 0.0], [0.0, 0.0]]))


def test_vector_target_hand_derived_with_constant_critics():
    state, cfg = _state(TD3Config(hidden=(8, 8), gamma=0.9))
    _constant_critic(state.critic_target, [[1.0, 2.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0]])
    b = _batch(3)
    z = torch.tensor([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    b = b._replace(z=z, terminated=torch.tensor([0.0, 0.0, 1.0]))
    y = vector_target(state, b, cfg, torch.Generator().manual_seed(0))
    # z=e0: z·ψ0 = 1 < z·ψ1 = 2 → ψ0;  z=e1: 2 > 0 → ψ1;  row 2 terminated → y = r
    expect = b.rew.clone()
    expect[0] += 0.9 * torch.tensor([1.0, 2.0, 0.0, 0.0])
    expect[1] += 0.9 * torch.tensor([2.0, 0.0, 0.0, 0.0])
    torch.testing.assert_close(y, expect)


def test_relabelled_targets_equal_z_dot_vector_target():
    state, cfg = _state()
    b = _batch(3)
    extra = torch.rand(3, 2, D, generator=torch.Generator().manual_seed(5))
    pairs = relabel(b, extra)
    assert pairs.obs.shape == (9, OBS)
    for i in range(3):  # transition-major: rows 3i..3i+2 share transition i, first has own z
        assert torch.equal(pairs.z[3 * i], b.z[i])
        assert torch.equal(pairs.z[3 * i + 1 : 3 * i + 3], extra[i])
        assert torch.equal(pairs.rew[3 * i + 2], b.rew[i])
    y = vector_target(state, pairs, cfg, torch.Generator().manual_seed(3))
    # independent scalar computation with the same smoothing noise
    g = torch.Generator().manual_seed(3)
    noise = (torch.randn(pairs.act.shape, generator=g) * cfg.policy_noise).clamp(-0.5, 0.5)
    with torch.no_grad():
        a2 = (policy(state.actor_target, pairs.next_obs, pairs.z) + noise).clamp(-1, 1)
        q2 = state.critic_target(torch.cat([pairs.next_obs, pairs.z, a2], -1))
        scal_min = (q2 * pairs.z).sum(-1).min(0).values
    scalar = (pairs.z * pairs.rew).sum(-1) + cfg.gamma * scal_min
    torch.testing.assert_close((pairs.z * y).sum(-1), scalar)


def test_delayed_actor_and_targets():
    state, cfg = _state(TD3Config(hidden=(8, 8), policy_delay=2))
    a0 = [p.clone() for p in state.actor.parameters()]
    t0 = [p.clone() for p in state.critic_target.parameters()]
    c0 = [p.clone() for p in state.critic.parameters()]
    g = torch.Generator().manual_seed(0)
    extra = torch.rand(4, 1, D, generator=g)
    info = td3_update(state, _batch(4), extra, cfg, g)
    assert "actor_loss" not in info and np.isfinite(info["critic_loss"])
    assert all(torch.equal(a, p) for a, p in zip(a0, state.actor.parameters()))
    assert all(torch.equal(a, p) for a, p in zip(t0, state.critic_target.parameters()))
    assert not all(torch.equal(a, p) for a, p in zip(c0, state.critic.parameters()))
    info = td3_update(state, _batch(4), extra, cfg, g)
    assert "actor_loss" in info and state.n_updates == 2
    assert not all(torch.equal(a, p) for a, p in zip(a0, state.actor.parameters()))
    # polyak with tau: target moved by tau toward the online critic, exactly
    for t, old, online in zip(state.critic_target.parameters(), t0, state.critic.parameters()):
        torch.testing.assert_close(t, old + cfg.tau * (online - old))


def test_critic_loss_is_vector_mse_summed_over_twins():
    state, cfg = _state(TD3Config(hidden=(8, 8), gamma=0.5))
    _constant_critic(state.critic_target, [[0.0] * 4, [0.0] * 4])
    _constant_critic(state.critic, [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 2.0, 0.0]])
    b = _batch(2)._replace(rew=torch.zeros(2, D))
    info = td3_update(state, b, None, cfg, torch.Generator().manual_seed(0))
    # y = 0; ‖ψ0‖² = 1, ‖ψ1‖² = 4 → loss = 1 + 4
    assert abs(info["critic_loss"] - 5.0) < 1e-6


def test_bf16_autocast_update_close_to_fp32():
    losses = {}
    for bf16 in (False, True):
        state, cfg = _state(TD3Config(hidden=(32, 32), bf16=bf16))
        g = torch.Generator().manual_seed(0)
        info = td3_update(state, _batch(64), torch.rand(64, 3, D, generator=g), cfg, g)
        losses[bf16] = info["critic_loss"]
        assert all(p.dtype == torch.float32 for p in state.critic.parameters())
    assert abs(losses[True] - losses[False]) < 0.02 * losses[False]


def test_shared_state_forward_equals_repeated_pairs():
    from continuous.td3 import critic_values, relabel_shared

    state, cfg = _state()
    b = _batch(3)
    extra = torch.rand(3, 2, D, generator=torch.Generator().manual_seed(5))
    full, shared = relabel(b, extra), relabel_shared(b, extra)
    assert shared.obs.shape == (3, OBS) and shared.z.shape == (9, D)
    torch.testing.assert_close(policy(state.actor, shared.obs, shared.z),
                               policy(state.actor, full.obs, full.z))
    torch.testing.assert_close(critic_values(state.critic, shared.obs, shared.z, shared.act),
                               critic_values(state.critic, full.obs, full.z, full.act))
    y_full = vector_target(state, full, cfg, torch.Generator().manual_seed(3))
    y_shared = vector_target(state, shared, cfg, torch.Generator().manual_seed(3))
    torch.testing.assert_close(y_shared, y_full)
