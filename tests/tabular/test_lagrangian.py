"""The exact Lagrangian method (tabular.exact.lagrangian) against the occupancy LP."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tabular.exact.lp as lp_mod
from tabular.exact.lp import solve_cmdp
from tabular.exact.planning import policy_return, value_iteration
from tabular.gridworld import corridor, corridor_of_size, garnet, set_binding_thresholds
from tabular.model import TabularCMDP

#: Objective, costs and values against the LP (relative to max(1, |objective|)).
MATCH_TOL = 1e-7
#: λ against the LP's dual (relative); λ is unique when the constraint binds generically.
LAMBDA_TOL = 1e-6


def _compare(cmdp, w=None):
    a = solve_cmdp(cmdp, w, method="lagrangian-pi")
    b = solve_cmdp(cmdp, w, method="highs-ds")
    assert a.status == b.status == "optimal"
    scale = max(1.0, abs(b.objective))
    assert abs(a.objective - b.objective) <= MATCH_TOL * scale
    np.testing.assert_allclose(a.costs, b.costs, atol=MATCH_TOL * scale)
    np.testing.assert_allclose(a.multipliers, b.multipliers, rtol=LAMBDA_TOL, atol=1e-9)
    # the returned (mixed) policy achieves the reported values, and is feasible
    V = policy_return(cmdp, a.policy)
    np.testing.assert_allclose(V, a.values, atol=MATCH_TOL * scale)
    assert np.all(a.costs <= cmdp.thresholds + MATCH_TOL * scale)
    # primal–dual certificate: μ·v + λ b = w·V
    assert abs(cmdp.mu @ a.state_duals + cmdp.thresholds @ a.multipliers - a.objective) <= (
        MATCH_TOL * scale
    )
    return a, b


@pytest.mark.parametrize("n_states", [200, 600, 1500])
def test_matches_lp_on_corridors(n_states):
    cmdp = set_binding_thresholds(corridor_of_size(n_states, gamma=0.99), 0.5)
    a, _ = _compare(cmdp)
    assert a.multipliers[0] > 0


def test_matches_lp_on_default_corridor():
    _compare(corridor())


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), frac=st.floats(0.05, 0.95), S=st.integers(5, 40))
def test_matches_lp_on_garnets(seed, frac, S):
    rng = np.random.default_rng(seed)
    cmdp = set_binding_thresholds(garnet(S, 3, d=3, n_costs=1, branching=3, rng=rng), frac)
    w = rng.normal(size=3) if seed % 2 else None
    if w is not None:
        w[2] = 0.0
    a = solve_cmdp(cmdp, w, method="lagrangian-pi")
    b = solve_cmdp(cmdp, w, method="highs-ds")
    assert a.status == b.status
    if b.status == "optimal":
        scale = max(1.0, abs(b.objective))
        assert abs(a.objective - b.objective) <= MATCH_TOL * scale
        assert np.all(a.costs <= cmdp.thresholds + MATCH_TOL * scale)
        np.testing.assert_allclose(policy_return(cmdp, a.policy), a.values, atol=MATCH_TOL * scale)


def _one_state(rewards, costs, b, gamma=0.5):
    """One state, one action per (reward, cost) pair; V = r / (1 − γ)."""
    A = len(rewards)
    R = np.zeros((1, A, 2))
    R[0, :, 0] = rewards
    R[0, :, 1] = -np.asarray(costs, float)
    return TabularCMDP.from_arrays(np.ones((1, A, 1)), R, [1.0], gamma, [1], [b])


def test_tie_at_lambda_star_mixes_two_policies():
    """Actions (task 1, cost 1) and (task 0, cost 0), γ = 1/2, b = 1 (discounted).

    Deterministic returns: (2, 2) and (0, 0). At λ* = 1 the Lagrangian rewards
    1 − λ·1 = 0 and 0 tie exactly, so policy iteration may return either; the optimum
    mixes 50/50: task 1, cost 1, λ* = 1.
    """
    cmdp = _one_state([1.0, 0.0], [1.0, 0.0], 1.0)
    a = solve_cmdp(cmdp, method="lagrangian-pi")
    assert a.objective == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(a.multipliers, [1.0], atol=1e-12)
    np.testing.assert_allclose(a.policy, [[0.5, 0.5]], atol=1e-12)


def test_tie_at_lambda_zero():
    """Two task-optimal actions at λ = 0, only one feasible: λ* = 0, no task lost.

    Actions (1, cost 1), (1, cost 0), (0, cost 0), b = 0.5. Greedy picks action 0 (first
    argmax, infeasible); the search must end at λ* = 0 with task 2 = 1/(1−γ).
    """
    cmdp = _one_state([1.0, 1.0, 0.0], [1.0, 0.0, 0.0], 0.5)
    a = solve_cmdp(cmdp, method="lagrangian-pi")
    b = solve_cmdp(cmdp, method="highs-ds")
    assert a.objective == pytest.approx(2.0, abs=1e-12) == b.objective
    np.testing.assert_allclose(a.multipliers, [0.0], atol=1e-12)
    assert a.costs[0] <= 0.5 + 1e-12


def test_tie_among_many_optimal_policies_on_a_grid():
    """A corridor without slip has many equally good paths (ties everywhere)."""
    cmdp = set_binding_thresholds(
        corridor(length=10, width=4, n_obstacles=4, slip=0.0, gamma=0.9), 0.5
    )
    _compare(cmdp)


def test_infeasible_and_unconstrained():
    cmdp = corridor()
    free = solve_cmdp(cmdp, method="lagrangian-pi", unconstrained=True)
    vi = value_iteration(cmdp, cmdp.w_task, tol=1e-12)
    assert free.objective == pytest.approx(cmdp.mu @ vi.v, rel=MATCH_TOL)
    lp = solve_cmdp(cmdp.with_thresholds([0.0]), method="highs-ds")
    lag = solve_cmdp(cmdp.with_thresholds([0.0]), method="lagrangian-pi")
    assert lp.status == lag.status == "infeasible"
    np.testing.assert_allclose(lag.min_cost, lp.min_cost, rtol=1e-6, atol=1e-12)


def test_auto_routes_large_single_constraint(monkeypatch):
    cmdp = set_binding_thresholds(corridor_of_size(300), 0.5)
    monkeypatch.setattr(lp_mod, "AUTO_LAGRANGIAN_MIN_STATES", 100)
    assert solve_cmdp(cmdp).method == "lagrangian-pi"
    monkeypatch.setattr(lp_mod, "AUTO_LAGRANGIAN_MIN_STATES", 10_000)
    assert solve_cmdp(cmdp).method == "highs-ds"


def test_lu_preconditioned_gmres_path_is_exact(monkeypatch):
    """The optional low-rank path (GMRES preconditioned by the previous LU) stays exact."""
    import tabular.exact.lagrangian as lag

    monkeypatch.setattr(lag, "LOWRANK_MAX_SWITCHED", 300)
    cmdp = set_binding_thresholds(corridor_of_size(600, gamma=0.99), 0.5)
    _compare(cmdp)
    assert lag.STATS["gmres"] > 0


# ------------------------------------------------- the warm-started front oracle


def _assert_same_optimum(cmdp, a, ref) -> bool:
    """``a`` has HiGHS's status and, if optimal, its objective, is feasible, and its (mixed)
    policy realises the reported values; returns whether the instance is feasible."""
    assert a.status == ref.status
    if ref.status != "optimal":
        return False
    scale = max(1.0, abs(ref.objective))
    assert abs(a.objective - ref.objective) <= MATCH_TOL * scale
    assert np.all(a.costs <= cmdp.thresholds + MATCH_TOL * scale)
    np.testing.assert_allclose(policy_return(cmdp, a.policy), a.values, atol=MATCH_TOL * scale)
    return True


def _oracle_sequence(cmdp, W, dense):
    """Solve the weights W in order with one LagrangianOracle; compare each with HiGHS."""
    import tabular.exact.lagrangian as lag

    orc = lag.LagrangianOracle(cmdp)
    orc.solver = lag._PolicySolver(cmdp, dense=dense, cache=4)  # LU cache path too
    for w in W:
        a = orc.solve(w)
        b = solve_cmdp(cmdp, w, method="highs-ds")
        if not _assert_same_optimum(cmdp, a, b):
            np.testing.assert_allclose(a.min_cost, b.min_cost, rtol=1e-6, atol=1e-12)
    assert orc.n_calls == len(W)
    return orc


@pytest.mark.parametrize("dense", [True, False])
@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000),
       # not within 1e-6 of the least cost (frac = 0): there the two solvers' feasibility
       # tolerances (FEAS_TOL 1e-10 here, HiGHS 1e-9) may rightly disagree
       frac=st.floats(-0.3, 1.5).filter(lambda f: abs(f) > 1e-6), S=st.integers(4, 25))
def test_oracle_matches_lp_along_a_weight_path(dense, seed, frac, S):
    """Consecutive close weights (as the front queries them), random far jumps, λ* = 0
    (loose b) and infeasible (b below the least cost) instances: each warm-started answer
    equals a cold HiGHS solve."""
    rng = np.random.default_rng(seed)
    cmdp = garnet(S, 3, d=4, n_costs=1, branching=3, rng=rng)
    cmdp = set_binding_thresholds(cmdp, frac)  # < 0: infeasible, > 1: often λ* = 0
    base = rng.dirichlet(np.ones(3))
    W = []
    for i in range(12):
        w3 = np.clip(base + 0.05 * rng.normal(size=3), 0, None) if i % 4 else \
            rng.dirichlet(np.ones(3))
        W.append(np.append(w3 / w3.sum(), 0.0))
    _oracle_sequence(cmdp, W, dense)


def test_oracle_ties_at_lambda_star_and_zero():
    """The one-state instances with exact ties, solved in sequence by one oracle."""
    from tabular.exact.lagrangian import LagrangianOracle

    for cmdp, obj in ((_one_state([1.0, 0.0], [1.0, 0.0], 1.0), 1.0),
                      (_one_state([1.0, 1.0, 0.0], [1.0, 0.0, 0.0], 0.5), 2.0)):
        orc = LagrangianOracle(cmdp)
        for _ in range(3):  # cold, then warm from its own bracket
            a = orc.solve(np.array([1.0, 0.0]))
            assert a.objective == pytest.approx(obj, abs=1e-12)
            assert a.costs[0] <= cmdp.thresholds[0] + 1e-12


def test_front_with_lagrangian_oracle_equals_lp_front_on_an_option_smdp():
    """The corridor's option SMDP (the compare front): both oracles give the same front
    (support gap at random weights within the front's tolerance) and the auto choice picks
    the Lagrangian oracle there, the LP on the corridor itself."""
    from smorl.zgrid import product_grid
    from tabular.exact.fronts import lp_front
    from tabular.exact.options import option_models, option_smdp_cmdp

    cmdp = corridor()
    smdp = option_smdp_cmdp(cmdp, option_models(cmdp, product_grid(2, cmdp.d), 2))
    O = [0, 1, 2]
    fa = lp_front(smdp, objectives=O, return_policies=False, tol=1e-6, oracle="lagrangian")
    fb = lp_front(smdp, objectives=O, return_policies=False, tol=1e-6, oracle="lp")
    W = np.random.default_rng(0).dirichlet(np.ones(3), 500)
    gap = np.abs((fa.points @ W.T).max(0) - (fb.points @ W.T).max(0))
    assert gap.max() <= 2e-6 * np.ptp(fb.points, axis=0).max()
    assert fa.n_certified == 0 and len(fa.points) > 10
    assert (fa.oracle, fb.oracle) == ("lagrangian", "lp")
    with pytest.raises(ValueError, match="oracle"):
        lp_front(smdp, objectives=O, oracle="simplex")
    import tabular.exact.lagrangian as lag

    made = []
    real = lag.LagrangianOracle
    monkey = pytest.MonkeyPatch()
    monkey.setattr(lag, "LagrangianOracle", lambda *a, **k: made.append(1) or real(*a, **k))
    try:
        lp_front(smdp, objectives=[0, 2], return_policies=False, tol=1e-3)
        assert made  # S·A = 152·U ≥ CERTIFY_MIN_COLUMNS, one constraint
        made.clear()
        lp_front(cmdp, objectives=[0, 2], return_policies=False)
        assert not made  # the corridor itself: 760 columns, the LP
    finally:
        monkey.undo()


# ------------------------------------------------- two constraints, nested


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000),  # away from the feasibility boundary, as above
       f1=st.floats(-0.2, 1.3).filter(lambda f: abs(f) > 1e-6),
       f2=st.floats(-0.2, 1.3).filter(lambda f: abs(f) > 1e-6),
       S=st.integers(3, 20))
def test_nested_lagrangian_matches_lp_with_two_constraints(seed, f1, f2, S):
    """Binding, loose and infeasible pairs of thresholds: status, objective, costs and the
    returned (mixed) policy's values agree with HiGHS; one solver reused across weights."""
    from tabular.exact.lagrangian import NestedLagrangian

    rng = np.random.default_rng(seed)
    cmdp = garnet(S, 3, d=4, n_costs=2, branching=3, rng=rng)
    b = np.array([set_binding_thresholds(cmdp, f).thresholds[i] for i, f in enumerate((f1, f2))])
    cmdp = cmdp.with_thresholds(b)
    solver = NestedLagrangian(cmdp)
    for w in (None, np.append(rng.dirichlet(np.ones(2)), [0.0, 0.0])):
        _assert_same_optimum(cmdp, solver.solve(w), solve_cmdp(cmdp, w, method="highs-ds"))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), f1=st.floats(0.1, 0.9), f2=st.floats(0.1, 0.9),
       pool=st.sampled_from([6, 10, 1024]))
def test_nested_column_generation_along_a_weight_path(seed, f1, f2, pool):
    """Column generation over the known policies (the nested solver's fast path) agrees
    with HiGHS along a path of weights, near and far, also when the policy pool is so
    small that the pricing evicts the master's basic policies; and it does answer."""
    import tabular.exact.lagrangian as lag

    rng = np.random.default_rng(seed)
    cmdp = garnet(25, 4, d=4, n_costs=2, branching=4, rng=rng)
    b = np.array([set_binding_thresholds(cmdp, f).thresholds[i] for i, f in enumerate((f1, f2))])
    cmdp = cmdp.with_thresholds(b)
    monkey = pytest.MonkeyPatch()
    monkey.setattr(lag, "NESTED_POOL", pool)
    try:
        solver = lag.NestedLagrangian(cmdp)
        if pool < 1024:  # each pricing also visits two random policies: the ring turns over
            inner_pi = solver.inner._policy_iteration

            def churn(omega, acts, w):
                p = inner_pi(omega, acts, w)
                for _ in range(2):
                    solver.inner._evaluate(rng.integers(0, cmdp.A, cmdp.S), w)
                return p

            solver.inner._policy_iteration = churn
        t = np.concatenate([np.linspace(0, 1, 10), rng.uniform(0, 1, 6)])
        feasible = False
        for ti in t:
            w = np.array([ti, 1 - ti, 0.0, 0.0])
            feasible |= _assert_same_optimum(cmdp, solver.solve(w),
                                             solve_cmdp(cmdp, w, method="highs-ds"))
        if feasible and pool == 1024:
            assert solver.n_by_columns > 0
    finally:
        monkey.undo()
