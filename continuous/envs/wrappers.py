"""Wrappers that turn the corridor's reward vector into what other libraries expect."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class ScalarizeReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Scalar reward ``w · r`` for single-objective libraries (SB3, CleanRL, …).

    ``info["vector_reward"]`` keeps the vector ``r`` (float32, as returned by the env);
    the weights are :attr:`weights` (not copied into every ``info``: Gymnasium's vector
    envs pay per ``info`` key and step). With the sign convention of docs/math.md §1 a
    positive weight on the collision dimension penalises collisions:
    ``w = [1, 0, 0, λ]`` gives ``r_goal − λ c``.

    Args:
        env: an env whose ``unwrapped.reward_space`` is a ``Box`` of shape ``(d,)``.
        weights: ``(d,)`` finite weights.
    """

    def __init__(self, env: gym.Env, weights: np.ndarray | list[float]):
        gym.utils.RecordConstructorArgs.__init__(self, weights=weights)
        gym.Wrapper.__init__(self, env)
        space = getattr(env.unwrapped, "reward_space", None)
        if space is None or len(space.shape) != 1:
            raise ValueError("env: must have a 1-D reward_space (a vector-reward env)")
        self.reward_dim = int(space.shape[0])
        self.set_weights(weights)

    def set_weights(self, weights: np.ndarray | list[float]) -> None:
        """Change ``w`` (shape ``(d,)``, finite)."""
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (self.reward_dim,) or not np.all(np.isfinite(w)):
            raise ValueError(
                f"weights: must be {self.reward_dim} finite numbers, got {np.asarray(weights)!r}"
            )
        self.weights = w

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        vec = np.asarray(reward)
        info["vector_reward"] = vec
        return obs, float(np.dot(vec, self.weights)), terminated, truncated, info
