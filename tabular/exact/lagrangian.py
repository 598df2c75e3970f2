"""Exact one-constraint CMDP solver for large ``S``: the Lagrangian dual over ``λ``.

For a deterministic policy ``π`` let ``T(π) = w·V(π)`` and ``C(π)`` its cost. The dual is

    g(λ) = max_π T(π) − λ (C(π) − b) = max_π ℓ_π(λ),      λ ≥ 0,

the upper envelope of finitely many lines ``ℓ_π`` (slope ``b − C(π)``); the maximiser at a
given ``λ`` is found by policy iteration on the scalar reward ``w·r − λ c`` (Howard, exact
sparse LU evaluations, warm-started from the previous policy). ``g`` is convex and
piecewise linear and ``min_{λ≥0} g = `` the CMDP optimum (LP duality, docs/math.md §2).

Exact search (Eisner–Severance): keep ``π_lo`` with ``C > b`` (negative slope) and
``π_hi`` with ``C ≤ b`` (slope ≥ 0). Their lines cross at

    λ' = (T_lo − T_hi) / (C_lo − C_hi)    (≥ the λ at which π_lo was optimal, so ≥ 0).

Solve the Lagrangian MDP at ``λ'``. If ``g(λ') = ℓ_lo(λ') (= ℓ_hi(λ'))`` up to
``DUAL_TOL``, then both policies are optimal at ``λ'`` and the slopes ``b − C_lo < 0 ≤
b − C_hi`` bracket 0, so ``0 ∈ ∂g(λ')``: ``λ* = λ'``. Otherwise the new policy ``π'`` lies
strictly above both lines at ``λ'`` and replaces ``π_lo`` or ``π_hi`` by the sign of its
slope (if ``C(π') = b`` it is optimal by itself). Each step adds a new line of the
envelope, so the search ends after finitely many steps with ``λ*`` exact — no bisection
tolerance. Start: ``π_lo`` optimal at ``λ = 0`` (if feasible it is the answer, ``λ* = 0``)
and ``π_hi`` the cost-minimising policy (if ``C_min > b``: infeasible).

**Ties at λ\\*.** Several policies may be optimal at ``λ*``, with costs on both sides of
``b``; policy iteration returns one of them, which one is arbitrary, so no single
deterministic policy can be trusted. The stopping rule only needs *some* optimal pair
with ``C_lo > b ≥ C_hi``: any mixture of Lagrangian-optimal occupancies is
Lagrangian-optimal (the Lagrangian is linear in ``x``), and the mixture

    x = θ x_lo + (1 − θ) x_hi,    θ = (b − C_hi) / (C_lo − C_hi)

has ``C(x) = b``, so complementary slackness holds and ``x`` is CMDP-optimal. The policy
is read from the occupancy (``π = x / Σ_a x``), which realises exactly ``x``.

Speed (S = 10^5 in under a minute): each policy evaluation is one SuperLU factorisation
with a minimum-degree ordering and no pivoting (``SPLU_OPTIONS``); the first policy
iteration starts from ``WARM_SWEEPS`` value-iteration sweeps, each later one from
``STEP_SWEEPS`` sweeps at the new ``λ`` started from the last Lagrangian values — cheap
sparse products that cut the factorisations needed by half. None of this affects
exactness: every returned policy is confirmed by an exact evaluation with no improving
action.

Certificate: ``v`` (the Lagrangian values at ``λ*``) satisfies the Bellman optimality
equation up to policy iteration's improvement threshold, so ``(v, λ*)`` is dual feasible
and the reported gap ``μ·v + λ* b − w·V`` is the exactness check.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from tabular.exact.planning import PI_IMPROVE_TOL, policy_from_occupancy
from tabular.model import TabularCMDP

#: Stop when ``g(λ') − ℓ(λ') ≤ DUAL_TOL · max(1, |g(λ')|)``.
DUAL_TOL = 1e-11
#: A policy is feasible if ``C ≤ b + FEAS_TOL · max(1, b)``.
FEAS_TOL = 1e-10
#: Cap on Eisner–Severance steps (each a warm-started policy iteration).
MAX_STEPS = 200


class _Evaluated:
    """A deterministic policy with its LU, values ``v`` (scalar), ``T``, ``C`` and occupancy."""

    def __init__(self, cmdp: TabularCMDP, acts: np.ndarray, v, solver: _PolicySolver, w, k,
                 per_channel: bool = False):
        self.acts = acts
        self.v = v
        S = cmdp.S
        Rp = cmdp.R[np.arange(S), acts]  # (S, d)
        #: per-channel state values ``(I − γP_π)⁻¹ R_π`` (S, d) when ``per_channel``: the
        #: scalar values at any weights are ``Vstate @ ω`` with no further solve
        self.Vstate = solver.solve(acts, Rp) if per_channel else None
        d = solver.solve(acts, np.asarray(cmdp.mu, float), trans=True)  # (I − γP_π)ᵀ d = μ
        d = np.maximum(d, 0.0)
        self.state_occ = d
        self.V = d @ Rp
        self.task = float(w @ self.V)
        self.cost = float(-self.V[k]) if k is not None else 0.0


#: SuperLU settings: ``I − γP_π`` is row diagonally dominant, so no pivoting is needed and
#: a minimum-degree ordering on ``A + Aᵀ`` halves the fill of the default COLAMD
#: (measured: 1.7 s vs 2.6 s per factorisation of a 10^5-state corridor).
SPLU_OPTIONS = {
    "permc_spec": "MMD_AT_PLUS_A",
    "diag_pivot_thresh": 0.0,
    "options": {"SymmetricMode": True},
}
#: Value-iteration sweeps that warm-start the first (cold) policy iteration.
WARM_SWEEPS = 300
#: Linear solves must reach ``‖M y − f‖_∞ ≤ SOLVE_TOL · max(1, ‖f‖_∞)``.
SOLVE_TOL = 1e-12
#: Use GMRES preconditioned by the previous LU when at most this many states switched
#: (0: off, the default — at S = 10^5 SuperLU's triangular solves made GMRES slower than
#: refactorising: 239 s vs 152 s wall for the benchmark instance, measured under load).
LOWRANK_MAX_SWITCHED = 0
#: GMRES iterations before falling back to a new factorisation.
GMRES_ITERS = 25
#: Value-iteration sweeps (from the last Lagrangian values, at the new λ) that pick the
#: starting policy of each search step's PI. Measured at S = 10^5 in one run: 0 sweeps
#: 187 LU factorisations, 61 s; 100 sweeps 97 LUs, 39 s; 300 sweeps 49 LUs, 40 s.
STEP_SWEEPS = 100
#: Value-iteration sweeps that pick the starting policy of each sparse
#: :class:`LagrangianOracle` policy iteration, from the values of the known policy best
#: at the new weights. Measured on the default corridor's budget SMDP (one budget's front,
#: 233 queries): 0 sweeps 2 398 new policies, 20 sweeps 1 430, 80 sweeps 1 321 (slower).
ORACLE_SWEEPS = 20
#: The same for dense models (small option SMDPs), where a factorisation costs less than
#: the sweeps (see :class:`LagrangianOracle`).
ORACLE_SWEEPS_DENSE = 0
#: A sparse :class:`LagrangianOracle` solves for a new policy by a low-rank update of the
#: nearest cached factorisation when at most this many states switched.
ORACLE_WOODBURY_MAX = 100
#: :class:`LagrangianOracle` works with dense ``P`` and LAPACK LU up to this many states
#: (an option SMDP's ``P^K`` is a fifth dense on the corridor at K = 5; SuperLU took
#: 1.3 ms per factorisation of its 152 × 152 matrices).
DENSE_MAX_STATES = 1500
#: Dense factorisations kept (the bracket's policies recur from one query to the next).
DENSE_LU_CACHE = 32
#: Sparse factorisations a :class:`LagrangianOracle` keeps above DENSE_MAX_STATES (the
#: bracket's policies recur between queries; a 2 280-state budget SMDP's LU is ≈ 0.1 s).
SPARSE_LU_CACHE = 16
#: Evaluated policies a :class:`LagrangianOracle` keeps to pick each query's starting
#: bracket from (most recently used).
ORACLE_POLICY_CACHE = 256
#: Work counters of the last :func:`solve_lagrangian` call (reported in its message).
STATS = {"lu": 0, "lu_time": 0.0, "gmres": 0, "woodbury": 0}


def repeated_rows(cmdp: TabularCMDP):
    """``(Q, G, A)`` when the transition rows repeat over groups of ``G`` consecutive states
    — row ``(s·G + p)·A + a`` equal to row ``(s·G)·A + a`` for every ``p`` — with ``Q``
    the rows of ``p = 0``; else ``None``. The switching-budget SMDP
    (:func:`tabular.exact.interventions.switching_budget_cmdp`: the previous option does
    not change where an option leads) has ``G = U + 1``, and ``P v`` then costs ``1/G``
    of the full product. The test is exact (the CSR arrays are compared)."""
    U = cmdp.extras.get("n_options") if cmdp.extras else None
    if U is None or "switch_dim" not in cmdp.extras:
        return None
    G, A = int(U) + 1, cmdp.A
    if cmdp.S % G:
        return None
    P = sp.csr_matrix(cmdp.P)  # rows compared as stored (a mismatch only costs speed)
    nb = cmdp.S // G
    rows = np.arange(cmdp.S * A).reshape(nb, G, A)
    Q = P[rows[:, 0, :].reshape(-1)]
    counts = np.diff(P.indptr).reshape(nb, G, A)
    if not np.all(counts == counts[:, :1, :]):
        return None
    for p in range(1, G):
        Qp = P[rows[:, p, :].reshape(-1)]
        if not (np.array_equal(Qp.indices, Q.indices) and np.array_equal(Qp.data, Q.data)):
            return None
    return sp.csr_matrix(Q), G, A


def _best_bracket(T: np.ndarray, C: np.ndarray, b: float, tol_b: float):
    """Indices ``(lo, hi)`` of the pair of known points with ``C_lo > b ≥ C_hi`` (up to
    ``tol_b``) whose mixture at ``C = b`` has the highest ``T``: the tightest lower bound
    the known Lagrangian lines give, hence the first multiplier closest to the optimum.
    ``None`` when the points do not bracket ``b``."""
    feas = np.less_equal(C, b + tol_b)
    if feas.all() or not feas.any():
        return None
    i_lo, i_hi = np.nonzero(~feas)[0], np.nonzero(feas)[0]
    Tl, Cl = T[i_lo][:, None], C[i_lo][:, None]
    Th, Ch = T[i_hi][None, :], C[i_hi][None, :]
    phi = Th + (Tl - Th) * (b - Ch) / (Cl - Ch)
    a, j = np.unravel_index(int(np.argmax(phi)), phi.shape)
    return int(i_lo[a]), int(i_hi[j])


class _PolicySolver:
    """Solves ``(I − γP_π) y = f`` (or the transpose) for deterministic policies ``π``.

    Keeps the sparse LU of the last factorised policy ``π_f``. A policy that differs from
    ``π_f`` in at most ``LOWRANK_MAX_SWITCHED`` states differs by a low-rank term, so
    GMRES preconditioned by the old LU converges in a few (cheap: two triangular solves
    each) iterations; the true residual is checked, and if it is not below ``SOLVE_TOL``
    the new policy is factorised instead. Exactness therefore never depends on GMRES.
    """

    def __init__(self, cmdp: TabularCMDP, dense: bool = False, cache: int = 0):
        self.cmdp = cmdp
        self.acts_f: np.ndarray | None = None
        self.lu = None
        self._idx = np.arange(cmdp.S)
        self._eye = sp.identity(cmdp.S, format="csr")
        #: dense mode (small S): ``P`` as an array, LAPACK LU instead of SuperLU
        self.P_dense = cmdp.P.toarray() if dense else None
        from collections import OrderedDict

        self._lus: OrderedDict = OrderedDict()  # recent factorisations (acts bytes → LU)
        #: factorisations kept: DENSE_LU_CACHE in dense mode, else ``cache`` (0: only the
        #: last one, as :func:`solve_lagrangian` at S = 10^5 needs)
        self.cache = DENSE_LU_CACHE if dense else int(cache)
        self._rep = repeated_rows(cmdp)
        #: low-rank (Woodbury) solves from the nearest cached factorisation for policies
        #: that switch at most this many states (0: off)
        self.woodbury_max = 0

    def _woodbury(self, acts, f, trans: bool, Mop, tol: float):
        """Solve for ``acts`` from the cached factorisation of the policy ``π_0`` nearest
        to it: ``M = M_0 + E D`` with ``E`` the ``r`` switched rows' unit columns and ``D``
        their row differences, so ``M⁻¹ F = Y_0 − Z (I + D Z)⁻¹ D Y_0`` with ``Y_0 = M_0⁻¹
        F``, ``Z = M_0⁻¹ E`` (transposed: ``M⁻ᵀ g = y_0 − Z' (I + Z'_E)⁻¹ y_0[E]`` with
        ``Z' = M_0⁻ᵀ Dᵀ``): ``r`` extra triangular solves instead of a factorisation.
        The true residual is checked (``None``: not close enough, or not accurate)."""
        best = None
        for key, lu in self._lus.items():
            a0 = np.frombuffer(key, dtype=acts.dtype)
            r = int(np.count_nonzero(a0 != acts))
            if best is None or r < best[0]:
                best = (r, a0, key, lu)
        r, a0, key, lu = best
        if r > self.woodbury_max:
            return None
        c = self.cmdp
        rows = np.nonzero(a0 != acts)[0]
        D = -c.gamma * (c.P[rows * c.A + acts[rows]] - c.P[rows * c.A + a0[rows]])
        if not trans:
            Y0 = lu.solve(f)
            E = np.zeros((c.S, r))
            E[rows, np.arange(r)] = 1.0
            Z = lu.solve(E)
            cap = np.eye(r) + D @ Z
            y = Y0 - Z @ np.linalg.solve(cap, D @ Y0)
        else:
            y0 = lu.solve(f, trans="T")
            Zt = lu.solve(np.ascontiguousarray(D.T.toarray()), trans="T")
            cap = np.eye(r) + Zt[rows]
            y = y0 - Zt @ np.linalg.solve(cap, y0[rows])
        if float(np.max(np.abs(Mop @ y - f))) > tol:
            return None
        self._lus.move_to_end(key)  # a useful base: keep it
        STATS["woodbury"] += 1
        return y

    def matrix(self, acts: np.ndarray) -> sp.csr_matrix:
        c = self.cmdp
        return sp.csr_matrix(self._eye - c.gamma * c.P[self._idx * c.A + acts])

    def _factorise(self, acts: np.ndarray, M: sp.csr_matrix) -> None:
        t = time.perf_counter()
        self.lu = spla.splu(sp.csc_matrix(M), **SPLU_OPTIONS)
        self.acts_f = acts.copy()
        STATS["lu"] += 1
        STATS["lu_time"] += time.perf_counter() - t
        self._remember(acts, self.lu)

    def _remember(self, acts: np.ndarray, lu) -> None:
        if self.cache <= 0:
            return
        self._lus[acts.tobytes()] = lu  # most recently used last
        if len(self._lus) > self.cache:
            self._lus.popitem(last=False)

    def _solve_dense(self, acts: np.ndarray, f: np.ndarray, trans: bool) -> np.ndarray:
        import scipy.linalg as sla

        if self.lu is None or not np.array_equal(acts, self.acts_f):
            key = acts.tobytes()
            lu = self._lus.pop(key, None)
            if lu is None:
                t = time.perf_counter()
                c = self.cmdp
                M = np.eye(c.S) - c.gamma * self.P_dense[self._idx * c.A + acts]
                lu = sla.lu_factor(M, check_finite=False)
                STATS["lu"] += 1
                STATS["lu_time"] += time.perf_counter() - t
            self._remember(acts, lu)
            self.lu, self.acts_f = lu, acts.copy()
        return sla.lu_solve(self.lu, f, trans=1 if trans else 0, check_finite=False)

    def matvec(self, v: np.ndarray) -> np.ndarray:
        """``P v`` (``(S·A,)``; sparse even in dense mode: half the time of a dense
        product at a fifth's density, and no BLAS threads). On a model whose rows repeat
        over groups of states (:func:`repeated_rows`) only one copy is multiplied."""
        if self._rep is not None:
            Q, G, A = self._rep
            y = (Q @ v).reshape(-1, 1, A)
            return np.broadcast_to(y, (y.shape[0], G, A)).reshape(-1)
        return self.cmdp.P @ v

    def solve(self, acts: np.ndarray, f: np.ndarray, trans: bool = False) -> np.ndarray:
        if self.P_dense is not None:
            return self._solve_dense(acts, f, trans)
        mode = "T" if trans else "N"
        if self.lu is not None and np.array_equal(acts, self.acts_f):
            return self.lu.solve(f, trans=mode)
        lu = self._lus.pop(acts.tobytes(), None) if self.cache > 0 else None
        if lu is not None:
            self._remember(acts, lu)
            self.lu, self.acts_f = lu, acts.copy()
            return lu.solve(f, trans=mode)
        M = self.matrix(acts)
        Mop = M.T if trans else M
        tol = SOLVE_TOL * max(1.0, float(np.max(np.abs(f))))
        if self.woodbury_max > 0 and self._lus:
            y = self._woodbury(acts, f, trans, Mop, tol)
            if y is not None:
                return y
        if self.lu is not None:
            n_sw = int(np.sum(acts != self.acts_f))
            lu = self.lu
            if n_sw <= LOWRANK_MAX_SWITCHED and f.ndim == 1:
                y0 = lu.solve(f, trans=mode)
                pre = spla.LinearOperator(M.shape, matvec=lambda z: lu.solve(z, trans=mode))
                y, _ = spla.gmres(
                    Mop, f, x0=y0, rtol=1e-15, atol=0.5 * tol, restart=GMRES_ITERS, maxiter=1, M=pre
                )
                STATS["gmres"] += 1
                if float(np.max(np.abs(Mop @ y - f))) <= tol:
                    return y
        self._factorise(acts, M)
        return self.lu.solve(f, trans=mode)


def _policy_iteration(cmdp: TabularCMDP, r: np.ndarray, acts: np.ndarray, solver: _PolicySolver,
                      evaluate=None):
    """Howard PI for scalar reward ``r`` (S, A) from ``acts``: (acts, v). ``evaluate(acts)``
    gives a policy's exact values (default: one solve with ``solver``)."""
    S, A = cmdp.S, cmdp.A
    idx = np.arange(S)
    acts = acts.copy()
    for _ in range(10_000):
        v = evaluate(acts) if evaluate is not None else solver.solve(acts, r[idx, acts])
        q = r + cmdp.gamma * solver.matvec(v).reshape(S, A)
        best = np.argmax(q, axis=1)
        cur = q[idx, acts]
        switch = q[idx, best] - cur > PI_IMPROVE_TOL * np.maximum(1.0, np.abs(cur))
        if not np.any(switch):
            return acts, v
        acts = np.where(switch, best, acts)
    raise RuntimeError("policy iteration did not converge")


def _vi_warm_start(cmdp: TabularCMDP, r: np.ndarray, sweeps: int, v0=None,
                   matvec=None) -> np.ndarray:
    """Greedy actions after ``sweeps`` value-iteration sweeps from ``v0`` (default 0; cheap:
    one sparse product each, ``matvec`` if given, e.g. :meth:`_PolicySolver.matvec`); only
    a starting point — policy iteration makes it exact."""
    S, A = cmdp.S, cmdp.A
    Pv = matvec if matvec is not None else (lambda x: cmdp.P @ x)
    v = np.zeros(S) if v0 is None else v0.copy()
    for _ in range(sweeps):
        v = (r + cmdp.gamma * Pv(v).reshape(S, A)).max(axis=1)
    return np.argmax(r + cmdp.gamma * Pv(v).reshape(S, A), axis=1)


def solve_lagrangian(cmdp: TabularCMDP, w=None, unconstrained: bool = False):
    """Solve the CMDP (one constraint) exactly by the Lagrangian dual (module docstring).

    Returns a :class:`tabular.exact.lp.CMDPSolution` with ``method="lagrangian-pi"``; its
    ``message`` reports the steps and the primal–dual gap.
    """
    from tabular.exact.lp import CMDPSolution, _weights

    t0 = time.perf_counter()
    STATS.update(lu=0, lu_time=0.0, gmres=0, woodbury=0)
    solver = _PolicySolver(cmdp)
    w = _weights(cmdp, w)
    S, A, m = cmdp.S, cmdp.A, cmdp.m
    constrained = m > 0 and not unconstrained
    if constrained and m != 1:
        raise ValueError("the Lagrangian method handles one constraint; use method='highs-ds'")
    rw = cmdp.R @ w
    k = int(cmdp.cost_dims[0]) if constrained else None
    b = float(cmdp.thresholds[0]) if constrained else 0.0

    def solve_at(lam: float, init: np.ndarray, v0=None) -> tuple[_Evaluated, float]:
        r = rw + lam * cmdp.R[:, :, k] if lam else rw
        if v0 is not None and STEP_SWEEPS:
            init = _vi_warm_start(cmdp, r, STEP_SWEEPS, v0)
        acts, v = _policy_iteration(cmdp, r, init, solver)
        pol = _Evaluated(cmdp, acts, v, solver, w, k)
        return pol, float(cmdp.mu @ v)

    def result(occ, V, v, lam, steps, status="optimal", min_cost=None) -> CMDPSolution:
        costs = -V[cmdp.cost_dims]
        obj = float(w @ V)
        gap = float(cmdp.mu @ v + lam * b - obj) if status == "optimal" else float("nan")
        msg = (
            f"{status}: {steps} policy iterations ({STATS['lu']} LU factorisations, "
            f"{STATS['lu_time']:.1f} s; {STATS['gmres']} LU-preconditioned GMRES solves); "
            f"primal-dual gap {gap:.3g}"
        )
        return CMDPSolution(
            status=status,
            message=msg,
            objective=obj if status == "optimal" else float("nan"),
            values=V,
            costs=costs,
            multipliers=np.full(m, lam if status == "optimal" else np.nan) if m else np.zeros(0),
            policy=policy_from_occupancy(occ),
            occupancy=occ,
            state_duals=v,
            min_cost=min_cost,
            method="lagrangian-pi",
            solve_time=time.perf_counter() - t0,
        )

    def occupancy(p: _Evaluated) -> np.ndarray:
        x = np.zeros((S, A))
        x[np.arange(S), p.acts] = p.state_occ
        return x

    p0, _ = solve_at(0.0, _vi_warm_start(cmdp, rw, WARM_SWEEPS))
    if not constrained:
        return result(occupancy(p0), p0.V, p0.v, 0.0, 1)
    tol_b = FEAS_TOL * max(1.0, b)
    if p0.cost <= b + tol_b:
        return result(occupancy(p0), p0.V, p0.v, 0.0, 1)
    # the cost-minimising policy (maximise −c = R[:, :, k])
    acts_c, _ = _policy_iteration(cmdp, cmdp.R[:, :, k], p0.acts, solver)
    pc = _Evaluated(cmdp, acts_c, None, solver, w, k)
    if pc.cost > b + tol_b:
        return result(
            occupancy(pc),
            pc.V,
            np.full(S, np.nan),
            float("nan"),
            2,
            status="infeasible",
            min_cost=np.array([pc.cost]),
        )
    lo, hi = p0, pc
    steps = 2
    last_v = p0.v
    for _ in range(MAX_STEPS):
        lam = max(0.0, (lo.task - hi.task) / (lo.cost - hi.cost))
        # warm start from the bracketing policy optimal at the nearer multiplier
        p, g = solve_at(lam, lo.acts if hi is pc else hi.acts, last_v)
        last_v = p.v
        steps += 1
        g += lam * b
        ell = lo.task - lam * (lo.cost - b)
        if g - ell <= DUAL_TOL * max(1.0, abs(g)):
            theta = (b - hi.cost) / (lo.cost - hi.cost)
            occ = theta * occupancy(lo) + (1 - theta) * occupancy(hi)
            V = theta * lo.V + (1 - theta) * hi.V
            return result(occ, V, p.v, lam, steps)
        if p.cost > b + tol_b:
            lo = p
        elif p.cost >= b - tol_b:  # Lagrangian-optimal with C = b: optimal by itself
            return result(occupancy(p), p.V, p.v, lam, steps)
        else:
            hi = p
    raise RuntimeError(f"Lagrangian search did not finish in {MAX_STEPS} steps")


class LagrangianOracle:
    """Many exact solves of one single-constraint CMDP with different weights ``w``: the
    front oracle of :func:`tabular.exact.fronts.lp_front` (``oracle="lagrangian"``), the same
    interface as :class:`tabular.exact.lp.WeightedLP`.

    Each solve is the Eisner–Severance search of :func:`solve_lagrangian`, warm-started
    from the policies found so far: a deterministic policy's value vector ``V(π)`` does not
    depend on ``w``, so among the last :data:`ORACLE_POLICY_CACHE` policies the pair
    ``(π_lo, π_hi)`` whose mixture at ``C = b`` is best at the new ``w`` gives the first
    ``λ'`` at once, and policy iteration at ``λ'`` starts from ``π_hi``'s actions (recent
    factorisations are cached). When the weights of consecutive queries are close (the
    front orders them so), that pair is often still optimal and a solve is one policy
    evaluation and one improvement check. The cost-minimising policy (the feasibility
    test) is computed once. No value-iteration sweeps on small dense models (option
    SMDPs), where a factorisation is cheaper than the sweeps (measured on the corridor's
    3^4-option SMDP at K = 5: 51 vs 285 ms per cold solve).

    Every policy met is kept with its per-channel state values ``(I − γP_π)⁻¹ R_π``, so
    its scalar values at any weights ``ω`` are ``Vstate @ ω``: policy iteration pays a
    solve only for a policy it has not seen. On sparse models (the switching-budget SMDP
    of :mod:`tabular.exact.interventions`) each policy iteration also starts from
    :data:`ORACLE_SWEEPS` value-iteration sweeps begun at the values of the known policy
    best at ``ω``, and a new policy that differs from a cached factorisation in at most
    :data:`ORACLE_WOODBURY_MAX` states is solved by a low-rank update of it (residual
    checked). Exactness is :func:`solve_lagrangian`'s: every returned pair is confirmed
    optimal at ``λ*`` by policy iteration, ``C(x) = b`` or ``λ* = 0``.
    """

    def __init__(self, cmdp: TabularCMDP, unconstrained: bool = False,
                 pool: int = ORACLE_POLICY_CACHE):
        if not unconstrained and cmdp.m > 1:
            raise ValueError("the Lagrangian oracle handles one constraint")
        self.cmdp = cmdp
        self.constrained = cmdp.m == 1 and not unconstrained
        self.solver = _PolicySolver(cmdp, dense=cmdp.S <= DENSE_MAX_STATES,
                                    cache=SPARSE_LU_CACHE)
        self.solver.woodbury_max = ORACLE_WOODBURY_MAX
        self.k = int(cmdp.cost_dims[0]) if self.constrained else None
        self.b = float(cmdp.thresholds[0]) if self.constrained else 0.0
        self.n_calls = 0
        self._last: _Evaluated | None = None  # the last λ = 0 optimum (a PI start)
        self._min_cost: _Evaluated | None = None
        self._acts0 = np.zeros(cmdp.S, dtype=np.int64)
        # the known policies: a ring of ORACLE_POLICY_CACHE slots (oldest overwritten),
        # with their value vectors and costs as arrays for the bracket search
        n = int(pool)
        self._slot: dict[bytes, int] = {}
        self._pols: list[_Evaluated | None] = [None] * n
        self._Vs = np.zeros((n, cmdp.d))
        self._Cs = np.full(n, np.nan)
        self._n_added = 0

    def _evaluate(self, acts: np.ndarray, w) -> _Evaluated:
        """The known policy ``acts`` (``task`` set at ``w``), else a new one: one
        factorisation and one multi-right-hand-side solve for its per-channel values."""
        key = acts.tobytes()
        i = self._slot.get(key)
        if i is not None:
            p = self._pols[i]
            p.task = float(w @ p.V)
            return p
        p = _Evaluated(self.cmdp, acts, None, self.solver, w, self.k, per_channel=True)
        i = self._n_added % len(self._pols)
        old = self._pols[i]
        if old is not None:
            del self._slot[old.acts.tobytes()]
        self._pols[i], self._slot[key] = p, i
        self._Vs[i], self._Cs[i] = p.V, p.cost
        self._n_added += 1
        return p

    def _bracket(self, w, b: float, tol_b: float):
        """The pair of known policies (``C_lo > b ≥ C_hi``) whose mixture at ``C = b`` has
        the highest ``w·V``: the tightest lower bound on the optimum that the known lines
        give, hence the first ``λ'`` closest to ``λ*``. ``(None, None)`` if no known policy
        is infeasible."""
        n = min(self._n_added, len(self._pols))
        T = self._Vs[:n] @ w
        pair = _best_bracket(T, self._Cs[:n], b, tol_b)
        if pair is None:
            return None, None
        lo, hi = self._pols[pair[0]], self._pols[pair[1]]
        lo.task, hi.task = float(T[pair[0]]), float(T[pair[1]])
        return lo, hi

    def _policy_iteration(self, omega: np.ndarray, acts: np.ndarray, w) -> _Evaluated:
        """Howard PI for the scalar reward ``R·ω`` from ``acts``, every evaluation from the
        known policies' per-channel values where it can (``v = Vstate @ ω``: a policy met
        at other weights costs no solve). Returns the optimum with ``v`` set."""
        c = self.cmdp
        r = c.R @ omega
        sweeps = ORACLE_SWEEPS if self.solver.P_dense is None else ORACLE_SWEEPS_DENSE
        if sweeps and self._n_added:
            # start from the known policy best at ω (its values are free), improved by a
            # few value-iteration sweeps: fewer PI steps, i.e. fewer new policies to solve
            n = min(self._n_added, len(self._pols))
            p0 = self._pols[int(np.argmax(self._Vs[:n] @ omega))]
            acts = _vi_warm_start(c, r, sweeps, p0.Vstate @ omega, matvec=self.solver.matvec)
        acts, v = _policy_iteration(c, r, acts, self.solver,
                                    evaluate=lambda a: self._evaluate(a, w).Vstate @ omega)
        p = self._evaluate(acts, w)
        p.v = v
        return p

    def _solve_at(self, w, lam: float, init: np.ndarray) -> tuple[_Evaluated, float]:
        omega = np.array(w, dtype=float)
        if lam:
            omega[self.k] += lam
        p = self._policy_iteration(omega, init, w)
        return p, float(self.cmdp.mu @ p.v)

    def certificate(self):
        """No basis certificates (``lp_front`` then queries every corner)."""
        return None

    def solve(self, w, basic=None):
        """The CMDP's optimum at weights ``w`` (``basic`` is ignored)."""
        from tabular.exact.lp import CMDPSolution, _weights

        t0 = time.perf_counter()
        c = self.cmdp
        w = _weights(c, w)
        self.n_calls += 1
        S, A, b, k = c.S, c.A, self.b, self.k
        tol_b = FEAS_TOL * max(1.0, b)

        def occupancy(p: _Evaluated) -> np.ndarray:
            x = np.zeros((S, A))
            x[np.arange(S), p.acts] = p.state_occ
            return x

        def result(occ, V, v, lam, status="optimal", min_cost=None) -> CMDPSolution:
            obj = float(w @ V)
            return CMDPSolution(
                status=status, message=status,
                objective=obj if status == "optimal" else float("nan"), values=V,
                costs=-V[c.cost_dims],
                multipliers=(np.full(c.m, lam if status == "optimal" else np.nan)
                             if self.constrained else np.zeros(c.m)),
                policy=policy_from_occupancy(occ), occupancy=occ, state_duals=v,
                min_cost=min_cost, method="lagrangian-pi",
                solve_time=time.perf_counter() - t0)

        if not self.constrained:
            init = self._last.acts if self._last is not None else self._acts0
            p, _ = self._solve_at(w, 0.0, init)
            self._last = p
            return result(occupancy(p), p.V, p.v, 0.0)
        if self._min_cost is None:
            e_k = np.zeros(c.d)
            e_k[k] = 1.0
            self._min_cost = self._policy_iteration(e_k, self._acts0, w)
        pc = self._min_cost
        if pc.cost > b + tol_b:
            return result(occupancy(pc), pc.V, np.full(S, np.nan), float("nan"),
                          status="infeasible", min_cost=np.array([pc.cost]))
        lo, hi = self._bracket(w, b, tol_b)
        if lo is None:  # no infeasible line known: start at λ = 0
            p, _ = self._solve_at(w, 0.0, self._last.acts if self._last is not None
                                  else pc.acts)
            self._last = p
            pc.task = float(w @ pc.V)
            hi = pc
            if p.cost <= b + tol_b:
                return result(occupancy(p), p.V, p.v, 0.0)
            lo = p
        for _ in range(MAX_STEPS):
            lam = max(0.0, (lo.task - hi.task) / (lo.cost - hi.cost))
            p, g = self._solve_at(w, lam, lo.acts if lam == 0.0 else hi.acts)
            g += lam * b
            ell = max(lo.task - lam * (lo.cost - b), hi.task - lam * (hi.cost - b))
            if p.cost <= b + tol_b and (lam == 0.0 or p.cost >= b - tol_b):
                # feasible and Lagrangian-optimal with λ = 0 or C = b: optimal by itself
                return result(occupancy(p), p.V, p.v, lam)
            tied = g - ell <= DUAL_TOL * max(1.0, abs(g))
            if tied and lam == 0.0:  # the lines crossed left of 0: π_hi is optimal at 0
                return result(occupancy(hi), hi.V, p.v, 0.0)
            if tied:
                theta = (b - hi.cost) / (lo.cost - hi.cost)
                occ = theta * occupancy(lo) + (1 - theta) * occupancy(hi)
                V = theta * lo.V + (1 - theta) * hi.V
                return result(occ, V, p.v, lam)
            if p.cost > b + tol_b:
                lo = p
            else:
                hi = p
        raise RuntimeError(f"Lagrangian search did not finish in {MAX_STEPS} steps")


#: Outer search of :class:`NestedLagrangian`: stop when ``g(μ') − ℓ(μ') ≤ OUTER_DUAL_TOL ·
#: max(1, |g(μ')|)``. Looser than :data:`DUAL_TOL`: each outer value is an inner optimum
#: (itself a mixture found to ≈ 1e-12), and a tie missed by rounding costs steps, not
#: exactness (the answer's optimality is argued from the inner optima at one ``μ``).
OUTER_DUAL_TOL = 1e-9
#: Inner optima a :class:`NestedLagrangian` keeps to pick each query's first ``μ`` from
#: (each is a point with ``C_1 ≤ b_1``, so its line bounds ``g(μ)`` from below at every
#: weight; most recently found).
NESTED_SOLUTION_CACHE = 64
#: Deterministic policies a :class:`NestedLagrangian` keeps as columns of its master LP
#: (each with its per-channel state values: 91 KB at the default corridor's 2 280-state
#: budget SMDP).
NESTED_POOL = 1024
#: Column-generation rounds per query before the nested search takes over.
CG_MAX_ROUNDS = 50
#: A master-LP weight counts as basic above this.
CG_SUPPORT_TOL = 1e-13
#: A threshold counts as binding for the exact re-solve of the master's mixture when its
#: slack is at most this (relative to ``max(1, |b|)``; HiGHS's own feasibility tolerance
#: is 1e-7).
CG_ACTIVE_TOL = 1e-7
#: The re-solved weights replace the LP's when none is below ``−CG_NEGATIVE_TOL``.
CG_NEGATIVE_TOL = 1e-12


class NestedLagrangian:
    """Exact solves of a CMDP with **two** constraints, for large models where the LP is out
    of reach (the switching-budget SMDP of :mod:`tabular.exact.interventions`).

    The second constraint ``C_2 ≤ b_2`` is dualised with ``μ ≥ 0``; for a given ``μ`` the
    rest is a one-constraint CMDP with weights ``w + μ e_{k_2}`` (``R[k_2] = −c_2``),
    solved exactly by a warm :class:`LagrangianOracle`. Its optimum ``x_μ`` (an occupancy
    with ``C_1 ≤ b_1``) gives the line ``ℓ(μ) = w·V(x_μ) − μ (C_2(x_μ) − b_2)`` of the
    convex, piecewise-linear dual ``g(μ) = max_{x: C_1 ≤ b_1} w·V(x) − μ (C_2(x) − b_2)``,
    and the outer search is the Eisner–Severance search of :func:`solve_lagrangian` over
    these lines: start from ``x_0`` (``μ = 0``; feasible: done) and the least-``C_2``
    point ``x_c`` (inner weights ``e_{k_2}``; ``C_2 > b_2``: infeasible). From the second
    query on, the search starts instead from the best bracket among the last
    :data:`NESTED_SOLUTION_CACHE` inner optima (as :class:`LagrangianOracle` does with
    policies): every inner optimum satisfies ``C_1 ≤ b_1`` whatever its weights, so its
    line ``w·V(x) − μ (C_2(x) − b_2)`` lies below ``g`` at the new ``w`` too, and the pair
    ``C_2(x_lo) > b_2 ≥ C_2(x_hi)`` whose mixture at ``C_2 = b_2`` is best gives the first
    ``μ'``. The stopping rule and the answer are unchanged (the tie is checked against a
    fresh inner solve at ``μ'``), so only the number of inner solves depends on it. At the end two
    inner optima ``x_lo, x_hi`` at the same ``μ*`` bracket ``b_2`` and the answer is their
    mixture with ``C_2 = b_2``: it satisfies both constraints (``C_1`` is linear and ``≤
    b_1`` at both), and for every feasible ``x``, ``w·V(x) ≤ w·V(x) − μ*(C_2(x) − b_2) ≤
    g(μ*) = w·V(mixture)`` — optimal. The solution's ``multipliers`` are ``(λ, μ*)`` with
    ``λ`` the inner multiplier of the last inner solve.

    Before that search, each query tries **column generation** over the deterministic
    policies met so far (:meth:`_column_generation`, the fast path from the second query
    on): a three-row master LP over their value vectors gives both multipliers at once,
    one policy iteration on the Lagrangian reward prices them, and the mixture is
    returned as soon as the dual bound meets it. On the default corridor's budget SMDP
    this answers most front queries without a new factorisation (numbers in
    ``benchmarks/README.md``); when the known policies cannot meet both thresholds the
    nested search above decides.
    """

    def __init__(self, cmdp: TabularCMDP):
        if cmdp.m != 2:
            raise ValueError("the nested Lagrangian solver handles exactly two constraints")
        self.cmdp = cmdp
        self.k2 = int(cmdp.cost_dims[1])
        self.inner = LagrangianOracle(self._inner_cmdp(cmdp), pool=NESTED_POOL)
        self.k1 = int(cmdp.cost_dims[0])
        self.column_generation = True
        self.n_rounds = 0  # column-generation pricing solves
        self.n_by_columns = 0  # queries answered by column generation
        self.n_inner = 0
        self.n_calls = 0  # solves (the front oracle's counter)
        self._min_c2 = None  # the inner least-C_2 solution (does not depend on w)
        self._known: list = []  # recent inner optima (CMDPSolution), oldest first
        self.warm = True  # start each search from the best known bracket

    def _forget(self) -> None:
        self._min_c2 = None
        self._known = []

    def _remember(self, x) -> None:
        if x.status != "optimal":
            return
        self._known.append(x)
        if len(self._known) > NESTED_SOLUTION_CACHE:
            del self._known[0]

    def _bracket(self, w, b2: float, tol_b: float):
        """The known pair ``C_2(x_lo) > b_2 ≥ C_2(x_hi)`` whose mixture at ``C_2 = b_2`` has
        the highest ``w·V``, or ``None`` when the known optima do not bracket ``b_2``."""
        if not self.warm or len(self._known) < 2:
            return None
        V = np.array([x.values for x in self._known])
        pair = _best_bracket(V @ w, -V[:, self.k2], b2, tol_b)
        return None if pair is None else (self._known[pair[0]], self._known[pair[1]])

    def certificate(self):
        """No basis certificates (as :class:`LagrangianOracle`; the front oracle API)."""
        return None

    def _column_generation(self, w, b1: float, b2: float, done):
        """The optimum by column generation over the known deterministic policies, or
        ``None`` when their mixtures cannot meet both thresholds (the nested search then
        decides, and adds its policies to the pool).

        Master LP: ``max Σ_i α_i w·V_i`` over mixtures ``α`` of the pool's policies with
        ``Σ α_i C_1(π_i) ≤ b_1``, ``Σ α_i C_2(π_i) ≤ b_2``; its duals ``(λ, μ)`` price a
        new column: the optimal policy of the Lagrangian MDP ``w + λ e_{k_1} + μ e_{k_2}``
        by policy iteration, started from the pool's best policy at those weights (every
        policy it visits joins the pool). ``g(λ, μ) = μ_0·v + λ b_1 + μ b_2`` bounds every
        feasible point from above (weak duality) and the master's mixture is feasible, so
        when they meet to :data:`OUTER_DUAL_TOL` the mixture is optimal — whatever the
        accuracy of the master's duals. The mixture's weights are re-solved exactly on
        its basis (at most three policies), so the thresholds hold to rounding."""
        from scipy.optimize import linprog

        inner, c = self.inner, self.cmdp
        k1, k2 = self.k1, self.k2
        for _ in range(CG_MAX_ROUNDS):
            n = min(inner._n_added, len(inner._pols))
            if n == 0:
                return None
            V = inner._Vs[:n].copy()  # the pricing below may overwrite ring slots
            T = V @ w
            Cs = -V[:, [k1, k2]].T  # (2, n)
            bb = np.array([b1, b2])
            res = linprog(-T, A_ub=Cs, b_ub=bb, A_eq=np.ones((1, n)), b_eq=[1.0],
                          bounds=(0, None), method="highs")
            if res.status != 0:
                return None  # infeasible with these columns (or a solver failure)
            lam, mu = (float(max(0.0, -m)) for m in res.ineqlin.marginals)
            alpha, J = self._exact_mixture(res.x, Cs, bb)
            basis = [inner._pols[int(j)] for j in J]
            omega = np.array(w, dtype=float)
            omega[k1] += lam
            omega[k2] += mu
            start = inner._pols[int(np.argmax(V @ omega))].acts
            n_before = inner._n_added
            p = inner._policy_iteration(omega, start, w)
            self.n_rounds += 1
            g = float(c.mu @ p.v) + lam * b1 + mu * b2
            primal = float(alpha @ T[J])
            feas = np.all(Cs[:, J] @ alpha <= bb + FEAS_TOL * np.maximum(1.0, bb))
            if feas and g - primal <= OUTER_DUAL_TOL * max(1.0, abs(g)):
                Vx = alpha @ V[J]
                occ = np.zeros((c.S, c.A))
                for a_i, q in zip(alpha, basis):
                    occ[np.arange(c.S), q.acts] += a_i * q.state_occ
                self.n_by_columns += 1
                return done(Vx, occ, p.v, lam, mu)
            if inner._n_added == n_before:  # no new column and no tie: the duals are off
                return None
        return None

    @staticmethod
    def _exact_mixture(x: np.ndarray, Cs: np.ndarray, bb: np.ndarray):
        """The master's basic weights ``(α, J)``, re-solved on the basis: the support ``J``
        and the binding thresholds ``A`` give ``|A| + 1`` equations ``C_A α = b_A``,
        ``Σ α = 1``; when that system is square and its solution non-negative it replaces
        the LP's weights (exact to rounding), else the LP's weights are kept."""
        J = np.nonzero(x > CG_SUPPORT_TOL)[0]
        a = x[J] / x[J].sum()
        slack = bb - Cs[:, J] @ a
        act = np.nonzero(slack <= CG_ACTIVE_TOL * np.maximum(1.0, np.abs(bb)))[0]
        if len(act) + 1 == len(J):
            M = np.vstack([Cs[act][:, J], np.ones((1, len(J)))])
            try:
                a2 = np.linalg.solve(M, np.concatenate([bb[act], [1.0]]))
            except np.linalg.LinAlgError:
                a2 = None
            if a2 is not None and np.all(a2 >= -CG_NEGATIVE_TOL):
                a = np.clip(a2, 0.0, None)
                a /= a.sum()
        return a, J

    @staticmethod
    def _inner_cmdp(cmdp: TabularCMDP) -> TabularCMDP:
        return TabularCMDP.from_arrays(cmdp.P, cmdp.R, cmdp.mu, cmdp.gamma,
                                       cmdp.cost_dims[:1], cmdp.thresholds[:1], cmdp.w_task,
                                       cmdp.reward_names, cmdp.extras)

    def _inner(self, w):
        self.n_inner += 1
        x = self.inner.solve(w)
        self._remember(x)
        return x

    def at(self, thresholds) -> _AtThresholds:
        """This solver as a front oracle at other thresholds ``(b_1, b_2)`` (own call
        counter; the inner oracle's known policies and factorisations are shared): one
        solver serves the fronts of a whole budget sweep."""
        return _AtThresholds(self, np.asarray(thresholds, float))

    def solve(self, w=None, thresholds=None, basic=None):
        """The optimum at weights ``w`` (default ``w_task``) and thresholds ``(b_1, b_2)``
        (default the CMDP's; the inner oracle is rebuilt when ``b_1`` changes); ``basic``
        is ignored (the front oracle API)."""
        from tabular.exact.lp import CMDPSolution, _weights

        t0 = time.perf_counter()
        c = self.cmdp
        w = _weights(c, w)
        self.n_calls += 1
        b = np.asarray(c.thresholds if thresholds is None else thresholds, float)
        if b[0] != self.inner.b:
            self.inner = LagrangianOracle(self._inner_cmdp(c.with_thresholds(b)),
                                          pool=NESTED_POOL)
            self._forget()
        b2, k2 = float(b[1]), self.k2
        tol_b = FEAS_TOL * max(1.0, b2)
        e2 = np.zeros(c.d)
        e2[k2] = 1.0

        def done(V, occ, v, lam, mu, status="optimal", min_cost=None):
            ok = status == "optimal"
            return CMDPSolution(
                status=status, message=f"{status}: {self.n_inner} inner solves",
                objective=float(w @ V) if ok else float("nan"), values=V,
                costs=-V[c.cost_dims],
                multipliers=np.array([lam, mu]) if ok else np.full(2, np.nan),
                policy=policy_from_occupancy(occ), occupancy=occ, state_duals=v,
                min_cost=min_cost, method="lagrangian-nested",
                solve_time=time.perf_counter() - t0)

        def line(x):  # (T, C_2) of an inner solution
            return float(w @ x.values), float(-x.values[k2])

        if self.column_generation:
            x = self._column_generation(w, float(b[0]), b2, done)
            if x is not None:
                return x
        known = self._bracket(w, b2, tol_b)
        if known is not None:  # a warm start (the known optima are C_1-feasible)
            lo, hi = known
        else:
            x0 = self._inner(w)
            if x0.status != "optimal":  # C_1 ≤ b_1 alone is infeasible
                return done(x0.values, x0.occupancy, x0.state_duals, np.nan, np.nan,
                            "infeasible", np.array([x0.min_cost[0], np.nan]))
            if line(x0)[1] <= b2 + tol_b:
                return done(x0.values, x0.occupancy, x0.state_duals, x0.multipliers[0],
                            0.0)
            if self._min_c2 is None:
                self._min_c2 = self._inner(e2)
            xc = self._min_c2
            if -xc.values[k2] > b2 + tol_b:
                return done(xc.values, xc.occupancy, xc.state_duals, np.nan, np.nan,
                            "infeasible", np.array([-xc.values[c.cost_dims[0]],
                                                    -xc.values[k2]]))
            lo, hi = x0, xc
        (tl, cl), (th, ch) = line(lo), line(hi)
        for _ in range(MAX_STEPS):
            mu = max(0.0, (tl - th) / (cl - ch))
            x = self._inner(w + mu * e2)
            tk, c2 = line(x)
            g = tk - mu * (c2 - b2)
            ell = max(tl - mu * (cl - b2), th - mu * (ch - b2))
            lam = float(x.multipliers[0])
            if c2 <= b2 + tol_b and (mu == 0.0 or c2 >= b2 - tol_b):
                return done(x.values, x.occupancy, x.state_duals, lam, mu)
            tied = g - ell <= OUTER_DUAL_TOL * max(1.0, abs(g))
            if tied and mu == 0.0:
                return done(hi.values, hi.occupancy, hi.state_duals, lam, 0.0)
            if tied:
                theta = (b2 - ch) / (cl - ch)
                V = theta * lo.values + (1 - theta) * hi.values
                occ = theta * lo.occupancy + (1 - theta) * hi.occupancy
                return done(V, occ, x.state_duals, lam, mu)
            if c2 > b2 + tol_b:
                lo, tl, cl = x, tk, c2
            else:
                hi, th, ch = x, tk, c2
        raise RuntimeError(f"nested Lagrangian search did not finish in {MAX_STEPS} steps")


class _AtThresholds:
    """:meth:`NestedLagrangian.at`: the front-oracle API (``solve``, ``certificate``,
    ``n_calls``, ``name``) at fixed thresholds."""

    name = "lagrangian"

    def __init__(self, solver: NestedLagrangian, thresholds: np.ndarray):
        self.solver, self.thresholds, self.n_calls = solver, thresholds, 0

    def certificate(self):
        return None

    def solve(self, w, basic=None):
        self.n_calls += 1
        return self.solver.solve(w, thresholds=self.thresholds)
