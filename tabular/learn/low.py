"""The tabular low level of Algorithm 1: vector Q-learning over a grid ``Z`` with relabeling.

The table ``Q_lo[s, i, a] ∈ R^d`` stands for the paper's vector critic ``ψ_lo(s, z_i, a)``
(Eq. 6); the greedy action maximises the scalarised value ``z_i·Q_lo[s, i, a]`` (Eq. 7–8).
One update on a replay batch ``(s, i, a, r, s', δ)``:

1. **Relabel** (paper §3.2, :func:`smorl.relabel.relabel_indices`): each transition keeps
   its own ``z`` index and gets ``n_extra`` more, drawn uniformly from the indices stored
   in the buffer.
2. **Target**, for every pair (transition, ``z̃``)::

       π̃(a'|s')  = uniform over argmax_a' z̃·Q_lo[s', z̃, a']     (ties as in docs/math.md §4)
       y         = r + γ (1 − δ) Σ_a' π̃(a'|s') Q_lo[s', z̃, a']   ∈ R^d

   Averaging over tied maximisers (rather than taking the first) makes the vector
   table converge to ``Q^{π_z}`` of the canonical option ``π_z`` (for ``z = 0``: the
   uniform policy), not to an arbitrary optimal one; ``z̃·y`` is the usual scalar
   Q-learning target.
3. **Step**: ``Q_lo[e] ← Q_lo[e] + η_e · mean(y − Q_lo[e])`` over the batch rows hitting
   entry ``e = (s, z̃, a)`` (one step per entry per batch), with the count-based step
   ``η_e = max(η_min, (1 + c·n_e)^{−p})``, ``c = lr_scale·(1 − γ)``, ``n_e`` the steps
   taken on ``e`` so far. The default ``p = 1`` is the "rescaled linear" rate
   ``1/(1 + (1 − γ) n)`` (Wainwright 2019): Robbins–Monro, yet its bias from the
   initial table shrinks like ``1/((1 − γ) n)`` instead of the ``n^{−(1−γ)}`` of the
   plain ``1/n`` rate, so the table converges to the fixed point for every ``z``
   whose entries are sampled infinitely often (Watkins & Dayan 1992).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from smorl.config import check_fields
from smorl.relabel import relabel_indices
from tabular.exact.planning import TIE_TOL


def tie_probs(q: np.ndarray, tie_tol: float = TIE_TOL) -> np.ndarray:
    """Uniform over the maximisers along the last axis (docs/math.md §4 tie rule), any shape."""
    qmax = q.max(axis=-1, keepdims=True)
    ties = q >= qmax - tie_tol * np.maximum(1.0, np.abs(qmax))
    return ties / ties.sum(axis=-1, keepdims=True)


def sample_categorical(rng: np.random.Generator, probs: np.ndarray) -> np.ndarray:
    """One draw per row of ``probs`` ``(n, k)`` (rows on the simplex), shape ``(n,)``."""
    cdf = np.cumsum(probs, axis=-1)
    u = rng.random(probs.shape[:-1]) * cdf[..., -1]
    return np.minimum((cdf <= u[..., None]).sum(axis=-1), probs.shape[-1] - 1)


@dataclass
class ReplayBuffer:
    """A circular buffer of named arrays (first axis = transition).

    Args:
        capacity: maximum number of transitions kept (the oldest are overwritten).
        specs: field name → (trailing shape, dtype).
    """

    capacity: int
    specs: dict[str, tuple[tuple[int, ...], type]]
    data: dict[str, np.ndarray] = field(init=False)
    size: int = field(init=False, default=0)
    pos: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        if self.capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {self.capacity}")
        self.data = {k: np.zeros((self.capacity, *shape), dtype=dt)
                     for k, (shape, dt) in self.specs.items()}

    def add(self, **batch: np.ndarray) -> None:
        """Append ``n`` transitions (every field an array with leading axis ``n``)."""
        n = len(next(iter(batch.values())))
        idx = (self.pos + np.arange(n)) % self.capacity
        for k, v in batch.items():
            self.data[k][idx] = v
        self.pos = int((self.pos + n) % self.capacity)
        self.size = int(min(self.capacity, self.size + n))

    def sample_indices(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.size < 1:
            raise ValueError("cannot sample from an empty buffer")
        return rng.integers(0, self.size, size=n)

    def get(self, name: str, idx: np.ndarray | None = None) -> np.ndarray:
        arr = self.data[name][: self.size]
        return arr if idx is None else arr[idx]


def step_size(n: np.ndarray, power: float, scale: float, floor: float) -> np.ndarray:
    """``η = max(floor, (1 + scale·n)^{−power})`` for update counts ``n``."""
    return np.maximum(floor, (1.0 + scale * np.asarray(n, float)) ** (-power))


def scatter_mean(flat_index: np.ndarray, values: np.ndarray, n_entries: int):
    """Group rows of ``values`` ``(n, c)`` by ``flat_index``.

    Returns ``(unique, mean (u, c), count (u,))``.
    """
    uniq, inv = np.unique(flat_index, return_inverse=True)
    cnt = np.bincount(inv, minlength=uniq.size).astype(float)
    sums = np.stack([np.bincount(inv, weights=values[:, j], minlength=uniq.size)
                     for j in range(values.shape[1])], axis=1)
    return uniq, sums / cnt[:, None], cnt


@dataclass(frozen=True)
class LowLevelConfig:
    """Hyper-parameters of the tabular vector Q-learning low level."""

    batch: int = 64
    """Transitions per replay batch."""
    n_extra: int = 4
    """Extra relabelled ``z``'s per transition (drawn from the buffer's stored ``z``'s)."""
    lr_power: float = 1.0
    """Count-based step ``η = (1 + c·n)^{−p}`` per entry (Robbins–Monro for 1/2 < p ≤ 1)."""
    lr_scale: float = 1.0
    """``c = lr_scale·(1 − γ)``: the rescaled linear rate of Wainwright (2019)."""
    lr_min: float = 0.0
    """Floor on the step size (0 = pure Robbins–Monro)."""
    epsilon: float = 0.5
    """ε-greedy exploration while the low level is learning (Stages 1–2)."""
    updates_per_step: int = 1
    """Replay updates per (vectorised) environment step."""
    buffer_size: int = 200_000
    """Replay capacity (transitions)."""

    def __post_init__(self) -> None:
        checks = (("batch", self.batch >= 1, ">= 1"), ("n_extra", self.n_extra >= 0, ">= 0"),
                  ("updates_per_step", self.updates_per_step >= 0, ">= 0"),
                  ("lr_power", 0.0 < self.lr_power <= 1.0, "in (0, 1]"),
                  ("lr_min", 0.0 <= self.lr_min <= 1.0, "in [0, 1]"),
                  ("epsilon", 0.0 <= self.epsilon <= 1.0, "in [0, 1]"),
                  ("buffer_size", self.buffer_size >= 1, ">= 1"))
        check_fields(self, checks)


def new_buffer(capacity: int, d: int) -> ReplayBuffer:
    """The low-level replay buffer ``D_LL`` of ``(s, z index, a, r, s', δ)``."""
    return ReplayBuffer(capacity, {"s": ((), np.int64), "iz": ((), np.int64), "a": ((), np.int64),
                                   "r": ((d,), np.float64), "s2": ((), np.int64),
                                   "done": ((), np.float64)})


@dataclass
class VectorQ:
    """The table ``Q_lo`` ``(S, nz, A, d)`` with per-entry update counts ``(S, nz, A)``."""

    z: np.ndarray
    q: np.ndarray
    counts: np.ndarray

    @classmethod
    def zeros(cls, S: int, z: np.ndarray, A: int) -> VectorQ:
        z = np.asarray(z, dtype=float)
        nz, d = z.shape
        return cls(z=z, q=np.zeros((S, nz, A, d)), counts=np.zeros((S, nz, A)))

    def scalar(self) -> np.ndarray:
        """``z_i·Q_lo[s, i, a]`` of shape ``(S, nz, A)``."""
        return np.einsum("siad,id->sia", self.q, self.z)

    def policies(self) -> np.ndarray:
        """The greedy low-level policies (tie-uniform), ``(nz, S, A)``."""
        return np.transpose(tie_probs(self.scalar()), (1, 0, 2))

    def act(self, rng: np.random.Generator, s: np.ndarray, iz: np.ndarray,
            epsilon: float) -> np.ndarray:
        """ε-greedy (tie-uniform) actions for the batch of states ``s`` and z indices ``iz``."""
        sq = np.einsum("nad,nd->na", self.q[s, iz], self.z[iz])
        a = sample_categorical(rng, tie_probs(sq))
        if epsilon > 0:
            explore = rng.random(len(s)) < epsilon
            a = np.where(explore, rng.integers(0, sq.shape[1], size=len(s)), a)
        return a


def vector_q_update(rng: np.random.Generator, table: VectorQ, buf: ReplayBuffer,
                    cfg: LowLevelConfig, gamma: float) -> dict[str, float]:
    """One relabelled replay update of ``table`` in place (module docstring); returns info."""
    idx = buf.sample_indices(rng, cfg.batch)
    s, iz, a = buf.get("s", idx), buf.get("iz", idx), buf.get("a", idx)
    r, s2, done = buf.get("r", idx), buf.get("s2", idx), buf.get("done", idx)
    stored = buf.get("iz")
    extra = stored[relabel_indices(rng, len(idx), len(stored), cfg.n_extra)]
    zt = np.concatenate([iz[:, None], extra], axis=1)  # (B, E)
    B, E = zt.shape
    q_next = table.q[s2[:, None], zt]  # (B, E, A, d)
    zv = table.z[zt]  # (B, E, d)
    pol = tie_probs(np.einsum("bead,bed->bea", q_next, zv))
    v_next = np.einsum("bea,bead->bed", pol, q_next)
    y = r[:, None, :] + gamma * (1.0 - done)[:, None, None] * v_next
    S, nz, A, d = table.q.shape
    flat = ((s[:, None] * nz + zt) * A + a[:, None]).ravel()
    q_flat = table.q.reshape(S * nz * A, d)
    td = y.reshape(B * E, d) - q_flat[flat]
    uniq, mean_td, _ = scatter_mean(flat, td, S * nz * A)
    c_flat = table.counts.reshape(-1)
    c_flat[uniq] += 1.0  # one step per entry per batch (on the mean of its rows)
    eta = step_size(c_flat[uniq], cfg.lr_power, cfg.lr_scale * (1.0 - gamma), cfg.lr_min)
    q_flat[uniq] += eta[:, None] * mean_td
    return {"td_abs": float(np.mean(np.abs(td)))}
