"""Planning: exact evaluation vs iterative evaluation, VI vs PI vs brute force, options."""

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tabular.exact.planning import (
    TIE_TOL,
    canonical_option,
    evaluate_policy,
    occupancy,
    policy_iteration,
    policy_return,
    reward_vector,
    transition_matrix,
    value_iteration,
)
from tabular.gridworld import corridor, garnet

#: Agreement of two exact computations (direct solve vs long iteration).
EXACT_TOL = 1e-8


def iterative_evaluation(cmdp, pi, sweeps=3000):
    """Independent: V ← R_π + γ P_π V by dense iteration."""
    P = cmdp.P_dense()
    Ppi = np.einsum("sa,sat->st", pi, P)
    Rpi = np.einsum("sa,sad->sd", pi, cmdp.R)
    V = np.zeros((cmdp.S, cmdp.d))
    for _ in range(sweeps):
        V = Rpi + cmdp.gamma * Ppi @ V
    return V


@given(st.integers(0, 10_000))
def test_evaluation_occupancy_consistency(seed):
    rng = np.random.default_rng(seed)
    c = garnet(8, 3, d=3, n_costs=1, gamma=0.8, rng=rng)
    pi = rng.dirichlet(np.ones(3), size=8)
    V = evaluate_policy(c, pi)
    np.testing.assert_allclose(V, iterative_evaluation(c, pi), atol=EXACT_TOL)
    x = occupancy(c, pi)
    assert x.sum() == pytest.approx(1 / (1 - c.gamma))
    # μ·V = Σ x R  (the LP objective identity)
    np.testing.assert_allclose(c.mu @ V, np.einsum("sa,sad->d", x, c.R), atol=EXACT_TOL)
    # flow constraints of docs/math.md §2: Σ_a x[s',a] − γ Σ P x = μ
    flow = x.sum(1) - c.gamma * (c.P.T @ x.ravel())
    np.testing.assert_allclose(flow, c.mu, atol=EXACT_TOL)


def test_brute_force_vi_pi_agree():
    rng = np.random.default_rng(7)
    c = garnet(5, 3, d=2, n_costs=0, gamma=0.9, rng=rng)
    w = np.array([1.0, 0.3])
    best = -np.inf
    for acts in itertools.product(range(3), repeat=5):
        best = max(best, float(policy_return(c, np.array(acts)) @ w))
    pi = policy_iteration(c, w)
    vi = value_iteration(c, w, tol=1e-11)
    assert c.mu @ pi.v == pytest.approx(best, abs=1e-9)
    np.testing.assert_allclose(vi.v, pi.v, atol=1e-9)
    np.testing.assert_allclose(pi.q.max(1), pi.v, atol=1e-9)  # Bellman optimality


def test_canonical_option_ties_and_zero():
    c = corridor()
    u = canonical_option(c, np.zeros(c.d))
    np.testing.assert_allclose(u, 1 / c.A)
    # without slip, z = collision only: staying never collides, so it is optimal everywhere
    # and the option collides never; moves into obstacle cells are never in the support
    c0 = corridor(slip=0.0)
    pi = canonical_option(c0, np.array([0.0, 0.0, 0.0, 1.0]))
    assert np.all(pi[:, 4] > 0)
    np.testing.assert_allclose(evaluate_policy(c0, pi)[:, 3], 0.0, atol=1e-12)
    assert np.all(pi[c0.R[:, :, 3] < 0] == 0)
    # every action in the support is optimal within the tie tolerance
    res = policy_iteration(c, np.array([1.0, 0.2, 0.1, 1.0]))
    opt = canonical_option(c, np.array([1.0, 0.2, 0.1, 1.0]))
    qmax = res.q.max(1, keepdims=True)
    assert np.all(
        res.q[opt > 0] >= (qmax - TIE_TOL * np.maximum(1, abs(qmax)))[np.nonzero(opt > 0)[0], 0]
    )


def test_transition_matrix_rows_and_reward_vector():
    c = corridor(slip=0.2)
    pi = np.full((c.S, c.A), 0.2)
    Ppi = transition_matrix(c, pi)
    np.testing.assert_allclose(np.asarray(Ppi.sum(1)).ravel(), 1.0)
    np.testing.assert_allclose(reward_vector(c, pi), c.R.mean(axis=1))
