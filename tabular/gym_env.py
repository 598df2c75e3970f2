"""A Gymnasium env of a :class:`~tabular.model.TabularCMDP` (for the deep cross-check).

Description
    One episode of the CMDP: ``s_0 ~ μ``, ``s_{t+1} ~ P[s_t, a_t, ·]``, reward vector
    ``R[s_t, a_t]`` (the file stores expected rewards). The CMDP is continuing, so an
    episode only *truncates*, after ``horizon`` steps; the meta-policy then bootstraps.

Action Space
    ``Discrete(A)``; with ``action_mode="distribution"`` a probability vector
    ``Box(0, 1, (A,))`` from which the env draws the action itself (with its own
    ``np_random``). A stochastic policy then acts through a deterministic callable,
    ``obs ↦ π(·|s)``, and an episode is reproduced exactly by its reset seed and the
    vectors it was given (the continuous trainer's exact resumption needs that).

Observation Space
    ``Box(0, 1, (S,))``: the one-hot encoding of the state (a network input); the state
    index itself is ``info["state"]``.

Rewards
    The reward **vector** ``R[s, a] ∈ R^d`` as an ``ndarray`` (MO-Gymnasium convention,
    with a ``reward_space`` attribute); each component by name in ``info``.

Costs
    ``info["cost"]``: ``c = −R[s, a, cost_dims]`` (``(m,)``; docs/math.md §1), and their sum in
    ``info["cost_total"]``.

Starting State
    ``s_0 ~ μ``.

Episode End
    Truncation at ``horizon`` steps; never terminates.

Arguments
    ``cmdp``, ``horizon`` (default 100), ``action_mode`` (``"index"`` or
    ``"distribution"``).

Randomness only through ``self.np_random`` after ``super().reset(seed=seed)``.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np

from tabular.model import TabularCMDP


class TabularCMDPEnv(gym.Env):
    """See the module docstring."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, cmdp: TabularCMDP, horizon: int = 100, action_mode: str = "index"):
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if action_mode not in ("index", "distribution"):
            raise ValueError(f"action_mode must be 'index' or 'distribution', got {action_mode!r}")
        self.cmdp = cmdp
        self.horizon = int(horizon)
        self.action_mode = action_mode
        if action_mode == "index":
            self.action_space = gym.spaces.Discrete(cmdp.A)
        else:
            self.action_space = gym.spaces.Box(0.0, 1.0, (cmdp.A,), dtype=np.float64)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (cmdp.S,), dtype=np.float32)
        lo = cmdp.R.min(axis=(0, 1)).astype(np.float32)
        hi = cmdp.R.max(axis=(0, 1)).astype(np.float32)
        self.reward_space = gym.spaces.Box(lo, hi, (cmdp.d,), dtype=np.float32)
        self._P = cmdp.P
        self._state = 0
        self._t = 0

    @property
    def state(self) -> int:
        return self._state

    def _obs(self) -> np.ndarray:
        o = np.zeros(self.cmdp.S, dtype=np.float32)
        o[self._state] = 1.0
        return o

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._state = int(self.np_random.choice(self.cmdp.S, p=self.cmdp.mu))
        self._t = 0
        return self._obs(), {"state": self._state}

    def step(self, action):
        if self.action_mode == "distribution":
            p = np.asarray(action, dtype=float)
            if p.shape != (self.cmdp.A,) or np.any(p < 0) or not np.isclose(p.sum(), 1.0):
                raise ValueError(f"action must be a probability vector of length {self.cmdp.A}")
            action = self.np_random.choice(self.cmdp.A, p=p / p.sum())
        a = int(action)
        if not 0 <= a < self.cmdp.A:
            raise ValueError(f"action must be in [0, {self.cmdp.A}), got {action}")
        s = self._state
        row = s * self.cmdp.A + a
        lo, hi = self._P.indptr[row], self._P.indptr[row + 1]
        probs = self._P.data[lo:hi]
        nxt = int(self._P.indices[lo + self.np_random.choice(hi - lo, p=probs / probs.sum())])
        r = self.cmdp.R[s, a].copy()
        cost = -r[self.cmdp.cost_dims]
        self._state = nxt
        self._t += 1
        info = {"state": nxt, "cost": cost, "cost_total": float(cost.sum())}
        info.update({name: float(v) for name, v in zip(self.cmdp.reward_names, r)})
        return self._obs(), r, False, self._t >= self.horizon, info

    def get_state(self) -> dict:
        """A snapshot of everything the env's future depends on (state, step count, random
        stream): after :meth:`set_state` the same actions give the same transitions (a
        lookahead from a decision state, the continuous trainer's ``meta.probes``)."""
        return {"state": self._state, "t": self._t,
                "rng": self.np_random.bit_generator.state}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` snapshot."""
        self._state, self._t = int(state["state"]), int(state["t"])
        self.np_random.bit_generator.state = state["rng"]
