"""The occupancy LP of a tabular CMDP (docs/math.md §2), solved exactly by HiGHS dual simplex.

Variables ``x[s,a] ≥ 0`` (unnormalised occupancy, ``Σx = 1/(1−γ)``), for weights ``w``::

    maximize    Σ_{s,a} x[s,a] (R[s,a,:]·w)
    subject to  Σ_a x[s',a] − γ Σ_{s,a} P[s,a,s'] x[s,a] = μ[s']      (flow rows, s' < S)
                −Σ_{s,a} x[s,a] R[s,a,k_i] ≤ b_i                     (cost rows, i < m)

The dual is the Lagrangian Bellman inequality system::

    minimize    μ·v + b·λ
    subject to  v[s] ≥ R[s,a]·w − λ·c[s,a] + γ Σ_{s'} P[s,a,s'] v[s']    λ ≥ 0

so ``state_duals = v`` is the optimal value of the scalar MDP with the Lagrangian reward
``w·r − λ·c`` and ``multipliers = λ``. The policy is ``π[a|s] = x[s,a] / Σ_a x[s,a]``
(uniform on unvisited states).

One model build (:func:`build_occupancy_lp`) serves every solve: the constraint matrix
is stored column-wise, and the CSR ``(S·A, S+m)`` matrix ``[E − γP, −R[:,:,cost]]`` (``E``
the state selector) *is* its CSC form, so it goes to HiGHS without a transpose. The
same matrix, with other costs and row bounds, answers the infeasibility questions.

Route: cvxpy's compile time dominates at ``S = 10^4`` (benchmarks/README.md), so HiGHS is called
directly through ``highspy`` on the matrices built here (``method="highs-ds"``, the
default for small and medium ``S``). ``method="cvxpy"`` solves the same LP through cvxpy
(an independent cross-check). For large ``S`` with one constraint ``method="auto"`` picks
the exact Lagrangian method of :mod:`tabular.exact.lagrangian`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from tabular.exact.planning import policy_from_occupancy
from tabular.model import TabularCMDP

#: HiGHS primal and dual feasibility tolerances (tighter than its 1e-7 default, so that
#: the reported optimum is exact to ~1e-9 relative; the simplex basis is exact anyway).
HIGHS_FEAS_TOL = 1e-9
#: A CMDP is declared infeasible when the least total violation exceeds this
#: (relative to max(1, Σb)).
INFEASIBLE_TOL = 1e-9
#: ``method="auto"`` uses the Lagrangian method above this many states (one constraint).
AUTO_LAGRANGIAN_MIN_STATES = 20_000
#: HiGHS drops matrix entries below this (its default 1e-9 would drop small multi-step
#: transition probabilities; 1e-12 is its smallest allowed value).
SMALL_MATRIX_VALUE = 1e-12
#: HiGHS ``simplex_strategy`` values: dual simplex (cold solves) and primal simplex (the
#: warm restarts of :class:`WeightedLP`, where only the objective changes).
DUAL_SIMPLEX = 1
PRIMAL_SIMPLEX = 4
METHODS = ("auto", "highs-ds", "cvxpy", "lagrangian-pi")


@dataclass(frozen=True)
class CMDPSolution:
    """The solution of a CMDP (or of the plain MDP when unconstrained).

    Attributes:
        status: ``"optimal"`` or ``"infeasible"``.
        message: solver message.
        objective: ``w·V`` (``nan`` if infeasible).
        values: ``(d,)`` ``V(π)`` of the returned policy.
        costs: ``(m,)`` ``C(π) = −V[cost_dims]``.
        multipliers: ``(m,)`` ``λ ≥ 0``, the duals of the cost rows (``nan`` if infeasible;
            zeros when unconstrained).
        policy: ``(S, A)`` the optimal policy; if infeasible, the policy that minimises the
            total violation ``Σ_i max(0, C_i − b_i)``.
        occupancy: ``(S, A)`` ``x[s,a]`` of that policy.
        state_duals: ``(S,)`` duals of the flow rows: the optimal Lagrangian values ``v``
            (``nan`` if infeasible).
        min_cost: ``(m,)`` when infeasible, each cost's own minimum ``min_π C_i(π)``
            (independently per constraint; for one constraint it is the cost of the
            returned policy); ``None`` when feasible.
        method: the method that produced it (``"highs-ds"``, ``"cvxpy"``, ``"lagrangian-pi"``).
        solve_time: wall seconds, model build included.
    """

    status: str
    message: str
    objective: float
    values: np.ndarray
    costs: np.ndarray
    multipliers: np.ndarray
    policy: np.ndarray
    occupancy: np.ndarray
    state_duals: np.ndarray
    min_cost: np.ndarray | None
    method: str
    solve_time: float


@dataclass(frozen=True, eq=False)
class OccupancyLP:
    """The sparse occupancy LP of a CMDP, built once.

    Attributes:
        S, A, m: sizes.
        flow_cost: CSR ``(S·A, S + m)``; row ``s·A+a`` is the column of ``x[s,a]`` in the
            constraint matrix: ``+1`` at flow row ``s``, ``−γP[s,a,s']`` at flow row ``s'``,
            ``c_i[s,a] = −R[s,a,k_i]`` at cost row ``S + i``.
        mu: ``(S,)`` flow right-hand side.
        cost: ``(S·A, m)`` the per-step costs ``c_i[s,a]``.
    """

    S: int
    A: int
    m: int
    flow_cost: sp.csr_matrix
    mu: np.ndarray
    cost: np.ndarray


def build_occupancy_lp(cmdp: TabularCMDP) -> OccupancyLP:
    """Build the constraint matrix of docs/math.md §2 (column-wise) in one sparse pass."""
    S, A, m = cmdp.S, cmdp.A, cmdp.m
    SA = S * A
    P = cmdp.P
    cost = -cmdp.R.reshape(SA, cmdp.d)[:, cmdp.cost_dims]
    # Row s·A+a: [e_s − γ P[s,a,:], cost(s,a)]. Assemble the CSR arrays directly.
    nnz_p = np.diff(P.indptr)
    row_len = nnz_p + 1 + m
    indptr = np.zeros(SA + 1, dtype=np.int64)
    np.cumsum(row_len, out=indptr[1:])
    indices = np.empty(indptr[-1], dtype=np.int32)
    data = np.empty(indptr[-1], dtype=float)
    starts = indptr[:-1]
    # −γP entries
    offs = np.arange(P.indptr[-1]) - np.repeat(P.indptr[:-1], nnz_p)
    pos = np.repeat(starts, nnz_p) + offs
    indices[pos] = P.indices
    data[pos] = -cmdp.gamma * P.data
    # +1 at the own state (HiGHS sums duplicates? no: keep it separate and merge below)
    own = starts + nnz_p
    indices[own] = np.repeat(np.arange(S), A)
    data[own] = 1.0
    for i in range(m):
        indices[own + 1 + i] = S + i
        data[own + 1 + i] = cost[:, i]
    M = sp.csr_matrix((data, indices, indptr), shape=(SA, S + m))
    M.sum_duplicates()  # self-loops: 1 − γP[s,a,s] in one entry
    return OccupancyLP(S=S, A=A, m=m, flow_cost=M, mu=cmdp.mu, cost=cost)


_BANNER_DONE = False


def _new_highs():
    """A silent ``highspy.Highs``. HiGHS prints its banner to fd 1 on the first construction
    in a process; that would pollute a CLI's stdout, so the first one is built with fd 1
    pointed at the null device."""
    import os
    import sys

    import highspy

    global _BANNER_DONE
    if _BANNER_DONE:
        h = highspy.Highs()
    else:
        sys.stdout.flush()
        saved = os.dup(1)
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, 1)
            h = highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            os.close(null)
        _BANNER_DONE = True
    h.setOptionValue("output_flag", False)
    return h


class _Highs:
    """A HiGHS dual-simplex session on one :class:`OccupancyLP` plus optional slack columns."""

    def __init__(
        self, lp: OccupancyLP, col_cost: np.ndarray, cost_upper: np.ndarray, slack: bool = False
    ):
        import highspy

        self.lp = lp
        h = _new_highs()
        h.setOptionValue("solver", "simplex")
        h.setOptionValue("simplex_strategy", DUAL_SIMPLEX)
        h.setOptionValue("primal_feasibility_tolerance", HIGHS_FEAS_TOL)
        h.setOptionValue("dual_feasibility_tolerance", HIGHS_FEAS_TOL)
        h.setOptionValue("threads", 1)
        # long options (K = 10: P^K entries below 1e-9) must not be dropped as "tiny"
        h.setOptionValue("small_matrix_value", SMALL_MATRIX_VALUE)
        M = lp.flow_cost
        n_x = M.shape[0]
        start, index, value = M.indptr, M.indices, M.data
        n_col = n_x
        lower = np.zeros(n_x)
        upper = np.full(n_x, np.inf)
        c = np.asarray(col_cost, float)
        if slack and lp.m:
            # one slack t_i ≥ 0 per cost row with coefficient −1: C_i − t_i ≤ b_i
            start = np.concatenate([start, start[-1] + np.arange(1, lp.m + 1)])
            index = np.concatenate([index, lp.S + np.arange(lp.m, dtype=np.int32)])
            value = np.concatenate([value, -np.ones(lp.m)])
            n_col += lp.m
            lower = np.concatenate([lower, np.zeros(lp.m)])
            upper = np.concatenate([upper, np.full(lp.m, np.inf)])
        row_lo = np.concatenate([lp.mu, np.full(lp.m, -np.inf)])
        row_hi = np.concatenate([lp.mu, np.asarray(cost_upper, float)])
        hlp = highspy.HighsLp()
        hlp.num_col_ = int(n_col)
        hlp.num_row_ = int(lp.S + lp.m)
        hlp.col_cost_ = c
        hlp.col_lower_ = lower
        hlp.col_upper_ = upper
        hlp.row_lower_ = row_lo
        hlp.row_upper_ = row_hi
        hlp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        hlp.a_matrix_.num_col_ = int(n_col)
        hlp.a_matrix_.num_row_ = int(lp.S + lp.m)
        hlp.a_matrix_.start_ = np.asarray(start, np.int32)
        hlp.a_matrix_.index_ = np.asarray(index, np.int32)
        hlp.a_matrix_.value_ = np.asarray(value, float)
        status = h.passModel(hlp)
        if status not in (highspy.HighsStatus.kOk, highspy.HighsStatus.kWarning):
            raise RuntimeError(f"HiGHS rejected the occupancy LP: {status}")
        self.h = h
        self.n_col = n_col

    def set_cost(self, c: np.ndarray) -> None:
        idx = np.arange(self.n_col, dtype=np.int32)
        self.h.changeColsCost(self.n_col, idx, np.asarray(c, float))

    def set_cost_upper(self, upper: np.ndarray) -> None:
        m = self.lp.m
        idx = (self.lp.S + np.arange(m)).astype(np.int32)
        self.h.changeRowsBounds(m, idx, np.full(m, -np.inf), np.asarray(upper, float))

    def run(self) -> tuple[str, np.ndarray, np.ndarray]:
        """Solve; returns (status string, column values, row duals)."""
        import highspy

        self.h.run()
        ms = self.h.getModelStatus()
        K = highspy.HighsModelStatus
        if ms == K.kOptimal:
            sol = self.h.getSolution()
            return "optimal", np.asarray(sol.col_value), np.asarray(sol.row_dual)
        if ms in (K.kInfeasible, K.kUnboundedOrInfeasible):
            return "infeasible", np.empty(0), np.empty(0)
        return "unknown", np.empty(0), np.empty(0)

    def run_robust(self) -> tuple[str, np.ndarray, np.ndarray]:
        """:meth:`run`, retried without presolve when HiGHS gives no verdict."""
        out = self.run()
        if out[0] == "unknown":
            self.h.setOptionValue("presolve", "off")
            self.h.clearSolver()
            out = self.run()
        return out


def _weights(cmdp: TabularCMDP, w) -> np.ndarray:
    w = cmdp.w_task if w is None else np.asarray(w, dtype=float)
    if w.shape != (cmdp.d,):
        raise ValueError(f"weights must have shape ({cmdp.d},), got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("weights must be finite")
    return w


def solve_cmdp(
    cmdp: TabularCMDP,
    w=None,
    unconstrained: bool = False,
    method: str = "auto",
    lp: OccupancyLP | None = None,
) -> CMDPSolution:
    """Solve ``max_π w·V(π)`` s.t. ``C(π) ≤ b`` exactly (docs/math.md §2).

    Args:
        cmdp: the CMDP.
        w: ``(d,)`` weights; defaults to ``cmdp.w_task``.
        unconstrained: drop the cost rows (the plain MDP). ``m = 0`` is always unconstrained.
        method: ``"highs-ds"`` (occupancy LP, HiGHS dual simplex via highspy),
            ``"cvxpy"`` (the same LP through cvxpy + HiGHS), ``"lagrangian-pi"`` (exact
            Lagrangian dual with policy iteration, one constraint only; see
            :mod:`tabular.exact.lagrangian`), or ``"auto"``: ``"lagrangian-pi"`` when there is
            one active constraint and ``S > AUTO_LAGRANGIAN_MIN_STATES``, else ``"highs-ds"``.
        lp: a prebuilt :class:`OccupancyLP` of ``cmdp`` (to reuse across many solves).

    Returns:
        A :class:`CMDPSolution`. If infeasible: ``status="infeasible"``, ``objective=nan``,
        ``min_cost`` = each cost's own minimum, and the policy/occupancy/values/costs of
        the LP minimising the total violation ``Σ_i max(0, C_i − b_i)`` (for ``m = 1``:
        the cost-minimising policy, whose cost is ``min_cost``).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    w = _weights(cmdp, w)
    constrained = cmdp.m > 0 and not unconstrained
    if method == "auto":
        big = cmdp.S > AUTO_LAGRANGIAN_MIN_STATES
        method = "lagrangian-pi" if (big and cmdp.m == 1) else "highs-ds"
    if method == "lagrangian-pi":
        from tabular.exact.lagrangian import solve_lagrangian

        return solve_lagrangian(cmdp, w, unconstrained=unconstrained)
    if method == "cvxpy":
        return _solve_cvxpy(cmdp, w, constrained)
    return _solve_highs(cmdp, w, constrained, lp)


def _solution(cmdp, w, x, v, lam, t0, method, message="optimal") -> CMDPSolution:
    S, A = cmdp.S, cmdp.A
    x = np.maximum(np.asarray(x, float)[: S * A], 0.0).reshape(S, A)
    values = np.einsum("sa,sad->d", x, cmdp.R)
    return CMDPSolution(
        status="optimal",
        message=message,
        objective=float(w @ values),
        values=values,
        costs=-values[cmdp.cost_dims],
        multipliers=np.asarray(lam, float),
        policy=policy_from_occupancy(x),
        occupancy=x,
        state_duals=np.asarray(v, float),
        min_cost=None,
        method=method,
        solve_time=time.perf_counter() - t0,
    )


def _solve_highs(cmdp, w, constrained, lp) -> CMDPSolution:
    t0 = time.perf_counter()
    lp = build_occupancy_lp(cmdp) if lp is None else lp
    S, m = cmdp.S, cmdp.m
    r = cmdp.R.reshape(S * cmdp.A, cmdp.d) @ w
    upper = cmdp.thresholds if constrained else np.full(m, np.inf)
    hs = _Highs(lp, -r, upper)
    status, x, y = hs.run_robust()
    if status == "optimal":
        # HiGHS (minimise −r): row duals y with −r − Aᵀy ≥ 0, so v = −y_flow, λ = −y_cost.
        lam = np.maximum(-y[S:], 0.0) if constrained else np.zeros(m)
        return _solution(cmdp, w, x, -y[:S], lam, t0, "highs-ds")
    if not constrained:
        raise RuntimeError(f"HiGHS failed on the unconstrained occupancy LP ({status})")
    # HiGHS says infeasible, or gives no verdict (thresholds within ~1e-8 of the least
    # cost): decide with the least-violation LP.
    violation, t = _least_violation(lp, cmdp.thresholds)
    if violation > INFEASIBLE_TOL * max(1.0, float(np.sum(cmdp.thresholds))):
        return _infeasible(cmdp, lp, t0)
    # feasible within tolerance: relax b by the (tiny) least violation and solve again
    hs = _Highs(lp, -r, cmdp.thresholds + t + INFEASIBLE_TOL)
    status, x, y = hs.run_robust()
    if status != "optimal":
        raise RuntimeError(f"HiGHS failed on the occupancy LP ({status})")
    lam = np.maximum(-y[S:], 0.0)
    msg = f"optimal (thresholds relaxed by {np.max(t) + INFEASIBLE_TOL:.2g} for HiGHS)"
    return _solution(cmdp, w, x, -y[:S], lam, t0, "highs-ds", msg)


def _least_violation(lp: OccupancyLP, b: np.ndarray) -> tuple[float, np.ndarray]:
    """``min Σ_i t_i`` s.t. flow, ``C_i − t_i ≤ b_i``, ``t ≥ 0``: (total, t)."""
    SA, m = lp.S * lp.A, lp.m
    hs = _Highs(lp, np.concatenate([np.zeros(SA), np.ones(m)]), b, slack=True)
    status, xt, _ = hs.run_robust()
    if status != "optimal":
        raise RuntimeError(f"the least-violation LP failed ({status})")
    t = np.maximum(xt[SA:], 0.0)
    return float(t.sum()), t


def _infeasible(cmdp: TabularCMDP, lp: OccupancyLP, t0: float) -> CMDPSolution:
    """Least total violation (slack LP) and each cost's own minimum, on the same matrix."""
    S, A, m = cmdp.S, cmdp.A, cmdp.m
    SA = S * A
    hs = _Highs(lp, np.concatenate([np.zeros(SA), np.ones(m)]), cmdp.thresholds, slack=True)
    status, xt, _ = hs.run_robust()
    if status != "optimal":
        raise RuntimeError(f"the least-violation LP failed ({status})")
    x = np.maximum(xt[:SA], 0.0)
    violation = float(xt[SA:].sum())
    scale = max(1.0, float(np.sum(cmdp.thresholds)))
    if violation <= INFEASIBLE_TOL * scale:
        raise RuntimeError(
            f"HiGHS reported infeasible but the least total violation is {violation:.3g}"
        )
    min_cost = np.empty(m)
    hs.set_cost_upper(np.full(m, np.inf))
    for i in range(m):
        hs.set_cost(np.concatenate([lp.cost[:, i], np.zeros(m)]))
        st, xi, _ = hs.run_robust()
        if st != "optimal":
            raise RuntimeError("the min-cost LP failed")
        min_cost[i] = float(lp.cost[:, i] @ xi[:SA])
    X = x.reshape(S, A)
    values = np.einsum("sa,sad->d", X, cmdp.R)
    nan_m = np.full(m, np.nan)
    return CMDPSolution(
        status="infeasible",
        message=(
            f"infeasible: least total violation {violation:.6g}; "
            f"least costs {np.array2string(min_cost, precision=6)} vs thresholds "
            f"{np.array2string(cmdp.thresholds, precision=6)}"
        ),
        objective=float("nan"),
        values=values,
        costs=-values[cmdp.cost_dims],
        multipliers=nan_m,
        policy=policy_from_occupancy(X),
        occupancy=X,
        state_duals=np.full(S, np.nan),
        min_cost=min_cost,
        method="highs-ds",
        solve_time=time.perf_counter() - t0,
    )


def _solve_cvxpy(cmdp, w, constrained) -> CMDPSolution:
    """The same LP through cvxpy (HiGHS); an independent cross-check of the matrix build."""
    import cvxpy as cp

    t0 = time.perf_counter()
    S, A, m = cmdp.S, cmdp.A, cmdp.m
    SA = S * A
    E = sp.csr_matrix((np.ones(SA), (np.arange(SA), np.repeat(np.arange(S), A))), shape=(SA, S))
    flow = (E - cmdp.gamma * cmdp.P).T.tocsr()
    Rf = cmdp.R.reshape(SA, cmdp.d)
    x = cp.Variable(SA, nonneg=True)
    cons = [flow @ x == cmdp.mu]
    if constrained:
        cons.append(-(Rf[:, cmdp.cost_dims].T @ x) <= cmdp.thresholds)
    prob = cp.Problem(cp.Maximize((Rf @ w) @ x), cons)
    prob.solve(solver=cp.HIGHS)
    if prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        return _infeasible(cmdp, build_occupancy_lp(cmdp), t0)
    if prob.status != cp.OPTIMAL:
        raise RuntimeError(f"cvxpy: {prob.status}")
    # cvxpy's equality duals follow its own sign convention: v solves the Bellman system.
    v = np.asarray(cons[0].dual_value, float)
    lam = np.maximum(np.asarray(cons[1].dual_value, float), 0.0) if constrained else np.zeros(m)
    b_lam = float(cmdp.thresholds @ lam) if constrained else 0.0
    if abs(prob.value - (-cmdp.mu @ v + b_lam)) < abs(prob.value - (cmdp.mu @ v + b_lam)):
        v = -v  # pick the sign that closes the primal–dual gap
    sol = _solution(cmdp, w, x.value, v, lam, t0, "cvxpy")
    return sol


@dataclass(frozen=True)
class BasisCertificate:
    """Where a basis of the occupancy LP is optimal, as a function of the weights.

    The LP's objective is linear in the weights (``c(w) = −R w``), so with the basis
    ``B`` fixed every reduced cost is linear in ``w`` too: ``d(w) = D w`` with one column of
    ``D`` per reward dimension (``D[:, j] = c_j − Aᵀ B^{−T} c_{j,B}`` over the nonbasic
    columns, and ``−y_j`` for the slack of a binding cost row). The basis — hence its
    solution — is optimal at every ``w`` with ``D w ≥ 0``: a polyhedral cone of weights
    (inside the normal cone of the solution's point; equal to it unless the basis is
    degenerate). :mod:`tabular.exact.fronts` uses it to certify corner weights without a solve.

    Attributes:
        basic: ``(S + m,)`` the basic variables, as HiGHS numbers them: ``j ≥ 0`` the
            column ``x_j``, ``−1 − r`` the logical (slack) of row ``r``.
    """

    lp: OccupancyLP
    R: np.ndarray
    basic: np.ndarray

    def factor(self):
        """The sparse LU of the basis and its bookkeeping (pass to :meth:`reduced_costs`
        to reuse it)."""
        from scipy.sparse.linalg import splu

        lp, basic = self.lp, np.asarray(self.basic, dtype=np.int64)
        n_row = lp.S + lp.m
        cols = basic[basic >= 0]
        rows = -1 - basic[basic < 0]
        Bx = lp.flow_cost[cols].T.tocsc()  # (n_row, |cols|): A's basic columns
        Bs = sp.csc_matrix(
            (np.ones(len(rows)), (rows, np.arange(len(rows)))), shape=(n_row, len(rows))
        )
        lu = splu(sp.hstack([Bx, Bs], format="csc"))
        nonbasic = np.ones(lp.flow_cost.shape[0], dtype=bool)
        nonbasic[cols] = False
        slack_rows = np.setdiff1d(np.arange(lp.S, n_row), rows)  # binding cost rows
        return lu, cols, len(rows), nonbasic, slack_rows

    def reduced_costs(self, W: np.ndarray, factor=None) -> np.ndarray:
        """``(n, q)`` reduced costs of the nonbasic variables at the ``q`` weights ``W``
        ``(d, q)`` (``≥ 0`` everywhere: the basis is optimal there)."""
        lu, cols, n_logical, nonbasic, slack_rows = self.factor() if factor is None else factor
        C = -(np.asarray(self.R, float) @ np.asarray(W, float).reshape(self.R.shape[1], -1))
        CB = np.vstack([C[cols], np.zeros((n_logical, C.shape[1]))])
        Y = lu.solve(CB, trans="T")  # Bᵀ Y = C_B
        Dx = C[nonbasic] - self.lp.flow_cost[nonbasic] @ Y
        return np.vstack([Dx, -Y[slack_rows]])

    @property
    def D(self) -> np.ndarray:
        """``(n, d)``: the reduced costs per reward dimension (``d(w) = D w``)."""
        return self.reduced_costs(np.eye(self.R.shape[1]))


def highs_basis(lp: OccupancyLP, basic: np.ndarray):
    """The ``highspy.HighsBasis`` with these basic variables (nonbasic columns at 0,
    nonbasic cost rows at their upper bound ``b``), to restart HiGHS from."""
    import highspy

    st = highspy.HighsBasisStatus
    n_col, n_row = lp.flow_cost.shape[0], lp.S + lp.m
    basic = np.asarray(basic, dtype=np.int64)
    col = np.zeros(n_col, dtype=bool)
    col[basic[basic >= 0]] = True
    row = np.zeros(n_row, dtype=bool)
    row[-1 - basic[basic < 0]] = True
    b = highspy.HighsBasis()
    b.col_status = [st.kBasic if c else st.kLower for c in col]
    b.row_status = [
        st.kBasic if r else (st.kLower if i < lp.S else st.kUpper) for i, r in enumerate(row)
    ]
    b.valid = True
    return b


class WeightedLP:
    """Many solves of one CMDP's occupancy LP with different weights ``w``.

    One model build and one HiGHS session: each :meth:`solve` changes only the objective,
    so HiGHS restarts from the previous optimal basis by primal simplex (the front oracle
    of :mod:`tabular.exact.fronts`, which orders its queries so that consecutive weights are
    close and few pivots are needed). Constrained unless ``unconstrained`` (or ``m = 0``).
    """

    def __init__(self, cmdp: TabularCMDP, unconstrained: bool = False):
        self.cmdp = cmdp
        self.constrained = cmdp.m > 0 and not unconstrained
        self.lp = build_occupancy_lp(cmdp)
        self._R = cmdp.R.reshape(cmdp.S * cmdp.A, cmdp.d)
        self._hs: _Highs | None = None
        self._last_ok = False  # the last solve ended optimal in self._hs (its basis is there)
        self.n_calls = 0

    def solve(self, w, basic: np.ndarray | None = None) -> CMDPSolution:
        """:func:`solve_cmdp` for weights ``w`` (``(d,)``), warm-started.

        Args:
            w: the weights.
            basic: the basic variables of an earlier solve (:meth:`certificate`'s
                ``basic``) to restart from, e.g. one optimal at a nearby weight; default the
                previous solve's basis.
        """
        t0 = time.perf_counter()
        cmdp = self.cmdp
        w = _weights(cmdp, w)
        self.n_calls += 1
        r = self._R @ w
        fresh = self._hs is None
        if fresh:
            upper = cmdp.thresholds if self.constrained else np.full(cmdp.m, np.inf)
            self._hs = _Highs(self.lp, -r, upper)
        else:
            self._hs.set_cost(-r)
            if basic is not None:
                self._hs.h.setBasis(highs_basis(self.lp, basic))
        status, x, y = self._hs.run_robust()
        if fresh and status == "optimal":
            # later solves change only the objective: the optimal basis stays primal
            # feasible, so primal simplex restarts from it (dual simplex would first have
            # to repair dual feasibility); measured 2× fewer seconds per front LP
            self._hs.h.setOptionValue("simplex_strategy", PRIMAL_SIMPLEX)
        self._last_ok = False
        if status != "optimal":
            self._hs = None  # a fresh session next time
            return _solve_highs(cmdp, w, self.constrained, self.lp)
        S, m = cmdp.S, cmdp.m
        lam = np.maximum(-y[S:], 0.0) if self.constrained else np.zeros(m)
        self._last_ok = True
        return _solution(cmdp, w, x, -y[:S], lam, t0, "highs-ds")

    def certificate(self) -> BasisCertificate | None:
        """The :class:`BasisCertificate` of the last solve's optimal basis (``None`` if the
        last solve did not end in this session's simplex basis)."""
        if self._hs is None or not self._last_ok:
            return None
        status, basic = self._hs.h.getBasicVariables()
        import highspy

        if status != highspy.HighsStatus.kOk:
            return None
        return BasisCertificate(self.lp, self._R, np.asarray(basic, dtype=np.int32))
