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

    def __init__(self, cmdp: TabularCMDP, acts: np.ndarray, v, solver: _PolicySolver, w, k):
        self.acts = acts
        self.v = v
        S = cmdp.S
        d = solver.solve(acts, np.asarray(cmdp.mu, float), trans=True)  # (I − γP_π)ᵀ d = μ
        d = np.maximum(d, 0.0)
        self.state_occ = d
        Rp = cmdp.R[np.arange(S), acts]  # (S, d)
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
STATS = {"lu": 0, "lu_time": 0.0, "gmres": 0}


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
        product at a fifth's density, and no BLAS threads)."""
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
        if self.lu is not None:
            n_sw = int(np.sum(acts != self.acts_f))
            lu = self.lu
            if n_sw <= LOWRANK_MAX_SWITCHED:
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


def _policy_iteration(cmdp: TabularCMDP, r: np.ndarray, acts: np.ndarray, solver: _PolicySolver):
    """Howard PI for scalar reward ``r`` (S, A) from ``acts``: (acts, v)."""
    S, A = cmdp.S, cmdp.A
    idx = np.arange(S)
    acts = acts.copy()
    for _ in range(10_000):
        v = solver.solve(acts, r[idx, acts])
        q = r + cmdp.gamma * solver.matvec(v).reshape(S, A)
        best = np.argmax(q, axis=1)
        cur = q[idx, acts]
        switch = q[idx, best] - cur > PI_IMPROVE_TOL * np.maximum(1.0, np.abs(cur))
        if not np.any(switch):
            return acts, v
        acts = np.where(switch, best, acts)
    raise RuntimeError("policy iteration did not converge")


def _vi_warm_start(cmdp: TabularCMDP, r: np.ndarray, sweeps: int, v0=None) -> np.ndarray:
    """Greedy actions after ``sweeps`` value-iteration sweeps from ``v0`` (default 0; cheap:
    one sparse product each); only a starting point — policy iteration makes it exact."""
    S, A = cmdp.S, cmdp.A
    v = np.zeros(S) if v0 is None else v0.copy()
    for _ in range(sweeps):
        v = (r + cmdp.gamma * (cmdp.P @ v).reshape(S, A)).max(axis=1)
    return np.argmax(r + cmdp.gamma * (cmdp.P @ v).reshape(S, A), axis=1)


def solve_lagrangian(cmdp: TabularCMDP, w=None, unconstrained: bool = False):
    """Solve the CMDP (one constraint) exactly by the Lagrangian dual (module docstring).

    Returns a :class:`tabular.exact.lp.CMDPSolution` with ``method="lagrangian-pi"``; its
    ``message`` reports the steps and the primal–dual gap.
    """
    from tabular.exact.lp import CMDPSolution, _weights

    t0 = time.perf_counter()
    STATS.update(lu=0, lu_time=0.0, gmres=0)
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
    test) is computed once. No value-iteration sweeps: on small dense models (option
    SMDPs) a factorisation is cheaper than the sweeps (measured on the corridor's
    3^4-option SMDP at K = 5: 51 vs 285 ms per cold solve). Exactness is
    :func:`solve_lagrangian`'s: every returned pair is confirmed optimal at ``λ*`` by
    policy iteration, ``C(x) = b`` or ``λ* = 0``.
    """

    def __init__(self, cmdp: TabularCMDP, unconstrained: bool = False):
        if not unconstrained and cmdp.m > 1:
            raise ValueError("the Lagrangian oracle handles one constraint")
        self.cmdp = cmdp
        self.constrained = cmdp.m == 1 and not unconstrained
        self.solver = _PolicySolver(cmdp, dense=cmdp.S <= DENSE_MAX_STATES,
                                    cache=SPARSE_LU_CACHE)
        self.k = int(cmdp.cost_dims[0]) if self.constrained else None
        self.b = float(cmdp.thresholds[0]) if self.constrained else 0.0
        self.n_calls = 0
        self._last: _Evaluated | None = None  # the last λ = 0 optimum (a PI start)
        self._min_cost: _Evaluated | None = None
        self._acts0 = np.zeros(cmdp.S, dtype=np.int64)
        # the known policies: a ring of ORACLE_POLICY_CACHE slots (oldest overwritten),
        # with their value vectors and costs as arrays for the bracket search
        n = ORACLE_POLICY_CACHE
        self._slot: dict[bytes, int] = {}
        self._pols: list[_Evaluated | None] = [None] * n
        self._Vs = np.zeros((n, cmdp.d))
        self._Cs = np.full(n, np.nan)
        self._n_added = 0

    def _evaluate(self, acts: np.ndarray, v, w) -> _Evaluated:
        key = acts.tobytes()
        i = self._slot.get(key)
        if i is not None:
            p = self._pols[i]
            p.v, p.task = v, float(w @ p.V)
            return p
        p = _Evaluated(self.cmdp, acts, v, self.solver, w, self.k)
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
        ps = self._pols
        T = self._Vs[:n] @ w
        C = self._Cs[:n]
        feas = np.less_equal(C, b + tol_b)
        if feas.all() or not feas.any():
            return None, None
        i_lo, i_hi = np.nonzero(~feas)[0], np.nonzero(feas)[0]
        Tl, Cl = T[i_lo][:, None], C[i_lo][:, None]
        Th, Ch = T[i_hi][None, :], C[i_hi][None, :]
        phi = Th + (Tl - Th) * (b - Ch) / (Cl - Ch)
        a, j = np.unravel_index(int(np.argmax(phi)), phi.shape)
        lo, hi = ps[int(i_lo[a])], ps[int(i_hi[j])]
        lo.task, hi.task = float(T[i_lo[a]]), float(T[i_hi[j]])
        return lo, hi

    def _solve_at(self, w, lam: float, init: np.ndarray) -> tuple[_Evaluated, float]:
        c = self.cmdp
        r = (c.R @ w) + (lam * c.R[:, :, self.k] if lam else 0.0)
        acts, v = _policy_iteration(c, r, init, self.solver)
        return self._evaluate(acts, v, w), float(c.mu @ v)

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
            acts_c, _ = _policy_iteration(c, c.R[:, :, k], self._acts0, self.solver)
            self._min_cost = self._evaluate(acts_c, None, w)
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
    point ``x_c`` (inner weights ``e_{k_2}``; ``C_2 > b_2``: infeasible). At the end two
    inner optima ``x_lo, x_hi`` at the same ``μ*`` bracket ``b_2`` and the answer is their
    mixture with ``C_2 = b_2``: it satisfies both constraints (``C_1`` is linear and ``≤
    b_1`` at both), and for every feasible ``x``, ``w·V(x) ≤ w·V(x) − μ*(C_2(x) − b_2) ≤
    g(μ*) = w·V(mixture)`` — optimal. The solution's ``multipliers`` are ``(λ, μ*)`` with
    ``λ`` the inner multiplier of the last inner solve.
    """

    def __init__(self, cmdp: TabularCMDP):
        if cmdp.m != 2:
            raise ValueError("the nested Lagrangian solver handles exactly two constraints")
        self.cmdp = cmdp
        self.k2 = int(cmdp.cost_dims[1])
        self.inner = LagrangianOracle(self._inner_cmdp(cmdp))
        self.n_inner = 0
        self.n_calls = 0  # solves (the front oracle's counter)
        self._min_c2 = None  # the inner least-C_2 solution (does not depend on w)

    def certificate(self):
        """No basis certificates (as :class:`LagrangianOracle`; the front oracle API)."""
        return None

    @staticmethod
    def _inner_cmdp(cmdp: TabularCMDP) -> TabularCMDP:
        return TabularCMDP.from_arrays(cmdp.P, cmdp.R, cmdp.mu, cmdp.gamma,
                                       cmdp.cost_dims[:1], cmdp.thresholds[:1], cmdp.w_task,
                                       cmdp.reward_names, cmdp.extras)

    def _inner(self, w):
        self.n_inner += 1
        return self.inner.solve(w)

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
            self.inner = LagrangianOracle(self._inner_cmdp(c.with_thresholds(b)))
            self._min_c2 = None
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

        x0 = self._inner(w)
        if x0.status != "optimal":  # C_1 ≤ b_1 alone is infeasible
            return done(x0.values, x0.occupancy, x0.state_duals, np.nan, np.nan,
                        "infeasible", np.array([x0.min_cost[0], np.nan]))
        t0_, c0 = line(x0)
        if c0 <= b2 + tol_b:
            return done(x0.values, x0.occupancy, x0.state_duals, x0.multipliers[0], 0.0)
        if self._min_c2 is None:
            self._min_c2 = self._inner(e2)
        xc = self._min_c2
        if -xc.values[k2] > b2 + tol_b:
            return done(xc.values, xc.occupancy, xc.state_duals, np.nan, np.nan,
                        "infeasible", np.array([-xc.values[c.cost_dims[0]],
                                                -xc.values[k2]]))
        lo, hi = x0, xc
        (tl, cl), (th, ch) = (t0_, c0), line(xc)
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
