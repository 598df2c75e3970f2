"""Dense reference implementations: the computations the fast solvers are checked against.

Tests, benchmarks and the claim checks import these; the fast code in ``tabular.exact``
never does, and this module imports nothing from ``tabular``, so a check always compares
two independent computations. Everything is dense NumPy and written for clarity (the
instances it serves are small): policy evaluation by one dense solve, the ``K``-step
option model by repeated products, the canonical option by dense policy iteration, soft
value iteration, and the soft and paper fixed points of the option SMDP.

Flat soft MDP with temperature ``α`` and scalar reward ``r`` ``(S, A)``::

    Q(s,a) = r(s,a) + γ Σ_s' P(s'|s,a) V(s')      V(s) = α log Σ_a exp(Q(s,a)/α)
    π(a|s) = exp((Q(s,a) − V(s))/α)

Soft SMDP over options (docs/math.md §6, one entropy bonus per decision): the same with
``r → u_λ[z, s]``, ``P → P^K_z`` and ``γ → γ^K``.
"""

from __future__ import annotations

import numpy as np

from smorl.boltzmann import boltzmann, entropy, soft_value

#: the canonical option is uniform over actions whose optimal Q is within this (relative,
#: ``max(1, |max Q|)``) of the maximum (docs/math.md §4).
TIE_TOL = 1e-8
#: policy iteration switches an action only when it improves Q by more than this (relative).
IMPROVE_TOL = 1e-12


def policy_matrices(P: np.ndarray, R: np.ndarray, pi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``P_π`` ``(S, S)`` and ``R_π`` ``(S, d)`` of a stochastic policy ``π`` ``(S, A)``."""
    return np.einsum("sa,sat->st", pi, P), np.einsum("sa,sad->sd", pi, R)


def option_model(
    P: np.ndarray, R: np.ndarray, gamma: float, pi: np.ndarray, K: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(P^K, R^K)`` of one policy: ``P^K = P_π^K``, ``R^K = Σ_{k<K} γ^k P_π^k R_π``."""
    Pz, Rz = policy_matrices(P, R, pi)
    M, acc = np.eye(P.shape[0]), np.zeros_like(Rz)
    for k in range(K):
        acc += gamma**k * M @ Rz
        M = M @ Pz
    return M, acc


def canonical_option(P: np.ndarray, R: np.ndarray, gamma: float, z: np.ndarray) -> np.ndarray:
    """``π_z`` ``(S, A)`` by dense policy iteration on ``z·R`` (docs/math.md §4).

    Uniform over the actions within :data:`TIE_TOL` of the optimal ``Q``; ``z = 0`` gives
    the uniform policy.
    """
    S = R.shape[0]
    r = R @ np.asarray(z, float)
    idx = np.arange(S)
    acts = np.zeros(S, dtype=int)
    while True:
        v = np.linalg.solve(np.eye(S) - gamma * P[idx, acts], r[idx, acts])
        q = r + gamma * P @ v
        cur = q[idx, acts]
        best = q.argmax(1)
        better = q[idx, best] - cur > IMPROVE_TOL * np.maximum(1.0, np.abs(cur))
        if not better.any():
            break
        acts = np.where(better, best, acts)
    top = q.max(axis=1, keepdims=True)
    tied = q >= top - TIE_TOL * np.maximum(1.0, np.abs(top))
    return tied / tied.sum(axis=1, keepdims=True)


def soft_vi(
    r: np.ndarray,
    P: np.ndarray,
    gamma: float,
    alpha: float,
    tol: float = 1e-12,
    v0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Soft value iteration. ``r`` ``(S, A)``, ``P`` ``(S, A, S)`` → ``(Q, π)``."""
    S = r.shape[0]
    v = np.zeros(S) if v0 is None else v0.copy()
    for _ in range(1_000_000):
        q = r + gamma * P @ v
        v_new = soft_value(q, alpha, axis=1)
        done = np.max(np.abs(v_new - v)) <= tol * (1 - gamma)
        v = v_new
        if done:
            break
    q = r + gamma * P @ v
    return q, boltzmann(q, alpha, axis=1)


def eval_dense(R: np.ndarray, P: np.ndarray, gamma: float, pi: np.ndarray) -> np.ndarray:
    """``V^π`` ``(S, d)`` for vector rewards ``R`` ``(S, A, d)``, ``P`` ``(S, A, S)``."""
    Ppi, Rpi = policy_matrices(P, R, pi)
    return np.linalg.solve(np.eye(R.shape[0]) - gamma * Ppi, Rpi)


def soft_q_of_policy(
    r: np.ndarray, P: np.ndarray, gamma: float, alpha: float, pi: np.ndarray
) -> np.ndarray:
    """Soft ``Q^π`` (entropy bonus at every decision) of a stochastic policy."""
    S = r.shape[0]
    Ppi = np.einsum("sa,sat->st", pi, P)
    rpi = np.sum(pi * r, axis=1) + alpha * entropy(pi, axis=1)
    v = np.linalg.solve(np.eye(S) - gamma * Ppi, rpi)
    return r + gamma * P @ v


def option_models(
    cmdp_R: np.ndarray, cmdp_P: np.ndarray, gamma: float, options: np.ndarray, K: int
) -> tuple[np.ndarray, np.ndarray]:
    """``R^K_z`` ``(nz, S, d)`` and ``P^K_z`` ``(nz, S, S)`` of option policies ``(nz, S, A)``.

    ``R^K_z = Σ_{k<K} γ^k P_z^k R_z`` (discounted inner sum, docs/math.md §5), ``P^K_z = P_z^K``.
    """
    pairs = [option_model(cmdp_P, cmdp_R, gamma, pi, K) for pi in options]
    return np.stack([r for _, r in pairs]), np.stack([p for p, _ in pairs])


def smdp_arrays(RK: np.ndarray, PK: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Options as actions: ``R`` ``(S, nz, d)`` and ``P`` ``(S, nz, S)``."""
    return np.transpose(RK, (1, 0, 2)), np.transpose(PK, (1, 0, 2))


def soft_smdp(
    u: np.ndarray,
    PK: np.ndarray,
    gK: float,
    alpha: float,
    tol: float = 1e-12,
    v0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Soft option-SMDP fixed point (docs/math.md §6, soft).

    ``u`` ``(nz, S)``, ``P^K`` ``(nz, S, S)`` → ``(Q (nz, S), V (S,), ω (S, nz))``.
    """
    S = u.shape[1]
    v = np.zeros(S) if v0 is None else v0.copy()
    for _ in range(1_000_000):
        q = u + gK * PK @ v
        v_new = soft_value(q, alpha, axis=0)
        done = np.max(np.abs(v_new - v)) <= tol * (1 - gK) * max(1.0, np.max(np.abs(v_new)))
        v = v_new
        if done:
            break
    q = u + gK * PK @ v
    return q, soft_value(q, alpha, axis=0), boltzmann(q, alpha, axis=0).T


def smdp_vector_values(RK: np.ndarray, PK: np.ndarray, gK: float, omega: np.ndarray) -> np.ndarray:
    """``ψ`` ``(nz, S, d)`` of the meta-policy ``ω`` ``(S, nz)``: ``ψ = R^K + γ^K P^K Ω ψ``.

    Solved through the state values: ``V = (I − γ^K P_ω)^{-1} R_ω``, ``ψ = R^K + γ^K P^K V``.
    """
    S = RK.shape[1]
    P_om = np.einsum("sz,zst->st", omega, PK)
    R_om = np.einsum("sz,zsd->sd", omega, RK)
    V = np.linalg.solve(np.eye(S) - gK * P_om, R_om)
    return RK + gK * np.einsum("zst,td->zsd", PK, V)


def decision_occupancy(mu: np.ndarray, PK: np.ndarray, gK: float, omega: np.ndarray) -> np.ndarray:
    """Discounted decision-state occupancy ``d = (I − γ^K P_ω^T)^{-1} μ`` (sums to 1/(1−γ^K))."""
    S = mu.shape[0]
    P_om = np.einsum("sz,zst->st", omega, PK)
    return np.linalg.solve(np.eye(S) - gK * P_om.T, mu)


def paper_fixed_point(
    RK: np.ndarray,
    PK: np.ndarray,
    gK: float,
    w: np.ndarray,
    alpha: float,
    log_mult: np.ndarray | None = None,
    omega0: np.ndarray | None = None,
    damping: float = 0.5,
    tol: float = 1e-10,
    max_iter: int = 20_000,
) -> tuple[np.ndarray, np.ndarray, float, int]:
    """The paper's fixed point ``ω = softmax(J^ω/α)``, ``J^ω = w·ψ^ω`` (docs/math.md §6 "paper").

    Damped iteration ``ω ← (1 − η) ω + η softmax(J^ω/α)`` with ``J^ω`` evaluated exactly
    (one dense solve of the scalar reward ``w·R`` per step). Works on option classes:
    ``RK`` ``(U, S, d)``, ``PK`` ``(U, S, S)``, ``log_mult`` ``(U,)`` the log multiplicity of
    each class on the grid. Returns ``(ω (U, S), J (U, S), residual, iterations)`` with
    ``residual = max |ω − softmax(J/α)|``.
    """
    U, S, _ = RK.shape
    lm = np.zeros(U) if log_mult is None else np.asarray(log_mult, float)
    r = RK @ w  # (U, S)
    omega = (np.exp(lm)[:, None] * np.ones((U, S))) if omega0 is None else omega0.copy()
    omega /= omega.sum(axis=0, keepdims=True)
    res, n, J = np.inf, 0, r
    for n in range(1, max_iter + 1):  # noqa: B007 (n is returned)
        P_om = np.einsum("us,ust->st", omega, PK)
        v = np.linalg.solve(np.eye(S) - gK * P_om, np.sum(omega * r, axis=0))
        J = r + gK * PK @ v
        x = J / alpha + lm[:, None]
        x -= x.max(axis=0, keepdims=True)
        target = np.exp(x)
        target /= target.sum(axis=0, keepdims=True)
        res = float(np.max(np.abs(target - omega)))
        if res <= tol:
            break
        omega = (1 - damping) * omega + damping * target
    return omega, J, res, n


def meta_return(
    RK: np.ndarray, PK: np.ndarray, gK: float, mu: np.ndarray, omega: np.ndarray
) -> np.ndarray:
    """``μ·V^ω`` ``(d,)`` of a meta-policy over option classes ``ω`` ``(U, S)``."""
    S = mu.shape[0]
    P_om = np.einsum("us,ust->st", omega, PK)
    R_om = np.einsum("us,usd->sd", omega, RK)
    return mu @ np.linalg.solve(np.eye(S) - gK * P_om, R_om)
