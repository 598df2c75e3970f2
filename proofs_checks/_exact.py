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
