"""Vectorised sampling of a :class:`~tabular.model.TabularCMDP` (``n`` copies stepped at once).

The file format stores expected rewards ``R[s, a]``, so a sampled step returns
``R[s, a]`` and a next state ``s' ~ P[s, a, ·]``. Next states are drawn by one
``searchsorted`` on the row-offset cumulative sums of the CSR data: row ``r``'s
cumulative probabilities, shifted by ``r``, lie in ``(r, r + 1]``, so the first entry
above ``r + u`` (``u ~ U[0, 1)``) is the sampled successor.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tabular.model import TabularCMDP


@dataclass
class VecCMDP:
    """``n`` synchronised copies of a CMDP; randomness only from the passed Generator."""

    cmdp: TabularCMDP
    _cdf: np.ndarray = field(init=False, repr=False)
    _mu_cdf: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        P = self.cmdp.P
        rows = np.repeat(np.arange(P.shape[0]), np.diff(P.indptr))
        cum = np.cumsum(P.data)
        start = np.concatenate([[0.0], cum])[P.indptr[:-1]]
        within = cum - np.repeat(start, np.diff(P.indptr))
        last = P.indptr[1:] - 1
        within[last[np.diff(P.indptr) > 0]] = 1.0  # exact 1 at each row end (no round-off gap)
        self._cdf = rows + within
        mu_cdf = np.cumsum(self.cmdp.mu)
        mu_cdf[-1] = 1.0
        self._mu_cdf = mu_cdf

    def reset(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` initial states ``s_0 ~ μ``."""
        u = rng.random(n)
        return np.minimum(np.searchsorted(self._mu_cdf, u, side="right"), self.cmdp.S - 1)

    def step(self, rng: np.random.Generator, s: np.ndarray, a: np.ndarray):
        """``(s', r)``: next states ``(n,)`` and reward vectors ``(n, d)``."""
        row = s * self.cmdp.A + a
        pos = np.searchsorted(self._cdf, row + rng.random(len(row)), side="right")
        pos = np.minimum(pos, self.cmdp.P.indptr[row + 1] - 1)
        return self.cmdp.P.indices[pos].astype(np.int64), self.cmdp.R[s, a]
