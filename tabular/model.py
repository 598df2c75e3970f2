"""The tabular CMDP (docs/math.md §2) and its ``.npz`` file format (docs/formats.md).

A :class:`TabularCMDP` is validated once, when built; code inside trusts it.
Internally ``P`` is always a CSR matrix of shape ``(S·A, S)`` whose row ``s·A + a`` is
``P[s, a, :]``; ``R`` is dense ``(S, A, d)``. Costs follow docs/math.md §1: reward dimension
``cost_dims[i]`` stores ``−c_i``.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from smorl.conventions import default_w_task, task_dims
from smorl.errors import InputError
from smorl.io import save_npz

#: Rows of ``P`` must sum to one within this.
STOCHASTIC_TOL = 1e-9
#: Largest |reward| (and |w_task| entry) accepted: values reach |R| / (1 − γ), and the LP
#: solvers work to tolerances of 1e-9; far larger magnitudes overflow or lose all precision.
MAX_ABS_REWARD = 1e12
#: Keys of the file format that the solvers read; any other key is kept in ``extras``.
KNOWN_KEYS = frozenset(
    {
        "P",
        "P_data",
        "P_indices",
        "P_indptr",
        "P_shape",
        "R",
        "mu",
        "gamma",
        "cost_dims",
        "thresholds",
        "w_task",
        "reward_names",
    }
)


class CMDPValidationError(InputError):
    """A CMDP field is invalid (one line: file, field, problem)."""


@dataclass(frozen=True, eq=False)
class TabularCMDP:
    """A finite constrained multi-objective MDP.

    Attributes:
        P: CSR ``(S·A, S)``; row ``s·A + a`` is the next-state distribution.
        R: ``(S, A, d)`` expected reward vectors (costs negated, docs/math.md §1).
        mu: ``(S,)`` initial distribution.
        gamma: discount in ``[0, 1)``.
        cost_dims: ``(m,)`` indices of cost dimensions in ``R``.
        thresholds: ``(m,)`` cost thresholds ``b ≥ 0``.
        w_task: ``(d,)`` task weights (default ``e_0``).
        reward_names: ``d`` names.
        extras: other arrays from the file (e.g. a grid layout), ignored by solvers.
    """

    P: sp.csr_matrix
    R: np.ndarray
    mu: np.ndarray
    gamma: float
    cost_dims: np.ndarray
    thresholds: np.ndarray
    w_task: np.ndarray
    reward_names: tuple[str, ...]
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    # ------------------------------------------------------------------ build
    @classmethod
    def from_arrays(
        cls,
        P: Any,
        R: Any,
        mu: Any,
        gamma: float,
        cost_dims: Any = (),
        thresholds: Any = (),
        w_task: Any = None,
        reward_names: Any = None,
        extras: dict[str, Any] | None = None,
        source: str | None = None,
    ) -> TabularCMDP:
        """Validate and build. ``P`` is dense ``(S, A, S)`` or sparse ``(S·A, S)``.

        Raises:
            CMDPValidationError: naming the field and the problem.
        """

        def bad(fld: str, problem: str) -> CMDPValidationError:
            return CMDPValidationError(problem, fld, source)

        R = _as_float(R, "R", bad)
        if R.ndim != 3:
            raise bad("R", f"expected shape (S, A, d), got {R.shape}")
        S, A, d = R.shape
        if S < 1 or A < 1 or d < 1:
            raise bad("R", f"S, A and d must be positive, got shape {R.shape}")
        if not np.all(np.isfinite(R)):
            raise bad("R", "contains non-finite numbers")
        if np.abs(R).max() > MAX_ABS_REWARD:
            raise bad("R", f"|R| up to {np.abs(R).max():.3g} exceeds {MAX_ABS_REWARD:g} (values "
                           f"/ (1 − γ) must stay far from overflow for the exact solvers)")

        if sp.issparse(P):
            Pm = sp.csr_matrix(P, dtype=float)
            if Pm.shape != (S * A, S):
                raise bad("P", f"expected sparse shape (S*A, S) = ({S * A}, {S}), got {Pm.shape}")
        else:
            Pd = _as_float(P, "P", bad)
            if Pd.shape != (S, A, S):
                raise bad(
                    "P", f"expected shape (S, A, S) = ({S}, {A}, {S}) to match R, got {Pd.shape}"
                )
            Pm = sp.csr_matrix(Pd.reshape(S * A, S))
        Pm.sum_duplicates()
        Pm.eliminate_zeros()
        if not np.all(np.isfinite(Pm.data)):
            raise bad("P", "contains non-finite numbers")
        if Pm.data.size and Pm.data.min() < 0:
            raise bad("P", f"negative probability {Pm.data.min():.3g}")
        rows = np.asarray(Pm.sum(axis=1)).ravel()
        worst = int(np.argmax(np.abs(rows - 1.0)))
        if abs(rows[worst] - 1.0) > STOCHASTIC_TOL:
            s, a = divmod(worst, A)
            raise bad(
                "P",
                f"row (s={s}, a={a}) sums to {rows[worst]:.12g}, not 1 (tol {STOCHASTIC_TOL:g})",
            )

        mu = _as_float(mu, "mu", bad)
        if mu.shape != (S,):
            raise bad("mu", f"expected shape ({S},), got {mu.shape}")
        if not np.all(np.isfinite(mu)):
            raise bad("mu", "contains non-finite numbers")
        if mu.min() < 0 or abs(mu.sum() - 1.0) > STOCHASTIC_TOL:
            raise bad(
                "mu", f"must be a distribution (non-negative, sums to 1); sum is {mu.sum():.12g}"
            )

        try:
            g = float(np.asarray(gamma).reshape(()))
        except (TypeError, ValueError):
            raise bad("gamma", f"must be a scalar number, got {np.asarray(gamma).shape}") from None
        if not np.isfinite(g) or not 0.0 <= g < 1.0:
            raise bad("gamma", f"must be in [0, 1), got {g}")

        cd = np.atleast_1d(np.asarray(cost_dims))
        if cd.size == 0:
            cd = np.zeros(0, dtype=int)
        if cd.ndim != 1 or not (np.issubdtype(cd.dtype, np.integer) or _integral(cd)):
            raise bad("cost_dims", f"must be a 1-D array of integers, got {cd.dtype} {cd.shape}")
        cd = cd.astype(int)
        if cd.size and (cd.min() < 0 or cd.max() >= d):
            raise bad("cost_dims", f"indices must be in [0, {d}), got {cd.tolist()}")
        if len(set(cd.tolist())) != cd.size:
            raise bad("cost_dims", f"repeated index in {cd.tolist()}")

        b = _as_float(
            np.atleast_1d(np.asarray(thresholds)) if np.size(thresholds) else np.zeros(0),
            "thresholds",
            bad,
        )
        if b.shape != cd.shape:
            raise bad(
                "thresholds",
                f"expected {cd.size} thresholds (one per cost dim), got shape {b.shape}",
            )
        if not np.all(np.isfinite(b)):
            raise bad("thresholds", "contains non-finite numbers")
        if b.size and b.min() < 0:
            raise bad(
                "thresholds", f"must be non-negative (thresholds are on costs), got {b.tolist()}"
            )

        if w_task is None:
            w = default_w_task(d)
        else:
            w = _as_float(w_task, "w_task", bad)
            if w.shape != (d,):
                raise bad("w_task", f"expected shape ({d},), got {w.shape}")
            if not np.all(np.isfinite(w)):
                raise bad("w_task", "contains non-finite numbers")
            if np.abs(w).max() > MAX_ABS_REWARD:
                raise bad("w_task", f"entries up to {np.abs(w).max():.3g} exceed "
                                    f"{MAX_ABS_REWARD:g}")

        if reward_names is None:
            names = tuple(f"r{i}" for i in range(d))
        else:
            names = tuple(str(n) for n in np.atleast_1d(np.asarray(reward_names)).tolist())
            if len(names) != d:
                raise bad("reward_names", f"expected {d} names, got {len(names)}")

        return cls(
            P=Pm,
            R=np.ascontiguousarray(R),
            mu=mu,
            gamma=g,
            cost_dims=cd,
            thresholds=b,
            w_task=w,
            reward_names=names,
            extras=dict(extras or {}),
        )

    # --------------------------------------------------------------- shapes
    @property
    def S(self) -> int:
        return self.R.shape[0]

    @property
    def A(self) -> int:
        return self.R.shape[1]

    @property
    def d(self) -> int:
        return self.R.shape[2]

    @property
    def m(self) -> int:
        return int(self.cost_dims.size)

    @property
    def objective_dims(self) -> np.ndarray:
        """Default front objectives: every non-cost dimension (docs/math.md §3)."""
        return task_dims(self.d, self.cost_dims)

    def P_dense(self) -> np.ndarray:
        """``P`` as a dense ``(S, A, S)`` array (small CMDPs only)."""
        return self.P.toarray().reshape(self.S, self.A, self.S)

    def with_thresholds(self, thresholds: Any) -> TabularCMDP:
        """A copy with other thresholds (validated)."""
        return TabularCMDP.from_arrays(
            self.P,
            self.R,
            self.mu,
            self.gamma,
            self.cost_dims,
            thresholds,
            self.w_task,
            self.reward_names,
            self.extras,
        )

    # ------------------------------------------------------------------ I/O
    def to_npz_dict(self, sparse: bool | None = None) -> dict[str, np.ndarray]:
        """The docs/formats.md keys. ``sparse=None`` picks CSR when ``S > 2000``."""
        out: dict[str, np.ndarray] = {}
        if sparse is None:
            sparse = self.S > 2000
        if sparse:
            out.update(
                P_data=self.P.data,
                P_indices=self.P.indices,
                P_indptr=self.P.indptr,
                P_shape=np.array(self.P.shape, dtype=np.int64),
            )
        else:
            out["P"] = self.P_dense()
        out.update(
            R=self.R,
            mu=self.mu,
            gamma=np.array(self.gamma),
            cost_dims=self.cost_dims,
            thresholds=self.thresholds,
            w_task=self.w_task,
            reward_names=np.array(self.reward_names),
        )
        for k, v in self.extras.items():
            if k not in out:
                out[k] = np.asarray(v)
        return out

    def save(self, path: str | os.PathLike, sparse: bool | None = None) -> None:
        """Write the ``.npz`` atomically."""
        save_npz(path, **self.to_npz_dict(sparse))


def load_cmdp(path: str | os.PathLike) -> TabularCMDP:
    """Load and validate a CMDP ``.npz`` (docs/formats.md).

    Raises:
        CMDPValidationError: file missing, not an npz, a key missing, or a field invalid;
            the message names the file.
    """
    src = str(path)
    p = Path(path)

    def bad(fld: str | None, problem: str) -> CMDPValidationError:
        return CMDPValidationError(problem, fld, src)

    if not p.exists():
        raise bad(None, "file does not exist")
    if p.is_dir():
        raise bad(None, "is a directory, not an .npz file")
    problem = _npz_member_problem(p)
    if problem is not None:
        raise bad(*problem)
    # reading is the boundary with arbitrary bytes: zipfile and NumPy raise many kinds of
    # exception on damaged archives (BadZipFile, NotImplementedError for "encrypted" or
    # "patched" members, RuntimeError, ValueError, EOFError, MemoryError ...)
    try:
        loaded = np.load(p, allow_pickle=False)
    except Exception as exc:
        raise bad(None, f"not a readable .npz file ({type(exc).__name__})") from None
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise bad(None, "not an .npz archive (a plain .npy array?)")
    try:
        with loaded as f:
            data = {k: f[k] for k in f.files}
    except Exception as exc:
        raise bad(None, f"not a readable .npz file ({type(exc).__name__})") from None

    csr_keys = ("P_data", "P_indices", "P_indptr", "P_shape")
    if "P" in data:
        P: Any = data["P"]
    elif any(k in data for k in csr_keys):
        for k in csr_keys:
            if k not in data:
                raise bad(
                    k, "missing key (the CSR form of P needs P_data, P_indices, P_indptr, P_shape)"
                )
        shape_arr = np.asarray(data["P_shape"]).ravel()
        if shape_arr.dtype.kind not in "iu" and not (
            shape_arr.dtype.kind == "f" and np.all(np.isfinite(shape_arr)) and _integral(shape_arr)
        ):
            raise bad("P_shape", f"must be 2 non-negative integers, got {shape_arr.dtype} values")
        shape = tuple(int(x) for x in shape_arr)
        if len(shape) != 2 or min(shape) < 0:
            raise bad("P_shape", f"must be 2 non-negative integers, got {list(shape)}")
        if max(shape) >= 2**62:
            raise bad("P_shape", f"too large: {list(shape)}")
        for k in ("P_indices", "P_indptr"):
            arr = np.asarray(data[k])
            if arr.ndim != 1 or not (arr.dtype.kind in "iu" or (arr.dtype.kind == "f"
                                     and np.all(np.isfinite(arr)) and _integral(arr)
                                     and (arr.size == 0 or np.abs(arr).max() < 2.0**62))):
                raise bad(k, f"must be a 1-D array of integers, got {arr.dtype} {arr.shape}")
        pdata = np.asarray(data["P_data"])
        if pdata.ndim != 1 or pdata.dtype.kind not in "biuf":
            raise bad("P_data", f"must be a 1-D numeric array, got {pdata.dtype} {pdata.shape}")
        indptr = np.asarray(data["P_indptr"]).astype(np.int64)
        if indptr.size != shape[0] + 1:
            raise bad("P_indptr", f"expected {shape[0] + 1} entries for P_shape {list(shape)}, "
                                  f"got {indptr.size}")
        n_idx, n_dat = np.asarray(data["P_indices"]).size, pdata.size
        if indptr[0] != 0 or np.any(np.diff(indptr) < 0) or not (indptr[-1] == n_idx == n_dat):
            raise bad("P_indptr", f"must rise from 0 to the number of entries ({n_idx} indices, "
                                  f"{n_dat} values), got {indptr[0]} … {indptr[-1]}")
        try:
            P = sp.csr_matrix((pdata.astype(float), np.asarray(data["P_indices"]).astype(np.int64),
                               indptr), shape=shape)
            P.check_format(full_check=True)
        except (ValueError, TypeError, MemoryError, OverflowError) as exc:
            raise bad("P_data", f"invalid CSR triple: {exc}") from None
    else:
        raise bad("P", "missing key (give P or the CSR triple P_data/P_indices/P_indptr/P_shape)")
    for k in ("R", "mu", "gamma"):
        if k not in data:
            raise bad(k, "missing key")
    if ("cost_dims" in data) != ("thresholds" in data):
        missing = "thresholds" if "cost_dims" in data else "cost_dims"
        raise bad(missing, "missing key (cost_dims and thresholds go together)")
    extras = {k: v for k, v in data.items() if k not in KNOWN_KEYS}
    return TabularCMDP.from_arrays(
        P,
        data["R"],
        data["mu"],
        data["gamma"],
        data.get("cost_dims", ()),
        data.get("thresholds", ()),
        data.get("w_task"),
        data.get("reward_names"),
        extras,
        source=src,
    )


def _npz_member_problem(p: Path) -> tuple[str | None, str] | None:
    """``(field, problem)`` if an array in the archive declares more data than it holds.

    A damaged ``.npy`` header can claim any shape; NumPy would allocate it before finding
    the data short. Each member's declared size (header shape × item size) must fit in
    its stored size, checked from the headers alone. ``None`` when the archive is not a
    zip (``np.load`` reports that) or every header is consistent.
    """
    try:
        zf = zipfile.ZipFile(p)
    except Exception:
        return None
    with zf:
        for info in zf.infolist():
            name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            try:
                with zf.open(info) as fh:
                    version = np.lib.format.read_magic(fh)
                    if version == (1, 0):
                        shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
                    else:
                        shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
                    header_end = fh.tell()
            except Exception:  # a damaged header: let np.load name the problem
                continue
            declared = int(np.prod(shape, dtype=object)) * int(dtype.itemsize)
            if declared > info.file_size - header_end:
                return name, (f"declares shape {tuple(shape)} ({declared:,} bytes) but holds "
                              f"{max(0, info.file_size - header_end):,} bytes")
    return None


def _as_float(x: Any, fld: str, bad) -> np.ndarray:
    try:
        arr = np.asarray(x)
        if arr.dtype.kind not in "biuf":
            raise TypeError
        return arr.astype(float)
    except (TypeError, ValueError):
        raise bad(fld, f"must be numeric, got {np.asarray(x).dtype}") from None


def _integral(a: np.ndarray) -> bool:
    try:
        return bool(np.all(np.asarray(a, float) == np.round(np.asarray(a, float))))
    except (TypeError, ValueError):
        return False
