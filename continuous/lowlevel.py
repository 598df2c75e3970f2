"""The TD3 learner of the package: a replay buffer of ``(s, z, a, r, s')``, acting with
exploration, and the update step (paper §3.2; docs/math.md §8).

One :class:`LowLevelLearner` is the low level ``π(a|s, z)`` of the hierarchical trainer
(:mod:`continuous.trainer`, Stages 1–2): each sampled transition is relabelled with extra
``z`` drawn from the buffer's stored ``z``, and the reward it learns from may be scaled
per channel (``td3.reward_norm``, ``td3.reward_scale``). The flat TD3-Lagrangian baseline
(:mod:`continuous.baselines`) is the same learner with a two-channel reward ``[task, −c]``,
no stored ``z`` and the Lagrangian's weights ``z_λ`` given to each update, so that the two
methods differ only in what they are asked to learn, not in how TD3 learns it.

Every draw comes from the generators it is given (``rng`` for actions, noise and replay
sampling; ``tgen`` for the update's target noise), in a fixed order per call, so a run
that saves and restores them resumes exactly.
"""

from __future__ import annotations

import numpy as np
import torch

from continuous.config import TD3Config
from continuous.replay import ReplayBuffer
from continuous.td3 import TD3Batch, make_td3, policy, td3_update
from smorl.relabel import relabel_indices

#: Smallest standard deviation ``td3.reward_norm = "std"`` divides a reward channel by
#: (a channel that has not varied yet is scaled by at most 1 / this).
REWARD_STD_FLOOR = 1e-2


class LowLevelLearner:
    """TD3 with twin vector critics on its own replay buffer.

    Args:
        obs_dim, z_dim, act_dim: sizes of the observation, of ``z`` (= the reward
            dimension the critics predict) and of the action.
        cfg: the TD3 settings.
        rng, tgen: the run's NumPy and torch generators (shared with the rest of the run).
        init_gen: the generator the networks are initialised from.
        device: torch device.
        store_z: keep each transition's ``z`` in the buffer (the hierarchical low level);
            without it every update is given its ``z`` (the flat baseline).
        scale_rewards: apply ``cfg.reward_norm`` / ``cfg.reward_scale`` to sampled rewards.
    """

    def __init__(self, obs_dim: int, z_dim: int, act_dim: int, cfg: TD3Config,
                 rng: np.random.Generator, tgen: torch.Generator, init_gen: torch.Generator,
                 device: torch.device, store_z: bool = True, scale_rewards: bool = True):
        self.cfg, self.rng, self.tgen, self.device = cfg, rng, tgen, device
        self.act_dim, self.d = act_dim, z_dim
        self.store_z, self.scale_rewards = store_z, scale_rewards
        self.state = make_td3(obs_dim, z_dim, act_dim, cfg, init_gen, device)
        spec = {"obs": ((obs_dim,), np.float32)}
        if store_z:
            spec["z"] = ((z_dim,), np.float32)
        spec.update({"act": ((act_dim,), np.float32), "rew": ((z_dim,), np.float32),
                     "next_obs": ((obs_dim,), np.float32), "terminated": ((), np.float32)})
        self.buf = ReplayBuffer(cfg.buffer_size, spec)
        # running per-channel statistics of the per-step rewards (Welford)
        self.rew_count = 0
        self.rew_mean = np.zeros(z_dim)
        self.rew_m2 = np.zeros(z_dim)

    # ------------------------------------------------------------ acting

    def act(self, obs: np.ndarray, z: np.ndarray, explore: bool, random: bool = False,
            client=None) -> np.ndarray:
        """The normalised action in ``[-1, 1]``: uniform when ``random`` (before learning
        starts), else ``π(s, z)`` (from ``client``, a lockstep batch, when given) plus
        Gaussian noise of std ``expl_noise`` when ``explore``."""
        if random:
            return self.rng.uniform(-1.0, 1.0, self.act_dim)
        if client is not None:
            a = client.act(np.asarray(obs, dtype=np.float32), z)
        else:
            with torch.no_grad():
                o = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)
                zt = torch.as_tensor(z, dtype=torch.float32, device=self.device)
                a = policy(self.state.actor, o.view(1, -1), zt.view(1, -1))[0].cpu().numpy()
            a = a.astype(np.float64)
        if explore and self.cfg.expl_noise > 0:
            a = np.clip(a + self.rng.normal(0.0, self.cfg.expl_noise, self.act_dim), -1.0, 1.0)
        return a

    # ------------------------------------------------------------ rewards

    def observe_reward(self, r: np.ndarray) -> None:
        """Fold one per-step reward vector into the running channel statistics."""
        self.rew_count += 1
        delta = r - self.rew_mean
        self.rew_mean += delta / self.rew_count
        self.rew_m2 += delta * (r - self.rew_mean)

    def reward_std_scale(self) -> np.ndarray:
        """``1 / std`` of each channel's per-step reward so far (1 where unknown)."""
        if self.rew_count < 2:
            return np.ones(self.d)
        var = self.rew_m2 / (self.rew_count - 1)
        return 1.0 / np.sqrt(np.maximum(var, REWARD_STD_FLOOR**2))

    def reward_scale(self) -> np.ndarray:
        """The per-channel factors ``s`` of the reward the low level learns from (``s ⊙ r``):
        ``td3.reward_norm`` (1 / running std, std floored at :data:`REWARD_STD_FLOOR`) times
        ``td3.reward_scale``."""
        s = self.reward_std_scale() if self.cfg.reward_norm == "std" else np.ones(self.d)
        if self.cfg.reward_scale:
            s = s * np.asarray(self.cfg.reward_scale, dtype=np.float64)
        return s

    def stats_state(self) -> np.ndarray:
        """The reward statistics as one ``(3, d)`` array (count, mean, M2) for checkpoints."""
        return np.stack([np.full(self.d, float(self.rew_count)), self.rew_mean, self.rew_m2])

    def load_stats(self, stats: np.ndarray) -> None:
        stats = np.asarray(stats, dtype=np.float64)
        self.rew_count = int(stats[0, 0])
        self.rew_mean, self.rew_m2 = stats[1].copy(), stats[2].copy()

    # ------------------------------------------------------------ learning

    def update(self, z: np.ndarray | None = None, client=None) -> dict[str, float]:
        """One TD3 update on a sampled batch; returns the losses.

        The batch's ``z`` are the stored ones, relabelled with ``n_relabel`` extra ``z``
        from the buffer — or, when ``z`` is given, that one ``z`` for every row (no
        relabeling). ``client`` (a lockstep batch) computes the update for all the batch's
        runs at once.
        """
        t = self.cfg
        b = self.buf.get(self.buf.sample_indices(self.rng, t.batch_size))
        extra = None
        if z is None and t.n_relabel > 0:
            zidx = relabel_indices(self.rng, t.batch_size, self.buf.size, t.n_relabel)
            extra = self._tensor(self.buf.data["z"][zidx])
        if self.scale_rewards and (t.reward_norm != "none" or t.reward_scale):
            b["rew"] = (b["rew"] * self.reward_scale()).astype(np.float32)
        zb = b["z"] if z is None else np.broadcast_to(z, (t.batch_size, len(z))).copy()
        batch = TD3Batch(*(self._tensor(x) for x in
                           (b["obs"], zb, b["act"], b["rew"], b["next_obs"], b["terminated"])))
        if client is not None:
            return client.update(batch, extra)
        return td3_update(self.state, batch, extra, t, self.tgen)

    def _tensor(self, x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, device=self.device)
