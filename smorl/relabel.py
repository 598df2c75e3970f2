"""Off-policy preference relabeling (paper §3.2), shared by the tabular and deep learners.

Each sampled transition ``(s, a, r, s', z)`` is paired with its own ``z`` plus
``n_extra`` scalarizations drawn uniformly (with replacement) from the ``z``'s stored in
the replay buffer. Because the vector critic is blind to ``z`` in its targets, the
relabelled scalar reward is simply ``z̃·r`` and the relabelled target ``z̃·y``.
"""

from __future__ import annotations

import numpy as np


def relabel_indices(
    rng: np.random.Generator, batch_size: int, n_stored: int, n_extra: int
) -> np.ndarray:
    """Indices into the stored ``z``'s for the extra preferences, ``(batch_size, n_extra)``."""
    if n_stored < 1:
        raise ValueError("relabeling needs at least one stored z")
    return rng.integers(0, n_stored, size=(batch_size, n_extra))


def relabel_z(
    rng: np.random.Generator, z_batch: np.ndarray, z_stored: np.ndarray, n_extra: int
) -> np.ndarray:
    """``(B, 1 + n_extra, d)``: each row's own ``z`` first, then ``n_extra`` from ``z_stored``."""
    z_batch = np.asarray(z_batch, dtype=float)
    extra = np.asarray(z_stored, dtype=float)[
        relabel_indices(rng, len(z_batch), len(z_stored), n_extra)
    ]
    return np.concatenate([z_batch[:, None, :], extra], axis=1)
