"""How often must the meta-policy intervene? Exact fronts against ``K`` and a switching budget.

Two questions the paper leaves open (its conclusion: how much a near-optimal trade-off
keeps relative to fully feasible stationary policies, and how often the meta-policy
must intervene), answered exactly on a tabular CMDP:

**The switching period.** ``F_switch(Z, K)`` (the LP front of the option SMDP,
:mod:`tabular.exact.compare`) for a list of ``K`` and grids ``Z``, each reported as the fraction
of ``F_LP`` it recovers: the ratio of hull hypervolumes (one reference point for every
front of the study) and the ratio of the best feasible task returns. ``F_fixed(Z)`` is the
floor. ``F_switch(Z, 1) ⊒ F_switch(Z, K)`` for every ``K`` (one-step switching can hold
an option for ``K`` steps); different ``K > 1`` are not nested.

**A switching budget.** The option SMDP augmented with the previous option: states
``(s, p)`` with ``p`` the option chosen at the previous decision (``p = ∅`` before the
first), actions the options ``u``, ``(s, p) → (s', u)`` with ``P^K_u(s, s')``, rewards
``R^K_u(s)`` and one more cost channel ``switch = 1[p ≠ ∅, u ≠ p]`` (paid at the decision,
discounted by ``γ^K`` per decision like every cost). The occupancy LP with
``E[Σ_n γ^{nK} switch_n] ≤ B`` gives the exact front ``F_switch(Z, K, B)``:

* ``B = 0``: an option is chosen once, from the start state (possibly at random), and
  held — the achievable set is ``{Σ_u α_u V(π_u) : Σ_u α_u C(π_u) ≤ b}`` (mixtures of
  fixed options drawn once per episode; it contains ``conv F_fixed(Z)`` and can be
  larger, as a mixture of an infeasible and a feasible option may be feasible);
* ``B ≥ 1/(1 − γ^K)``: the budget cannot bind and the front is ``F_switch(Z, K)``;
* in between the front grows with ``B``.

For each ``B`` the task-optimal feasible meta-policy is reported too: its return, its
discounted number of switches (``−V_switch``), and where it switches (the probability
of changing option at each state, from its occupancy).

Sizes: the augmented SMDP has ``S·(U+1)`` states and ``U`` actions, ``U`` the distinct
options of the grid (10–20 for a ``2^4`` grid on the corridor, 42 for ``3^4``), so the
budget sweep is meant for small grids. From :data:`BUDGET_LAGRANGIAN_MIN_COLUMNS`
columns the task optima and the budget fronts come from the exact nested Lagrangian
(:class:`LagrangianBudgetSweep`, one solver for the whole sweep; the default corridor's
2^4 grid at K = 5: six budget fronts in about two minutes, where HiGHS did not finish one
task LP in 10 minutes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from smorl.pareto import default_reference_point
from tabular.exact.compare import hull_hypervolume
from tabular.exact.fronts import NESTED_MIN_COLUMNS
from tabular.exact.options import OptionModels, option_models, option_smdp_cmdp
from tabular.model import TabularCMDP

#: Name of the added cost channel (one per change of option).
SWITCH_NAME = "switch"


def switching_budget_cmdp(cmdp: TabularCMDP, models: OptionModels,
                          budget: float = np.inf) -> TabularCMDP:
    """The option SMDP with the previous option in the state and a switch-cost channel.

    State ``(s, p)`` is index ``s·(U+1) + p`` (``p = U``: no option yet); action ``u``;
    reward dims: the CMDP's ``d`` plus ``switch`` (``−1`` per switch), a cost with
    threshold ``budget`` (``inf``: unconstrained in switches). ``μ`` puts the start
    distribution on ``p = U``. ``extras["switch_dim"]`` is the new dimension's index.
    """
    smdp = option_smdp_cmdp(cmdp, models)
    U, S, d = models.n_options, cmdp.S, cmdp.d
    Pu = sp.csr_matrix(smdp.P)  # row s·U + u → distribution over s'
    # augmented rows ((s·(U+1) + p)·U + u) for every p: the same row as (s, u), with the
    # next state s' sent to (s', u)
    n_rows = S * (U + 1) * U
    counts = np.diff(Pu.indptr)  # nnz of SMDP row s·U + u
    s_idx = np.repeat(np.arange(S), (U + 1) * U)
    u_idx = np.tile(np.arange(U), S * (U + 1))
    src = s_idx * U + u_idx  # the SMDP row of each augmented row
    row_nnz = counts[src]
    indptr = np.zeros(n_rows + 1, dtype=np.int64)
    np.cumsum(row_nnz, out=indptr[1:])
    starts = Pu.indptr[src]
    offs = np.arange(indptr[-1]) - np.repeat(indptr[:-1], row_nnz)
    take = np.repeat(starts, row_nnz) + offs
    cols = Pu.indices[take].astype(np.int64) * (U + 1) + np.repeat(u_idx, row_nnz)
    P = sp.csr_matrix((Pu.data[take], cols, indptr), shape=(n_rows, S * (U + 1)))
    R = np.zeros((S * (U + 1), U, d + 1))
    R[:, :, :d] = np.repeat(smdp.R, U + 1, axis=0)
    p_of = np.tile(np.arange(U + 1), S)
    switch = (p_of[:, None] != np.arange(U)[None, :]) & (p_of[:, None] < U)
    R[:, :, d] = -switch.astype(float)
    mu = np.zeros(S * (U + 1))
    mu[np.arange(S) * (U + 1) + U] = cmdp.mu
    cost_dims = np.concatenate([cmdp.cost_dims, [d]]).astype(int)
    thresholds = np.concatenate([cmdp.thresholds, [min(float(budget), 1e12)]])
    w = np.concatenate([cmdp.w_task, [0.0]])
    names = (*cmdp.reward_names, SWITCH_NAME)
    extras = {"switch_dim": np.array(d), "n_options": np.array(U),
              "option_z": smdp.extras["option_z"]}
    return TabularCMDP.from_arrays(P, R, mu, smdp.gamma, cost_dims, thresholds, w, names, extras)


def switch_probability(aug: TabularCMDP, occupancy: np.ndarray, S: int) -> np.ndarray:
    """``(S,)``: the probability that the policy changes option at a decision in state ``s``
    (occupancy-weighted over the previous option; 0 where ``s`` is never a decision
    state; the first decision is not a switch)."""
    U = int(aug.extras["n_options"])
    x = np.asarray(occupancy, float).reshape(S, U + 1, U)
    keep = x[:, :U, :].copy()  # previous option known
    total = keep.sum(axis=(1, 2))
    same = np.einsum("spp->s", keep[:, :, :U])
    out = np.zeros(S)
    nz = total > 1e-15
    out[nz] = 1.0 - same[nz] / total[nz]
    return out


#: The least-switching optimum keeps the task return within this (relative) of the optimum.
TASK_KEEP_RTOL = 1e-5
#: Weight of the switch channel, relative to the task return, in the sweep's perturbed
#: least-switching objective (:class:`BudgetSweep`); below :data:`TASK_KEEP_RTOL`.
LEX_EPS = 1e-5
#: Primal and dual feasibility tolerances of :class:`BudgetSweep`'s HiGHS session. The
#: budget LP's K-step probabilities reach 1e-9; at the library's 1e-9 the dual simplex
#: reaches the optimum and then cycles on dual infeasibilities of ~1e-6 (a 9×5 corridor:
#: no answer in 5 minutes, against 14 s at 1e-7).
BUDGET_FEAS_TOL = 1e-7


def min_switch_solution(aug: TabularCMDP, task_value: float,
                        rtol: float = TASK_KEEP_RTOL):
    """Among the policies of ``aug`` (budget included) whose task return is at least
    ``task_value`` (less ``rtol``), the one with the fewest discounted switches.

    The task optimum of the budget LP is rarely unique: where switching is free of charge
    the solver may switch between tied options at will, so its switch count and switch
    map say little. This second LP (objective: the switch channel; the task return a
    constraint, written as a cost channel ``task − T(1 − γ)`` with threshold 0, since a
    constant reward ``c`` per decision is worth ``c/(1 − γ)``) answers "how many
    switches does the optimum need". Returns the :func:`tabular.exact.lp.solve_cmdp` solution.
    """
    from tabular.exact.lp import solve_cmdp

    sw = int(aug.extras["switch_dim"])
    keep = task_value - rtol * max(1.0, abs(task_value))
    task = np.asarray(aug.R) @ aug.w_task  # (S', U)
    R = np.concatenate([aug.R, (task - keep * (1.0 - aug.gamma))[..., None]], axis=-1)
    w = np.zeros(aug.d + 1)
    w[sw] = 1.0
    c = TabularCMDP.from_arrays(aug.P, R, aug.mu, aug.gamma,
                                np.concatenate([aug.cost_dims, [aug.d]]).astype(int),
                                np.concatenate([aug.thresholds, [0.0]]), w,
                                (*aug.reward_names, "task kept"), aug.extras)
    return solve_cmdp(c, method="highs-ds")


class BudgetSweep:
    """One HiGHS session on the budget LP of ``aug`` for a sweep over budgets ``B``.

    Budgets only change the right-hand side of the switch row, so each solve is a dual
    simplex warm-started from the previous basis; the least-switching solve perturbs the
    objective to ``task + ε·switch`` (primal simplex from the task optimum's basis). Both
    answers equal those of
    :func:`tabular.exact.lp.solve_cmdp` and :func:`min_switch_solution` built from scratch (the
    tests check this, to the looser :data:`BUDGET_FEAS_TOL`). A solve that ends without
    an optimum (e.g. an infeasible budget) is handed to those fresh solvers.
    """

    def __init__(self, aug: TabularCMDP):
        from tabular.exact.lp import _Highs, build_occupancy_lp

        self.aug = aug
        self.lp = build_occupancy_lp(aug)
        flat = np.asarray(aug.R).reshape(aug.S * aug.A, aug.d)
        self.r_task = flat @ aug.w_task
        self.r_switch = flat[:, int(aug.extras["switch_dim"])]
        self.hs = _Highs(self.lp, -self.r_task, aug.thresholds)
        for opt in ("primal_feasibility_tolerance", "dual_feasibility_tolerance"):
            self.hs.h.setOptionValue(opt, BUDGET_FEAS_TOL)

    def front_oracle(self, thresholds):
        """``None``: the budget's front is :func:`tabular.exact.fronts.lp_front`'s own choice."""
        return None

    def solve(self, budget: float, least: bool = True):
        """``(task optimum, least-switching optimum or None)`` at switching budget ``B``,
        as :class:`tabular.exact.lp.CMDPSolution`."""
        import time

        from tabular.exact.lp import DUAL_SIMPLEX, PRIMAL_SIMPLEX, _solution, solve_cmdp

        a = self.aug.with_thresholds(np.concatenate([self.aug.thresholds[:-1],
                                                     [min(float(budget), 1e12)]]))
        t0 = time.perf_counter()
        S = self.lp.S
        self.hs.set_cost(-self.r_task)
        self.hs.set_cost_upper(a.thresholds)
        status, x, y = self.hs.run()
        if status != "optimal":
            task = solve_cmdp(a, method="highs-ds")
            if task.status != "optimal" or not least:
                return task, None
            return task, min_switch_solution(a, task.objective)
        task = _solution(a, a.w_task, x, -y[:S], np.maximum(-y[S:], 0.0), t0, "highs-ds")
        if not least:
            return task, None
        # the least-switching optimum as one perturbed objective, task + ε·switch: a
        # discounted switch count is at most 1/(1 − γ), so the task return given up is at
        # most LEX_EPS·max(1, |T|), and for ε below the LP's own threshold the answer is
        # the lexicographic one. A cost change keeps the basis primal feasible, so primal
        # simplex restarts from it; the fresh row-constrained LP (min_switch_solution) is
        # the fallback and the tests' oracle.
        T = task.objective
        eps = LEX_EPS * max(1.0, abs(T)) * (1.0 - a.gamma)
        h = self.hs.h
        h.setOptionValue("simplex_strategy", PRIMAL_SIMPLEX)
        self.hs.set_cost(-(self.r_task + eps * self.r_switch))
        status, x2, y2 = self.hs.run()
        h.setOptionValue("simplex_strategy", DUAL_SIMPLEX)
        if status != "optimal":
            return task, min_switch_solution(a, T)
        least_sol = _solution(a, a.w_task, x2, -y2[:S], np.maximum(-y2[S:], 0.0), t0,
                              "highs-ds")
        if least_sol.objective < T - TASK_KEEP_RTOL * max(1.0, abs(T)):
            return task, min_switch_solution(a, T)  # not expected: ε bounds the loss
        return task, least_sol


#: From this many columns (``S'·U`` of the budget SMDP) the budget sweep uses
#: :class:`LagrangianBudgetSweep` (one constraint besides the switches): the default
#: 12 × 7 corridor's budget LP (2^4 grid, K = 5: 31 920 columns, 1.1 M nonzeros) did not
#: finish in 10 minutes with HiGHS; the nested Lagrangian solves five budgets in 14 s. On
#: the 9 × 5 corridor (14 924 columns) HiGHS is faster (6 s against 17 s).
BUDGET_LAGRANGIAN_MIN_COLUMNS = NESTED_MIN_COLUMNS


class LagrangianBudgetSweep:
    """:class:`BudgetSweep`'s answers by :class:`tabular.exact.lagrangian.NestedLagrangian`
    (exact; the switch budget is the outer constraint, the CMDP's own constraint the inner
    one), for budget SMDPs too large for the LP. One solver for the whole sweep, so the
    inner oracle's known policies and factorisations carry over from budget to budget. The
    least-switching optimum is the same perturbed objective ``task + ε·switch`` as the LP
    sweep's, solved exactly."""

    def __init__(self, aug: TabularCMDP):
        from tabular.exact.lagrangian import NestedLagrangian

        if aug.m != 2:
            raise ValueError("the Lagrangian budget sweep needs exactly one constraint "
                             "besides the switch budget")
        self.aug = aug
        self.solver = NestedLagrangian(aug)
        self.sw = int(aug.extras["switch_dim"])

    def front_oracle(self, thresholds):
        """The budget's front oracle: this sweep's nested solver at ``thresholds``, so its
        known policies and factorisations carry over from budget to budget."""
        return self.solver.at(thresholds)

    def solve(self, budget: float, least: bool = True):
        """``(task optimum, least-switching optimum or None)`` at switching budget ``B``."""
        from dataclasses import replace

        a = self.aug
        b = np.concatenate([a.thresholds[:-1], [min(float(budget), 1e12)]])
        task = self.solver.solve(a.w_task, thresholds=b)
        if task.status != "optimal" or not least:
            return task, None
        T = task.objective
        w = a.w_task.astype(float).copy()
        w[self.sw] += LEX_EPS * max(1.0, abs(T)) * (1.0 - a.gamma)
        lex = self.solver.solve(w, thresholds=b)
        lex = replace(lex, objective=float(a.w_task @ lex.values))
        if lex.status != "optimal" or lex.objective < T - TASK_KEEP_RTOL * max(1.0, abs(T)):
            return task, None  # not expected: ε bounds the task return given up
        return task, lex


def budget_sweep(aug: TabularCMDP):
    """The budget sweep for ``aug``: :class:`LagrangianBudgetSweep` from
    :data:`BUDGET_LAGRANGIAN_MIN_COLUMNS` columns (one constraint besides the switches),
    else the HiGHS :class:`BudgetSweep`."""
    if aug.m == 2 and aug.S * aug.A >= BUDGET_LAGRANGIAN_MIN_COLUMNS:
        return LagrangianBudgetSweep(aug)
    return BudgetSweep(aug)


def decision_occupancy(aug: TabularCMDP, occupancy: np.ndarray, S: int) -> np.ndarray:
    """``(S,)``: the discounted occupancy of decision states ``s`` (summed over the previous
    option and the option chosen, the first decision included)."""
    U = int(aug.extras["n_options"])
    return np.asarray(occupancy, float).reshape(S, U + 1, U).sum(axis=(1, 2))


@dataclass
class PeriodRow:
    """One ``(grid, K)``: front sizes and fractions of ``F_LP`` recovered."""

    grid: str
    K: int
    n_options: int
    n_points: int
    hv_hull: float
    hv_ratio: float
    task_return: float
    task_ratio: float


@dataclass
class BudgetRow:
    """One switching budget ``B`` at ``(grid, K)``."""

    grid: str
    K: int
    budget: float
    n_points: int
    hv_hull: float
    hv_ratio: float
    task_return: float
    task_ratio: float
    switches: float  # discounted switches of the least-switching task-optimal meta-policy
    status: str
    switch_map: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    #: discounted occupancy of each decision state under the task optimum
    visits: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))


@dataclass
class Interventions:
    objectives: np.ndarray
    reference_point: np.ndarray
    lp_hv: float
    lp_task: float
    fixed: dict  # grid → (hv_hull, hv_ratio, best feasible task return)
    period: list[PeriodRow]
    budget: list[BudgetRow]
    #: the fronts a limit stopped: ``{"front", "stop_reason", "gap_bound"}`` each
    incomplete: list = field(default_factory=list)

    @property
    def status(self) -> str:
        """``"incomplete"`` when a limit stopped any front of the study, else ``"optimal"``."""
        return "incomplete" if self.incomplete else "optimal"

    def to_json(self) -> dict:
        def row(r):
            out = {k: v for k, v in r.__dict__.items() if k not in ("switch_map", "visits")}
            if isinstance(r, BudgetRow):
                out["budget"] = None if not np.isfinite(r.budget) else r.budget
                out["switch_probability"] = r.switch_map
                out["decision_occupancy"] = r.visits
            return out

        return {
            "objectives": self.objectives,
            "reference_point": self.reference_point,
            "lp": {"hypervolume_hull": self.lp_hv, "task_return": self.lp_task},
            "fixed": {g: {"hypervolume_hull": v[0], "hv_ratio": v[1], "task_return": v[2]}
                      for g, v in self.fixed.items()},
            "period": [row(r) for r in self.period],
            "budget": [row(r) for r in self.budget],
            "status": self.status,
            "incomplete_fronts": self.incomplete,
        }


def _task(cmdp: TabularCMDP):
    from tabular.exact.lp import solve_cmdp

    return solve_cmdp(cmdp, method="highs-ds")


def _ratio(x: float, ref: float) -> float:
    return float(x / ref) if ref > 0 else float("nan")


def interventions(cmdp: TabularCMDP, grids: dict[str, np.ndarray], Ks: list[int],
                  budgets: list[float], budget_grid: str | None = None,
                  budget_K: int | None = None, objectives=None, tol: float | None = None,
                  budget_fronts: bool = True, min_switches: bool = True,
                  max_calls: int | None = None,
                  time_limit: float | None = None) -> Interventions:
    """The period study over ``grids × Ks`` and the budget study at ``(budget_grid, budget_K)``
    (default: the first grid and the largest ``K``). All hull hypervolumes share one
    reference point, :func:`smorl.pareto.default_reference_point` of the union of every
    front computed, so the ratios to ``F_LP`` are comparable across rows.

    ``budget_fronts=False`` solves only the task optimum of each budget (one LP each: its
    return, discounted switches and switch map); the budget rows' front columns are then
    NaN. On the corridor the budget fronts are the slow part of the study.

    ``min_switches`` (default): each budget's switches, switch map and decision occupancy
    are those of the least-switching task optimum (:func:`min_switch_solution`), not of
    whichever tied optimum the solver returns.

    ``max_calls`` (oracle calls per front, default :data:`tabular.exact.fronts.MAX_CALLS`)
    and ``time_limit`` (seconds for all fronts together): a front they stop is listed in
    :attr:`Interventions.incomplete` with its gap bound, and the study's
    :attr:`Interventions.status` is ``"incomplete"``."""
    from tabular.exact.fronts import FRONT_TOL, MAX_CALLS, Deadline, fixed_front
    from tabular.exact.fronts import lp_front as _lp_front

    tol = FRONT_TOL if tol is None else tol
    obj = cmdp.objective_dims if objectives is None else np.asarray(objectives, dtype=int)
    clock = Deadline(time_limit)
    incomplete: list[dict] = []

    def lp_front(c, name, **kw):
        f = _lp_front(c, max_calls=MAX_CALLS if max_calls is None else max_calls,
                      time_limit=clock.left(), **kw)
        if f.status == "incomplete":
            incomplete.append({"front": name, "stop_reason": f.stop_reason,
                               "gap_bound": f.gap_bound})
        return f

    f_lp = lp_front(cmdp, "F_LP", objectives=obj, return_policies=False, tol=tol)
    if f_lp.status == "infeasible":
        raise ValueError("the CMDP is infeasible: no policy meets the constraints")
    lp_task = _task(cmdp)
    fixed_pts, fixed_task = {}, {}
    models: dict = {}
    for g, Z in grids.items():
        ff = fixed_front(cmdp, Z, objectives=obj, return_policies=False)
        fixed_pts[g] = ff.points
        # best feasible task return of a single fixed z: one evaluation per distinct option
        from tabular.exact.options import option_policies
        from tabular.exact.planning import policy_return

        V = np.array([policy_return(cmdp, pi) for pi in option_policies(cmdp, Z).policies])
        slack = 1e-9 * np.maximum(1, cmdp.thresholds)
        ok = np.all(-V[:, cmdp.cost_dims] <= cmdp.thresholds + slack, axis=1)
        best = float(np.max(V[ok] @ cmdp.w_task)) if ok.any() else -np.inf
        fixed_task[g] = best
    switch_pts = {}
    for g, Z in grids.items():
        for K in Ks:
            m = option_models(cmdp, Z, K)
            models[(g, K)] = m
            smdp = option_smdp_cmdp(cmdp, m)
            fs = lp_front(smdp, f"F_switch {g} K={K}", objectives=obj,
                          return_policies=False, tol=tol)
            switch_pts[(g, K)] = (fs.points, _task(smdp), m.n_options)
    b_grid = budget_grid or next(iter(grids))
    b_K = budget_K or max(Ks)
    if (b_grid, b_K) not in models:
        models[(b_grid, b_K)] = option_models(cmdp, grids[b_grid], b_K)
    budget_raw = []
    if budgets:
        m = models[(b_grid, b_K)]
        aug = switching_budget_cmdp(cmdp, m)
        sweep = budget_sweep(aug)
        for B in budgets:
            fb = None
            if budget_fronts:  # the budget's own CMDP (validated once per budget)
                a = aug.with_thresholds(np.concatenate([cmdp.thresholds, [min(B, 1e12)]]))
                fb = lp_front(a, f"F_switch {b_grid} K={b_K} budget {B:g}", objectives=obj,
                              return_policies=False, tol=tol,
                              oracle=sweep.front_oracle(a.thresholds))
            sol, least = sweep.solve(B, least=min_switches)
            budget_raw.append((B, fb, sol, least))
    sets = [f_lp.points, *fixed_pts.values(), *(v[0] for v in switch_pts.values()),
            *(fb.points for _, fb, _, _ in budget_raw
              if fb is not None and fb.status != "infeasible")]
    ref = default_reference_point(*[s for s in sets if len(s)])
    lp_hv = hull_hypervolume(f_lp.points, ref)
    fixed = {g: (hull_hypervolume(p, ref) if len(p) else 0.0,
                 _ratio(hull_hypervolume(p, ref), lp_hv) if len(p) else 0.0, fixed_task[g])
             for g, p in fixed_pts.items()}
    period = []
    for (g, K), (pts, sol, U) in switch_pts.items():
        hv = hull_hypervolume(pts, ref) if len(pts) else 0.0
        tr = float(sol.objective) if sol.status == "optimal" else float("nan")
        period.append(PeriodRow(g, int(K), int(U), len(pts), hv, _ratio(hv, lp_hv), tr,
                                _ratio(tr, lp_task.objective)))
    budget = []
    for B, fb, sol, least in budget_raw:
        if fb is None:
            hv, n_pts = float("nan"), 0
        else:
            hv = hull_hypervolume(fb.points, ref) if fb.status != "infeasible" else 0.0
            n_pts = len(fb.points)
        ok = sol.status == "optimal"
        tr = float(sol.objective) if ok else float("nan")
        if ok and least is not None and least.status == "optimal":
            sol = least
        # the budget only moves a threshold: the map needs aug's layout, nothing else
        sw = float(-sol.values[int(aug.extras["switch_dim"])]) if ok else float("nan")
        smap = switch_probability(aug, sol.occupancy, cmdp.S) if ok else np.zeros(cmdp.S)
        visits = decision_occupancy(aug, sol.occupancy, cmdp.S) if ok else np.zeros(cmdp.S)
        budget.append(BudgetRow(b_grid, int(b_K), float(B), n_pts, hv,
                                _ratio(hv, lp_hv), tr, _ratio(tr, lp_task.objective), sw,
                                sol.status, smap, visits))
    return Interventions(obj, ref, lp_hv, float(lp_task.objective), fixed, period, budget,
                         incomplete)

