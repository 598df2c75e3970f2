"""Exact rational evaluation of a stationary policy (verification of counterexamples).

The instance is defined by its stored floating-point numbers; every float is converted
to the rational it represents exactly (:class:`fractions.Fraction`), and
``(I − γ P_π) V = R_π`` is solved by Gaussian elimination over the rationals, so the
verdict "``C(π) ≤ b``" or "``C(π) > b``" carries no rounding error at all. Meant for the
tiny instances of the counterexample searches (``S`` ≲ 20).
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np


def _frac(x: float) -> Fraction:
    return Fraction(float(x))


def solve_exact(M: list[list[Fraction]], rhs: list[list[Fraction]]) -> list[list[Fraction]]:
    """Solve ``M X = rhs`` over the rationals (Gauss–Jordan with exact pivots)."""
    n = len(M)
    A = [row[:] + r[:] for row, r in zip(M, rhs)]
    k = len(rhs[0])
    for c in range(n):
        p = next(r for r in range(c, n) if A[r][c] != 0)
        A[c], A[p] = A[p], A[c]
        piv = A[c][c]
        A[c] = [v / piv for v in A[c]]
        for r in range(n):
            if r != c and A[r][c] != 0:
                f = A[r][c]
                A[r] = [a - f * b for a, b in zip(A[r], A[c])]
    return [row[n : n + k] for row in A]


def exact_return(
    P: np.ndarray, R: np.ndarray, mu: np.ndarray, gamma: float, pi: np.ndarray, dims: list[int]
) -> list[Fraction]:
    """Exact ``μ·V^π`` for the reward dimensions ``dims``.

    ``P`` ``(S, A, S)``, ``R`` ``(S, A, d)``, ``μ`` ``(S,)``, ``π`` ``(S, A)`` (all floats,
    taken as the exact rationals they store).
    """
    S, A, _ = R.shape
    g = _frac(gamma)
    pif = [[_frac(pi[s, a]) for a in range(A)] for s in range(S)]
    M = []
    rhs = []
    for s in range(S):
        row = [Fraction(0)] * S
        row[s] += 1
        for a in range(A):
            if pif[s][a] == 0:
                continue
            for t in np.nonzero(P[s, a])[0]:
                row[int(t)] -= g * pif[s][a] * _frac(P[s, a, t])
        M.append(row)
        rhs.append(
            [sum((pif[s][a] * _frac(R[s, a, k]) for a in range(A)), Fraction(0)) for k in dims]
        )
    V = solve_exact(M, rhs)
    return [sum((_frac(mu[s]) * V[s][j] for s in range(S)), Fraction(0)) for j in range(len(dims))]


def exact_switching_return(
    P: np.ndarray,
    R: np.ndarray,
    mu: np.ndarray,
    gamma: float,
    options: np.ndarray,
    pattern: np.ndarray,
    K: int,
    dims: list[int],
) -> list[Fraction]:
    """Exact ``μ·V`` of the switching meta-policy ``σ(s) = pattern[s]`` over ``K``-step options.

    The option models are built in rational arithmetic — ``P_u = Σ_a π_u(a|s) P[s,a,·]``,
    ``R^K_u = Σ_{k<K} γ^k P_u^k R_u``, ``P^K_u = P_u^K`` (docs/math.md §5) — and the SMDP system
    ``(I − γ^K P^K_σ) V = R^K_σ`` is solved exactly (its values are the flat values of the
    hierarchical policy; claim 5 checks that numerically). ``K = 1`` is the flat policy
    ``π(·|s) = π_{σ(s)}(·|s)``.
    """
    S, A, _ = R.shape
    g = _frac(gamma)
    used = sorted(set(int(u) for u in pattern))
    models = {}
    for u in used:
        pi = options[u]
        Pu = [[Fraction(0)] * S for _ in range(S)]
        Ru = [[Fraction(0)] * len(dims) for _ in range(S)]
        for s in range(S):
            for a in range(A):
                w = _frac(pi[s, a])
                if w == 0:
                    continue
                for t in np.nonzero(P[s, a])[0]:
                    Pu[s][int(t)] += w * _frac(P[s, a, t])
                for j, k in enumerate(dims):
                    Ru[s][j] += w * _frac(R[s, a, k])
        RK = [row[:] for row in Ru]
        M = [row[:] for row in Pu]  # P_u^k, k = 1
        disc = Fraction(1)
        for _ in range(K - 1):
            disc *= g
            step = [
                [sum((M[s][t] * Ru[t][j] for t in range(S)), Fraction(0)) for j in range(len(dims))]
                for s in range(S)
            ]
            RK = [[RK[s][j] + disc * step[s][j] for j in range(len(dims))] for s in range(S)]
            M = [
                [sum((M[s][t] * Pu[t][r] for t in range(S)), Fraction(0)) for r in range(S)]
                for s in range(S)
            ]
        models[u] = (RK, M)
    gK = g**K
    Msys, rhs = [], []
    for s in range(S):
        RK, PK = models[int(pattern[s])]
        row = [-gK * PK[s][t] for t in range(S)]
        row[s] += 1
        Msys.append(row)
        rhs.append(RK[s][:])
    V = solve_exact(Msys, rhs)
    return [sum((_frac(mu[s]) * V[s][j] for s in range(S)), Fraction(0)) for j in range(len(dims))]
