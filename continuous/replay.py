"""Ring-buffer replay of named NumPy arrays, sampled with an explicit Generator.

One class serves both levels: the low level stores ``obs, z, act, rew, next_obs,
terminated`` per env step, the high level ``obs, z, ret, steps, terminated, next_obs``
per decision. ``state_dict`` holds only the filled rows, so checkpoints stay small early on.
"""

from __future__ import annotations

import numpy as np


class ReplayBuffer:
    """Fixed-capacity FIFO of rows; ``fields`` maps name → (per-row shape, dtype)."""

    def __init__(self, capacity: int, fields: dict[str, tuple[tuple[int, ...], type]]):
        self.capacity = int(capacity)
        self.fields = dict(fields)
        self.data = {k: np.zeros((self.capacity, *shape), dtype=dt)
                     for k, (shape, dt) in self.fields.items()}
        self.ptr = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, **row: np.ndarray) -> None:
        """Append one row (every field must be given)."""
        if row.keys() != self.data.keys():
            raise KeyError(f"expected fields {sorted(self.data)}, got {sorted(row)}")
        for k, v in row.items():
            self.data[k][self.ptr] = v
        self.ptr = (self.ptr + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_indices(self, rng: np.random.Generator, n: int | tuple[int, ...]) -> np.ndarray:
        """Uniform row indices (with replacement) among the filled rows."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty buffer")
        return rng.integers(0, self.size, size=n)

    def last_indices(self, n: int) -> np.ndarray:
        """Row indices of the ``min(n, size)`` most recent rows, oldest first."""
        return last_rows(self.ptr, self.size, n)

    def get(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        return {k: v[idx] for k, v in self.data.items()}

    def state_dict(self) -> dict[str, np.ndarray]:
        """The filled rows in storage order plus ``ptr``/``size`` (plain arrays for npz)."""
        out = {k: v[: self.size] for k, v in self.data.items()}
        out["_ptr"] = np.array(self.ptr)
        out["_size"] = np.array(self.size)
        return out

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        self.size = int(state["_size"])
        self.ptr = int(state["_ptr"])
        for k in self.data:
            self.data[k][: self.size] = state[k]


def last_rows(ptr: int, size: int, n: int) -> np.ndarray:
    """Indices of the ``min(n, size)`` most recent rows of a ring buffer (or of its
    :meth:`ReplayBuffer.state_dict`, which keeps storage order) with write pointer ``ptr``,
    oldest first: until the buffer is full ``ptr == size``, after it ``size == capacity``."""
    n = min(int(n), int(size))
    return np.arange(ptr - n, ptr) % max(int(size), 1)
