"""A tiny vector-reward env for tests, benchmarks and smoke checks (no MuJoCo).

``continuous.testing:VectorPoint-v0`` (``gym.make`` imports this module first) is a 2-D
point mass with a goal that flips sides when reached and one Brownian obstacle,
returning the corridor's reward vector ``[goal, progress, energy, collision]`` (the
collision entry is the negated cost, ``info["cost"]``). It terminates when the point
leaves ``[−3, 3]²`` and truncates after ``max_episode_steps`` (default 50).

Observation: ``[x, y, ẋ, ẏ, Δg_x, Δg_y, Δo_x, Δo_y]`` followed by zero padding up to
``obs_dim``. Arguments: ``obs_dim`` (≥ 8), ``nan_at_step`` (return a NaN reward at that
step of every episode; for the NaN guard tests). Deterministic given the reset seed and
the actions; randomness only through ``self.np_random``.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import register, registry

ENV_ID = "VectorPoint-v0"


class VectorPointEnv(gym.Env):
    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, obs_dim: int = 8, nan_at_step: int | None = None):
        if obs_dim < 8:
            raise ValueError("obs_dim must be >= 8")
        self.obs_dim = obs_dim
        self.nan_at_step = nan_at_step
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.reward_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float64)

    def _obs(self) -> np.ndarray:
        out = np.zeros(self.obs_dim)
        out[:8] = [*self.pos, *self.vel, *(self.goal - self.pos), *(self.obstacle - self.pos)]
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(-0.2, 0.2, 2) + np.array([-1.0, 0.0])
        self.vel = np.zeros(2)
        self.goal = np.array([1.0, 0.0])
        self.obstacle = np.array([0.0, self.np_random.uniform(-0.3, 0.3)])
        self.t = 0
        return self._obs(), {}

    def get_state(self) -> dict:
        """Snapshot for lookahead (``meta.probes``): position, velocity, goal, obstacle,
        time and the random stream."""
        return {"pos": self.pos.copy(), "vel": self.vel.copy(), "goal": self.goal.copy(),
                "obstacle": self.obstacle.copy(), "t": self.t,
                "rng": self.np_random.bit_generator.state}

    def set_state(self, state: dict) -> None:
        self.pos, self.vel = state["pos"].copy(), state["vel"].copy()
        self.goal, self.obstacle = state["goal"].copy(), state["obstacle"].copy()
        self.t = state["t"]
        self.np_random.bit_generator.state = state["rng"]

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        d0 = np.linalg.norm(self.goal - self.pos)
        self.vel = 0.8 * self.vel + 0.1 * a
        self.pos = self.pos + self.vel
        self.obstacle = self.obstacle + self.np_random.normal(0.0, 0.02, 2)
        d1 = np.linalg.norm(self.goal - self.pos)
        goal = 0.0
        if d1 < 0.2:
            goal = 10.0
            self.goal = -self.goal
            d1 = np.linalg.norm(self.goal - self.pos)
            d0 = d1
        cost = float(np.linalg.norm(self.obstacle - self.pos) < 0.25)
        r = np.array([goal, d0 - d1, -0.1 * float(a @ a), -cost])
        self.t += 1
        if self.nan_at_step is not None and self.t == self.nan_at_step:
            r[1] = np.nan
        terminated = bool(np.any(np.abs(self.pos) > 3.0))
        info = {"cost": cost, "goal": r[0], "progress": r[1], "energy": r[2], "collision": r[3]}
        return self._obs(), r, terminated, False, info


if ENV_ID not in registry:
    register(id=ENV_ID, entry_point=VectorPointEnv, max_episode_steps=50)

#: The id to pass to ``gym.make`` / ``TrainConfig.env_id`` from anywhere.
FULL_ID = "continuous.testing:" + ENV_ID
