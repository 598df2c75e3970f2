"""The exact meta-policy (docs/math.md §6): soft and paper fixed points, λ*, the dual.

The references here are built independently of the library's
:mod:`tabular.exact.options` / :mod:`tabular.exact.meta`:
dense ``P^K_z`` from :func:`tabular.exact.planning.canonical_option`, dense linear solves.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from smorl import reference
from smorl.boltzmann import boltzmann, logsumexp
from smorl.conventions import lagrangian_weights
from smorl.zgrid import product_grid
from tabular.exact.meta import dual, min_cost, paper_solve, soft_solve, solve_meta
from tabular.exact.options import option_models, option_smdp_cmdp
from tabular.exact.planning import canonical_option, policy_iteration
from tabular.gridworld import corridor, garnet


def dense_models(cmdp, Z, K):
    """``(PK (nz,S,S), RK (nz,S,d), P1 (nz,S,S), R1 (nz,S,d))`` with the dense reference."""
    Pd = cmdp.P_dense()
    out = []
    for z in Z:
        pi = canonical_option(cmdp, z)
        out.append((*reference.option_model(Pd, cmdp.R, cmdp.gamma, pi, K),
                    *reference.policy_matrices(Pd, cmdp.R, pi)))
    return tuple(np.stack(x) for x in zip(*out))


def dense_critic(cmdp, PK, RK, omega, K):
    """ψ (S, nz, d) of ω (S, nz) on the SMDP by one dense solve."""
    S = cmdp.S
    gk = cmdp.gamma**K
    Pw = np.einsum("sz,zst->st", omega, PK)
    rw = np.einsum("sz,zsd->sd", omega, RK)
    V = np.linalg.solve(np.eye(S) - gk * Pw, rw)
    return np.transpose(RK + gk * np.einsum("zst,td->zsd", PK, V), (1, 0, 2)), V


@pytest.fixture(scope="module")
def setup():
    c = corridor(length=6, width=3, n_obstacles=2, slip=0.1, gamma=0.9, seed=1)
    Z = product_grid(2, c.d)
    K = 3
    return c, Z, K, dense_models(c, Z, K)


@pytest.mark.parametrize("alpha", [1e-3, 0.3, 1e3])
def test_soft_bellman_equation(setup, alpha):
    c, Z, K, (PK, RK, _, _) = setup
    lam = np.array([2.0])
    sol = solve_meta(c, Z, K, alpha, lam=lam)
    w = lagrangian_weights(c.w_task, c.cost_dims, lam)
    Q = (RK @ w).T + c.gamma**K * np.einsum("zst,t->sz", PK, sol.v)  # (S, nz), dense
    V = alpha * logsumexp(Q / alpha, axis=1)
    assert np.all(np.isfinite(sol.v))
    assert np.max(np.abs(V - sol.v)) <= 1e-9
    np.testing.assert_allclose(sol.q, Q, atol=1e-9)
    np.testing.assert_allclose(sol.omega, boltzmann(Q, alpha, axis=1), atol=1e-8)
    # the entropy is that of ω over the grid
    om = sol.omega
    ent = -np.sum(np.where(om > 0, om * np.log(np.where(om > 0, om, 1)), 0), axis=1)
    np.testing.assert_allclose(sol.entropy, ent, atol=1e-10)


def test_small_alpha_approaches_hard_optimum(setup):
    c, Z, K, _ = setup
    lam = np.array([3.0])
    models = option_models(c, Z, K)
    smdp = option_smdp_cmdp(c, models)
    hard = policy_iteration(smdp, lagrangian_weights(c.w_task, c.cost_dims, lam)).v
    gaps = []
    for alpha in (1.0, 0.1, 0.01, 1e-3):
        v = soft_solve(c, models, alpha, lam).v
        gap = v - hard
        # 0 ≤ V_soft − V_hard ≤ α log(nz) / (1 − γ^K)
        assert gap.min() >= -1e-8
        assert gap.max() <= alpha * np.log(len(Z)) / (1 - c.gamma**K) + 1e-8
        gaps.append(gap.max())
    assert gaps[-1] < 1e-2 * gaps[0]


def test_large_alpha_approaches_uniform(setup):
    c, Z, K, _ = setup
    tv = []
    for alpha in (10.0, 100.0, 1000.0):
        sol = solve_meta(c, Z, K, alpha, lam=np.array([1.0]))
        tv.append(0.5 * np.abs(sol.omega - 1 / len(Z)).sum(axis=1).max())
    assert tv[2] < 0.02 and tv[2] < tv[1] < tv[0]


def test_smdp_values_equal_flat_augmented_evaluation(setup):
    """ψ(s,z) equals the flat value of the hierarchical policy on (s, z, steps-into-option)."""
    c, Z, K, (_, _, P1, R1) = setup
    sol = solve_meta(c, Z, K, 0.5, lam=np.array([1.5]))
    S, nz, d = c.S, len(Z), c.d
    n = K * nz * S

    def ix(k, i, s):
        return (k * nz + i) * S + s

    Paug = np.zeros((n, n))
    raug = np.zeros((n, d))
    for k in range(K):
        for i in range(nz):
            rows = ix(k, i, np.arange(S))
            raug[rows] = R1[i]
            if k < K - 1:
                Paug[np.ix_(rows, ix(k + 1, i, np.arange(S)))] = P1[i]
            else:
                for j in range(nz):  # s' then z' ~ ω(·|s')
                    Paug[np.ix_(rows, ix(0, j, np.arange(S)))] = P1[i] * sol.omega[:, j][None, :]
    Vaug = np.linalg.solve(np.eye(n) - c.gamma * Paug, raug)
    psi_flat = np.stack([Vaug[ix(0, i, np.arange(S))] for i in range(nz)], axis=1)  # (S, nz, d)
    np.testing.assert_allclose(sol.psi, psi_flat, atol=1e-8)
    start = np.einsum("s,sz,szd->d", c.mu, sol.omega, psi_flat)
    np.testing.assert_allclose(sol.values, start, atol=1e-8)


def _binding_threshold(c, Z, K, alpha, lam_ref):
    sol = solve_meta(c, Z, K, alpha, lam=lam_ref)
    return c.with_thresholds(sol.costs)


@pytest.mark.parametrize("K,alpha", [(1, 0.2), (3, 2.0)])
def test_lambda_star_binds(setup, K, alpha):
    c, Z, _, _ = setup
    cb = _binding_threshold(c, Z, K, alpha, np.array([4.0]))
    sol = solve_meta(cb, Z, K, alpha)
    assert sol.status == "optimal"
    assert abs(sol.costs[0] - cb.thresholds[0]) <= 1e-6
    assert sol.lam[0] == pytest.approx(4.0, rel=1e-4)
    # the cost dims' values are the λ search's own evaluation, the others a fresh one:
    # together they are the critic of the returned ω (dense reference)
    PK, RK, _, _ = dense_models(cb, Z, K)
    psi, V = dense_critic(cb, PK, RK, sol.omega, K)
    np.testing.assert_allclose(sol.psi, psi, atol=1e-8)
    np.testing.assert_allclose(sol.state_values, V, atol=1e-8)
    np.testing.assert_allclose(sol.costs, -(cb.mu @ V)[cb.cost_dims], atol=1e-9)


@pytest.mark.parametrize("f,lo,hi", [
    (lambda x: np.exp(-x) - 0.3, 0.0, 16.0),
    (lambda x: 1.0 - x**9, 0.0, 4.0),                    # flat, then steep
    (lambda x: np.where(x < 2.5, 2.5 - x, 0.01 * (2.5 - x)), 0.0, 64.0),  # a kink
    (lambda x: 1e-3 / (1.0 + x) - 1e-4, 0.0, 1e3),       # a long tail
])
def test_bracketed_root(f, lo, hi):
    """The λ* search's root finder: |f| ≤ ftol inside the bracket, in few evaluations,
    never outside ``[lo, hi]`` and never at the known ends."""
    from tabular.exact.meta import _bracketed_root

    seen = []

    def g(x):
        seen.append(x)
        return float(f(x))

    flo, fhi = float(f(lo)), float(f(hi))
    ftol = 1e-10 * max(abs(flo), abs(fhi))
    root = _bracketed_root(g, lo, flo, hi, fhi, ftol)
    assert abs(f(root)) <= ftol
    assert all(lo < x < hi for x in seen)
    assert len(seen) <= 20  # 7–14 here; bisection alone would need about 50


def test_lambda_zero_when_slack(setup):
    c, Z, K, _ = setup
    free = solve_meta(c, Z, K, 0.5, lam=np.zeros(1))
    slack = c.with_thresholds(free.costs + 0.1)
    sol = solve_meta(slack, Z, K, 0.5)
    assert sol.lam[0] == 0.0 and sol.costs[0] < slack.thresholds[0]


def test_dual_derivative_matches_finite_differences(setup):
    c, Z, K, _ = setup
    models = option_models(c, Z, K)
    for lam in (0.5, 3.0):
        g, grad, _ = dual(c, models, 0.4, lam)
        h = 1e-3
        gp, _, _ = dual(c, models, 0.4, lam + h)
        gm, _, _ = dual(c, models, 0.4, lam - h)
        fd = (gp - gm) / (2 * h)
        assert abs(fd - grad[0]) <= 1e-5 * max(1.0, abs(grad[0]))
        # convexity: g lies above its tangent
        assert gp >= g + h * grad[0] - 1e-9 and gm >= g - h * grad[0] - 1e-9


def test_several_constraints_dual():
    c = garnet(10, 3, d=4, n_costs=2, gamma=0.8, rng=np.random.default_rng(7))
    Z = np.random.default_rng(8).random((12, 4))
    K = 2
    cb = _binding_threshold(c, Z, K, 0.3, np.array([1.0, 2.0]))
    sol = solve_meta(cb, Z, K, 0.3)
    assert sol.status == "optimal"
    np.testing.assert_allclose(sol.costs, cb.thresholds, atol=1e-6)
    np.testing.assert_allclose(sol.lam, [1.0, 2.0], rtol=1e-3)


def test_paper_backup_fixed_point(setup):
    c, Z, K, (PK, RK, _, _) = setup
    lam = np.array([1.0])
    models = option_models(c, Z, K)
    sol = paper_solve(c, models, 1.0, lam, tol=1e-10)
    assert sol.converged and sol.residual <= 1e-10
    full = solve_meta(c, Z, K, 1.0, backup="paper", lam=lam)
    psi, _ = dense_critic(c, PK, RK, full.omega, K)
    J = psi @ lagrangian_weights(c.w_task, c.cost_dims, lam)
    np.testing.assert_allclose(full.omega, boltzmann(J, 1.0, axis=1), atol=1e-7)


def test_paper_backup_warns_when_not_converged(setup):
    c, Z, K, _ = setup
    models = option_models(c, Z, K)
    with pytest.warns(RuntimeWarning, match="did not converge"):
        sol = paper_solve(c, models, 0.01, 20.0, max_iter=3)
    assert not sol.converged and sol.residual > 0


def test_infeasible_reports_min_cost(setup):
    c, Z, K, _ = setup
    from tabular.exact.lp import solve_cmdp

    models = option_models(c, Z, K)
    mc = min_cost(c, models)
    zero = c.with_thresholds(np.maximum(mc - 1e-3, 0.0) * 0.5)
    sol = solve_meta(zero, Z, K, 0.5)
    if mc[0] <= 0:
        pytest.skip("a cost-free switching policy exists on this instance")
    assert sol.status == "infeasible"
    np.testing.assert_allclose(sol.min_cost, mc)
    lp = solve_cmdp(option_smdp_cmdp(zero, models))
    assert lp.status == "infeasible"
    np.testing.assert_allclose(lp.min_cost, mc, atol=1e-8)


def test_soft_meta_cost_matches_dense_evaluation(setup):
    c, Z, K, (PK, RK, _, _) = setup
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sol = solve_meta(c, Z, K, 0.7, lam=np.array([0.5]))
    psi, V = dense_critic(c, PK, RK, sol.omega, K)
    np.testing.assert_allclose(sol.psi, psi, atol=1e-8)
    np.testing.assert_allclose(sol.costs, -(c.mu @ V)[c.cost_dims], atol=1e-9)
