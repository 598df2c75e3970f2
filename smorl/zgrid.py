"""Scalarization grids ``Z ⊂ [0, 1]^d``.

* :func:`product_grid` — ``linspace(0, 1, N)`` in each dimension, C order (docs/formats.md
  ``--zgrid N``): row ``i`` is ``np.unravel_index(i, (N,)*d)`` scaled to ``[0,1]``.
* :func:`simplex_grid` — all ``z ≥ 0`` with ``Σz = 1`` and coordinates in multiples of ``1/n``.
* :func:`sample_uniform` — ``U[0,1]^d`` samples from a passed Generator.
"""

from __future__ import annotations

import itertools

import numpy as np


def product_grid(n: int, d: int) -> np.ndarray:
    """The product grid of ``linspace(0,1,n)^d`` in C order, shape ``(n**d, d)``."""
    if n < 1 or d < 1:
        raise ValueError(f"product_grid needs n >= 1 and d >= 1, got n={n}, d={d}")
    axis = np.linspace(0.0, 1.0, n) if n > 1 else np.array([1.0])
    mesh = np.meshgrid(*([axis] * d), indexing="ij")
    return np.stack([m.reshape(-1) for m in mesh], axis=1)


def product_grid_cell_volume(n: int, d: int) -> float:
    """Cell volume ``Δ`` of the product grid: ``H + log Δ`` approximates differential entropy.

    Each grid point stands for a cell of side ``1/n`` (n points partitioning [0,1]).
    """
    return float(n) ** (-d)


def simplex_grid(n: int, d: int) -> np.ndarray:
    """Points of the simplex with coordinates in ``{0, 1/n, …, 1}``, lexicographic order."""
    if n < 1 or d < 1:
        raise ValueError(f"simplex_grid needs n >= 1 and d >= 1, got n={n}, d={d}")
    pts = [c for c in itertools.product(range(n + 1), repeat=d) if sum(c) == n]
    return np.array(pts, dtype=float) / n


def sample_uniform(rng: np.random.Generator, size: int, d: int) -> np.ndarray:
    """``size`` samples of ``U[0,1]^d`` drawn from ``rng``."""
    return rng.random((size, d))


def sample_simplex(rng: np.random.Generator, size: int, d: int) -> np.ndarray:
    """``size`` uniform samples of the probability simplex (flat Dirichlet)."""
    return rng.dirichlet(np.ones(d), size=size)


def validate_z(z: np.ndarray, d: int, source: str = "Z") -> np.ndarray:
    """Check a user grid: shape ``(nz, d)``, finite, entries in ``[0, 1]``."""
    from smorl.errors import InputError

    z = np.asarray(z, dtype=float)
    if z.ndim != 2 or z.shape[1] != d or z.shape[0] < 1:
        raise InputError(f"expected shape (nz, {d}), got {z.shape}", "z", source)
    if not np.all(np.isfinite(z)):
        raise InputError("contains non-finite entries", "z", source)
    if z.min() < 0 or z.max() > 1:
        raise InputError("entries must lie in [0, 1]", "z", source)
    return z
