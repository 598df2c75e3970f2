"""The reward/cost sign convention (docs/math.md §1), in one place.

A reward vector ``r ∈ R^d`` is "higher is better" in every dimension. A cost
dimension ``k`` stores the *negated* cost, ``r_k = -c_k`` with ``c_k ≥ 0``, so a
low level scalarises every dimension the same way (``z·r``) and a large ``z_k`` on a
cost dimension means "avoid that cost". Constraints are on costs:
``C_i(π) = -V_{k_i}(π) ≤ b_i``.
"""

from __future__ import annotations

import numpy as np

#: The paper's reward order for the corridor tasks.
CORRIDOR_REWARD_NAMES: tuple[str, ...] = ("goal", "progress", "energy", "collision")
#: Index of the collision (cost) dimension in the corridor reward vector.
CORRIDOR_COST_DIMS: tuple[int, ...] = (3,)
#: The paper's task weights (goal only).
CORRIDOR_W_TASK: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)


def costs_from_values(values: np.ndarray, cost_dims) -> np.ndarray:
    """Costs ``c = -V[..., cost_dims]`` from value/return vectors (last axis = d)."""
    return -np.asarray(values)[..., np.asarray(cost_dims, dtype=int)]


def reward_from_cost(cost: np.ndarray | float) -> np.ndarray | float:
    """The reward-vector entry that stores a (non-negative) cost: ``r_k = -c_k``."""
    return -np.asarray(cost) if isinstance(cost, np.ndarray) else -float(cost)


def task_dims(d: int, cost_dims) -> np.ndarray:
    """Indices of the non-cost dimensions, in order (the default objectives of a front)."""
    cost = set(int(k) for k in np.atleast_1d(cost_dims))
    return np.array([i for i in range(d) if i not in cost], dtype=int)


def default_w_task(d: int) -> np.ndarray:
    """``e_0``: the first reward dimension is the task (docs/formats.md)."""
    w = np.zeros(d)
    w[0] = 1.0
    return w


def lagrangian_weights(w_task: np.ndarray, cost_dims, lam: np.ndarray) -> np.ndarray:
    """Weights ``w`` with ``w·r = w_task·r − λ·c`` (up to the constant ``λ·b``).

    Because ``r_k = -c_k`` on cost dimension ``k``, penalising the cost by ``λ``
    adds ``+λ`` to the weight of that reward dimension.
    """
    w = np.array(w_task, dtype=float, copy=True)
    for k, l in zip(np.atleast_1d(cost_dims).astype(int), np.atleast_1d(lam)):
        w[k] += float(l)
    return w
