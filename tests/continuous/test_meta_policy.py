"""Meta-policy: exact log-density on [0,1]^d, entropy, SMDP targets (termination vs truncation)."""

from __future__ import annotations

import math

import numpy as np
import torch
from scipy import stats

from continuous.config import MetaConfig
from continuous.meta_policy import (
    LOG_STD_MAX,
    LOG_STD_MIN,
    MetaBatch,
    actor_update_on,
    average_actor,
    gaussian_params,
    lagrangian_scalarise,
    log_prob_u,
    log_prob_z,
    make_meta,
    meta_critic,
    meta_target,
    meta_update,
    sample,
)

OBS, D = 3, 4


def _meta(d: int = D, **kw):
    cfg = MetaConfig(hidden=(8,), w_task=(1.0,) + (0.0,) * (d - 1), **kw)
    return make_meta(OBS, d, cfg, torch.Generator().manual_seed(0)), cfg


def test_log_density_matches_change_of_variables():
    # z = (1 + tanh u)/2, u ~ N(mu, s): p(z) = N(atanh(2z-1); mu, s) · 2 / (1 - (2z-1)^2)
    mu, s = 0.3, 0.7
    z = np.array([0.01, 0.2, 0.5, 0.77, 0.999])
    expect = stats.norm.logpdf(np.arctanh(2 * z - 1), mu, s) + np.log(2 / (1 - (2 * z - 1) ** 2))
    got = log_prob_z(torch.tensor(z).view(-1, 1), torch.full((5, 1), mu, dtype=torch.float64),
                     torch.full((5, 1), math.log(s), dtype=torch.float64), eps=1e-12)
    np.testing.assert_allclose(got.numpy(), expect, rtol=1e-10)
    # and it integrates to one on [0, 1] (midpoint rule)
    n = 200_000
    grid = (np.arange(n) + 0.5) / n
    dens = np.exp(log_prob_z(torch.tensor(grid).view(-1, 1),
                             torch.full((n, 1), mu, dtype=torch.float64),
                             torch.full((n, 1), math.log(s), dtype=torch.float64)).numpy())
    assert abs(dens.mean() - 1.0) < 1e-4


def test_samples_in_cube_and_log_prob_consistent():
    state, cfg = _meta()
    obs = torch.randn(64, OBS, generator=torch.Generator().manual_seed(1))
    z, logp = sample(state, obs, cfg, torch.Generator().manual_seed(2))
    assert z.shape == (64, D) and torch.all((z >= 0) & (z <= 1))
    mu, log_std = gaussian_params(state, obs, cfg)
    torch.testing.assert_close(log_prob_z(z, mu, log_std), logp, atol=2e-3, rtol=1e-4)
    assert torch.all(log_std >= LOG_STD_MIN) and torch.all(log_std <= LOG_STD_MAX)


def test_entropy_estimate_matches_numerical_integral():
    # 1-D: H = -∫ p log p; Monte Carlo of -log p(z) at samples converges to it
    mu, log_s = torch.tensor([[0.4]]), torch.tensor([[math.log(0.5)]])
    n = 200_000
    grid = torch.tensor((np.arange(n) + 0.5) / n).view(-1, 1)
    lp = log_prob_z(grid, mu.double().expand(n, 1), log_s.double().expand(n, 1))
    h_exact = float(-(lp.exp() * lp).mean())
    u = mu + log_s.exp() * torch.randn(100_000, 1, generator=torch.Generator().manual_seed(0))
    h_mc = float(-log_prob_u(u, mu.expand_as(u), log_s.expand_as(u)).mean())
    assert abs(h_mc - h_exact) < 0.01


def _constant_critic(critic, values):
    with torch.no_grad():
        for w, b in critic._layers:
            w.zero_()
            b.zero_()
        critic._layers[-1][1][:, 0, :] = torch.tensor(values, dtype=torch.float32)


def _three_decisions():
    """γ, returns, and a batch of a full option, a terminated and a truncated 2-step one."""
    ret = torch.tensor([[1.0, 2.0, 3.0, -1.0]] * 3)
    batch = MetaBatch(torch.zeros(3, OBS), torch.rand(3, D), ret,
                      steps=torch.tensor([5.0, 2.0, 2.0]),
                      terminated=torch.tensor([0.0, 1.0, 0.0]), next_obs=torch.zeros(3, OBS))
    return 0.9, ret, batch, torch.tensor([1.0, 0, 0, 0]), torch.tensor([2.0])


def test_smdp_target_termination_vs_truncation_and_lagrangian_twin_min():
    state, cfg = _meta()
    c0, c1 = [1.0, 0.0, 0.0, -1.0], [0.5, 0.0, 0.0, 0.0]
    _constant_critic(state.critic_target, [c0, c1])
    gamma, ret, batch, w, b = _three_decisions()
    g = torch.Generator().manual_seed(0)
    # λ = 0: J(c0) = 1 > J(c1) = 0.5 → bootstrap with c1
    y = meta_target(state, batch, cfg, gamma, w, [3], torch.tensor([0.0]), b, g)
    expect = ret.clone()
    expect[0] += gamma**5 * torch.tensor(c1)  # full option
    # row 1 terminated after 2 steps: no bootstrap
    expect[2] += gamma**2 * torch.tensor(c1)  # truncated after 2 steps: bootstrap γ^2
    torch.testing.assert_close(y, expect)
    # λ = 1: J = w·ψ − λ(−ψ_3 − b): J(c0) = 1 − (1 − 2) = 2, J(c1) = 0.5 + 2 = 2.5 → c0
    lam = torch.tensor([1.0])
    j = lagrangian_scalarise(torch.tensor([c0, c1]), w, [3], lam, b)
    torch.testing.assert_close(j, torch.tensor([2.0, 2.5]))
    y = meta_target(state, batch, cfg, gamma, w, [3], lam, b, g)
    torch.testing.assert_close(y[0], ret[0] + gamma**5 * torch.tensor(c0))


def test_mean_actor_reads_the_twins_average():
    # the actor: α·log ω − ½(J_0 + J_1) = 0.5·log ω − 2.5 with J = (3, 2)
    info, logp = _frozen_critic_actor_update(actor_q="mean")
    assert abs(info["actor_loss"] - float(0.5 * logp.mean() - 2.5)) < 1e-5


def _frozen_critic_actor_update(**kw):
    """One meta update with α = 0.5 and twin critics frozen at J ≡ 3 and J ≡ 2; returns its
    statistics and the log-densities of the actor's samples (re-drawn with a copy of the
    generator: the target draws first)."""
    state, cfg = _meta(alpha=0.5, critic_lr=0.0, **kw)
    _constant_critic(state.critic, [[3.0, 0, 0, 0], [2.0, 0, 0, 0]])
    batch = MetaBatch(torch.zeros(4, OBS), torch.rand(4, D), torch.zeros(4, D), torch.ones(4),
                      torch.zeros(4), torch.zeros(4, OBS))
    g, g2 = torch.Generator().manual_seed(7), torch.Generator().manual_seed(7)
    with torch.no_grad():
        sample(state, batch.next_obs, cfg, g2)
        _, logp = sample(state, batch.obs, cfg, g2)
    info = meta_update(state, batch, cfg, 0.9, torch.tensor([1.0, 0, 0, 0]), [3],
                       torch.tensor([0.0]), torch.tensor([2.0]), g)
    return info, logp


def test_actor_loss_hand_derived_and_update_runs():
    # critic frozen: J ≡ min(3, 2) = 2, so the actor loss is α·log ω(z|s) − 2 at its samples
    info, logp = _frozen_critic_actor_update()
    assert abs(info["actor_loss"] - float(0.5 * logp.mean() - 2.0)) < 1e-5
    assert abs(info["entropy"] + float(logp.mean())) < 1e-5


def test_actor_update_on_a_given_critic_is_hand_derived():
    # meta.critic = low_level: the actor climbs given twin values; here ψ_0 = (3, 0, 0, −z_0)
    # and ψ_1 = (2, 0, 0, 0) with λ = 10 on the cost dim 3 (b = 0.5):
    # J_0 = 3 − 10 (z_0 − 0.5), J_1 = 2 + 5, and the min is taken per sample
    state, cfg = _meta(alpha=0.5)
    obs = torch.zeros(4, OBS)

    def values(o, z):
        zero = torch.zeros_like(z[:, 0])
        q0 = torch.stack([torch.full_like(zero, 3.0), zero, zero, -z[:, 0]], -1)
        q1 = torch.stack([torch.full_like(zero, 2.0), zero, zero, zero], -1)
        return torch.stack([q0, q1])

    g, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    with torch.no_grad():
        z, logp = sample(state, obs, cfg, g2)
    j = torch.minimum(3.0 - 10.0 * (z[:, 0] - 0.5), torch.full_like(z[:, 0], 7.0))
    before = [p.detach().clone() for p in state.critic.parameters()]
    info = actor_update_on(state, obs, values, cfg, torch.tensor([1.0, 0, 0, 0]), [3],
                           torch.tensor([10.0]), torch.tensor([0.5]), g)
    assert abs(info["actor_loss"] - float((0.5 * logp - j).mean())) < 1e-5
    assert info["critic_loss"] == 0.0
    assert all(torch.equal(a, b) for a, b in zip(before, state.critic.parameters()))


def test_soft_backup_carries_the_entropy_to_go_in_an_extra_channel():
    # soft: critics have d + 1 outputs; y_h = γ^k (1 − δ)(h_targ(s', z') − α log ω(z'|s')),
    # the reward part of h is 0, and the twin-min is on J_λ + h
    state, cfg = _meta(alpha=0.7, backup="soft")
    assert state.critic.weights[-1].shape[-1] == D + 1
    c0, c1 = [1.0, 0.0, 0.0, -1.0, 0.2], [0.5, 0.0, 0.0, 0.0, 0.1]
    _constant_critic(state.critic_target, [c0, c1])
    gamma, ret, batch, w, b = _three_decisions()
    y = meta_target(state, batch, cfg, gamma, w, [3], torch.tensor([0.0]), b,
                    torch.Generator().manual_seed(0))
    # the same z' draw: sample with the same generator state
    _, logp2 = sample(state, batch.next_obs, cfg, torch.Generator().manual_seed(0))
    # λ = 0: J + h = 1.2 for c0, 0.6 for c1 → c1
    boot = torch.tensor([gamma**5, 0.0, gamma**2]).unsqueeze(-1)
    nv = torch.tensor(c1).expand(3, -1).clone()
    nv[:, D] = nv[:, D] - cfg.alpha * logp2
    expect = torch.cat([ret, torch.zeros(3, 1)], -1) + boot * nv
    torch.testing.assert_close(y, expect)
    # the paper backup has no such channel
    paper, _ = _meta()
    assert paper.critic.weights[-1].shape[-1] == D


def test_average_actor_is_the_uniform_mean_then_an_exponential_average():
    # rates max(τ̄, 1/(n+1)): τ̄ = 1/4 over iterates 1, 2, …, 6 (every weight set to the
    # iterate's value): the mean 2.5 after four, then 2.5 + (5 − 2.5)/4 = 3.125 and
    # 3.125 + (6 − 3.125)/4 = 3.84375
    state, cfg = _meta(actor_avg=0.25)
    assert state.n_avg == 0
    obs = torch.randn(2, OBS)
    with torch.no_grad():
        online = gaussian_params(state, obs, cfg, averaged=True)[0]
    torch.testing.assert_close(online, gaussian_params(state, obs, cfg)[0])  # empty: ω
    want = {4: 2.5, 5: 3.125, 6: 3.84375}
    for it in range(1, 7):
        with torch.no_grad():
            for p in state.actor.parameters():
                p.fill_(float(it))
        average_actor(state, cfg.actor_avg)
        assert state.n_avg == it
        if it in want:
            for p in state.actor_avg.parameters():
                torch.testing.assert_close(p, torch.full_like(p, want[it]))
    assert not any(p.requires_grad for p in state.actor_avg.parameters())


def test_least_squares_z_head_solves_the_normal_equations_and_recovers_a_planted_slope():
    """meta.z_head_fit = lstsq: after refit_z_head each critic's residual y − MLP − W z − c
    is orthogonal to [z, 1] (the normal equations, up to the named ridge), W equals an
    independent numpy least-squares fit, and a slope planted in the returns shows up in
    the heads; an SGD update then leaves the heads as they are."""
    from continuous.meta_policy import Z_HEAD_RIDGE, refit_z_head

    st, cfg = _meta(z_head=True, z_head_fit="lstsq")
    gen = torch.Generator().manual_seed(3)
    n = 4000
    z = torch.rand(n, D, generator=gen)
    slope = torch.tensor([0.0, 0.0, 0.0, 0.5])
    ret = (z @ slope).unsqueeze(-1) * torch.tensor([0.0, 0.0, 0.0, 1.0]) \
        + 0.1 * torch.randn(n, D, generator=gen)
    batch = MetaBatch(torch.randn(n, OBS, generator=gen), z, ret, torch.full((n,), 5.0),
                      torch.ones(n), torch.randn(n, OBS, generator=gen))
    args = (cfg, 0.9, torch.tensor(cfg.w_task), [3], torch.tensor([1.0]), torch.tensor([0.5]))
    refit_z_head(st, batch, *args, torch.Generator().manual_seed(1))
    # terminated decisions: the targets are the returns, so the fit can be re-derived
    with torch.no_grad():
        mlp = meta_critic(st.critic, batch.obs, z, cfg).numpy()
        head = st.z_head(z).numpy()
    x = np.c_[z.numpy(), np.ones(n)]
    for i in range(2):  # the twin critics
        resid = ret.numpy() - mlp[i]
        ridge = np.diag([Z_HEAD_RIDGE * n] * D + [0.0])
        beta = np.linalg.solve(x.T @ x + ridge, x.T @ resid)
        np.testing.assert_allclose(head[i], x @ beta, atol=1e-4)
        # normal equations: what is left is uncorrelated with [z, 1]
        left = resid - head[i]
        assert np.abs(x.T @ left / n).max() < 1e-4 + Z_HEAD_RIDGE * np.abs(beta).max()
        # the planted slope on the last channel, net of what the MLP already has
        mlp_slope = np.linalg.lstsq(x, mlp[i][:, 3], rcond=None)[0][3]
        assert abs(beta[3, 3] + mlp_slope - 0.5) < 0.05
    before = [p.detach().clone() for p in st.z_head.parameters()]
    meta_update(st, MetaBatch(*(t[:64] for t in batch)), *args, torch.Generator().manual_seed(2),
                use_head=True)
    for p, q in zip(st.z_head.parameters(), before):
        assert torch.equal(p, q)
