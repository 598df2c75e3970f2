"""Option models (docs/math.md §5) against dense, independently built K-step models."""

from __future__ import annotations

import numpy as np
import pytest

from smorl import reference
from smorl.zgrid import product_grid
from tabular.exact.options import option_models, option_policies, option_smdp_cmdp
from tabular.exact.planning import canonical_option
from tabular.gridworld import corridor, garnet


def dense_option(cmdp, z, K):
    """(P^K_z, R^K_z) of the library's canonical option by the dense reference model."""
    return reference.option_model(cmdp.P_dense(), cmdp.R, cmdp.gamma, canonical_option(cmdp, z), K)


@pytest.fixture(scope="module")
def small_corridor():
    return corridor(length=6, width=3, n_obstacles=2, slip=0.1, gamma=0.9, seed=1)


@pytest.mark.parametrize("K", [1, 3])
def test_models_match_dense(small_corridor, K):
    c = small_corridor
    Z = product_grid(2, c.d)
    m = option_models(c, Z, K)
    rng = np.random.default_rng(0)
    V = rng.normal(size=(c.S, 2))
    PKV = m.apply_PK(V)
    stacked = m.PK_stacked().toarray()
    for i, z in enumerate(Z):
        PK, RK = dense_option(c, z, K)
        u = m.option_of_z[i]
        np.testing.assert_allclose(m.policy_of_z(i), canonical_option(c, z), atol=0)
        np.testing.assert_allclose(m.RK[u], RK, atol=1e-12)
        np.testing.assert_allclose(PKV[u], PK @ V, atol=1e-12)
        np.testing.assert_allclose(m.PK(u).toarray(), PK, atol=1e-12)
        np.testing.assert_allclose(stacked[u * c.S:(u + 1) * c.S], PK, atol=1e-12)
    # the adjoint: <Y, P^K V> = <Σ_u (P^K_u)^T Y_u, V>
    Y = rng.normal(size=(m.n_options, c.S))
    lhs = np.sum(Y * m.apply_PK(V[:, 0]))
    assert abs(lhs - m.apply_PK_T(Y) @ V[:, 0]) < 1e-10


def test_dedup_and_cache(small_corridor):
    c = small_corridor
    Z = np.vstack([product_grid(2, c.d), 0.5 * product_grid(2, c.d)])  # z and z/2: same options
    opts = option_policies(c, Z)
    n = len(Z) // 2
    np.testing.assert_array_equal(opts.option_of_z[:n], opts.option_of_z[n:])
    assert opts.policies.shape[0] == len(np.unique(opts.option_of_z))
    assert option_policies(c, Z) is opts
    assert option_models(c, Z, 2) is option_models(c, Z, 2)
    assert option_models(c, Z, 2) is not option_models(c, Z, 3)


def test_options_on_garnet_match_canonical():
    c = garnet(12, 3, d=3, n_costs=1, rng=np.random.default_rng(3))
    Z = np.random.default_rng(4).random((15, 3))
    Z[0] = 0.0
    opts = option_policies(c, Z)
    for i, z in enumerate(Z):
        np.testing.assert_allclose(opts.policies[opts.option_of_z[i]], canonical_option(c, z),
                                   atol=0)


def test_smdp_cmdp(small_corridor):
    c = small_corridor
    Z = product_grid(2, c.d)
    m = option_models(c, Z, 3)
    smdp = option_smdp_cmdp(c, m)
    assert m.n_options == smdp.A and smdp.S == c.S
    assert smdp.gamma == pytest.approx(c.gamma**3)
    for u in range(m.n_options):
        np.testing.assert_allclose(smdp.P_dense()[:, u, :], m.PK(u).toarray(), atol=1e-14)
        np.testing.assert_allclose(smdp.R[:, u, :], m.RK[u], atol=1e-14)
