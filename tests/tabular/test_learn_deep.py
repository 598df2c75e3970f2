"""The Gymnasium env of a TabularCMDP and the exact side of the deep cross-check."""

from __future__ import annotations

import numpy as np
import pytest

from smorl.zgrid import product_grid, product_grid_cell_volume
from tabular.gridworld import corridor, garnet
from tabular.gym_env import TabularCMDPEnv
from tabular.learn import omega_per_option
from tabular.learn_deep import cell_index, soft_objective
from tabular.meta import solve_meta
from tabular.options import option_models


@pytest.mark.filterwarnings("ignore::UserWarning:gymnasium.utils.passive_env_checker")
def test_env_passes_check_env_and_samples_P():
    from gymnasium.utils.env_checker import check_env

    c = garnet(4, 2, d=2, rng=np.random.default_rng(0))
    env = TabularCMDPEnv(c, horizon=7)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs.sum() == 1.0 and obs[info["state"]] == 1.0
    counts = np.zeros(4)
    n = 20_000
    for _ in range(n):
        env.reset()
        s0 = env.state
        if s0 != 1:
            continue
        _, r, term, trunc, info = env.step(0)
        counts[info["state"]] += 1
        np.testing.assert_array_equal(r, c.R[1, 0])
        assert not term and not trunc
    p = counts / counts.sum()
    np.testing.assert_allclose(p, c.P_dense()[1, 0], atol=5 * np.sqrt(0.25 / counts.sum()))


def test_env_reward_terms_add_up_and_truncates():
    c = corridor(length=6, width=3, n_obstacles=2, slip=0.2, gamma=0.9, seed=0)
    env = TabularCMDPEnv(c, horizon=5)
    env.reset(seed=0)
    for t in range(5):
        _, r, term, trunc, info = env.step(3)
        np.testing.assert_allclose([info[n] for n in c.reward_names], r)
        np.testing.assert_allclose(info["cost"], -r[c.cost_dims])
        assert not term
        assert trunc == (t == 4)


def test_cell_index_partitions_the_cube_in_c_order():
    n, d = 3, 2
    z = np.array([[0.0, 0.0], [0.34, 0.0], [0.0, 0.99], [1.0, 1.0], [0.5, 0.7]])
    # cells of side 1/3: ⌊z·3⌋ clipped to 2; C order over (i, j) → 3·i + j
    np.testing.assert_array_equal(cell_index(z, n), [0, 3, 2, 8, 5])
    # the grid point of each cell lies in its cell: product_grid(n, d)[k] ↦ k
    np.testing.assert_array_equal(cell_index(product_grid(n, d), n), np.arange(n**d))


@pytest.mark.parametrize("backup", ["soft"])
def test_exact_soft_objective_is_grid_value_plus_entropy_correction(backup):
    # F* = μ·V_λ^grid + α log Δ/(1 − γ^K): with H = H_grid + log Δ per decision the soft
    # objective of ω* is the grid's soft value plus the constant per-decision correction.
    c = corridor(length=6, width=3, n_obstacles=2, slip=0.2, gamma=0.9, seed=0,
                 goal_reward=1.0, threshold=0.04)
    n, K, alpha = 2, 3, 0.3
    Z = product_grid(n, c.d)
    models = option_models(c, Z, K)
    sol = solve_meta(c, Z, K, alpha, backup=backup)
    log_delta = np.log(product_grid_cell_volume(n, c.d))
    obj, values, _ = soft_objective(
        c, models, omega_per_option(sol.omega, models.option_of_z, models.n_options),
        sol.lam, sol.entropy + log_delta, alpha)
    expected = c.mu @ sol.v + alpha * log_delta / (1.0 - models.discount)
    assert obj == pytest.approx(expected, rel=1e-7, abs=1e-7)
    np.testing.assert_allclose(values, sol.values, atol=1e-8)
