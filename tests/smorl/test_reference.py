"""The dense references of :mod:`smorl.reference` agree with the fast solvers they check
(and with a brute force over deterministic policies), so a test that uses them compares
two computations that were built independently and agree where both are right."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from smorl import reference
from smorl.zgrid import product_grid
from tabular.exact.options import option_models
from tabular.exact.planning import canonical_option, evaluate_policy
from tabular.gridworld import corridor, garnet

#: agreement of two exact computations in double precision.
EXACT_TOL = 1e-10


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_canonical_option_and_evaluation_match_the_library(seed):
    c = garnet(12, 3, d=3, gamma=0.9, rng=np.random.default_rng(seed))
    P = c.P_dense()
    for z in product_grid(3, c.d):
        pi = reference.canonical_option(P, c.R, c.gamma, z)
        np.testing.assert_array_equal(pi, canonical_option(c, z))
        np.testing.assert_allclose(
            reference.eval_dense(c.R, P, c.gamma, pi), evaluate_policy(c, pi), atol=EXACT_TOL
        )


def test_canonical_option_is_optimal_by_brute_force():
    c = garnet(5, 2, d=2, gamma=0.8, rng=np.random.default_rng(3))
    P = c.P_dense()
    z = np.array([0.7, 0.3])
    best = max(
        (c.mu @ reference.eval_dense(c.R, P, c.gamma, np.eye(c.A)[list(acts)]) @ z)
        for acts in itertools.product(range(c.A), repeat=c.S)
    )
    pi = reference.canonical_option(P, c.R, c.gamma, z)
    assert c.mu @ reference.eval_dense(c.R, P, c.gamma, pi) @ z == pytest.approx(best, abs=1e-12)


@pytest.mark.parametrize("K", [1, 4])
def test_option_models_match_the_sparse_library_models(K):
    c = corridor(length=5, width=3, n_obstacles=1, slip=0.1, gamma=0.9, seed=0)
    Z = product_grid(2, c.d)
    m = option_models(c, Z, K)
    RK, PK = reference.option_models(c.R, c.P_dense(), c.gamma, m.policies[m.option_of_z], K)
    np.testing.assert_allclose(RK, m.RK[m.option_of_z], atol=EXACT_TOL)
    V = np.random.default_rng(0).normal(size=(c.S, 2))
    lib = m.apply_PK(V)[m.option_of_z]
    np.testing.assert_allclose(np.einsum("zst,td->zsd", PK, V), lib, atol=EXACT_TOL)
