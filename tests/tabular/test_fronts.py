"""Exact fronts (MATH.md §3): F_LP by OLS against the LP oracle, and F_fixed ⊑ F_LP."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from smorl.pareto import pareto_mask
from smorl.zgrid import product_grid
from tabular.fronts import corner_weights, fixed_front, lp_front
from tabular.gridworld import corridor, garnet, set_binding_thresholds
from tabular.lp import solve_cmdp
from tabular.planning import policy_return

#: max_p w·p over the front vs the LP optimum for w, relative to max(1, |LP optimum|).
SUPPORT_TOL = 1e-6
#: A front point is reproduced by evaluating its policy within this (relative).
ACHIEVE_TOL = 1e-7
#: Weak-dominance slack for F_fixed ⊑ F_LP.
DOMINANCE_TOL = 1e-7
N_WEIGHTS = 50


def _check_front(cmdp, front, unconstrained, rng):
    O = front.objectives
    assert front.status == "optimal"
    P = front.points
    assert P.ndim == 2 and P.shape[1] == O.size and len(P) >= 1
    # none dominated
    assert np.all(pareto_mask(P))
    # support function equals the LP optimum on random simplex weights (and the vertices)
    Ws = np.vstack([np.eye(O.size), rng.dirichlet(np.ones(O.size), size=N_WEIGHTS)])
    for wk in Ws:
        w = np.zeros(cmdp.d)
        w[O] = wk
        sol = solve_cmdp(cmdp, w, unconstrained=unconstrained, method="highs-ds")
        best = float(np.max(P @ wk))
        assert abs(best - sol.objective) <= SUPPORT_TOL * max(1.0, abs(sol.objective)), wk
    # every point achievable (and feasible)
    assert front.policies is not None and len(front.policies) == len(P)
    for p, pi in zip(P, front.policies):
        V = policy_return(cmdp, pi)
        scale = max(1.0, float(np.max(np.abs(p))))
        np.testing.assert_allclose(V[O], p, atol=ACHIEVE_TOL * scale)
        if not unconstrained and cmdp.m:
            assert np.all(-V[cmdp.cost_dims] <= cmdp.thresholds + ACHIEVE_TOL * scale)
    assert front.n_oracle_calls >= len(P)
    assert front.weights.shape == (front.n_oracle_calls, O.size)


@settings(max_examples=10, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    S=st.integers(3, 7),
    d=st.sampled_from([3, 4]),
    unconstrained=st.booleans(),
    frac=st.floats(0.2, 0.8),
)
def test_lp_front_is_exact_on_random_cmdps(seed, S, d, unconstrained, frac):
    rng = np.random.default_rng(seed)
    cmdp = set_binding_thresholds(garnet(S, 3, d=d, n_costs=1, branching=2, rng=rng), frac)
    objectives = None if not unconstrained else np.arange(d - 1)
    front = lp_front(cmdp, objectives, unconstrained=unconstrained)
    _check_front(cmdp, front, unconstrained, rng)


def test_lp_front_corridor_two_objectives():
    cmdp = corridor()
    rng = np.random.default_rng(0)
    front = lp_front(cmdp, [0, 2])
    _check_front(cmdp, front, False, rng)
    assert len(front.points) > 3
    # exact OLS needs at most (points + corners) calls: about two per point in 2-D
    assert front.n_oracle_calls <= 3 * len(front.points) + 2


def test_lp_front_unconstrained_default_is_all_dims():
    cmdp = garnet(5, 2, d=3, n_costs=1, rng=np.random.default_rng(1))
    front = lp_front(cmdp, unconstrained=True)
    np.testing.assert_array_equal(front.objectives, [0, 1, 2])
    np.testing.assert_array_equal(lp_front(cmdp).objectives, [0, 1])


def test_lp_front_infeasible():
    cmdp = garnet(5, 2, d=3, n_costs=1, rng=np.random.default_rng(2))
    e = solve_cmdp(cmdp, np.array([0.0, 0.0, 1.0]), unconstrained=True)  # min cost
    bad = cmdp.with_thresholds([0.5 * e.costs[0]])
    front = lp_front(bad)
    assert front.status == "infeasible" and front.points.shape == (0, 2)
    assert fixed_front(bad, product_grid(2, 3)).status == "infeasible"


def test_corner_weights_by_hand():
    # u(w) = max(w1, w2) for points e1, e2: corners at the vertices and at (1/2, 1/2)
    W = corner_weights(np.array([[1.0, 0.0], [0.0, 1.0]]))
    got = sorted(map(tuple, np.round(W, 12)))
    assert got == [(0.0, 1.0), (0.5, 0.5), (1.0, 0.0)]
    # a third point (0.6, 0.6) cuts the middle corner into two: w1 = 0.4/1.0 → (0.4, 0.6)
    W = corner_weights(np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.6]]))
    got = sorted(map(tuple, np.round(W, 12)))
    assert got == [(0.0, 1.0), (0.4, 0.6), (0.6, 0.4), (1.0, 0.0)]


def _weakly_dominated_by_hull(p, P, tol):
    """Is there α ∈ Δ with Σ α_i P_i ≥ p − tol (p ⪯ conv(P))?"""
    n = len(P)
    res = linprog(
        np.zeros(n),
        A_ub=-P.T,
        b_ub=-(p - tol),
        A_eq=np.ones((1, n)),
        b_eq=[1.0],
        bounds=[(0, None)] * n,
        method="highs",
    )
    return res.status == 0


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000), frac=st.floats(0.3, 0.9))
def test_fixed_front_is_dominated_by_lp_front(seed, frac):
    rng = np.random.default_rng(seed)
    cmdp = set_binding_thresholds(garnet(6, 3, d=3, n_costs=1, branching=2, rng=rng), frac)
    Z = product_grid(3, 3)
    fixed = fixed_front(cmdp, Z)
    lp = lp_front(cmdp)
    if fixed.status == "infeasible":
        return
    assert np.all(pareto_mask(fixed.points))
    for p, pi in zip(fixed.points, fixed.policies):
        V = policy_return(cmdp, pi)
        np.testing.assert_allclose(V[fixed.objectives], p, atol=1e-9)
        assert -V[2] <= cmdp.thresholds[0] + 1e-9
        assert _weakly_dominated_by_hull(p, lp.points, DOMINANCE_TOL * max(1, np.abs(p).max()))
    assert fixed.n_oracle_calls == len(Z)
