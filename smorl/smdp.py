"""SMDP return accumulation and targets (docs/math.md §5).

An option started at step ``t`` runs ``k ≤ K`` steps (fewer when the episode
terminates or truncates). Its discounted vector return and bootstrap factor are::

    r^K = Σ_{j<k} γ^j r_{t+j}              (the discounted inner sum; the paper prints
                                            an undiscounted sum — see docs/math.md §5)
    y   = r^K + γ^k (1 − δ) · V(s_{t+k})   (δ = 1 only on *termination*; on truncation
                                            the next state is bootstrapped, Gymnasium's rule)

The paper's Eq. 1 prints the bootstrap factor as ``(1 − γ)``; we read it as ``γ^k(1 − δ)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class SMDPAccumulator:
    """Accumulates one option's discounted vector return step by step."""

    gamma: float
    d: int
    ret: np.ndarray = field(init=False)
    steps: int = field(init=False, default=0)
    discount: float = field(init=False, default=1.0)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.ret = np.zeros(self.d)
        self.steps = 0
        self.discount = 1.0

    def add(self, reward: np.ndarray) -> None:
        """Add the reward vector of the next executed step."""
        self.ret = self.ret + self.discount * np.asarray(reward, dtype=float)
        self.discount *= self.gamma
        self.steps += 1


def discounted_sum(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """``Σ_j γ^j r_j`` over the first axis of ``rewards`` (shape ``(k, …)``)."""
    rewards = np.asarray(rewards, dtype=float)
    return np.tensordot(gamma ** np.arange(len(rewards)), rewards, axes=(0, 0))


def smdp_target(
    ret: np.ndarray, steps: np.ndarray, terminated: np.ndarray, next_value: np.ndarray, gamma: float
) -> np.ndarray:
    """Batched ``y = r^K + γ^k (1 − δ) V(s')``.

    Args:
        ret: ``(B, d)`` discounted option returns.
        steps: ``(B,)`` steps actually executed.
        terminated: ``(B,)`` 1 where the episode *terminated* inside the option.
        next_value: ``(B, d)`` (or ``(B,)``) value at the next decision state.
        gamma: per-step discount.
    """
    steps = np.asarray(steps, dtype=float)
    boot = (gamma**steps) * (1.0 - np.asarray(terminated, dtype=float))
    nv = np.asarray(next_value, dtype=float)
    if nv.ndim == 2:
        boot = boot[:, None]
    return np.asarray(ret, dtype=float) + boot * nv
