"""The occupancy LP (docs/math.md §2) against brute force, value iteration and its own duals."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tabular.exact.lp import build_occupancy_lp, solve_cmdp
from tabular.exact.planning import optimal_actions, policy_return, q_from_v, value_iteration
from tabular.gridworld import corridor, garnet, set_binding_thresholds

#: Relative tolerance for the LP optimum against brute force / value iteration.
OPT_TOL = 1e-7
#: Primal–dual gap and complementary slackness, relative to max(1, |objective|).
GAP_TOL = 1e-7
#: The LP policy evaluated exactly must reproduce the LP's values within this (relative).
EVAL_TOL = 1e-7
#: cvxpy (a different path through HiGHS) agrees within this (relative).
CVXPY_TOL = 1e-6


def _scale(x: float) -> float:
    return max(1.0, abs(x))


def brute_force_cmdp(cmdp, w) -> tuple[float, np.ndarray]:
    """Best feasible mixture of at most two deterministic policies (one constraint).

    With one constraint the CMDP optimum is attained by mixing the occupancies of two
    deterministic policies, ``x = θ x_i + (1−θ) x_j``, so ``V = θ V_i + (1−θ) V_j``; the
    best such mixture with ``C ≤ b`` is the optimum. Returns (objective, values).
    """
    k = int(cmdp.cost_dims[0])
    b = float(cmdp.thresholds[0])
    vals = np.array(
        [
            policy_return(cmdp, np.array(acts))
            for acts in itertools.product(range(cmdp.A), repeat=cmdp.S)
        ]
    )
    T = vals @ w
    C = -vals[:, k]
    best, best_v = -np.inf, None
    for i in range(len(vals)):
        if C[i] <= b and T[i] > best:
            best, best_v = T[i], vals[i]
    for i, j in itertools.product(range(len(vals)), repeat=2):
        if C[i] > b >= C[j]:
            th = (b - C[j]) / (C[i] - C[j])
            t = th * T[i] + (1 - th) * T[j]
            if t > best:
                best, best_v = t, th * vals[i] + (1 - th) * vals[j]
    return float(best), best_v


def _check_duals(cmdp, sol, w, constrained=True):
    """Dual feasibility, primal–dual gap and complementary slackness of ``sol``."""
    lam = sol.multipliers if constrained else np.zeros(cmdp.m)
    r = cmdp.R @ w - sum(l * (-cmdp.R[:, :, k]) for l, k in zip(lam, cmdp.cost_dims))
    q = q_from_v(cmdp, r, sol.state_duals)
    red = sol.state_duals[:, None] - q  # ≥ 0 (dual feasibility)
    scale = _scale(sol.objective)
    assert red.min() >= -GAP_TOL * scale
    dual_obj = cmdp.mu @ sol.state_duals + (cmdp.thresholds @ lam if constrained else 0.0)
    assert abs(sol.objective - dual_obj) <= GAP_TOL * scale
    assert np.all(sol.occupancy >= 0)
    assert float(np.sum(sol.occupancy * np.abs(red))) <= GAP_TOL * scale
    if constrained:
        assert np.all(lam >= 0)
        assert np.all(sol.costs <= cmdp.thresholds + GAP_TOL * scale)
        assert np.all(np.abs(lam * (sol.costs - cmdp.thresholds)) <= GAP_TOL * scale)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), S=st.integers(2, 4), frac=st.floats(0.1, 0.9))
def test_constrained_lp_equals_brute_force(seed, S, frac):
    rng = np.random.default_rng(seed)
    A = 2 if S > 3 else 3
    cmdp = set_binding_thresholds(garnet(S, A, d=3, n_costs=1, branching=2, rng=rng), frac)
    w = cmdp.w_task
    best, _ = brute_force_cmdp(cmdp, w)
    sol = solve_cmdp(cmdp, method="highs-ds")
    assert sol.status == "optimal"
    assert abs(sol.objective - best) <= OPT_TOL * _scale(best)
    assert sol.costs[0] <= cmdp.thresholds[0] + OPT_TOL
    _check_duals(cmdp, sol, w)
    # the returned policy really achieves the reported values
    V = policy_return(cmdp, sol.policy)
    np.testing.assert_allclose(V, sol.values, rtol=0, atol=EVAL_TOL * _scale(best))


def test_brute_force_prefers_mixtures():
    """Hand-made 1-state CMDP where only a mixture meets the threshold exactly.

    One state, two actions: a=0 gives task 1, cost 1; a=1 gives task 0, cost 0. With
    γ = 0.5 a deterministic policy has V = r / (1−γ) = 2r. Threshold b = 1: the optimum
    mixes 50/50 (cost 1, task 1, λ = 1: the Lagrangian reward 1 − λ·1 = 0 ties both).
    """
    P = np.ones((1, 2, 1))
    R = np.array([[[1.0, -1.0], [0.0, 0.0]]])
    from tabular.model import TabularCMDP

    cmdp = TabularCMDP.from_arrays(P, R, [1.0], 0.5, [1], [1.0])
    best, _ = brute_force_cmdp(cmdp, cmdp.w_task)
    sol = solve_cmdp(cmdp)
    assert best == pytest.approx(1.0)
    assert sol.objective == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(sol.policy, [[0.5, 0.5]], atol=1e-12)
    np.testing.assert_allclose(sol.multipliers, [1.0], atol=1e-12)
    np.testing.assert_allclose(sol.occupancy.sum(), 2.0, atol=1e-12)  # 1/(1−γ)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_unconstrained_lp_equals_value_iteration(seed):
    rng = np.random.default_rng(seed)
    cmdp = garnet(30, 4, d=3, n_costs=1, branching=3, gamma=0.9, rng=rng)
    w = rng.normal(size=3)
    sol = solve_cmdp(cmdp, w, unconstrained=True)
    vi = value_iteration(cmdp, w, tol=1e-12)
    assert sol.status == "optimal"
    assert abs(sol.objective - cmdp.mu @ vi.v) <= OPT_TOL * _scale(sol.objective)
    np.testing.assert_allclose(sol.state_duals, vi.v, atol=OPT_TOL * _scale(sol.objective))
    np.testing.assert_allclose(sol.multipliers, 0.0)
    _check_duals(cmdp, sol, w, constrained=False)
    np.testing.assert_allclose(
        policy_return(cmdp, sol.policy), sol.values, atol=EVAL_TOL * _scale(sol.objective)
    )


def test_corridor_lp_duals_evaluation_and_cvxpy():
    cmdp = corridor()
    sol = solve_cmdp(cmdp)
    assert sol.status == "optimal" and sol.method == "highs-ds"
    free = solve_cmdp(cmdp, unconstrained=True)
    assert free.costs[0] > cmdp.thresholds[0]  # the default threshold binds
    assert sol.multipliers[0] > 0
    assert sol.costs[0] == pytest.approx(cmdp.thresholds[0], abs=1e-9)
    _check_duals(cmdp, sol, cmdp.w_task)
    np.testing.assert_allclose(
        policy_return(cmdp, sol.policy), sol.values, atol=EVAL_TOL * _scale(sol.objective)
    )
    np.testing.assert_allclose(sol.occupancy.sum(), 1 / (1 - cmdp.gamma), rtol=1e-9)
    ref = solve_cmdp(cmdp, method="cvxpy")
    assert ref.objective == pytest.approx(sol.objective, rel=CVXPY_TOL)
    np.testing.assert_allclose(ref.values, sol.values, rtol=CVXPY_TOL, atol=CVXPY_TOL)
    np.testing.assert_allclose(ref.multipliers, sol.multipliers, rtol=1e-4)


def test_m0_is_a_plain_mdp():
    rng = np.random.default_rng(3)
    base = garnet(10, 3, d=2, n_costs=1, rng=rng)
    from tabular.model import TabularCMDP

    mdp = TabularCMDP.from_arrays(base.P, base.R, base.mu, base.gamma)
    sol = solve_cmdp(mdp)
    assert sol.costs.shape == (0,) and sol.multipliers.shape == (0,)
    vi = value_iteration(mdp, mdp.w_task, tol=1e-12)
    assert sol.objective == pytest.approx(mdp.mu @ vi.v, rel=OPT_TOL)


def _min_cost_by_planning(cmdp, i):
    k = int(cmdp.cost_dims[i])
    e = np.zeros(cmdp.d)
    e[k] = 1.0  # maximise −c
    return -policy_return(cmdp, optimal_actions(cmdp, e))[k]


def test_infeasible_reports_min_cost():
    cmdp = corridor()
    c_min = _min_cost_by_planning(cmdp, 0)
    assert c_min > 0
    bad = cmdp.with_thresholds([0.5 * c_min])
    sol = solve_cmdp(bad)
    assert sol.status == "infeasible"
    assert np.isnan(sol.objective)
    np.testing.assert_allclose(sol.min_cost, [c_min], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(sol.costs, sol.min_cost, rtol=1e-6, atol=1e-12)
    # the threshold right at the minimum is feasible
    ok = solve_cmdp(cmdp.with_thresholds([c_min * (1 + 1e-6)]))
    assert ok.status == "optimal" and ok.min_cost is None


def test_infeasible_two_constraints():
    rng = np.random.default_rng(7)
    cmdp = garnet(12, 3, d=4, n_costs=2, branching=3, rng=rng)
    mins = np.array([_min_cost_by_planning(cmdp, i) for i in range(2)])
    # each threshold alone is achievable, the first one is not
    bad = cmdp.with_thresholds([0.9 * mins[0], 2 * mins[1]])
    sol = solve_cmdp(bad)
    assert sol.status == "infeasible"
    np.testing.assert_allclose(sol.min_cost, mins, rtol=1e-6)
    # the least-violation policy: it violates by exactly the smallest amount possible
    assert sol.costs[0] >= bad.thresholds[0]
    np.testing.assert_allclose(sol.costs[0], mins[0], rtol=1e-6)


def test_occupancy_lp_matrix_is_the_flow_equation():
    """Each column of the built matrix is ``e_s − γP[s,a,:]`` plus the costs (docs/math.md §2)."""
    cmdp = garnet(6, 2, d=3, n_costs=1, rng=np.random.default_rng(0))
    lp = build_occupancy_lp(cmdp)
    M = lp.flow_cost.toarray()
    P = cmdp.P_dense()
    for s in range(cmdp.S):
        for a in range(cmdp.A):
            e = np.zeros(cmdp.S)
            e[s] = 1.0
            np.testing.assert_allclose(M[s * 2 + a, : cmdp.S], e - cmdp.gamma * P[s, a])
            np.testing.assert_allclose(M[s * 2 + a, cmdp.S], -cmdp.R[s, a, 2])
