"""The tabular high level of Algorithm 1: a vector critic table and a logits-table actor.

**Critic.** ``psi[s, i] ∈ R^{d+1}``: channels ``0..d−1`` are the vector critic
``ψ_hi(s, z_i)`` of the paper (Eq. 1–2, with the SMDP reading of docs/math.md §5); channel
``d`` is the discounted *entropy to go* ``h(s, z_i)``, used only by the soft backup.
From an SMDP transition ``(s, i, r^K, k, s', δ)`` (``r^K`` the discounted K-step return,
``k`` the steps executed)::

    ψ-target  y   = r^K + γ^k (1 − δ) Σ_j ω(z_j|s') ψ(s', z_j)                 (both backups)
    h-target  y_h =       γ^k (1 − δ) Σ_j ω(z_j|s') [h(s', z_j) − α log ω(z_j|s')]   (soft)

(:func:`smorl.smdp.smdp_target` on the ``d + 1`` channels, a zero reward in channel ``d``).
The critic is blind to ``λ``: the Lagrangian enters only the actor's objective

    Q(s, z) = J_λ(s, z) [+ h(s, z) for soft],   J_λ = w_task·ψ − λ·(ψ_c − b)   (Eq. 3)

so the multiplier can move without invalidating the critic. At a fixed point with
``ω = softmax(Q/α)`` the soft ``Q`` equals docs/math.md §6's ``Q_λ`` (up to the constant
``λ·b``, which no softmax sees): ``V_λ(s) = Σ_z ω (J_λ + h) + α H(ω)`` and the two
channels unroll exactly the soft Bellman equation. The paper backup (``h ≡ 0``) gives
docs/math.md §6's "paper" fixed point ``ω = softmax(J^ω_λ/α)``. Steps are count-based,
``η = max(η_min, n^{−p})`` per entry, as in the low level. No twin critics and no target
table: the target is an expectation over ``ω`` (no max), so there is no overestimation
for double critics to correct, and a table has no generalisation to stabilise.

**Actor.** Logits ``θ[s, ·]``, ``ω(·|s) = softmax(θ[s])``. Stochastic gradient ascent on
Eq. 4 over decision states ``s`` drawn from the high-level buffer, with the expectation
over the finite grid taken exactly::

    F(θ_s)     = Σ_z ω_z Q(s, z) + α H(ω)
    ∂F/∂θ_{s,z} = ω_z (A_z − Σ_j ω_j A_j),     A_z = Q(s, z) − α log ω_z

The step is ``θ_s ← θ_s + (η_θ/α) ∂F/∂θ_s`` (scaled by ``1/α`` so that one setting of
``η_θ`` behaves alike across temperatures: near the optimum ``θ_{s,z}`` moves towards
``Q/α`` at rate ``η_θ ω_z``). The unique stationary point is ``ω = softmax(Q/α)`` (Eq. 5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smorl.boltzmann import boltzmann, logsumexp
from smorl.config import check_fields
from smorl.conventions import lagrangian_weights
from smorl.smdp import smdp_target
from tabular.learn.low import ReplayBuffer, scatter_mean

BACKUPS = ("soft", "paper")


@dataclass(frozen=True)
class HighLevelConfig:
    """Hyper-parameters of the tabular meta-policy (critic table + logits actor)."""

    critic_batch: int = 128
    """SMDP transitions per critic update."""
    critic_lr_power: float = 0.6
    """Count-based critic step ``η = n^{−p}`` per ``(s, z)`` entry."""
    critic_lr_min: float = 0.0
    """Floor on the critic step size."""
    actor_batch: int = 128
    """Decision states per actor update."""
    actor_lr: float = 0.5
    """Actor step ``η_θ`` (applied as ``η_θ/α`` times the gradient of Eq. 4)."""
    updates_per_decision: int = 1
    """Critic and actor updates per (vectorised) high-level decision."""
    buffer_size: int = 200_000
    """Capacity of the high-level buffer ``D_HL`` (SMDP transitions)."""

    def __post_init__(self) -> None:
        checks = (("critic_batch", self.critic_batch >= 1, ">= 1"),
                  ("actor_batch", self.actor_batch >= 1, ">= 1"),
                  ("updates_per_decision", self.updates_per_decision >= 0, ">= 0"),
                  ("critic_lr_power", 0.0 < self.critic_lr_power <= 1.0, "in (0, 1]"),
                  ("critic_lr_min", 0.0 <= self.critic_lr_min <= 1.0, "in [0, 1]"),
                  ("actor_lr", self.actor_lr > 0, "> 0"),
                  ("buffer_size", self.buffer_size >= 1, ">= 1"))
        check_fields(self, checks)


def new_buffer(capacity: int, d: int) -> ReplayBuffer:
    """``D_HL`` of SMDP transitions ``(s, z index, r^K, steps, s', δ)``."""
    return ReplayBuffer(capacity, {"s": ((), np.int64), "iz": ((), np.int64),
                                   "ret": ((d,), np.float64), "steps": ((), np.int64),
                                   "s2": ((), np.int64), "done": ((), np.float64)})


@dataclass
class MetaTables:
    """Critic ``psi`` ``(S, nz, d+1)`` (last channel: entropy to go), its counts, logits."""

    psi: np.ndarray
    counts: np.ndarray
    logits: np.ndarray

    @classmethod
    def zeros(cls, S: int, nz: int, d: int) -> MetaTables:
        return cls(psi=np.zeros((S, nz, d + 1)), counts=np.zeros((S, nz)), logits=np.zeros((S, nz)))

    def omega(self, s: np.ndarray | None = None) -> np.ndarray:
        """``ω(·|s)`` for the states ``s`` (all states when ``None``)."""
        th = self.logits if s is None else self.logits[s]
        return boltzmann(th, 1.0)

    def sample(self, rng: np.random.Generator, s: np.ndarray) -> np.ndarray:
        """``z`` indices drawn from ``ω(·|s)`` (Gumbel-max on the logits)."""
        g = -np.log(-np.log(rng.random((len(s), self.logits.shape[1]))))
        return np.argmax(self.logits[s] + g, axis=1)


def objective(psi: np.ndarray, w_task: np.ndarray, cost_dims: np.ndarray, lam: np.ndarray,
              thresholds: np.ndarray, backup: str) -> np.ndarray:
    """The actor's ``Q(s, z)`` from critic rows ``psi`` ``(…, d+1)`` (module docstring).

    ``J_λ = w_task·ψ + λ·ψ[cost dims] + λ·b`` (``ψ_c = −ψ[cost dims]``), plus ``h`` for soft.
    """
    d = psi.shape[-1] - 1
    w = lagrangian_weights(w_task, cost_dims, lam) if len(cost_dims) else np.asarray(w_task, float)
    q = psi[..., :d] @ w + float(np.dot(lam, thresholds))
    if backup == "soft":
        q = q + psi[..., d]
    return q


def critic_update(rng: np.random.Generator, tables: MetaTables, buf: ReplayBuffer,
                  cfg: HighLevelConfig, gamma: float, alpha: float,
                  backup: str) -> dict[str, float]:
    """One replay update of the critic table in place (module docstring)."""
    idx = buf.sample_indices(rng, cfg.critic_batch)
    s, iz, s2 = buf.get("s", idx), buf.get("iz", idx), buf.get("s2", idx)
    ret, steps, done = buf.get("ret", idx), buf.get("steps", idx), buf.get("done", idx)
    d = ret.shape[1]
    th = tables.logits[s2]
    log_w = th - logsumexp(th, axis=1)[:, None]
    w = np.exp(log_w)
    nxt = np.einsum("bj,bjc->bc", w, tables.psi[s2])
    if backup == "soft":
        nxt[:, d] -= alpha * np.sum(w * log_w, axis=1)
    else:
        nxt[:, d] = 0.0
    ret_aug = np.concatenate([ret, np.zeros((len(idx), 1))], axis=1)
    y = smdp_target(ret_aug, steps, done, nxt, gamma)
    S, nz, c = tables.psi.shape
    flat = s * nz + iz
    p_flat = tables.psi.reshape(S * nz, c)
    td = y - p_flat[flat]
    uniq, mean_td, _ = scatter_mean(flat, td, S * nz)
    n_flat = tables.counts.reshape(-1)
    n_flat[uniq] += 1.0  # one step per entry per batch (on the mean of its rows)
    eta = np.maximum(cfg.critic_lr_min, n_flat[uniq] ** (-cfg.critic_lr_power))
    p_flat[uniq] += eta[:, None] * mean_td
    return {"critic_td_abs": float(np.mean(np.abs(td[:, :d])))}


def actor_gradient(logits: np.ndarray, q: np.ndarray, alpha: float) -> np.ndarray:
    """``∂F/∂θ`` of ``F = Σ_z ω_z q_z + α H(ω)``, ``ω = softmax(θ)``, row-wise ``(n, nz)``."""
    log_w = logits - logsumexp(logits, axis=1)[:, None]
    w = np.exp(log_w)
    adv = q - alpha * log_w
    return w * (adv - np.sum(w * adv, axis=1, keepdims=True))


def actor_update(rng: np.random.Generator, tables: MetaTables, buf: ReplayBuffer,
                 cfg: HighLevelConfig, alpha: float, q_of: callable) -> dict[str, float]:
    """One stochastic-gradient step of Eq. 4 on decision states drawn from ``buf``.

    ``q_of(psi_rows)`` maps critic rows ``(n, nz, d+1)`` to the actor's ``Q`` ``(n, nz)``.
    """
    s = buf.get("s", buf.sample_indices(rng, cfg.actor_batch))
    uniq = np.unique(s)
    grad = actor_gradient(tables.logits[uniq], q_of(tables.psi[uniq]), alpha)
    tables.logits[uniq] += (cfg.actor_lr / alpha) * grad
    return {"actor_grad_abs": float(np.mean(np.abs(grad)))}
