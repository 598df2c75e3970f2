"""The low level: TD3 with twin *vector* critics and preference relabeling (docs/math.md §8).

Actor ``a = π(s, z) ∈ [−1, 1]^A`` (tanh; the env's bounds are applied outside), twin
critics ``ψ_i(s, z, a) ∈ R^d`` fused as one ensemble of 2. For a relabelled batch of
pairs ``(s, z̃, a, r, s', δ)`` (``δ`` = terminated; truncation bootstraps)::

    ã      = clip(π_targ(s', z̃) + clip(ε, −c, c), −1, 1),   ε ~ N(0, σ²)
    i*     = argmin_i  z̃·ψ_i^targ(s', z̃, ã)                 (twin-min on the scalarised value)
    y      = r + γ (1 − δ) ψ_{i*}^targ(s', z̃, ã)             (the chosen critic's whole vector)

(``TD3Config.target = "mean"`` bootstraps from ``½ Σ_i ψ_i^targ`` instead: no selection,
hence none of the min's underestimation, which compounds over ``1/(1 − γ)`` steps.)
    L_ψ    = Σ_i mean ‖ψ_i(s, z̃, a) − y‖²
    L_π    = −mean z̃·ψ_1(s, z̃, π(s, z̃))                     (every ``policy_delay`` updates)

so the scalar target of pair ``(s, z̃)`` is ``z̃·y = z̃·r + γ(1 − δ) min_i z̃·ψ_i^targ``.
Relabeling: each of the ``B`` sampled transitions is paired with its own ``z`` and
``n_relabel`` more drawn uniformly from the ``z`` stored in the buffer; all
``B(1 + n)`` pairs go through each network in one batched forward pass, and the state
block of each first layer is computed once per transition, not once per pair.

``TD3Config.bf16`` runs the forward passes under bf16 autocast (on CPUs with AMX, e.g.
Sapphire Rapids, the matmuls are ~4× faster); the output layers, parameters, optimiser
state, targets and losses stay fp32.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch

from continuous.config import TD3Config
from continuous.nets import EnsembleMLP, ModuleState, make_adam, polyak


class TD3Batch(NamedTuple):
    """A low-level batch of ``N`` pairs (tensors on the learner's device).

    obs ``(N, o)``, z ``(N, d)``, act ``(N, A)`` normalised to [−1, 1], rew ``(N, d)``,
    next_obs ``(N, o)``, terminated ``(N,)`` float (1 = terminated; truncation is 0).
    """

    obs: torch.Tensor
    z: torch.Tensor
    act: torch.Tensor
    rew: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor


@dataclass
class TD3State(ModuleState):
    """Networks, targets, optimisers and the update counter of the low level."""

    actor: EnsembleMLP
    actor_target: EnsembleMLP
    critic: EnsembleMLP
    critic_target: EnsembleMLP
    actor_opt: torch.optim.Optimizer
    critic_opt: torch.optim.Optimizer
    n_updates: int = 0

    PARTS = ("actor", "actor_target", "critic", "critic_target", "actor_opt",
             "critic_opt")


def make_td3(obs_dim: int, z_dim: int, act_dim: int, cfg: TD3Config, generator: torch.Generator,
             device: torch.device | str = "cpu") -> TD3State:
    """Fresh networks (weights drawn from ``generator``), targets as copies."""
    f = cfg.activation
    actor = EnsembleMLP(1, obs_dim + z_dim, cfg.hidden, act_dim, generator, device, f)
    critic = EnsembleMLP(2, obs_dim + z_dim + act_dim, cfg.hidden, z_dim, generator, device, f)
    actor_t = EnsembleMLP(1, obs_dim + z_dim, cfg.hidden, act_dim, generator, device, f)
    critic_t = EnsembleMLP(2, obs_dim + z_dim + act_dim, cfg.hidden, z_dim, generator, device,
                           f)
    actor_t.load_state_dict(actor.state_dict())
    critic_t.load_state_dict(critic.state_dict())
    for p in (*actor_t.parameters(), *critic_t.parameters()):
        p.requires_grad_(False)
    return TD3State(actor, actor_t, critic, critic_t,
                    make_adam(actor.parameters(), cfg.actor_lr),
                    make_adam(critic.parameters(), cfg.critic_lr))


def policy(actor: EnsembleMLP, obs: torch.Tensor, z: torch.Tensor, **kw) -> torch.Tensor:
    """``π(s, z) = tanh(MLP([s, z]))``, shape ``(N, A)``.

    ``obs`` may have ``N/m`` rows (shared by ``m`` consecutive rows of ``z``); ``kw`` go to
    the network (``detach_params``)."""
    if obs.shape[0] == z.shape[0]:
        return torch.tanh(actor(torch.cat([obs, z], -1), **kw)[0])
    return torch.tanh(actor.forward_split(obs, z, **kw)[0])


def critic_values(critic: EnsembleMLP, obs: torch.Tensor, z: torch.Tensor, act: torch.Tensor,
                  **kw) -> torch.Tensor:
    """``ψ_i(s, z, a)``, ``(n, N, d)``; ``obs`` may be shared as in :func:`policy`."""
    if obs.shape[0] == z.shape[0]:
        return critic(torch.cat([obs, z, act], -1), **kw)
    return critic.forward_split(obs, torch.cat([z, act], -1), **kw)


def twin_min_vector(q: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """The whole vector of the critic whose scalarised value ``z·ψ_i`` is lowest.

    Args:
        q: ``(2, N, d)`` twin vector values. z: ``(N, d)`` scalarisations.
    Returns: ``(N, d)``; ties pick critic 0.
    """
    scal = (q * z.unsqueeze(0)).sum(-1)  # (2, N)
    idx = scal.argmin(0)  # (N,)
    return q.gather(0, idx.view(1, -1, 1).expand(1, q.shape[1], q.shape[2])).squeeze(0)


def relabel(batch: TD3Batch, extra_z: torch.Tensor) -> TD3Batch:
    """Pair each of the ``B`` transitions with its own ``z`` and ``extra_z[b]`` (``(B, n, d)``).

    Returns ``B(1 + n)`` pairs, transition-major: rows ``b(1+n) … b(1+n)+n`` share
    transition ``b``; the first of them carries the original ``z``.
    """
    B, n = extra_z.shape[0], extra_z.shape[1]
    m = n + 1

    def rep(x: torch.Tensor) -> torch.Tensor:
        return x.unsqueeze(1).expand(B, m, *x.shape[1:]).reshape(B * m, *x.shape[1:])

    z = torch.cat([batch.z.unsqueeze(1), extra_z], 1).reshape(B * m, -1)
    return TD3Batch(rep(batch.obs), z, rep(batch.act), rep(batch.rew), rep(batch.next_obs),
                    rep(batch.terminated))


def relabel_shared(batch: TD3Batch, extra_z: torch.Tensor) -> TD3Batch:
    """Like :func:`relabel`, but ``obs``/``next_obs`` keep their ``B`` rows (not repeated):
    the networks' first layers then multiply each state once (``EnsembleMLP.forward_split``)."""
    full = relabel(batch._replace(obs=batch.obs[:, :0], next_obs=batch.next_obs[:, :0]),
                   extra_z)
    return full._replace(obs=batch.obs, next_obs=batch.next_obs)


def vector_target(state: TD3State, batch: TD3Batch, cfg: TD3Config,
                  generator: torch.Generator) -> torch.Tensor:
    """The vector target ``y`` of every pair, ``(N, d)`` (no gradient)."""
    with torch.no_grad():
        noise = torch.randn(batch.act.shape, generator=generator, device=batch.act.device)
        noise = (noise * cfg.policy_noise).clamp(-cfg.noise_clip, cfg.noise_clip)
        a2 = (policy(state.actor_target, batch.next_obs, batch.z) + noise).clamp(-1.0, 1.0)
        q2 = critic_values(state.critic_target, batch.next_obs, batch.z, a2)
        boot = cfg.gamma * (1.0 - batch.terminated).unsqueeze(-1)
        nxt = q2.mean(0) if cfg.target == "mean" else twin_min_vector(q2, batch.z)
        return batch.rew + boot * nxt


def _autocast(x: torch.Tensor, cfg: TD3Config):
    """bf16 autocast of the forward passes when ``cfg.bf16`` (weights and losses stay fp32)."""
    return torch.autocast(device_type=x.device.type, dtype=torch.bfloat16, enabled=cfg.bf16)


def td3_update(state: TD3State, batch: TD3Batch, extra_z: torch.Tensor | None, cfg: TD3Config,
               generator: torch.Generator) -> dict[str, float]:
    """One TD3 update on ``batch`` relabelled with ``extra_z``; returns loss statistics.

    Mutates the networks/optimisers held by ``state`` (a thin holder) and its counter.
    """
    relabelled = extra_z is not None and extra_z.shape[1] > 0
    pairs = relabel_shared(batch, extra_z) if relabelled else batch
    with _autocast(pairs.obs, cfg):
        y = vector_target(state, pairs, cfg, generator).float()
        q = critic_values(state.critic, pairs.obs, pairs.z, pairs.act).float()  # (2, N, d)
    critic_loss = (q - y.unsqueeze(0)).pow(2).sum(-1).mean(-1).sum()
    state.critic_opt.zero_grad(set_to_none=True)
    critic_loss.backward()
    state.critic_opt.step()
    state.n_updates += 1
    info = {"critic_loss": critic_loss.item()}
    if state.n_updates % cfg.policy_delay == 0:
        with _autocast(pairs.obs, cfg):
            a = policy(state.actor, pairs.obs, pairs.z)
            q1 = critic_values(state.critic, pairs.obs, pairs.z, a, member=0,
                               detach_params=True).float()
        actor_loss = -(q1[0] * pairs.z).sum(-1).mean()
        state.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        state.actor_opt.step()
        polyak(state.critic_target, state.critic, cfg.tau)
        polyak(state.actor_target, state.actor, cfg.tau)
        info["actor_loss"] = actor_loss.item()
    return info


# ---------------------------------------------------------------- an ensemble over runs


def _stack(xs: list[torch.Tensor]) -> torch.Tensor:
    return torch.stack(xs, 0)


def _twins(x: torch.Tensor) -> torch.Tensor:
    """``(R, …)`` per-run inputs → ``(2R, …)``: each run's block once per twin critic."""
    return x.unsqueeze(1).expand(x.shape[0], 2, *x.shape[1:]).reshape(2 * x.shape[0],
                                                                       *x.shape[1:])


def policy_runs(actor: EnsembleMLP, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """:func:`policy` of ``R`` runs' actors at once: ``actor`` has ``R`` members, ``obs``
    ``(R, B, o)``, ``z`` ``(R, N, d)`` (``N`` a multiple of ``B``); returns ``(R, N, A)``."""
    if obs.shape[1] == z.shape[1]:
        return torch.tanh(actor(torch.cat([obs, z], -1)))
    return torch.tanh(actor.forward_split(obs, z))


def critic_values_runs(critic: EnsembleMLP, obs: torch.Tensor, z: torch.Tensor,
                       act: torch.Tensor, member: slice | None = None,
                       **kw) -> torch.Tensor:
    """:func:`critic_values` of ``R`` runs' twin critics (``2R`` members, run ``r``'s at
    ``2r, 2r + 1``): inputs ``(R, ·, ·)``; returns ``(R, 2, N, d)`` (``(R, 1, N, d)`` with
    ``member = slice(0, None, 2)``, the first twin of each run)."""
    pair = torch.cat([z, act], -1)
    spread = _twins if member is None else (lambda x: x)
    R = obs.shape[0]
    if obs.shape[1] == z.shape[1]:
        out = critic(spread(torch.cat([obs, pair], -1)), member=member, **kw)
    else:
        out = critic.forward_split(spread(obs), spread(pair), member=member, **kw)
    return out.view(R, -1, *out.shape[1:])


def td3_update_runs(state: TD3State, batches: list[TD3Batch],
                    extras: list[torch.Tensor | None], cfg: TD3Config,
                    generators: list[torch.Generator]) -> list[dict[str, float]]:
    """:func:`td3_update` for ``R`` runs in one pass (:mod:`continuous.lockstep`).

    ``state`` holds the runs' networks as one ensemble (actor ``R`` members, critics
    ``2R``); run ``r`` brings its own batch, relabelled ``z`` and torch generator (its
    target-policy noise is drawn from it exactly as :func:`td3_update` draws it). The loss
    is the sum of the runs' losses, so each run's gradients, Adam steps and Polyak updates
    are those of its own update, independent of the other runs' data.
    """
    pairs = [relabel_shared(b, e) if e is not None and e.shape[1] > 0 else b
             for b, e in zip(batches, extras)]
    obs, nobs = _stack([p.obs for p in pairs]), _stack([p.next_obs for p in pairs])
    z, act = _stack([p.z for p in pairs]), _stack([p.act for p in pairs])
    rew, term = _stack([p.rew for p in pairs]), _stack([p.terminated for p in pairs])
    with torch.no_grad():
        noise = _stack([torch.randn(p.act.shape, generator=g, device=p.act.device)
                        for p, g in zip(pairs, generators)])
    with _autocast(obs, cfg):
        with torch.no_grad():
            noise = (noise * cfg.policy_noise).clamp(-cfg.noise_clip, cfg.noise_clip)
            a2 = (policy_runs(state.actor_target, nobs, z) + noise).clamp(-1.0, 1.0)
            q2 = critic_values_runs(state.critic_target, nobs, z, a2)  # (R, 2, N, d)
            boot = cfg.gamma * (1.0 - term).unsqueeze(-1)
            if cfg.target == "mean":
                nxt = q2.mean(1)
            else:
                idx = (q2 * z.unsqueeze(1)).sum(-1).argmin(1)  # (R, N)
                nxt = q2.gather(1, idx.view(*idx.shape[:1], 1, -1, 1).expand(
                    -1, 1, -1, q2.shape[-1])).squeeze(1)
            y = (rew + boot * nxt).float()
        q = critic_values_runs(state.critic, obs, z, act).float()
    per_run = (q - y.unsqueeze(1)).pow(2).sum(-1).mean(-1).sum(-1)  # (R,)
    state.critic_opt.zero_grad(set_to_none=True)
    per_run.sum().backward()
    state.critic_opt.step()
    state.n_updates += 1
    infos = [{"critic_loss": v} for v in per_run.detach().tolist()]
    if state.n_updates % cfg.policy_delay == 0:
        with _autocast(obs, cfg):
            a = policy_runs(state.actor, obs, z)
            q1 = critic_values_runs(state.critic, obs, z, a, member=slice(0, None, 2),
                                    detach_params=True).float()  # (R, 1, N, d)
        actor_runs = -(q1[:, 0] * z).sum(-1).mean(-1)
        state.actor_opt.zero_grad(set_to_none=True)
        actor_runs.sum().backward()
        state.actor_opt.step()
        polyak(state.critic_target, state.critic, cfg.tau)
        polyak(state.actor_target, state.actor, cfg.tau)
        for info, v in zip(infos, actor_runs.detach().tolist()):
            info["actor_loss"] = v
    return infos
