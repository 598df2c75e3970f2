"""Tests of the tabular Algorithm 1 (:mod:`tabular.learn.algorithm`):
hand-derived units, then learned vs exact.

Layers: unit checks of the update equations on hand-derived cases; the sampler against
``P``; the low level against value iteration for every ``z`` (random Garnet CMDPs); the
meta-policy learner (Stage 3 on the exact options) against :func:`tabular.exact.meta.solve_meta`
on a small corridor, both backups; seeded-twice determinism; the CLI end to end.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from smorl.boltzmann import boltzmann, entropy
from smorl.pid import PIDConfig
from tabular.exact.meta import solve_meta
from tabular.exact.options import option_models
from tabular.exact.planning import value_iteration
from tabular.gridworld import corridor, garnet
from tabular.learn.algorithm import LearnConfig, cross_check, learn, models_for_policies
from tabular.learn.high import (
    HighLevelConfig,
    MetaTables,
    actor_gradient,
    critic_update,
    new_buffer,
    objective,
)
from tabular.learn.low import LowLevelConfig, tie_probs
from tabular.learn.sim import VecCMDP

# The small corridor of the meta-policy tests: 6x3 cells, 2 obstacles, 32 states, slip 0.2,
# γ = 0.9, goal reward 1, and four scalarizations with four distinct canonical options.
Z_SMALL = np.array([[1, 0, 0, 0], [1, 0, 0, 1], [0, 1, 0, 1], [0, 0, 0, 1.0]])
K_SMALL, ALPHA_SMALL = 3, 0.3


def small_corridor():
    """The corridor with ``b`` half-way between the least cost and the cost at λ = 0."""
    c = corridor(length=6, width=3, n_obstacles=2, slip=0.2, gamma=0.9, threshold=0.0,
                 seed=0, goal_reward=1.0)
    c0 = solve_meta(c, Z_SMALL, K_SMALL, ALPHA_SMALL, lam=0.0).costs[0]
    cmin = solve_meta(c, Z_SMALL, K_SMALL, ALPHA_SMALL, lam=1e4).costs[0]
    return c.with_thresholds([cmin + 0.5 * (c0 - cmin)])


# ----------------------------------------------------------------- units
def test_actor_gradient_matches_finite_differences_and_vanishes_at_boltzmann():
    # F(θ) = Σ ω q + α H(ω), ω = softmax(θ); the gradient is ω (A − ω·A), A = q − α log ω.
    rng = np.random.default_rng(0)
    q = rng.normal(size=(1, 5))
    theta = rng.normal(size=(1, 5))
    alpha = 0.7

    def F(th):
        w = boltzmann(th, 1.0)
        return float(np.sum(w * q) + alpha * entropy(w).sum())

    g = actor_gradient(theta, q, alpha)
    eps = 1e-6
    fd = np.array([(F(theta + eps * np.eye(5)[i]) - F(theta - eps * np.eye(5)[i])) / (2 * eps)
                   for i in range(5)])
    np.testing.assert_allclose(g[0], fd, atol=1e-8)
    # stationary point of Eq. 4 is ω = softmax(q/α) (Eq. 5): θ = q/α + any constant
    np.testing.assert_allclose(actor_gradient(q / alpha + 3.0, q, alpha), 0.0, atol=1e-12)


def test_critic_target_hand_derived_soft_and_paper():
    # One state s=0 → s'=1 after k=2 steps with discounted return r^K; s'=1 has two z's with
    # ω(·|1) = (1/4, 3/4) and ψ(1, ·) = (ψa, ψb), entropy channel h = (0.5, -1).
    # y   = r^K + γ^2 (ω·ψ(1,·))
    # y_h = γ^2 Σ ω (h − α log ω)
    gamma, alpha = 0.9, 0.5
    tables = MetaTables.zeros(2, 2, 2)
    tables.logits[1] = np.log([0.25, 0.75])
    tables.psi[1, 0] = [1.0, -2.0, 0.5]
    tables.psi[1, 1] = [3.0, 0.0, -1.0]
    buf = new_buffer(4, 2)
    buf.add(s=np.array([0]), iz=np.array([1]), ret=np.array([[0.2, -0.1]]),
            steps=np.array([2]), s2=np.array([1]), done=np.array([0.0]))
    w = np.array([0.25, 0.75])
    cfg = HighLevelConfig(critic_batch=1, critic_lr_power=1.0)  # first step η = 1: ψ ← y
    for backup in ("soft", "paper"):
        t = MetaTables(tables.psi.copy(), tables.counts.copy(), tables.logits.copy())
        critic_update(np.random.default_rng(0), t, buf, cfg, gamma, alpha, backup)
        nxt = w[0] * np.array([1.0, -2.0]) + w[1] * np.array([3.0, 0.0])
        y = np.array([0.2, -0.1]) + gamma**2 * nxt
        h = gamma**2 * np.sum(w * (np.array([0.5, -1.0]) - alpha * np.log(w)))
        h = h if backup == "soft" else 0.0
        np.testing.assert_allclose(t.psi[0, 1], [*y, h], atol=1e-12)
    # a terminated option does not bootstrap
    buf2 = new_buffer(4, 2)
    buf2.add(s=np.array([0]), iz=np.array([0]), ret=np.array([[0.2, -0.1]]),
             steps=np.array([2]), s2=np.array([1]), done=np.array([1.0]))
    t = MetaTables(tables.psi.copy(), tables.counts.copy(), tables.logits.copy())
    critic_update(np.random.default_rng(0), t, buf2, cfg, gamma, alpha, "soft")
    np.testing.assert_allclose(t.psi[0, 0], [0.2, -0.1, 0.0], atol=1e-12)


def test_objective_is_eq3_lagrangian():
    # J = w·ψ − λ(ψ_c − b) with ψ_c = −ψ[cost]; soft adds the entropy channel.
    psi = np.array([[[2.0, 0.5, -0.3, 0.7]]])  # d = 3 (+1 channel), cost dim 2
    w = np.array([1.0, 0.0, 0.0])
    lam, b = np.array([4.0]), np.array([0.1])
    J = 2.0 - 4.0 * (0.3 - 0.1)
    assert objective(psi, w, np.array([2]), lam, b, "paper")[0, 0] == pytest.approx(J)
    assert objective(psi, w, np.array([2]), lam, b, "soft")[0, 0] == pytest.approx(J + 0.7)


def test_tie_probs_follow_the_canonical_tie_rule():
    q = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 0.0], [2.0, 1.0, 2.0 - 1e-12]])
    np.testing.assert_allclose(tie_probs(q), [[0.5, 0.5, 0], [1 / 3] * 3, [0.5, 0, 0.5]])


def test_vec_cmdp_samples_follow_P_and_mu():
    c = garnet(5, 2, rng=np.random.default_rng(3))
    env = VecCMDP(c)
    rng = np.random.default_rng(0)
    n = 20_000
    s = np.repeat(np.arange(5), 2 * n)
    a = np.tile(np.repeat(np.arange(2), n), 5)
    s2, r = env.step(rng, s, a)
    emp = np.zeros((10, 5))
    np.add.at(emp, (s * 2 + a, s2), 1.0 / n)
    np.testing.assert_allclose(emp, c.P.toarray(), atol=5 * np.sqrt(0.25 / n))
    np.testing.assert_array_equal(r, c.R[s, a])
    s0 = env.reset(rng, 100_000)
    np.testing.assert_allclose(np.bincount(s0, minlength=5) / 1e5, c.mu, atol=0.01)


def test_models_for_canonical_policies_equal_option_models():
    c = small_corridor()
    exact = option_models(c, Z_SMALL, K_SMALL)
    mine = models_for_policies(c, Z_SMALL, K_SMALL, exact.policies[exact.option_of_z])
    np.testing.assert_array_equal(mine.option_of_z, exact.option_of_z)
    np.testing.assert_allclose(mine.RK, exact.RK, atol=1e-12)
    v = np.random.default_rng(0).normal(size=c.S)
    np.testing.assert_allclose(mine.apply_PK(v), exact.apply_PK(v), atol=1e-12)


# ------------------------------------------------------- learned vs exact
def low_level_errors(seed: int, steps: int = 150_000) -> np.ndarray:
    """Max |z·Q_lo(·,z,·) − Q*_z| / (max Q*_z − min Q*_z) for every z ≠ 0 of the grid."""
    from smorl.zgrid import product_grid

    c = garnet(6, 3, d=3, gamma=0.8, rng=np.random.default_rng(seed))
    Z = product_grid(2, 3)
    cfg = LearnConfig(steps=steps, stage_fractions=(1, 0, 0), n_envs=32, horizon=50,
                      low=LowLevelConfig(batch=256, n_extra=4, epsilon=1.0))
    res = learn(c, Z, cfg, np.random.default_rng(seed))
    sq = res.q_lo.scalar()
    assert np.all(sq[:, 0, :] == 0.0)  # z = 0 scalarises everything to 0, exactly
    errs = []
    for i in range(1, len(Z)):
        q = value_iteration(c, Z[i], tol=1e-12).q
        errs.append(np.abs(sq[:, i, :] - q).max() / (q.max() - q.min()))
    return np.array(errs)


def test_low_level_matches_value_iteration_for_every_z():
    errs = low_level_errors(seed=0)
    print("low-level relative errors per z:", np.round(errs, 4))
    assert errs.max() <= 0.02


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_low_level_matches_value_iteration_more_cmdps(seed):
    errs = low_level_errors(seed=seed)
    print(f"seed {seed} low-level relative errors per z:", np.round(errs, 4))
    assert errs.max() <= 0.02


def meta_run(backup: str, seed: int = 0, steps: int = 300_000):
    c = small_corridor()
    exact = solve_meta(c, Z_SMALL, K_SMALL, ALPHA_SMALL, backup=backup)
    cfg = LearnConfig(K=K_SMALL, alpha=ALPHA_SMALL, backup=backup, steps=steps,
                      low_level="exact", stage_fractions=(0, 0.3, 0.7), n_envs=32, horizon=60,
                      pid=PIDConfig(k_i=50.0))
    res = learn(c, Z_SMALL, cfg, np.random.default_rng(seed), reference_omega=exact.omega)
    return c, exact, res, cross_check(c, res, exact)


@pytest.mark.parametrize("backup", ["soft", "paper"])
def test_meta_policy_matches_exact_on_small_corridor(backup):
    # Stage 3 on the exact options π_z (docs/math.md §4): isolates the meta-policy learner.
    _, exact, res, cc = meta_run(backup)
    print(f"{backup}: TV visits {cc.tv_visits:.4f} occupancy {cc.tv_occupancy:.4f}; "
          f"λ {cc.lam} vs λ* {cc.lam_exact}; cost {cc.costs} (sampled {cc.sampled_costs}) "
          f"vs b {cc.thresholds}")
    assert exact.status == "optimal" and exact.lam[0] > 0  # the constraint binds
    assert cc.tv_visits <= 0.05
    assert cc.tv_occupancy <= 0.05
    assert abs(cc.lam[0] - cc.lam_exact[0]) <= 0.10 * cc.lam_exact[0]
    assert abs(cc.costs[0] - cc.thresholds[0]) <= 0.05 * cc.thresholds[0]
    assert res.history[-1]["tv"] <= 0.05


@pytest.mark.slow
@pytest.mark.parametrize("backup", ["soft", "paper"])
@pytest.mark.parametrize("seed", [1, 2])
def test_meta_policy_matches_exact_other_seeds(backup, seed):
    _, _, _, cc = meta_run(backup, seed=seed)
    assert cc.tv_visits <= 0.05
    assert abs(cc.lam[0] - cc.lam_exact[0]) <= 0.10 * cc.lam_exact[0]
    assert abs(cc.costs[0] - cc.thresholds[0]) <= 0.05 * cc.thresholds[0]


def test_same_seed_twice_is_identical_all_three_stages():
    c = small_corridor()
    cfg = LearnConfig(K=3, alpha=0.3, steps=4_800, n_envs=8, horizon=30,
                      pid=PIDConfig(k_i=30.0))

    def run(seed):
        return learn(c, Z_SMALL, cfg, np.random.default_rng(seed))

    a, b, other = run(7), run(7), run(8)
    assert [h["stage"] for h in a.history] == [1] * 8 + [2] * 4 + [3] * 8
    assert a.history == b.history
    np.testing.assert_array_equal(a.q_lo.q, b.q_lo.q)
    np.testing.assert_array_equal(a.tables.psi, b.tables.psi)
    np.testing.assert_array_equal(a.omega, b.omega)
    np.testing.assert_array_equal(a.lam, b.lam)
    assert not np.array_equal(a.q_lo.q, other.q_lo.q)


def test_stage3_freezes_the_low_level_and_stage2_keeps_lambda_zero():
    c = small_corridor()
    cfg = LearnConfig(K=3, alpha=0.3, steps=2_400, n_envs=4, horizon=30,
                      stage_fractions=(0.5, 0.25, 0.25), pid=PIDConfig(k_i=30.0))
    res = learn(c, Z_SMALL, cfg, np.random.default_rng(0))
    n3 = cfg.stage_rounds()[2]
    assert all(h["lambda"] == [0.0] for h in res.history if h["stage"] < 3)
    assert any(h["lambda"][0] > 0 for h in res.history if h["stage"] == 3)
    # the policies reported for Stage 3 are the greedy policies of the final table
    np.testing.assert_array_equal(res.option_policies, res.q_lo.policies())
    assert res.decision_visits.sum() == n3 * cfg.n_envs * (cfg.horizon // cfg.K)


# -------------------------------------------------------------------- CLI
def test_cli_learn_writes_meta_keys_history_and_plot(tmp_path):
    from smorl.cli import main

    c = small_corridor()
    f = tmp_path / "c.npz"
    c.save(f)
    zf = tmp_path / "z.npy"
    np.save(zf, Z_SMALL)
    out, png = tmp_path / "out.json", tmp_path / "curves.png"
    rc = main(["tabular", "learn", str(f), "--K", "3", "--alpha", "0.3", "--z-file", str(zf),
               "--seed", "1", "--steps", "2400", "--n_envs", "4", "--no-progress",
               "--json", str(out), "--plot", str(png)])
    assert rc == 0
    data = json.loads(out.read_text())
    for k in ("backup", "z", "omega", "lambda", "values", "costs", "entropy", "residual",
              "history", "exact"):
        assert k in data
    assert np.array(data["omega"]).shape == (c.S, len(Z_SMALL))
    np.testing.assert_allclose(np.array(data["omega"]).sum(axis=1), 1.0)
    assert {"step", "stage", "lambda", "cost", "entropy", "tv"} <= set(data["history"][0])
    assert png.stat().st_size > 10_000


def test_cli_learn_infeasible_exits_3_with_min_cost(tmp_path):
    from smorl.cli import main

    c = small_corridor().with_thresholds([0.0])  # no switching policy avoids every slip
    f = tmp_path / "c.npz"
    c.save(f)
    out = tmp_path / "out.json"
    rc = main(["tabular", "learn", str(f), "--K", "3", "--alpha", "0.3", "--zgrid", "2",
               "--seed", "0", "--steps", "2000", "--n_envs", "2", "--low_level", "exact",
               "--no-progress", "--json", str(out)])
    assert rc == 3
    data = json.loads(out.read_text())
    assert data["status"] == "infeasible" and data["min_cost"][0] > 0


def test_cli_learn_bad_input_exits_2(tmp_path, capsys):
    from smorl.cli import main

    c = small_corridor()
    f = tmp_path / "c.npz"
    c.save(f)
    out = tmp_path / "out.json"
    rc = main(["tabular", "learn", str(f), "--K", "3", "--alpha", "0.3", "--zgrid", "2",
               "--seed", "0", "--stage_fractions", "1,2", "--json", str(out)])
    assert rc == 2
    assert "stage_fractions" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_full_three_stages_learned_low_level_matches_exact_over_its_own_options():
    # All three stages with the learned low level. Where π_z has tied actions the learned
    # greedy option picks one of them, so the reference is the exact meta-policy over the
    # learned options (models_for_policies), as the CLI's exact_on_learned_options.
    c = small_corridor()
    cfg = LearnConfig(K=K_SMALL, alpha=ALPHA_SMALL, steps=1_200_000, n_envs=32, horizon=60,
                      stage_fractions=(0.5, 0.1, 0.4), pid=PIDConfig(k_i=50.0),
                      low=LowLevelConfig(epsilon=1.0, batch=256))
    res = learn(c, Z_SMALL, cfg, np.random.default_rng(0))
    mods = models_for_policies(c, Z_SMALL, K_SMALL, res.option_policies)
    own = solve_meta(c, Z_SMALL, K_SMALL, ALPHA_SMALL, models=mods)
    cc = cross_check(c, res, own, exact_models=mods)
    print(f"learned low level: TV {cc.tv_visits:.4f}, λ {cc.lam} vs {cc.lam_exact}, "
          f"cost {cc.costs} vs b {cc.thresholds}")
    assert cc.tv_visits <= 0.05
    assert abs(cc.lam[0] - cc.lam_exact[0]) <= 0.10 * cc.lam_exact[0]
    assert abs(cc.costs[0] - cc.thresholds[0]) <= 0.05 * cc.thresholds[0]


def test_unconstrained_cmdp_runs_without_multipliers(tmp_path):
    from smorl.cli import main

    c = garnet(5, 2, d=2, n_costs=0, rng=np.random.default_rng(0))
    f, out = tmp_path / "c.npz", tmp_path / "out.json"
    c.save(f)
    rc = main(["tabular", "learn", str(f), "--K", "2", "--alpha", "0.5", "--zgrid", "2",
               "--seed", "0", "--steps", "2000", "--n_envs", "4", "--no-progress",
               "--json", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["lambda"] == [] and data["costs"] == []
    assert all(h["lambda"] == [] for h in data["history"])
