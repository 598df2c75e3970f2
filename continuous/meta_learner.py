"""The meta-policy's learner: its replay of SMDP decisions, the critics' units, and one
update step (paper §3.1, Eq. 1–4; docs/math.md §5–6, §8).

A :class:`MetaLearner` holds the meta-policy's networks (:mod:`continuous.meta_policy`),
a replay buffer of decisions ``(s, z, r^K, k, δ, s')`` and, with ``meta.critic_norm =
std``, the frozen per-channel scale ``s`` of the critics. :meth:`MetaLearner.update` is
one update at the trainer's current multiplier ``λ``: from the learned twin critics
(the paper) or, with ``meta.critic = low_level``, from the low level's own critics
(given as a function). In Stage 3 the update follows ``meta.stage3_alpha`` when set,
uses the critics' ``z`` head with ``meta.z_head``, and folds the actor into the averaged
ω̄ with ``meta.actor_avg``.

Every draw comes from the generators it is given (the run's ``rng`` for replay sampling,
``tgen`` for the actor's reparameterised samples), in a fixed order per call.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import torch

from continuous import meta_policy
from continuous.config import TrainConfig
from continuous.meta_policy import (
    Z_HEAD_REFIT_EVERY,
    MetaBatch,
    actor_update_on,
    average_actor,
    make_meta,
    refit_z_head,
)
from continuous.replay import ReplayBuffer


class MetaLearner:
    """The meta-policy, its decision replay and its update.

    Args:
        obs_dim, d: sizes of the observation and of ``z`` (= the reward dimension).
        cfg: the run's config (``meta``, ``pid`` and the low level's ``γ`` are read).
        rng, tgen: the run's NumPy and torch generators.
        init_gen: the generator the networks are initialised from.
        device: torch device.
    """

    def __init__(self, obs_dim: int, d: int, cfg: TrainConfig, rng: np.random.Generator,
                 tgen: torch.Generator, init_gen: torch.Generator, device: torch.device):
        self.cfg, self.rng, self.tgen, self.device = cfg, rng, tgen, device
        self.state = make_meta(obs_dim, d, cfg.meta, init_gen, device)
        #: the meta settings of Stage 3's updates (meta.stage3_alpha, when set, as meta.alpha)
        self.cfg3 = replace(cfg.meta, alpha=cfg.meta.alpha_in(3))
        self.buf = ReplayBuffer(cfg.meta.buffer_size, {
            "obs": ((obs_dim,), np.float32), "z": ((d,), np.float32),
            "ret": ((d,), np.float32), "steps": ((), np.float32),
            "terminated": ((), np.float32), "next_obs": ((obs_dim,), np.float32)})
        self.cost_dims = [int(k) for k in cfg.pid.cost_dims]
        self.w_task_np = np.array(cfg.meta.w_task, dtype=np.float64)
        self.w_task = torch.tensor(cfg.meta.w_task, dtype=torch.float32, device=device)
        self.thresholds = torch.tensor(cfg.pid.thresholds, dtype=torch.float32, device=device)
        self.scale: np.ndarray | None = None  # meta.critic_norm = std, once frozen

    def set_scale(self, s: np.ndarray) -> None:
        """Freeze the critics' channel scale ``s`` (and the derived ``w_task / s`` and
        ``s_c`` tensors every update uses)."""
        self.scale = np.asarray(s, dtype=np.float64).copy()
        self._norm = (self.scale,
                      self._tensor((self.w_task_np / self.scale).astype(np.float32)),
                      self._tensor(self.scale[self.cost_dims].astype(np.float32)))

    def update(self, stage: int, lam: np.ndarray, reward_std_scale: Callable[[], np.ndarray],
               low_level_values: Callable | None = None) -> dict[str, float]:
        """One meta update at multiplier ``lam`` (the trainer's; 0 before Stage 3); returns
        the losses. ``reward_std_scale()`` gives the scale frozen at the first update under
        ``meta.critic_norm = std``; ``low_level_values`` the values ``meta.critic =
        low_level`` climbs."""
        m = self.cfg3 if stage == 3 else self.cfg.meta
        idx = self.buf.sample_indices(self.rng, m.batch_size)
        lam_t = torch.as_tensor(lam, dtype=torch.float32, device=self.device)
        if m.critic == "low_level":
            obs = self._tensor(self.buf.data["obs"][idx])
            info = actor_update_on(self.state, obs, low_level_values, m, self.w_task,
                                   self.cost_dims, lam_t, self.thresholds, self.tgen)
            self._average(stage)
            return info
        w_task, thresholds = self.w_task, self.thresholds
        if m.critic_norm == "std":
            # critics in units s ⊙ ψ: pass s ⊙ r^K, w_task / s, λ / s_c, b·s_c — the same
            # J_λ = w_task·ψ − λ·(ψ_c − b) in raw units
            if self.scale is None:
                self.set_scale(reward_std_scale())
            _, w_task, sc = self._norm
            lam_t = lam_t / sc
            thresholds = thresholds * sc
        batch = self.batch(idx)
        use_head = m.z_head and stage == 3
        if use_head and m.z_head_fit == "lstsq" and self.state.n_updates % Z_HEAD_REFIT_EVERY == 0:
            # refit the heads on the most recent decisions, in the critics' units
            recent = self.batch(self.buf.last_indices(meta_policy.Z_HEAD_WINDOW))
            refit_z_head(self.state, recent, self.cfg.meta, self.cfg.td3.gamma, w_task,
                         self.cost_dims, lam_t, thresholds, self.tgen)
        info = meta_policy.meta_update(self.state, batch, m, self.cfg.td3.gamma, w_task,
                                       self.cost_dims, lam_t, thresholds, self.tgen,
                                       use_head=use_head)
        self._average(stage)
        return info

    def batch(self, idx: np.ndarray) -> MetaBatch:
        """Rows ``idx`` of the decision replay as tensors, the option returns in the
        critics' units (``s ⊙ r^K`` under ``meta.critic_norm = std``)."""
        b = self.buf.get(idx)
        if self.cfg.meta.critic_norm == "std":
            b["ret"] = (b["ret"] * self._norm[0]).astype(np.float32)
        return MetaBatch(*(self._tensor(b[k]) for k in MetaBatch._fields))

    def _average(self, stage: int) -> None:
        """``meta.actor_avg``: fold this update's actor into ω̄ (Stage 3 only)."""
        if self.cfg.meta.actor_avg > 0 and stage == 3:
            average_actor(self.state, self.cfg.meta.actor_avg)

    def _tensor(self, x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, device=self.device)

