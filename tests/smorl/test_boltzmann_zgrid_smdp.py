"""Boltzmann/entropy helpers, z grids and SMDP accumulation."""

import math

import numpy as np
import pytest

from smorl.boltzmann import boltzmann, entropy, logsumexp, soft_value, total_variation
from smorl.conventions import costs_from_values, lagrangian_weights, task_dims
from smorl.smdp import SMDPAccumulator, discounted_sum, smdp_target
from smorl.zgrid import product_grid, sample_uniform, simplex_grid


def test_logsumexp_stable():
    x = np.array([1000.0, 1000.0])
    assert logsumexp(x) == pytest.approx(1000.0 + math.log(2))
    assert logsumexp(np.array([-np.inf, 0.0])) == pytest.approx(0.0)
    assert logsumexp(np.array([-1e300, -1e300])) == pytest.approx(-1e300 + math.log(2))


def test_boltzmann_maximises_entropy_regularised_objective():
    rng = np.random.default_rng(1)
    for alpha in (1e-2, 1.0, 1e2):
        q = rng.normal(size=6)
        w = boltzmann(q, alpha)
        best = w @ q + alpha * entropy(w)
        assert best == pytest.approx(soft_value(q, alpha), rel=1e-12, abs=1e-12)
        for _ in range(200):
            p = rng.dirichlet(np.ones(6))
            assert p @ q + alpha * entropy(p) <= best + 1e-12


def test_entropy_and_tv():
    assert entropy(np.full(4, 0.25)) == pytest.approx(math.log(4))
    assert entropy(np.array([1.0, 0.0])) == 0.0
    assert total_variation(np.array([1.0, 0.0]), np.array([0.5, 0.5])) == pytest.approx(0.5)


def test_product_grid_c_order_and_simplex_grid():
    z = product_grid(3, 2)
    # C order: the last dimension varies fastest
    np.testing.assert_allclose(z[:4], [[0, 0], [0, 0.5], [0, 1], [0.5, 0]])
    assert product_grid(4, 4).shape == (256, 4)
    s = simplex_grid(4, 3)
    assert len(s) == math.comb(4 + 2, 2)
    np.testing.assert_allclose(s.sum(axis=1), 1.0)
    u = sample_uniform(np.random.default_rng(0), 5, 3)
    np.testing.assert_array_equal(u, sample_uniform(np.random.default_rng(0), 5, 3))


def test_sign_convention():
    v = np.array([3.0, 1.0, -0.5])
    assert costs_from_values(v, [2]).tolist() == [0.5]
    assert task_dims(3, [2]).tolist() == [0, 1]
    # w·r = w_task·r − λ·c with r_2 = −c
    w = lagrangian_weights(np.array([1.0, 0.0, 0.0]), [2], [2.0])
    r = np.array([1.0, 5.0, -0.25])
    assert w @ r == pytest.approx(1.0 - 2.0 * 0.25)


def test_smdp_accumulator_and_targets():
    acc = SMDPAccumulator(gamma=0.5, d=2)
    for r in ([1.0, 0.0], [1.0, 2.0], [1.0, 4.0]):
        acc.add(np.array(r))
    # 1 + 0.5 + 0.25 = 1.75 ; 0 + 1 + 1 = 2
    np.testing.assert_allclose(acc.ret, [1.75, 2.0])
    assert acc.steps == 3 and acc.discount == 0.125
    np.testing.assert_allclose(discounted_sum(np.array([[1.0, 0], [1, 2], [1, 4]]), 0.5), acc.ret)
    ret = np.array([[1.0], [1.0]])
    nv = np.array([[8.0], [8.0]])
    # truncated (δ=0) after 3 steps bootstraps with γ^3; terminated (δ=1) does not
    y = smdp_target(ret, np.array([3, 3]), np.array([0, 1]), nv, 0.5)
    np.testing.assert_allclose(y[:, 0], [1.0 + 0.125 * 8.0, 1.0])


def test_relabel_keeps_original_first_and_draws_from_store():
    from smorl.relabel import relabel_z

    rng = np.random.default_rng(0)
    zb = np.array([[0.1, 0.2], [0.3, 0.4]])
    store = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    out = relabel_z(rng, zb, store, 4)
    assert out.shape == (2, 5, 2)
    np.testing.assert_array_equal(out[:, 0], zb)
    assert all(any(np.array_equal(e, s) for s in store) for e in out[:, 1:].reshape(-1, 2))
