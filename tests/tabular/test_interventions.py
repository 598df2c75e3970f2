"""Switching period and switching budget (tabular/exact/interventions.py) against independent
computations: the B = 0 front is the front of mixtures of fixed options drawn once (a
one-state CMDP whose actions are the options), a budget that cannot bind gives
F_switch(Z, K), the fronts grow with B, and F_switch(Z, 1) ⊒ F_switch(Z, K)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from smorl.pareto import default_reference_point
from smorl.zgrid import product_grid
from tabular.exact.compare import hull_hypervolume
from tabular.exact.fronts import lp_front
from tabular.exact.interventions import switch_probability, switching_budget_cmdp
from tabular.exact.lp import solve_cmdp
from tabular.exact.options import option_models, option_smdp_cmdp
from tabular.exact.planning import policy_return
from tabular.gridworld import garnet, set_binding_thresholds
from tabular.model import TabularCMDP

#: Hull hypervolumes of fronts that must be equal agree to this (relative).
HV_TOL = 1e-7


def _instance(seed: int, frac: float) -> TabularCMDP:
    rng = np.random.default_rng(seed)
    c = garnet(5, 3, d=3, n_costs=1, branching=2, gamma=0.8, rng=rng)
    mu = np.zeros(c.S)
    mu[0] = 1.0  # one start state: "chosen once from the start state" is one mixture
    c = TabularCMDP.from_arrays(c.P, c.R, mu, c.gamma, c.cost_dims, c.thresholds, None, None)
    return set_binding_thresholds(c, frac)


def _mixture_cmdp(values: np.ndarray, cmdp: TabularCMDP) -> TabularCMDP:
    """One state, one action per option, self-loop: the values of its policies are exactly
    the mixtures Σ α_u V_u (an independent model of "choose once, hold")."""
    U = values.shape[0]
    g = 0.5
    P = sp.csr_matrix(np.ones((U, 1)))
    R = (values * (1 - g))[None, :, :]
    return TabularCMDP.from_arrays(P, R, np.ones(1), g, cmdp.cost_dims, cmdp.thresholds,
                                   None, None)


def _hv(points, ref):
    return hull_hypervolume(points, ref) if len(points) else 0.0


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), frac=st.floats(0.3, 0.8), K=st.sampled_from([1, 2, 3]))
def test_budget_fronts_against_independent_models(seed, frac, K):
    cmdp = _instance(seed, frac)
    Z = product_grid(2, cmdp.d)
    models = option_models(cmdp, Z, K)
    aug = switching_budget_cmdp(cmdp, models)
    O = cmdp.objective_dims
    sw_dim = int(aug.extras["switch_dim"])

    def front_at(B):
        a = aug.with_thresholds(np.concatenate([cmdp.thresholds, [B]]))
        return lp_front(a, objectives=O, return_policies=False), solve_cmdp(a)

    fronts = {B: front_at(B) for B in (0.0, 0.3, 1.0, 1e12)}
    values = np.array([policy_return(cmdp, pi) for pi in models.policies])
    mix = lp_front(_mixture_cmdp(values, cmdp), objectives=O, return_policies=False)
    smdp = option_smdp_cmdp(cmdp, models)
    free = lp_front(smdp, objectives=O, return_policies=False)
    sets = [f.points for f, _ in fronts.values() if f.status == "optimal"]
    sets += [p for p in (mix.points, free.points) if len(p)]
    if not sets:
        return
    ref = default_reference_point(*sets)
    hv = {B: _hv(f.points, ref) if f.status == "optimal" else 0.0 for B, (f, _) in fronts.items()}
    scale = max(1.0, hv[1e12])
    # B = 0: exactly the mixtures of fixed options chosen once at the start state
    assert abs(hv[0.0] - (_hv(mix.points, ref) if mix.status == "optimal" else 0.0)) \
        <= HV_TOL * scale
    # a budget that cannot bind: the switching front of the option SMDP
    assert abs(hv[1e12] - _hv(free.points, ref)) <= HV_TOL * scale
    # grows with B
    Bs = sorted(hv)
    assert all(hv[a] <= hv[b] + HV_TOL * scale for a, b in itertools.pairwise(Bs))
    # the task optimum respects its budget and the switch map is a probability
    for B, (_, sol) in fronts.items():
        if sol.status == "optimal":
            assert -sol.values[sw_dim] <= B + 1e-7
            p = switch_probability(aug, sol.occupancy, cmdp.S)
            assert np.all((p >= -1e-12) & (p <= 1 + 1e-12))
    # the free task optimum equals the option SMDP's
    s_free, s_smdp = fronts[1e12][1], solve_cmdp(smdp)
    if s_smdp.status == "optimal":
        assert abs(s_free.objective - s_smdp.objective) <= 1e-7 * max(1, abs(s_smdp.objective))


@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 10_000), frac=st.floats(0.3, 0.8))
def test_one_step_switching_contains_every_period(seed, frac):
    cmdp = _instance(seed, frac)
    Z = product_grid(2, cmdp.d)
    O = cmdp.objective_dims
    fr = {K: lp_front(option_smdp_cmdp(cmdp, option_models(cmdp, Z, K)), objectives=O,
                      return_policies=False) for K in (1, 2, 3, 5)}
    sets = [f.points for f in fr.values() if len(f.points)]
    if not sets:
        return
    ref = default_reference_point(*sets)
    hv = {K: _hv(f.points, ref) for K, f in fr.items()}
    assert all(hv[1] >= hv[K] - HV_TOL * max(1.0, hv[1]) for K in hv)


def test_interventions_cli(tmp_path, capsys):
    import json

    from smorl.cli import main

    path = tmp_path / "g.npz"
    _instance(3, 0.5).save(path)
    out, png = tmp_path / "i.json", tmp_path / "i.png"
    assert main(["tabular", "interventions", str(path), "--K", "1,3", "--zgrids", "2",
                 "--budgets", "0,0.5,inf", "--json", str(out), "--plot", str(png)]) == 0
    res = json.loads(out.read_text())
    assert png.stat().st_size > 10_000
    assert {r["K"] for r in res["period"]} == {1, 3}
    assert all(0 <= r["hv_ratio"] <= 1 + 1e-9 for r in res["period"])
    b = res["budget"]
    assert [r["budget"] for r in b] == [0.0, 0.5, None]
    assert all(x["hv_ratio"] <= y["hv_ratio"] + 1e-9 for x, y in itertools.pairwise(b))
    assert b[0]["switches"] <= 1e-7 and len(b[0]["switch_probability"]) == 5
    for bad in (["--K", "0"], ["--K", "1", "--budgets=-1"], ["--K", "x"]):
        rc = main(["tabular", "interventions", str(path), *bad, "--json",
                   str(tmp_path / "bad.json")])
        assert rc == 2
        assert not (tmp_path / "bad.json").exists()
    assert capsys.readouterr().err.count("smorl: error:") == 3


def test_class_study_runs_on_one_instance():
    from experiments.interventions_random_class import class_study

    (row,) = class_study([0], Ks=(1, 3), budgets=(0.0, np.inf), budget_K=3)
    assert set(row["K_task"]) == {1, 3} and set(row["B_task"]) == {0.0, np.inf}
    # a fixed z ≤ B = 0 (mixtures) ≤ free switching at the same K ≤ K = 1
    assert row["fixed_task"] <= row["B_task"][0.0] + 1e-9
    assert row["B_task"][0.0] <= row["B_task"][np.inf] + 1e-9
    assert abs(row["B_task"][np.inf] - row["K_task"][3]) <= 1e-7
    assert row["K_task"][3] <= row["K_task"][1] + 1e-9


def _small_corridor() -> TabularCMDP:
    from tabular.gridworld import corridor

    return corridor(length=6, width=3, n_obstacles=3, gamma=0.9, threshold=0.05,
                    goal_reward=1.0, seed=0)


def test_switch_map_accounts_for_every_discounted_switch():
    """The per-state switch probability, weighted by the decision occupancy that has a
    previous option (all of it but the start mass μ), adds up to the LP's own discounted
    switch count, at every budget: the map is the optimum's switching, not a proxy."""
    from tabular.exact.interventions import TASK_KEEP_RTOL, decision_occupancy, min_switch_solution

    cmdp = _small_corridor()
    m = option_models(cmdp, product_grid(2, cmdp.d), 3)
    aug = switching_budget_cmdp(cmdp, m)
    sw_dim = int(aug.extras["switch_dim"])
    for B in (0.0, 0.2, 1.0, 1e12):
        a = aug.with_thresholds(np.concatenate([cmdp.thresholds, [B]]))
        sol = solve_cmdp(a, method="highs-ds")
        assert sol.status == "optimal"
        p = switch_probability(a, sol.occupancy, cmdp.S)
        visits = decision_occupancy(a, sol.occupancy, cmdp.S)
        assert np.all((p >= -1e-12) & (p <= 1 + 1e-12))
        assert visits.sum() == pytest.approx(1 / (1 - a.gamma), rel=1e-9)
        assert p @ np.maximum(visits - cmdp.mu, 0) == pytest.approx(-sol.values[sw_dim],
                                                                    abs=1e-8)
        assert -sol.values[sw_dim] <= B + 1e-7
        # the least-switching optimum: same task return, no more switches, same accounting
        least = min_switch_solution(a, sol.objective)
        assert least.status == "optimal"
        assert least.values[:a.d] @ a.w_task >= sol.objective - TASK_KEEP_RTOL - 1e-9
        assert -least.values[sw_dim] <= -sol.values[sw_dim] + 1e-8
        p = switch_probability(a, least.occupancy, cmdp.S)
        visits = decision_occupancy(a, least.occupancy, cmdp.S)
        assert p @ np.maximum(visits - cmdp.mu, 0) == pytest.approx(-least.values[sw_dim],
                                                                    abs=1e-8)
        if B == 0.0:
            assert -least.values[sw_dim] <= 1e-9


def test_warm_started_budget_sweep_equals_fresh_solves():
    """:class:`BudgetSweep` (one HiGHS session, budgets as right-hand sides, the
    least-switching row added and removed) against a fresh LP per budget, in an order
    that moves the budget both ways."""
    from tabular.exact.interventions import TASK_KEEP_RTOL, BudgetSweep, min_switch_solution

    cmdp = _small_corridor()
    aug = switching_budget_cmdp(cmdp, option_models(cmdp, product_grid(2, cmdp.d), 3))
    sw_dim = int(aug.extras["switch_dim"])
    sweep = BudgetSweep(aug)
    for B in (0.5, 0.0, 2.0, 0.1, 1e12, 0.25):
        a = aug.with_thresholds(np.concatenate([cmdp.thresholds, [B]]))
        fresh = solve_cmdp(a, method="highs-ds")
        fresh_least = min_switch_solution(a, fresh.objective)
        task, least = sweep.solve(B)
        assert task.status == least.status == "optimal"
        assert task.objective == pytest.approx(fresh.objective, rel=1e-6)
        T = task.objective
        assert least.objective >= T - TASK_KEEP_RTOL * max(1.0, abs(T))
        # no more switches than the plain optimum, and Pareto-optimal: at its own task
        # return no policy switches less (a fresh LP, 1e-9 tolerances). The fresh
        # least-switching LP's floor is TASK_KEEP_RTOL lower, and it may buy switches off
        # with that slack, so it is a bound, not an equality
        assert -least.values[sw_dim] <= -fresh.values[sw_dim] + 1e-6
        assert -fresh_least.values[sw_dim] <= -least.values[sw_dim] + 1e-6
        # (to 1e-3 switches: near the optimum this LP trades ~5e-5 switches for 1e-7 of
        # task return, the size of the sweep's feasibility tolerance)
        own = min_switch_solution(a, least.objective, rtol=0.0)
        assert own.values[sw_dim] == pytest.approx(least.values[sw_dim], abs=1e-3)


def test_lagrangian_budget_sweep_equals_the_lp_sweep():
    """:class:`LagrangianBudgetSweep` (nested Lagrangian, exact) against fresh LPs per
    budget, budgets moving both ways, infeasible and loose budgets included; the
    dispatch picks it only for large budget SMDPs."""
    import tabular.exact.interventions as iv
    from tabular.exact.interventions import (
        TASK_KEEP_RTOL,
        LagrangianBudgetSweep,
        budget_sweep,
        min_switch_solution,
    )

    cmdp = _small_corridor()
    aug = switching_budget_cmdp(cmdp, option_models(cmdp, product_grid(2, cmdp.d), 3))
    sw_dim = int(aug.extras["switch_dim"])
    sweep = LagrangianBudgetSweep(aug)
    for B in (0.5, 0.0, 2.0, 0.1, 1e12, 0.25):
        a = aug.with_thresholds(np.concatenate([cmdp.thresholds, [B]]))
        fresh = solve_cmdp(a, method="highs-ds")
        task, least = sweep.solve(B)
        assert task.status == least.status == "optimal" == fresh.status
        assert task.objective == pytest.approx(fresh.objective, rel=1e-8, abs=1e-10)
        assert np.all(task.costs <= a.thresholds + 1e-9)
        T = task.objective
        assert least.objective >= T - TASK_KEEP_RTOL * max(1.0, abs(T))
        assert -least.values[sw_dim] <= -task.values[sw_dim] + 1e-9
        # the least-switching answer is Pareto-optimal in (task, switches): no policy with
        # its task return switches less (a fresh LP)
        own = min_switch_solution(a, least.objective, rtol=0.0)
        assert own.values[sw_dim] == pytest.approx(least.values[sw_dim], abs=1e-3)
        np.testing.assert_allclose(policy_return(a, least.policy), least.values, atol=1e-8)
    tight = cmdp.with_thresholds([0.0])
    aug0 = switching_budget_cmdp(tight, option_models(tight, product_grid(2, cmdp.d), 3))
    task, least = LagrangianBudgetSweep(aug0).solve(0.5)
    assert task.status == solve_cmdp(aug0.with_thresholds([0.0, 0.5])).status
    assert isinstance(budget_sweep(aug), iv.BudgetSweep)  # small: HiGHS
    old = iv.BUDGET_LAGRANGIAN_MIN_COLUMNS
    try:
        iv.BUDGET_LAGRANGIAN_MIN_COLUMNS = 1
        assert isinstance(budget_sweep(aug), LagrangianBudgetSweep)
    finally:
        iv.BUDGET_LAGRANGIAN_MIN_COLUMNS = old


@pytest.mark.parametrize("sparse", [False, True])
def test_budget_study_with_the_nested_solver_equals_the_lp_study(monkeypatch, sparse):
    """The whole budget study (fronts and task optima per budget) through one nested
    Lagrangian solver, shared by every budget's front, equals the HiGHS study — with
    dense LUs, and on the sparse path of large models (SuperLU, value-iteration starts,
    low-rank Woodbury solves, which must then be used)."""
    import tabular.exact.interventions as iv
    import tabular.exact.lagrangian as lag

    if sparse:
        monkeypatch.setattr(lag, "DENSE_MAX_STATES", 0)
    lag.STATS.update(woodbury=0)
    cmdp = _small_corridor()
    kw = dict(grids={"2^4": product_grid(2, cmdp.d)}, Ks=(3,), budgets=(0.0, 0.25, np.inf),
              objectives=[0, 3])
    lp = iv.interventions(cmdp, **kw)
    monkeypatch.setattr(iv, "BUDGET_LAGRANGIAN_MIN_COLUMNS", 1)
    made = []
    real = iv.LagrangianBudgetSweep
    monkeypatch.setattr(iv, "LagrangianBudgetSweep",
                        type("Spy", (real,), {"__init__": lambda self, aug: (
                            made.append(1), real.__init__(self, aug))[1]}))
    nested = iv.interventions(cmdp, **kw)
    assert made == [1]
    for a, b in zip(lp.budget, nested.budget):
        assert b.task_return == pytest.approx(a.task_return, rel=1e-7, abs=1e-9)
        assert b.hv_hull == pytest.approx(a.hv_hull, rel=1e-6, abs=1e-9)
        assert b.switches == pytest.approx(a.switches, abs=1e-3)
    assert (lag.STATS["woodbury"] > 0) == sparse


def test_repeated_rows_product_is_exact():
    """The budget SMDP's rows repeat over the previous option: the product from one copy
    equals the full ``P v`` bit for bit; any other model (or a budget SMDP with one row
    changed) is multiplied in full."""
    from tabular.exact.lagrangian import _PolicySolver, repeated_rows

    cmdp = _small_corridor()
    aug = switching_budget_cmdp(cmdp, option_models(cmdp, product_grid(2, cmdp.d), 3))
    solver = _PolicySolver(aug)
    assert solver._rep is not None and solver._rep[1] == int(aug.extras["n_options"]) + 1
    v = np.random.default_rng(0).normal(size=aug.S)
    np.testing.assert_array_equal(solver.matvec(v), aug.P @ v)
    assert repeated_rows(cmdp) is None
    # swap two different probabilities in one row of a p ≥ 1 copy (rows still sum to 1)
    P = aug.P.tocsr(copy=True)
    G = int(aug.extras["n_options"]) + 1
    row = next(r for r in range(aug.S * aug.A) if (r // aug.A) % G
               and np.ptp(P.data[P.indptr[r]:P.indptr[r + 1]]) > 0)
    seg = P.data[P.indptr[row]:P.indptr[row + 1]]
    i, j = int(np.argmin(seg)), int(np.argmax(seg))
    seg[i], seg[j] = seg[j], seg[i]
    changed = type(aug).from_arrays(P, aug.R, aug.mu, aug.gamma, aug.cost_dims,
                                    aug.thresholds, aug.w_task, aug.reward_names, aug.extras)
    assert repeated_rows(changed) is None


def test_interventions_cli_task_only_budgets_and_switch_map(tmp_path):
    import json

    from smorl.cli import main

    path = tmp_path / "c.npz"
    _small_corridor().save(path)
    full, fast = tmp_path / "full.json", tmp_path / "fast.json"
    png = tmp_path / "map.png"
    common = ["tabular", "interventions", str(path), "--K", "3", "--zgrids", "2",
              "--budgets", "0,0.25,inf", "--objectives", "0,3"]
    assert main([*common, "--json", str(full)]) == 0
    assert main([*common, "--budget-task-only", "--switch-map", str(png), "--json",
                 str(fast)]) == 0
    a, b = json.loads(full.read_text())["budget"], json.loads(fast.read_text())["budget"]
    for x, y in zip(a, b, strict=True):
        assert y["hv_ratio"] is None and y["n_points"] == 0 and x["hv_ratio"] is not None
        for k in ("task_return", "task_ratio", "switches"):
            assert y[k] == pytest.approx(x[k], abs=1e-9), k
        assert np.allclose(y["switch_probability"], x["switch_probability"], atol=1e-7)
    assert png.stat().st_size > 10_000
    # the map needs budgets and a gridworld
    g = tmp_path / "g.npz"
    _instance(3, 0.5).save(g)
    assert main(["tabular", "interventions", str(g), "--K", "1", "--budgets", "0",
                 "--switch-map", str(png), "--json", str(tmp_path / "x.json")]) == 2
    assert main([*common[:-4], "--switch-map", str(png), "--json",
                 str(tmp_path / "y.json")]) == 2
    assert not (tmp_path / "x.json").exists() and not (tmp_path / "y.json").exists()
