"""Exact fronts (docs/math.md §3): F_LP by OLS against the LP oracle, and F_fixed ⊑ F_LP."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from smorl.pareto import pareto_mask
from smorl.zgrid import product_grid
from tabular.exact.fronts import corner_weights, fixed_front, lp_front
from tabular.exact.lp import solve_cmdp
from tabular.exact.planning import policy_return
from tabular.gridworld import corridor, garnet, set_binding_thresholds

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


@settings(max_examples=10, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    S=st.integers(3, 9),
    d=st.sampled_from([3, 4]),
    unconstrained=st.booleans(),
    frac=st.floats(0.05, 1.3),
    m=st.sampled_from([1, 2]),
)
def test_lagrangian_oracle_front_is_exact_on_random_cmdps(seed, S, d, unconstrained, frac, m):
    """The front from the warm-started Lagrangian oracle (one constraint) or the nested one
    (two) passes the same exactness checks (support function = HiGHS at random weights,
    every point achieved by its policy and feasible) and equals the LP oracle's front."""
    rng = np.random.default_rng(seed)
    d = max(d, m + 2)
    cmdp = set_binding_thresholds(garnet(S, 3, d=d, n_costs=m, branching=2, rng=rng), frac)
    objectives = None if not unconstrained else np.arange(d - 1)
    front = lp_front(cmdp, objectives, unconstrained=unconstrained, oracle="lagrangian")
    assert front.oracle == "lagrangian"
    plain = lp_front(cmdp, objectives, unconstrained=unconstrained, oracle="lp")
    assert front.status == plain.status  # two thresholds feasible apart may clash
    if plain.status != "optimal":
        return
    _check_front(cmdp, front, unconstrained, rng)
    assert _support_gap(front.points, plain.points, rng) <= SUPPORT_TOL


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


# ------------------------------------------------------- the fast OLS machinery
def _support_gap(A, B, rng, n=2000):
    """max over random simplex weights of |max_a w·a − max_b w·b|, relative to the range."""
    lo, hi = np.vstack([A, B]).min(axis=0), np.vstack([A, B]).max(axis=0)
    # a range at rounding level (a one-point front found twice) is no range
    sc = np.where(hi - lo > 1e-9 * np.maximum(1.0, np.abs(lo)), hi - lo, 1.0)
    W = rng.dirichlet(np.ones(A.shape[1]), size=n)
    a = (((A - lo) / sc) @ W.T).max(axis=0)
    b = (((B - lo) / sc) @ W.T).max(axis=0)
    return float(np.abs(a - b).max())


@settings(max_examples=8, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    S=st.integers(4, 9),
    d=st.sampled_from([3, 4]),
    unconstrained=st.booleans(),
)
def test_certified_ols_equals_plain_ols(seed, S, d, unconstrained):
    """Certificates and basis restarts change how corners are settled, never the front."""
    rng = np.random.default_rng(seed)
    cmdp = set_binding_thresholds(garnet(S, 3, d=d, n_costs=1, branching=2, rng=rng), 0.5)
    O = np.arange(d) if unconstrained else None
    fast = lp_front(cmdp, O, unconstrained=unconstrained, certify=True)
    plain = lp_front(cmdp, O, unconstrained=unconstrained, certify=False)
    _check_front(cmdp, fast, unconstrained, rng)
    assert _support_gap(fast.points, plain.points, rng) <= SUPPORT_TOL
    assert fast.n_oracle_calls + fast.n_certified >= len(fast.points)


def test_certificates_save_lp_calls_on_a_nondegenerate_cmdp():
    # μ with full support: bases are not degenerate, certificates cover the normal cones
    rng = np.random.default_rng(3)
    cmdp = garnet(12, 4, d=4, n_costs=1, branching=3, rng=rng)
    fast = lp_front(cmdp, np.arange(4), unconstrained=True, certify=True)
    plain = lp_front(cmdp, np.arange(4), unconstrained=True, certify=False)
    assert len(fast.points) > 100
    assert fast.n_certified > 0
    assert fast.n_oracle_calls <= 1.2 * len(fast.points) < plain.n_oracle_calls
    assert _support_gap(fast.points, plain.points, rng) <= SUPPORT_TOL


def test_basis_certificate_is_sound():
    """Where the certificate says the last basis is optimal, the LP agrees (and at the
    weight it was solved for, the certificate holds)."""
    from tabular.exact.lp import WeightedLP

    rng = np.random.default_rng(0)
    for cmdp in (corridor(), set_binding_thresholds(garnet(8, 3, d=3, rng=rng), 0.5)):
        oracle = WeightedLP(cmdp)
        checked = 0
        for _ in range(4):
            w = rng.dirichlet(np.ones(cmdp.d))
            sol = oracle.solve(w)
            cert = oracle.certificate()
            assert cert is not None and cert.D.shape[1] == cmdp.d
            assert float((cert.D @ w).min()) >= -1e-9
            probe = WeightedLP(cmdp)
            for _ in range(40):
                w2 = np.abs(w + 0.05 * rng.normal(size=cmdp.d))
                if np.all(cert.D @ w2 >= 0):
                    checked += 1
                    v = probe.solve(w2).objective
                    assert abs(v - w2 @ sol.values) <= 1e-8 * max(1.0, abs(v))
        assert checked > 0


def test_eps_front_is_within_eps():
    """``tol = ε``: the support function is within ε (rescaled) of the exact front's."""
    rng = np.random.default_rng(5)
    cmdp = set_binding_thresholds(garnet(10, 4, d=4, n_costs=1, rng=rng), 0.5)
    exact = lp_front(cmdp)
    for eps in (1e-3, 1e-5):
        approx = lp_front(cmdp, tol=eps)
        assert len(approx.points) <= len(exact.points)
        assert _support_gap(exact.points, approx.points, rng) <= eps * (1 + 1e-6)
    import pytest

    with pytest.raises(ValueError, match="tol"):
        lp_front(cmdp, tol=0.0)


def test_unconstrained_front_against_all_deterministic_policies():
    """Brute force: the unconstrained front's support function is the max over the A^S
    deterministic policies, and every front point is one of their values."""
    import itertools

    rng = np.random.default_rng(11)
    cmdp = garnet(4, 3, d=3, n_costs=1, branching=2, rng=rng)
    front = lp_front(cmdp, np.arange(3), unconstrained=True)
    values = []
    for acts in itertools.product(range(cmdp.A), repeat=cmdp.S):
        pi = np.zeros((cmdp.S, cmdp.A))
        pi[np.arange(cmdp.S), acts] = 1.0
        values.append(policy_return(cmdp, pi))
    V = np.array(values)
    for p in front.points:
        assert np.min(np.max(np.abs(V - p), axis=1)) <= ACHIEVE_TOL * max(1.0, np.abs(p).max())
    assert _support_gap(front.points, V, rng) <= SUPPORT_TOL


@settings(max_examples=30, deadline=None)
@given(st.lists(st.lists(st.integers(0, 3), min_size=2, max_size=2), min_size=0, max_size=30))
def test_unique_index_brute_force(rows):
    from tabular.exact.fronts import _unique_index

    X = np.array(rows, dtype=float).reshape(-1, 2) * 0.5e-9  # neighbours within 1e-9
    tol = 1e-9
    keep = []
    for i in range(len(X)):
        if not any(np.max(np.abs(X[i] - X[j])) <= tol for j in keep):
            keep.append(i)
    np.testing.assert_array_equal(_unique_index(X, tol), keep)


def test_nearest_neighbour_order_is_a_greedy_tour():
    from tabular.exact.fronts import nearest_neighbour_order

    rng = np.random.default_rng(0)
    W = rng.dirichlet(np.ones(3), size=200)
    order = nearest_neighbour_order(W, np.array([1.0, 0.0, 0.0]))
    assert sorted(order.tolist()) == list(range(200))
    # each step goes to the nearest weight not visited yet (brute force)
    cur, left = np.array([1.0, 0.0, 0.0]), set(range(200))
    for j in order:
        best = min(left, key=lambda i: float(np.sum((W[i] - cur) ** 2)))
        assert np.isclose(np.sum((W[j] - cur) ** 2), np.sum((W[best] - cur) ** 2))
        left.discard(j)
        cur = W[j]
