"""``OptionEnv(env, low_level, K)``: the SMDP on which the meta-policy is an agent.

Its action is a scalarisation ``z``; one ``step(z)`` runs the low level
``a = low_level(obs, z)`` in the wrapped env for up to ``K`` steps (fewer if the
episode terminates or truncates) and returns (docs/math.md §5)::

    obs'        the state at the next decision
    reward      r^K = Σ_{j<k} γ^j r_j   (discounted vector return, SMDPAccumulator)
    terminated  the wrapped env terminated inside the option (δ = 1: no bootstrap)
    truncated   the wrapped env truncated inside the option (bootstrap from obs')
    info        {"steps": k, "undiscounted": Σ_j r_j, "discount": γ^k, "env_info": last info}

``low_level`` is any callable ``(obs, z) -> action`` (a TD3 actor on the corridor, the
exact option ``π_z`` on a gridworld); ``on_step(StepRecord)`` is called after every
primitive step (the trainer stores low-level transitions and updates there).
``step(z, max_steps=m)`` cuts the option after ``m < K`` steps (the trainer ends each
stage exactly on its budget); a cut option is bootstrapped like a truncated one.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from smorl.smdp import SMDPAccumulator


class StepRecord(NamedTuple):
    """One primitive transition inside an option."""

    obs: np.ndarray
    z: np.ndarray
    action: Any
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: bool
    truncated: bool
    info: dict


def reward_dim(env: gym.Env) -> int | None:
    """``d`` from the env's ``reward_space`` (MO-Gymnasium convention), if it has one."""
    space = getattr(env.unwrapped, "reward_space", None) or getattr(env, "reward_space", None)
    if space is not None and getattr(space, "shape", None):
        return int(space.shape[0])
    return None


class OptionEnv(gym.Env):
    """An SMDP env whose action is ``z ∈ [0,1]^d`` (see the module docstring)."""

    def __init__(self, env: gym.Env, low_level: Callable[[Any, np.ndarray], Any], K: int,
                 gamma: float, d: int | None = None,
                 on_step: Callable[[StepRecord], None] | None = None):
        if K < 1:
            raise ValueError(f"K must be >= 1, got {K}")
        d = d if d is not None else reward_dim(env)
        if d is None:
            raise ValueError("reward dimension unknown: pass d= or give the env a reward_space")
        self.env = env
        self.low_level = low_level
        self.K = int(K)
        self.gamma = float(gamma)
        self.d = int(d)
        self.on_step = on_step
        self.observation_space = env.observation_space
        self.action_space = gym.spaces.Box(0.0, 1.0, (self.d,), dtype=np.float32)
        self._acc = SMDPAccumulator(self.gamma, self.d)
        self._obs = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        return obs, info

    def step(self, z: np.ndarray, max_steps: int | None = None):
        """Run one option of ``min(K, max_steps)`` steps (``max_steps`` cuts it short)."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        z = np.asarray(z)
        acc = self._acc
        acc.reset()
        undiscounted = np.zeros(self.d)
        obs = self._obs
        terminated = truncated = False
        info: dict = {}
        limit = self.K if max_steps is None else max(1, min(self.K, int(max_steps)))
        while acc.steps < limit:
            action = self.low_level(obs, z)
            next_obs, reward, terminated, truncated, info = self.env.step(action)
            reward = np.asarray(reward, dtype=float)
            acc.add(reward)
            undiscounted += reward
            if self.on_step is not None:
                self.on_step(StepRecord(obs, z, action, reward, next_obs, bool(terminated),
                                        bool(truncated), info))
            obs = next_obs
            if terminated or truncated:
                break
        self._obs = obs
        out_info = {"steps": acc.steps, "undiscounted": undiscounted,
                    "discount": self.gamma ** acc.steps, "env_info": info}
        return obs, acc.ret.copy(), bool(terminated), bool(truncated), out_info

    def can_probe(self) -> bool:
        """Whether the wrapped env can snapshot and restore its state (:meth:`probe`)."""
        u = self.env.unwrapped
        return callable(getattr(u, "get_state", None)) and callable(getattr(u, "set_state", None))

    def probe(self, z: np.ndarray):
        """A counterfactual option: run ``z`` for up to ``K`` steps from the current state
        and put the env back as it was (``get_state``/``set_state`` of the unwrapped env,
        random stream included, so the real continuation is unaffected and the obstacles
        move in the probe as they will in the real run). No ``on_step`` calls; the time
        limit is not counted (a probe near the episode's end is a valid option of the
        same SMDP, bootstrapped from where it ends). Returns ``(obs', r^K, terminated, k)``.
        """
        if self._obs is None:
            raise RuntimeError("call reset() before probe()")
        env = self.env.unwrapped
        snapshot = env.get_state()
        acc = SMDPAccumulator(self.gamma, self.d)
        obs = self._obs
        terminated = False
        try:
            while acc.steps < self.K:
                obs, reward, terminated, _, _ = env.step(self.low_level(obs, z))
                acc.add(np.asarray(reward, dtype=float))
                if terminated:
                    break
        finally:
            env.set_state(snapshot)
        return obs, acc.ret.copy(), bool(terminated), acc.steps

    def close(self) -> None:
        self.env.close()
