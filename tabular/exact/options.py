"""Option models of the canonical low-level policies (docs/math.md §4–5).

For every ``z`` of a grid ``Z`` (shape ``(nz, d)``) the canonical option ``π_z`` is the
optimal policy of the scalar MDP with reward ``z·R`` (uniform over tied actions,
:func:`tabular.exact.planning.canonical_option`). Run for ``K`` steps from ``s`` it has the
``K``-step model::

    R^K_z[s]     = E[Σ_{k<K} γ^k R[s_k, a_k]]  = Σ_{k<K} γ^k (P_z^k R_z)[s]     ∈ R^d
    P^K_z[s, s'] = Pr(s_K = s' | s_0 = s)      = (P_z^K)[s, s']

with ``P_z = Σ_a π_z[s,a] P[s,a,·]`` and ``R_z = Σ_a π_z[s,a] R[s,a,:]``. The inner sum is
discounted (docs/math.md §5; the paper prints an undiscounted sum), so that the SMDP with
discount ``γ^K`` has the same values as the flat process.

Storage. Many ``z`` share one option (``z`` and ``2z`` give the same ``π_z``; so do
neighbouring grid points), so the models are kept for the *distinct* options only, with
``option_of_z`` mapping each grid point to its option. ``P^K_z`` itself is never stored:
it fills in with ``K`` (about 50 entries a row on the corridor at ``K = 5``), while the
one-step matrices have about 5. :meth:`OptionModels.apply_PK` computes ``P^K_u V`` for
all options ``u`` at once as ``K`` products with the block-diagonal matrix
``B = diag(P_1, …, P_U)``; :meth:`OptionModels.PK` and :meth:`OptionModels.PK_stacked`
materialise ``P^K`` when a caller needs the matrix (the LP on the option SMDP).

Computing the options. ``π_z`` for every ``z`` is one policy iteration each. The vector
value ``V^π ∈ R^{S×d}`` of a deterministic policy gives its scalar value for every ``z``
at once (``V^π z``), so evaluated policies are cached and each policy iteration starts
from the greedy policy of ``max_i V^{π_i} z`` over the recent ones (a lower bound on
``V*_z``, so the greedy policy improves on all of them). Usually one sparse LU per grid
point remains. The improvement and tie rules are those of
:func:`tabular.exact.planning.policy_iteration` and :func:`tabular.exact.planning.tie_policy`.

Models are cached per ``(CMDP, Z, K)`` (the options themselves per ``(CMDP, Z)``), keyed
by the CMDP's identity: a :class:`~tabular.model.TabularCMDP` is immutable.
"""

from __future__ import annotations

import hashlib
import weakref
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from tabular.exact.planning import PI_IMPROVE_TOL, evaluate_policy, tie_policy
from tabular.model import TabularCMDP

#: How many recently evaluated policies seed the next policy iteration.
WARM_START_POOL = 64
#: Policy-iteration steps allowed per grid point before giving up.
MAX_PI_STEPS = 1000


@dataclass(frozen=True)
class OptionPolicies:
    """The canonical options of a grid.

    Attributes:
        Z: ``(nz, d)`` the grid.
        policies: ``(U, S, A)`` the distinct options ``π_u``.
        option_of_z: ``(nz,)`` index ``u`` of ``π_z`` in ``policies``.
        n_evaluations: policy evaluations (sparse LU solves) spent computing them.
    """

    Z: np.ndarray
    policies: np.ndarray
    option_of_z: np.ndarray
    n_evaluations: int


@dataclass(frozen=True, eq=False)
class OptionModels:
    """``K``-step models of the distinct options of a grid (module docstring).

    Attributes:
        Z: ``(nz, d)`` the grid.
        K: steps per option.
        gamma: the per-step discount ``γ``.
        option_of_z: ``(nz,)`` option index of each grid point.
        policies: ``(U, S, A)`` the options.
        R1: ``(U, S, d)`` one-step expected rewards ``R_u``.
        RK: ``(U, S, d)`` ``K``-step discounted rewards ``R^K_u``.
        B: CSR ``(U·S, U·S)``, block-diagonal one-step matrices ``diag(P_1, …, P_U)``.
        mu: ``(S,)`` initial distribution (from the CMDP).
        n_evaluations: policy evaluations spent on the options.
    """

    Z: np.ndarray
    K: int
    gamma: float
    option_of_z: np.ndarray
    policies: np.ndarray
    R1: np.ndarray
    RK: np.ndarray
    B: sp.csr_matrix
    mu: np.ndarray
    n_evaluations: int = 0
    _pk_cache: dict = field(default_factory=dict, repr=False)

    # ---------------------------------------------------------------- shapes
    @property
    def nz(self) -> int:
        return int(self.Z.shape[0])

    @property
    def n_options(self) -> int:
        """``U``, the number of distinct options."""
        return int(self.policies.shape[0])

    @property
    def S(self) -> int:
        return int(self.policies.shape[1])

    @property
    def d(self) -> int:
        return int(self.RK.shape[2])

    @property
    def discount(self) -> float:
        """``γ^K``, the discount of the option SMDP."""
        return float(self.gamma**self.K)

    @property
    def multiplicity(self) -> np.ndarray:
        """``(U,)`` how many grid points share each option."""
        return np.bincount(self.option_of_z, minlength=self.n_options)

    def RK_z(self) -> np.ndarray:
        """``R^K_z`` for every grid point, ``(nz, S, d)``."""
        return self.RK[self.option_of_z]

    def policy_of_z(self, i: int) -> np.ndarray:
        """``π_z`` of grid point ``i``, ``(S, A)``."""
        return self.policies[self.option_of_z[i]]

    # ------------------------------------------------------------ operators
    def apply_PK(self, V: np.ndarray) -> np.ndarray:
        """``P^K_u V`` for every option: ``V`` ``(S,)`` or ``(S, c)`` → ``(U, S)`` or ``(U, S, c)``.

        ``K`` sparse products with ``B`` (never forms ``P^K``).
        """
        V = np.asarray(V, dtype=float)
        X = np.tile(V, (self.n_options,) + (1,) * (V.ndim - 1))
        for _ in range(self.K):
            X = self.B @ X
        return X.reshape((self.n_options, self.S, *V.shape[1:]))

    def apply_PK_T(self, Y: np.ndarray) -> np.ndarray:
        """The adjoint: ``Σ_u (P^K_u)^T Y_u`` for ``Y`` ``(U, S)`` → ``(S,)``."""
        X = np.asarray(Y, dtype=float).reshape(self.n_options * self.S)
        BT = self._BT()
        for _ in range(self.K):
            X = BT @ X
        return X.reshape(self.n_options, self.S).sum(axis=0)

    def _BT(self) -> sp.csr_matrix:
        if "BT" not in self._pk_cache:
            self._pk_cache["BT"] = self.B.T.tocsr()
        return self._pk_cache["BT"]

    def P1(self, u: int) -> sp.csr_matrix:
        """One-step matrix ``P_u`` of option ``u``, CSR ``(S, S)``."""
        S = self.S
        return self.B[u * S:(u + 1) * S, u * S:(u + 1) * S].tocsr()

    def PK(self, u: int) -> sp.csr_matrix:
        """``P^K_u`` of option ``u`` as CSR ``(S, S)`` (by repeated sparse products)."""
        P = self.P1(u)
        out = P
        for _ in range(self.K - 1):
            out = (out @ P).tocsr()
        out.sum_duplicates()
        return out

    def PK_stacked(self) -> sp.csr_matrix:
        """All ``P^K_u`` stacked, CSR ``(U·S, S)``, row ``u·S + s`` (cached).

        Memory grows with the fill-in of ``P^K``; meant for the LP on small SMDPs.
        """
        if "stacked" not in self._pk_cache:
            S, U = self.S, self.n_options
            X = self.B
            for _ in range(self.K - 1):
                X = (self.B @ X).tocsr()
            X = X.tocsr()  # for K = 1 this is B itself: build a new matrix, never edit B
            X = sp.csr_matrix((X.data.copy(), X.indices % S, X.indptr.copy()), shape=(U * S, S))
            X.sum_duplicates()
            self._pk_cache["stacked"] = X
        return self._pk_cache["stacked"]


# ------------------------------------------------------------------ options
def _z_key(Z: np.ndarray) -> str:
    Z = np.ascontiguousarray(Z, dtype=float)
    return hashlib.sha1(Z.tobytes() + str(Z.shape).encode()).hexdigest()


_POLICY_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_MODEL_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def option_policies(cmdp: TabularCMDP, Z: np.ndarray) -> OptionPolicies:
    """The canonical options ``π_z`` of every grid point, deduplicated (cached per (CMDP, Z)).

    Args:
        cmdp: the CMDP.
        Z: ``(nz, d)`` scalarizations in ``[0, 1]^d`` (validated by the caller).

    Returns:
        :class:`OptionPolicies`; ``policies[option_of_z[i]]`` equals
        ``canonical_option(cmdp, Z[i])`` (up to floating-point ties at the 1e-8 level).
    """
    Z = np.ascontiguousarray(Z, dtype=float)
    key = _z_key(Z)
    per = _POLICY_CACHE.setdefault(cmdp, {})
    if key in per:
        return per[key]
    S, A, _d = cmdp.S, cmdp.A, cmdp.d
    idx = np.arange(S)
    pool: list[tuple[bytes, np.ndarray]] = []  # recently evaluated (policy, vector value)
    distinct: dict[bytes, int] = {}
    policies: list[np.ndarray] = []
    option_of_z = np.empty(len(Z), dtype=int)
    n_eval = 0
    acts = np.zeros(S, dtype=int)
    for i, z in enumerate(Z):
        if not np.any(z):
            pi = np.full((S, A), 1.0 / A)
        else:
            rz = cmdp.R @ z
            if pool:
                v0 = np.max(np.stack([V @ z for _, V in pool]), axis=0)  # ≤ V*_z
                q0 = rz + cmdp.gamma * (cmdp.P @ v0).reshape(S, A)
                acts = np.argmax(q0, axis=1)
            for _ in range(MAX_PI_STEPS):
                k = acts.tobytes()
                Vv = next((V for kk, V in pool if kk == k), None)
                if Vv is None:
                    Vv = evaluate_policy(cmdp, acts)
                    n_eval += 1
                    pool = [*pool[-(WARM_START_POOL - 1):], (k, Vv)]
                q = rz + cmdp.gamma * (cmdp.P @ (Vv @ z)).reshape(S, A)
                cur = q[idx, acts]
                best = np.argmax(q, axis=1)
                gain = q[idx, best] - cur
                switch = gain > PI_IMPROVE_TOL * np.maximum(1.0, np.abs(cur))
                if not np.any(switch):
                    break
                acts = np.where(switch, best, acts)
            pi = tie_policy(q)
        k = pi.tobytes()
        if k not in distinct:
            distinct[k] = len(policies)
            policies.append(pi)
        option_of_z[i] = distinct[k]
    out = OptionPolicies(Z=Z.copy(), policies=np.stack(policies), option_of_z=option_of_z,
                         n_evaluations=n_eval)
    per[key] = out
    return out


def _block_diag_transitions(cmdp: TabularCMDP, policies: np.ndarray) -> sp.csr_matrix:
    """``diag(P_1, …, P_U)`` with ``P_u = Π_u P``, CSR ``(U·S, U·S)``."""
    U, S, A = policies.shape
    rows = np.repeat(np.arange(U * S), A)
    cols = np.tile(np.arange(S * A), U)
    sel = sp.csr_matrix((policies.reshape(-1), (rows, cols)), shape=(U * S, S * A))
    sel.eliminate_zeros()
    P1 = (sel @ cmdp.P).tocsr()  # (U·S, S), row u·S + s
    P1.sum_duplicates()
    offset = np.repeat(np.arange(U) * S, np.diff(P1.indptr).reshape(U, S).sum(axis=1))
    return sp.csr_matrix((P1.data, P1.indices + offset, P1.indptr), shape=(U * S, U * S))


def option_models(cmdp: TabularCMDP, Z: np.ndarray, K: int) -> OptionModels:
    """``R^K_z`` and (implicitly) ``P^K_z`` for a grid, cached per (CMDP, Z, K).

    Args:
        cmdp: the CMDP.
        Z: ``(nz, d)`` grid in ``[0, 1]^d``.
        K: option length, ``K ≥ 1``.
    """
    if int(K) != K or K < 1:
        raise ValueError(f"K must be a positive integer, got {K}")
    K = int(K)
    Z = np.ascontiguousarray(Z, dtype=float)
    if Z.ndim != 2 or Z.shape[1] != cmdp.d:
        raise ValueError(f"Z must have shape (nz, {cmdp.d}), got {Z.shape}")
    key = (_z_key(Z), K)
    per = _MODEL_CACHE.setdefault(cmdp, {})
    if key in per:
        return per[key]
    opts = option_policies(cmdp, Z)
    models = models_from_policies(cmdp, Z, K, opts.policies, opts.option_of_z,
                                  n_evaluations=opts.n_evaluations)
    per[key] = models
    return models


def models_from_policies(
    cmdp: TabularCMDP, Z: np.ndarray, K: int, policies: np.ndarray, option_of_z: np.ndarray,
    n_evaluations: int = 0,
) -> OptionModels:
    """The ``K``-step models of given distinct low-level policies (no cache).

    ``policies`` ``(U, S, A)`` are the distinct options and ``option_of_z`` ``(nz,)`` maps
    grid points to them; ``R^K_u = Σ_{k<K} γ^k P_u^k R_u`` by ``K − 1`` sparse products
    with the block-diagonal one-step matrix ``B`` (``P^K`` itself is never stored).
    """
    pol = np.asarray(policies, dtype=float)
    U, S, _ = pol.shape
    B = _block_diag_transitions(cmdp, pol)
    R1 = np.einsum("usa,sad->usd", pol, cmdp.R)
    X = R1.reshape(U * S, cmdp.d)
    RK = X.copy()
    disc = 1.0
    for _ in range(K - 1):
        X = B @ X
        disc *= cmdp.gamma
        RK += disc * X
    return OptionModels(
        Z=np.array(Z, dtype=float), K=int(K), gamma=cmdp.gamma,
        option_of_z=np.asarray(option_of_z, dtype=int), policies=pol, R1=R1,
        RK=RK.reshape(U, S, cmdp.d), B=B, mu=cmdp.mu.copy(), n_evaluations=n_evaluations,
    )


def option_smdp_cmdp(cmdp: TabularCMDP, models: OptionModels) -> TabularCMDP:
    """The option SMDP as a :class:`TabularCMDP` (docs/math.md §3 ``F_switch``).

    States ``S``; action ``u`` = the ``u``-th distinct option (``extras["option_z"]`` holds
    one grid point per option and ``extras["option_of_z"]`` the map from grid points);
    ``P[s·U + u] = P^K_u[s]``; ``R[s, u] = R^K_u[s]``; same ``μ``, costs, thresholds and
    ``w_task``; discount ``γ^K``. Its values equal the flat values of the hierarchical
    policy, so the LP on it gives ``F_switch(Z, K)``. Grid points that share an option
    give identical actions, so keeping one per option leaves the front unchanged.
    """
    U, S = models.n_options, models.S
    PK = models.PK_stacked()  # row u·S + s
    perm = (np.arange(U)[None, :] * S + np.arange(S)[:, None]).reshape(-1)  # row s·U + u
    P = PK[perm]
    R = np.transpose(models.RK, (1, 0, 2))
    first = np.array([np.flatnonzero(models.option_of_z == u)[0] for u in range(U)])
    extras = dict(cmdp.extras)
    extras.update(option_z=models.Z[first], option_of_z=models.option_of_z,
                  option_K=np.array(models.K))
    return TabularCMDP.from_arrays(
        P, R, cmdp.mu, models.discount, cmdp.cost_dims, cmdp.thresholds, cmdp.w_task,
        cmdp.reward_names, extras,
    )
