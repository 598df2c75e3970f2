"""The high level: an entropy-regularised meta-policy ω(z|s) on [0,1]^d (docs/math.md §5, §6, §8).

**Actor.** A squashed Gaussian mapped onto the unit cube: ``u ~ N(μ(s), σ(s)²)`` per
dimension and ``z = (1 + tanh u)/2``. Its log-density is exact by the change of variables
``dz/du = (1 − tanh² u)/2``::

    log ω(z|s) = Σ_i [ log N(u_i; μ_i, σ_i) − log((1 − tanh² u_i)/2) ]
    log((1 − tanh² u)/2) = log 2 − 2u − 2·softplus(−2u)          (stable form)

``−log ω(z|s)`` at a sampled ``z`` is an unbiased estimate of the differential entropy
``H(ω(·|s))`` (nats), which is what we log as ``charts/meta_entropy``.

**Critics.** Twin vector critics ``ψ_i(s, z) ∈ R^d``, one ensemble. With
``J_λ(s,z) = w_task·ψ(s,z) − λ·(ψ_c(s,z) − b)``, ``ψ_c = −ψ[cost dims]`` (Eq. 3), the
SMDP target (docs/math.md §5; ``k`` = steps actually executed, ``δ`` = terminated)::

    z' ~ ω(·|s'),   i* = argmin_i J_λ(s', z'; ψ_i^targ)
    y  = r^K + γ^k (1 − δ) ψ_{i*}^targ(s', z')          (smorl.smdp.smdp_target)

``MetaConfig.backup`` picks the fixed point (docs/math.md §6):

- ``paper`` — the target above carries no entropy term (Eq. 1 as printed, with the
  bootstrap factor read as ``γ^k(1 − δ)``).
- ``soft`` — as SAC: each critic has one more output ``h(s, z)``, the discounted entropy
  bonus *to go* (from the next decision on), with reward 0 and target
  ``y_h = γ^k (1 − δ) (h^targ_{i*}(s', z') − α log ω(z'|s'))``; the critics' scalar value
  is ``J_λ + h``. The actor's fixed point is then the optimum of Eq. 4, the soft
  objective ``E[Σ_n γ^{t_n} (J_λ-reward_n + α H(ω(·|s_n)))]``.

``MetaConfig.z_head`` (beyond the paper) adds a linear head ``W_i z + c_i`` to critic
``i`` from Stage 3 on (zero there, trained with the critic, Polyak-averaged into its own
target): the average effect of ``z`` on each channel is then a direct parameter, where
the MLP alone learns a weak effect on a rare cost last.

**Actor loss** ``E_s E_{z~ω}[α log ω(z|s) − min_i Q_i(s, z)]`` (Eq. 4), reparameterised,
α fixed, with ``Q = J_λ`` (paper) or ``J_λ + h`` (soft); ``MetaConfig.actor_q = "mean"``
reads ``½ Σ_i Q_i`` instead of the min. The hidden layers are ReLU; ``log σ`` is squashed
into ``[LOG_STD_MIN, LOG_STD_MAX]`` (SAC's customary bounds).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from continuous.config import MetaConfig
from continuous.nets import EnsembleMLP, ModuleState, make_adam, polyak
from smorl.smdp import smdp_target

LOG2 = math.log(2.0)
HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
#: Bounds of the actor's pre-squash Gaussian log-std (:func:`gaussian_params`).
LOG_STD_MIN = -5.0
LOG_STD_MAX = 2.0


class MetaBatch(NamedTuple):
    """High-level transitions (tensors): obs ``(B, o)``, z ``(B, d)``, ret ``(B, d)``
    (discounted option return), steps ``(B,)``, terminated ``(B,)``, next_obs ``(B, o)``."""

    obs: torch.Tensor
    z: torch.Tensor
    ret: torch.Tensor
    steps: torch.Tensor
    terminated: torch.Tensor
    next_obs: torch.Tensor


@dataclass
class MetaState(ModuleState):
    """Actor, twin vector critics, target critics, optimisers, update counter."""

    actor: EnsembleMLP
    critic: EnsembleMLP
    critic_target: EnsembleMLP
    actor_opt: torch.optim.Optimizer
    critic_opt: torch.optim.Optimizer
    d: int
    n_updates: int = 0
    z_head: EnsembleMLP | None = None
    """``MetaConfig.z_head``: the twin linear heads ``W_i z + c_i`` (zero at creation)."""
    z_head_target: EnsembleMLP | None = None
    z_head_opt: torch.optim.Optimizer | None = None
    actor_avg: EnsembleMLP | None = None
    """``MetaConfig.actor_avg``: the averaged actor ω̄ (what evaluation reads once
    ``n_avg > 0``)."""
    n_avg: int = 0
    """Actor iterates averaged into :attr:`actor_avg` so far."""

    PARTS = ("actor", "critic", "critic_target", "actor_opt", "critic_opt")
    HEAD_PARTS = ("z_head", "z_head_target", "z_head_opt")

    def state_dict(self) -> dict:
        out = super().state_dict()
        if self.z_head is not None:
            out.update({name: getattr(self, name).state_dict() for name in self.HEAD_PARTS})
        if self.actor_avg is not None:
            out["actor_avg"] = self.actor_avg.state_dict()
            out["n_avg"] = torch.tensor(self.n_avg)
        return out

    def load_state_dict(self, state: dict) -> None:
        """Also loads the heads and the averaged actor where the checkpoint has them; a
        checkpoint from before they were used (before Stage 3) leaves the heads at zero
        and the average empty."""
        super().load_state_dict(state)
        if self.z_head is not None and "z_head" in state:
            for name in self.HEAD_PARTS:
                getattr(self, name).load_state_dict(state[name])
        if self.actor_avg is not None and "actor_avg" in state:
            self.actor_avg.load_state_dict(state["actor_avg"])
            self.n_avg = int(state["n_avg"])


def critic_dim(d: int, cfg: MetaConfig) -> int:
    """Outputs per critic: ``d`` (paper backup) or ``d + 1`` (soft: + entropy to go)."""
    return d + (cfg.backup == "soft")


def make_meta(obs_dim: int, d: int, cfg: MetaConfig, generator: torch.Generator,
              device: torch.device | str = "cpu") -> MetaState:
    actor = EnsembleMLP(1, obs_dim, cfg.hidden, 2 * d, generator, device)
    out = critic_dim(d, cfg)
    n = 2  # the twin critics
    critic = EnsembleMLP(n, obs_dim + d, cfg.hidden, out, generator, device)
    critic_t = EnsembleMLP(n, obs_dim + d, cfg.hidden, out, generator, device)
    critic_t.load_state_dict(critic.state_dict())
    for p in critic_t.parameters():
        p.requires_grad_(False)
    state = MetaState(actor, critic, critic_t, make_adam(actor.parameters(), cfg.actor_lr),
                      make_adam(critic.parameters(), cfg.critic_lr), d)
    if cfg.z_head:
        # zero weights need no random numbers: the run's generator is not touched, so
        # everything before Stage 3 is bit-identical to a run without heads
        pair = [EnsembleMLP(n, d, (), out, torch.Generator().manual_seed(0), device)
                for _ in range(2)]
        for h in pair:
            with torch.no_grad():
                for prm in h.parameters():
                    prm.zero_()
        for prm in pair[1].parameters():
            prm.requires_grad_(False)
        state.z_head, state.z_head_target = pair
        state.z_head_opt = make_adam(pair[0].parameters(), cfg.critic_lr)
    if cfg.actor_avg > 0:
        # a copy, not a new network: no random numbers drawn, so training is bit-identical
        # to a run without the average (it is never read while training)
        state.actor_avg = copy.deepcopy(actor)
        for prm in state.actor_avg.parameters():
            prm.requires_grad_(False)
    return state


def average_actor(state: MetaState, tau: float) -> None:
    """Fold the current actor into ω̄ with rate ``max(τ̄, 1/(n + 1))`` at the ``n``-th call:
    the uniform mean of the iterates for the first ``1/τ̄`` calls (the first call copies),
    an exponential average over about the last ``1/τ̄`` after (Polyak–Ruppert averaging of
    the final iterates)."""
    polyak(state.actor_avg, state.actor, max(tau, 1.0 / (state.n_avg + 1)))
    state.n_avg += 1


def log_dz_du(u: torch.Tensor) -> torch.Tensor:
    """``log((1 − tanh² u)/2)`` elementwise, stable for large ``|u|``."""
    return LOG2 - 2.0 * u - 2.0 * F.softplus(-2.0 * u)


def holds_average(state: MetaState) -> bool:
    """Whether ``state`` keeps an averaged actor ω̄ with at least one iterate in it (else
    whatever asks for ω̄ reads the last iterate ω)."""
    return state.actor_avg is not None and state.n_avg > 0


def gaussian_params(state: MetaState, obs: torch.Tensor, cfg: MetaConfig,
                    averaged: bool = False):
    """``(μ, log σ)``, each ``(B, d)``; log σ squashed smoothly into
    ``[LOG_STD_MIN, LOG_STD_MAX]``.

    ``averaged``: read the averaged actor ω̄ (``MetaConfig.actor_avg``) where it holds any
    iterate, else the online actor — what evaluation reports; training acts with ω."""
    actor = state.actor_avg if averaged and holds_average(state) else state.actor
    out = actor(obs)[0]
    mu, raw = out[:, : state.d], out[:, state.d :]
    lo, hi = LOG_STD_MIN, LOG_STD_MAX
    log_std = lo + 0.5 * (hi - lo) * (torch.tanh(raw) + 1.0)
    return mu, log_std


def log_prob_u(u: torch.Tensor, mu: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """``log ω(z(u)|s)`` summed over dimensions, ``(B,)``."""
    normal = -0.5 * ((u - mu) / log_std.exp()).pow(2) - log_std - HALF_LOG_2PI
    return (normal - log_dz_du(u)).sum(-1)


def log_prob_z(z: torch.Tensor, mu: torch.Tensor, log_std: torch.Tensor,
               eps: float = 1e-6) -> torch.Tensor:
    """``log ω(z|s)`` of given ``z ∈ (0,1)^d`` via ``u = atanh(2z − 1)`` (clipped by ``eps``)."""
    u = torch.atanh((2.0 * z - 1.0).clamp(-1.0 + eps, 1.0 - eps))
    return log_prob_u(u, mu, log_std)


def sample(state: MetaState, obs: torch.Tensor, cfg: MetaConfig, generator: torch.Generator,
           deterministic: bool = False,
           averaged: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Reparameterised ``z ~ ω(·|s)`` and ``log ω(z|s)``; ``(B, d)``, ``(B,)``.

    ``deterministic`` returns the squashed mean ``(1 + tanh μ)/2``; ``averaged`` samples
    the averaged actor ω̄ as :func:`gaussian_params` reads it.
    """
    mu, log_std = gaussian_params(state, obs, cfg, averaged)
    if deterministic:
        u = mu
    else:
        eps = torch.randn(mu.shape, generator=generator, device=mu.device)
        u = mu + log_std.exp() * eps
    return 0.5 * (1.0 + torch.tanh(u)), log_prob_u(u, mu, log_std)


def lagrangian_scalarise(psi: torch.Tensor, w_task: torch.Tensor, cost_dims: list[int],
                         lam: torch.Tensor, thresholds: torch.Tensor) -> torch.Tensor:
    """``J_λ = w_task·ψ − λ·(ψ_c − b)`` with ``ψ_c = −ψ[..., cost_dims]``; last axis reduced."""
    psi_c = -psi[..., cost_dims]
    return (psi * w_task).sum(-1) - ((psi_c - thresholds) * lam).sum(-1)


def critic_value(q: torch.Tensor, d: int, w_task: torch.Tensor, cost_dims: list[int],
                 lam: torch.Tensor, thresholds: torch.Tensor) -> torch.Tensor:
    """The scalar value of critic outputs ``q (…, d[+1])``: ``J_λ`` (+ ``h``, soft backup)."""
    j = lagrangian_scalarise(q[..., :d], w_task, cost_dims, lam, thresholds)
    return j + q[..., d] if q.shape[-1] > d else j


def read_critics(j: torch.Tensor, cfg: MetaConfig) -> torch.Tensor:
    """The actor's reading of the critics' scalar values ``j (n, …)``: their min or their
    mean (:attr:`MetaConfig.actor_q`)."""
    return j.mean(0) if cfg.actor_q == "mean" else j.min(0).values


def meta_critic(critic: EnsembleMLP, obs: torch.Tensor, z: torch.Tensor, cfg: MetaConfig,
                head: EnsembleMLP | None = None, **kw) -> torch.Tensor:
    """``ψ_i(s, z)`` of the critics, ``(n, B, d[+1])``; they see ``z_gain · z``.
    ``head`` (``MetaConfig.z_head``) adds ``W_i z + c_i`` to critic ``i``."""
    out = critic(torch.cat([obs, z * cfg.z_gain if cfg.z_gain != 1.0 else z], -1), **kw)
    return out if head is None else out + head(z, **kw)


def heads(state: MetaState, use_head: bool) -> tuple[EnsembleMLP | None, EnsembleMLP | None]:
    """``(online, target)`` heads when they are in use, else ``(None, None)``."""
    return (state.z_head, state.z_head_target) if use_head else (None, None)


def meta_target(state: MetaState, batch: MetaBatch, cfg: MetaConfig, gamma: float,
                w_task: torch.Tensor, cost_dims: list[int], lam: torch.Tensor,
                thresholds: torch.Tensor, generator: torch.Generator,
                use_head: bool = False) -> torch.Tensor:
    """SMDP target ``y`` of each decision, ``(B, d)`` or ``(B, d + 1)`` (soft; no gradient)."""
    d = state.d
    with torch.no_grad():
        nobs = batch.next_obs
        z2, logp2 = sample(state, nobs, cfg, generator)
        q2 = meta_critic(state.critic_target, nobs, z2, cfg,
                         head=heads(state, use_head)[1])  # (2, B, d[+1])
        j2 = critic_value(q2, d, w_task, cost_dims, lam, thresholds)  # (2, B)
        idx = j2.argmin(0)
        nv = q2.gather(0, idx.view(1, -1, 1).expand(1, *q2.shape[1:])).squeeze(0)
        ret = batch.ret
        if q2.shape[-1] > d:  # soft: entropy bonus of the next decision, reward 0 now
            nv = torch.cat([nv[:, :d], (nv[:, d] - cfg.alpha * logp2).unsqueeze(-1)], -1)
            ret = torch.cat([ret, torch.zeros_like(ret[:, :1])], -1)
    y = smdp_target(ret.cpu().numpy(), batch.steps.cpu().numpy(),
                    batch.terminated.cpu().numpy(), nv.cpu().numpy(), gamma)
    return torch.as_tensor(y, dtype=batch.ret.dtype, device=batch.ret.device)


#: ``meta.z_head_fit = lstsq`` refits the heads every this many meta updates.
Z_HEAD_REFIT_EVERY = 25
#: ``meta.z_head_fit = lstsq`` fits the heads on this many decisions, the most recent (the
#: trainer reads it from this module at each refit).
Z_HEAD_WINDOW = 20_000
#: Ridge on the heads' ``W`` (not ``c``) in the least-squares refit, per decision: keeps the
#: solve defined when a window's ``z`` barely vary, and is negligible otherwise.
Z_HEAD_RIDGE = 1e-6


def refit_z_head(state: MetaState, batch: MetaBatch, cfg: MetaConfig, gamma: float,
                 w_task: torch.Tensor, cost_dims: list[int], lam: torch.Tensor,
                 thresholds: torch.Tensor, generator: torch.Generator) -> None:
    """``meta.z_head_fit = lstsq``: set each critic's head ``W_i z + c_i`` to the least-
    squares fit of ``y − MLP_i(s, z)`` on ``[z, 1]`` over ``batch`` (the targets ``y`` as in
    :func:`meta_update`, with the current heads). The MLP sees ``z`` too; the head takes
    what its fit left of the average slope."""
    y = meta_target(state, batch, cfg, gamma, w_task, cost_dims, lam, thresholds, generator,
                    use_head=True)
    with torch.no_grad():
        mlp = meta_critic(state.critic, batch.obs, batch.z, cfg)  # (n, B, out)
        resid = (y.unsqueeze(0) - mlp).double()
        x = torch.cat([batch.z.double(), torch.ones_like(batch.z[:, :1]).double()], -1)
        gram = x.T @ x
        ridge = torch.zeros_like(gram)
        ridge.diagonal()[:-1] = Z_HEAD_RIDGE * len(x)
        beta = torch.linalg.solve(gram + ridge, x.T @ resid)  # (n, d + 1, out)
        (w, b), = state.z_head._layers
        w.copy_(beta[:, :-1].to(w.dtype))
        b.copy_(beta[:, -1:].to(b.dtype))


def meta_update(state: MetaState, batch: MetaBatch, cfg: MetaConfig, gamma: float,
                w_task: torch.Tensor, cost_dims: list[int], lam: torch.Tensor,
                thresholds: torch.Tensor, generator: torch.Generator,
                use_head: bool = False) -> dict[str, float]:
    """One critic + actor update of the meta-policy; returns statistics. ``use_head``:
    the critics include ``MetaConfig.z_head``'s heads (the trainer: in Stage 3)."""
    y = meta_target(state, batch, cfg, gamma, w_task, cost_dims, lam, thresholds, generator,
                    use_head)
    head, head_t = heads(state, use_head)
    q = meta_critic(state.critic, batch.obs, batch.z, cfg, head=head)
    critic_loss = (q - y.unsqueeze(0)).pow(2).sum(-1).mean(-1).sum()
    state.critic_opt.zero_grad(set_to_none=True)
    train_head = head is not None and cfg.z_head_fit == "sgd"
    if train_head:
        state.z_head_opt.zero_grad(set_to_none=True)
    critic_loss.backward()
    state.critic_opt.step()
    if train_head:
        state.z_head_opt.step()
    elif head is not None:
        head.zero_grad(set_to_none=True)  # least-squares heads: set by refit_z_head

    z, logp = sample(state, batch.obs, cfg, generator)
    qa = meta_critic(state.critic, batch.obs, z, cfg, head=head, detach_params=True)
    j2 = critic_value(qa, state.d, w_task, cost_dims, lam, thresholds)  # (2, B)
    j = read_critics(j2, cfg)
    actor_loss = (cfg.alpha * logp - j).mean()
    state.actor_opt.zero_grad(set_to_none=True)
    actor_loss.backward()
    state.actor_opt.step()
    polyak(state.critic_target, state.critic, cfg.tau)
    if head is not None:
        polyak(head_t, head, cfg.tau)
    state.n_updates += 1
    return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item(),
            "entropy": float(-logp.detach().mean().item()), "J": float(j.detach().mean())}


def actor_update_on(state: MetaState, obs: torch.Tensor, values, cfg: MetaConfig,
                    w_task: torch.Tensor, cost_dims: list[int], lam: torch.Tensor,
                    thresholds: torch.Tensor, generator: torch.Generator) -> dict[str, float]:
    """The actor step of :func:`meta_update` against a given critic (``meta.critic =
    low_level``): ``values(obs, z)`` returns twin vector values ``(2, B, d)`` in raw units,
    differentiable in ``z``; the loss is ``E[α log ω − J_λ]`` with the twins read as
    ``cfg.actor_q`` says. No critic is trained."""
    z, logp = sample(state, obs, cfg, generator)
    j2 = critic_value(values(obs, z), state.d, w_task, cost_dims, lam, thresholds)
    j = read_critics(j2, cfg)
    actor_loss = (cfg.alpha * logp - j).mean()
    state.actor_opt.zero_grad(set_to_none=True)
    actor_loss.backward()
    state.actor_opt.step()
    state.n_updates += 1
    return {"critic_loss": 0.0, "actor_loss": actor_loss.item(),
            "entropy": float(-logp.detach().mean().item()), "J": float(j.detach().mean())}


def to_numpy_z(z: torch.Tensor) -> np.ndarray:
    return z.detach().cpu().numpy().astype(np.float32)
