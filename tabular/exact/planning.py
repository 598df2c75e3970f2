"""Exact planning on a :class:`~tabular.model.TabularCMDP` (scipy.sparse throughout).

For a stationary policy ``π`` (``(S, A)`` rows on the simplex)::

    P_π[s, s'] = Σ_a π[s,a] P[s,a,s']          R_π[s] = Σ_a π[s,a] R[s,a,:]
    V^π = (I − γ P_π)^{-1} R_π   ∈ R^{S×d}      (sparse direct solve, all d at once)
    d^π = (I − γ P_π^T)^{-1} μ                  (discounted state occupancy, Σ = 1/(1−γ))
    x^π[s,a] = d^π[s] π[s,a]                    (the occupancy of the LP, docs/math.md §2)

For a scalarization ``w``: ``Q_w = R·w + γ P V``; value iteration, policy iteration
(Howard; exact up to the linear solve), and the canonical option ``π_z`` of docs/math.md §4.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from tabular.model import TabularCMDP

#: docs/math.md §4: actions whose optimal Q is within TIE_TOL·max(1, |max Q|) of the max tie.
TIE_TOL = 1e-8
#: Policy iteration switches an action only if it improves Q by more than this (relative).
PI_IMPROVE_TOL = 1e-12


@dataclass(frozen=True)
class PlanningResult:
    """Result of value or policy iteration for one scalarization.

    Attributes:
        v: ``(S,)`` optimal scalar values.
        q: ``(S, A)`` optimal scalar Q-values.
        policy: ``(S, A)`` a greedy policy (deterministic, one-hot).
        iterations: sweeps (VI) or improvement steps (PI).
        residual: final ``‖T v − v‖_∞``.
    """

    v: np.ndarray
    q: np.ndarray
    policy: np.ndarray
    iterations: int
    residual: float


def as_policy(cmdp: TabularCMDP, policy: np.ndarray) -> np.ndarray:
    """Deterministic actions ``(S,)`` → one-hot ``(S, A)``; stochastic ``(S, A)`` passes through."""
    policy = np.asarray(policy)
    if policy.ndim == 1:
        out = np.zeros((cmdp.S, cmdp.A))
        out[np.arange(cmdp.S), policy.astype(int)] = 1.0
        return out
    if policy.shape != (cmdp.S, cmdp.A):
        raise ValueError(
            f"policy must be (S,) or (S, A) = ({cmdp.S}, {cmdp.A}), got {policy.shape}"
        )
    return policy.astype(float)


def policy_selector(cmdp: TabularCMDP, policy: np.ndarray) -> sp.csr_matrix:
    """``Π`` of shape ``(S, S·A)`` with ``Π[s, s·A+a] = π[s,a]``, so ``P_π = Π P``."""
    pi = as_policy(cmdp, policy)
    S, A = cmdp.S, cmdp.A
    rows = np.repeat(np.arange(S), A)
    cols = np.arange(S * A)
    return sp.csr_matrix((pi.ravel(), (rows, cols)), shape=(S, S * A))


def transition_matrix(cmdp: TabularCMDP, policy: np.ndarray) -> sp.csr_matrix:
    """``P_π`` as CSR ``(S, S)``."""
    return (policy_selector(cmdp, policy) @ cmdp.P).tocsr()


def reward_vector(cmdp: TabularCMDP, policy: np.ndarray) -> np.ndarray:
    """``R_π`` of shape ``(S, d)``."""
    return np.einsum("sa,sad->sd", as_policy(cmdp, policy), cmdp.R)


def _solve(M: sp.spmatrix, rhs: np.ndarray) -> np.ndarray:
    lu = spla.splu(sp.csc_matrix(M))
    return lu.solve(np.asarray(rhs, dtype=float))


def evaluate_policy(cmdp: TabularCMDP, policy: np.ndarray) -> np.ndarray:
    """Exact ``V^π`` of shape ``(S, d)`` by one sparse LU solve."""
    Ppi = transition_matrix(cmdp, policy)
    M = sp.identity(cmdp.S, format="csc") - cmdp.gamma * Ppi
    return _solve(M, reward_vector(cmdp, policy))


def policy_return(cmdp: TabularCMDP, policy: np.ndarray) -> np.ndarray:
    """``V(π) = μ·V^π`` ∈ ``R^d``."""
    return cmdp.mu @ evaluate_policy(cmdp, policy)


def state_occupancy(cmdp: TabularCMDP, policy: np.ndarray) -> np.ndarray:
    """``d^π = (I − γ P_π^T)^{-1} μ`` (unnormalised, sums to ``1/(1−γ)``)."""
    Ppi = transition_matrix(cmdp, policy)
    M = sp.identity(cmdp.S, format="csc") - cmdp.gamma * Ppi.T
    return _solve(M, cmdp.mu)


def occupancy(cmdp: TabularCMDP, policy: np.ndarray) -> np.ndarray:
    """State-action occupancy ``x[s,a] = d^π[s] π[s,a]`` of shape ``(S, A)``."""
    return state_occupancy(cmdp, policy)[:, None] * as_policy(cmdp, policy)


def policy_from_occupancy(x: np.ndarray) -> np.ndarray:
    """``π[a|s] = x[s,a] / Σ_a x[s,a]``, uniform where never visited (docs/math.md §2)."""
    x = np.maximum(np.asarray(x, float), 0.0)
    tot = x.sum(axis=1, keepdims=True)
    A = x.shape[1]
    with np.errstate(invalid="ignore", divide="ignore"):
        pi = np.where(tot > 0, x / np.where(tot > 0, tot, 1.0), 1.0 / A)
    return pi


def scalar_reward(cmdp: TabularCMDP, w: np.ndarray) -> np.ndarray:
    """``R·w`` of shape ``(S, A)``."""
    w = np.asarray(w, dtype=float)
    if w.shape != (cmdp.d,):
        raise ValueError(f"weights must have shape ({cmdp.d},), got {w.shape}")
    return cmdp.R @ w


def q_from_v(cmdp: TabularCMDP, r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``Q = r + γ P v`` for scalar reward ``r`` ``(S, A)`` and values ``v`` ``(S,)``."""
    return r + cmdp.gamma * (cmdp.P @ v).reshape(cmdp.S, cmdp.A)


def _greedy(q: np.ndarray) -> np.ndarray:
    pi = np.zeros_like(q)
    pi[np.arange(q.shape[0]), np.argmax(q, axis=1)] = 1.0
    return pi


def value_iteration(
    cmdp: TabularCMDP,
    w: np.ndarray,
    tol: float = 1e-10,
    max_iter: int = 1_000_000,
    v0: np.ndarray | None = None,
) -> PlanningResult:
    """Value iteration for reward ``R·w``; stops when ``‖v − v*‖_∞ ≤ tol`` is guaranteed.

    The stopping rule ``‖T v − v‖_∞ ≤ tol (1 − γ) / γ`` bounds the distance of ``T v`` to
    ``v*`` by ``tol`` (contraction with modulus γ).
    """
    r = scalar_reward(cmdp, w)
    v = np.zeros(cmdp.S) if v0 is None else np.asarray(v0, float).copy()
    g = cmdp.gamma
    stop = tol * (1 - g) / max(g, 1e-300)
    res = np.inf
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (it is reported)
        q = q_from_v(cmdp, r, v)
        v_new = q.max(axis=1)
        res = float(np.max(np.abs(v_new - v)))
        v = v_new
        if res <= stop:
            break
    q = q_from_v(cmdp, r, v)
    return PlanningResult(v=q.max(axis=1), q=q, policy=_greedy(q), iterations=it, residual=res)


def policy_iteration(
    cmdp: TabularCMDP, w: np.ndarray, init: np.ndarray | None = None, max_iter: int = 10_000
) -> PlanningResult:
    """Howard policy iteration for reward ``R·w`` (exact: each evaluation is a sparse solve).

    Args:
        init: optional initial deterministic actions ``(S,)`` (a warm start).
    """
    r = scalar_reward(cmdp, w)
    S = cmdp.S
    acts = np.zeros(S, dtype=int) if init is None else np.asarray(init, dtype=int).copy()
    idx = np.arange(S)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (it is reported)
        Ppi = cmdp.P[idx * cmdp.A + acts]
        v = _solve(sp.identity(S, format="csc") - cmdp.gamma * Ppi, r[idx, acts])
        q = q_from_v(cmdp, r, v)
        best = np.argmax(q, axis=1)
        cur = q[idx, acts]
        gain = q[idx, best] - cur
        switch = gain > PI_IMPROVE_TOL * np.maximum(1.0, np.abs(cur))
        if not np.any(switch):
            break
        acts = np.where(switch, best, acts)
    res = float(np.max(np.abs(q.max(axis=1) - v)))
    return PlanningResult(v=v, q=q, policy=as_policy(cmdp, acts), iterations=it, residual=res)


def optimal_actions(cmdp: TabularCMDP, w: np.ndarray, init: np.ndarray | None = None) -> np.ndarray:
    """Deterministic optimal actions ``(S,)`` for ``R·w`` (policy iteration)."""
    return np.argmax(policy_iteration(cmdp, w, init=init).policy, axis=1)


def tie_policy(q: np.ndarray, tie_tol: float = TIE_TOL) -> np.ndarray:
    """Uniform over actions within ``tie_tol·max(1, |max Q|)`` of the max, per state."""
    qmax = q.max(axis=1, keepdims=True)
    ties = q >= qmax - tie_tol * np.maximum(1.0, np.abs(qmax))
    return ties / ties.sum(axis=1, keepdims=True)


def canonical_option(
    cmdp: TabularCMDP, z: np.ndarray, init: np.ndarray | None = None
) -> np.ndarray:
    """The canonical low-level policy ``π_z`` (docs/math.md §4), shape ``(S, A)``.

    Optimal for reward ``z·R`` with discount γ, uniform over the actions whose optimal Q
    is within ``TIE_TOL·max(1, |max Q|)`` of the maximum; ``z = 0`` gives the uniform policy.
    """
    z = np.asarray(z, dtype=float)
    if not np.any(z):
        return np.full((cmdp.S, cmdp.A), 1.0 / cmdp.A)
    res = policy_iteration(cmdp, z, init=init)
    return tie_policy(res.q)
