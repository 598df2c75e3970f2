"""The vector-reward LQR env and its closed-form answers; the LQR known-answer check."""

from __future__ import annotations

import numpy as np
import pytest

from continuous.crosscheck.lqr import GAMMA, HELD_OUT_Z, evaluate_low_level, rollout_returns
from continuous.envs.lqr import VectorLQREnv, discounted_lqr


def test_riccati_solution_matches_value_iteration():
    # independent: iterate the discounted Bellman (Riccati) map from P = 0 to convergence
    env = VectorLQREnv()
    for z in HELD_OUT_Z:
        Q, R = env.weighted(z)
        A, B = env.A, env.B
        P = np.zeros_like(Q)
        for _ in range(5000):
            G = R + GAMMA * B.T @ P @ B
            P = Q + GAMMA * A.T @ P @ A - GAMMA**2 * A.T @ P @ B @ np.linalg.solve(G, B.T @ P @ A)
        sol = discounted_lqr(A, B, Q, R, GAMMA)
        np.testing.assert_allclose(sol.P, P, rtol=1e-9, atol=1e-12)


def _held_out_optima(seed: int, n_starts: int):
    """``(env, rng, x0, z, optimum)`` for every held-out ``z`` (one env, one start batch)."""
    env = VectorLQREnv()
    rng = np.random.default_rng(seed)
    x0 = env.sample_starts(rng, n_starts)
    for z in HELD_OUT_Z:
        yield env, rng, x0, z, env.optimum(z, GAMMA)


def test_channel_values_add_up_to_the_optimum_and_match_rollouts():
    for env, _, x0, z, opt in _held_out_optima(0, 16):
        M = env.channel_values(opt.K, GAMMA)
        # z·V_i = V_z: the channels of the optimal policy add up to −xᵀP_z x
        np.testing.assert_allclose(np.tensordot(z, M, 1), opt.P, rtol=1e-9, atol=1e-12)
        G = rollout_returns(env, lambda x, _z, K=opt.K: -x @ K.T, x0, z, GAMMA)
        np.testing.assert_allclose(G, -np.einsum("ni,kij,nj->nk", x0, M, x0), rtol=1e-6,
                                   atol=1e-9)


def test_optimum_beats_perturbed_gains():
    # the LQR gain is optimal: any perturbation of K costs more from every start state
    for env, rng, x0, z, opt in _held_out_optima(1, 64):
        best = np.einsum("ni,ij,nj->n", x0, opt.P, x0)
        for _ in range(5):
            K = opt.K + 0.05 * rng.standard_normal(opt.K.shape)
            M = np.tensordot(z, env.channel_values(K, GAMMA), 1)
            assert np.all(np.einsum("ni,ij,nj->n", x0, M, x0) >= best - 1e-10)


def test_optimal_actions_and_states_stay_inside_bounds():
    # the optimum is an interior one: no clipping of actions, no terminal boundary touched
    env = VectorLQREnv()
    corners = np.array([[p, v] for p in (-1.0, 1.0) for v in (-0.5, 0.5)])
    zs = np.vstack([HELD_OUT_Z, np.random.default_rng(2).uniform(0, 1, (200, 3))])
    for z in zs:
        K = env.optimum(z, GAMMA).K
        x = corners.copy()
        for _ in range(200):
            u = -x @ K.T
            assert np.abs(u).max() < env.u_max
            x = x @ env.A.T + u @ env.B.T
            assert np.abs(x).max() < env.bound


def test_env_step_rewards_terminal_and_truncation():
    env = VectorLQREnv(horizon=7)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2,) and env.reward_space.shape == (3,)
    x = env._x.copy()
    o2, r, term, trunc, info = env.step(np.array([0.5], np.float32))
    u = np.array([0.5])
    np.testing.assert_allclose(r, env.rewards(x, u), rtol=1e-6)
    np.testing.assert_allclose(o2, env.A @ x + env.B @ u, rtol=1e-6)
    np.testing.assert_allclose([info[k] for k in ("position", "velocity", "effort")], r)
    assert not term and not trunc
    for _ in range(6):
        *_, term, trunc, _ = env.step(np.zeros(1, np.float32))
    assert trunc and not term
    # leaving the box terminates, with the hand-over value as terminal reward
    env.reset(seed=1)
    env._x = np.array([2.99, 2.0])
    x = env._x.copy()
    _, r, term, _, _ = env.step(np.array([3.0], np.float32))
    x2 = env.A @ x + env.B @ np.array([3.0])
    assert term
    np.testing.assert_allclose(
        r, env.rewards(x, np.array([3.0])) - np.einsum("i,kij,j->k", x2, env.M_ref, x2),
        rtol=1e-5)


def test_terminal_value_never_beats_continuing_optimally():
    # z·(−x'ᵀ M_ref x') = V_z^{K_ref}(x') ≤ V*_z(x') for every z and x'
    env = VectorLQREnv()
    rng = np.random.default_rng(3)
    xs = rng.uniform(-4, 4, (100, 2))
    for z in np.vstack([HELD_OUT_Z, rng.uniform(0.01, 1, (50, 3))]):
        P = env.optimum(z, GAMMA).P
        hand = np.einsum("ni,ij,nj->n", xs, np.tensordot(z, env.M_ref, 1), xs)
        opt = np.einsum("ni,ij,nj->n", xs, P, xs)
        assert np.all(hand >= opt - 1e-9)


def test_evaluate_low_level_on_the_exact_policy_reports_ratio_one():
    # feed the evaluation an 'actor' that is the exact optimum per z and a 'critic' that is
    # the exact per-channel value: every error must be ~0 and the ratio 1
    import torch

    env = VectorLQREnv()
    K = {tuple(z): env.optimum(z, GAMMA).K for z in HELD_OUT_Z}
    M = {k: env.channel_values(v, GAMMA) for k, v in K.items()}

    class Actor:
        def __call__(self, x):
            obs, z = x[:, :2].double().numpy(), x[:, 2:5].double().numpy()
            key = tuple(z[0].astype(float).round(6))
            Kz = next(v for k, v in K.items() if np.allclose(k, key))
            u = -obs @ Kz.T / env.u_max
            return torch.as_tensor(np.arctanh(np.clip(u, -0.999999, 0.999999))).float()[None]

    class Critic:
        def __call__(self, x):
            obs, z = x[:, :2].double().numpy(), x[:, 2:5].double().numpy()
            Mz = next(v for k, v in M.items() if np.allclose(k, z[0]))
            vals = -np.einsum("ni,kij,nj->nk", obs, Mz, obs)
            return torch.as_tensor(np.stack([vals, vals])).float()

    class State:
        actor, critic = Actor(), Critic()

    res = evaluate_low_level(State(), env, n_starts=32)
    np.testing.assert_allclose(res["return_ratio"], 1.0, atol=1e-4)
    assert res["critic_error"].max() < 1e-4 and res["channel_error"].max() < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_slow_td3_reaches_the_lqr_optimum(seed):
    # every target asserted (256×256, twins' mean target, episodes of 10, arcsine z, no
    # target smoothing, 60 000 steps). Measured: return ratio ≥ 0.999 / 0.994 / 0.997,
    # critic ≤ 4.3 / 3.2 / 2.0 %, worst channel 8.4 / 5.1 / 5.8 % (seeds 0 / 1 / 2); at
    # 40 000 steps seeds 1 / 2 missed the channel target (10.6 / 10.1 %)
    from continuous.crosscheck.lqr import THRESHOLDS, format_check, run_lqr_check

    res = run_lqr_check(seed=seed)
    print(format_check(res))
    assert res.return_ratio.min() >= THRESHOLDS["return_ratio"], format_check(res)
    assert res.passed(), format_check(res)


@pytest.mark.slow
def test_slow_relabeling_helps_at_the_same_budget():
    # measured at 40 000 steps (seed 0, the check's settings): mean ratio 0.9987 with
    # relabeling vs 0.9963 without (worst 0.996 vs 0.985), critic error 1.0 vs 2.7 % on
    # average; before arcsine z and zero target smoothing 0.997 vs 0.993 (worst 0.996 vs
    # 0.988); with the twin-min target and episodes of 50 it was 0.994 vs 0.610 (two z at
    # 0.04-0.05), and at 64×64 over seeds 0-2 0.987 vs 0.973
    from continuous.crosscheck.lqr import ABLATION_STEPS, run_lqr_check

    on = run_lqr_check(ABLATION_STEPS, seed=0)
    off = run_lqr_check(ABLATION_STEPS, seed=0, n_relabel=0)
    assert on.return_ratio.mean() > off.return_ratio.mean()
    assert on.return_ratio.min() > off.return_ratio.min()


#: The quick run (make test): 10 k Stage-1 steps, no relabeling (half the update cost).
#: Loose thresholds, measured on seed 0 (see the test); a z-blind low level fails them.
QUICK_STEPS = 10_000
QUICK_RATIO = 0.90  # mean over the held-out z (measured 0.951; z-blind learner 0.821)
QUICK_HARD = 0.85  # at z = (.05, 1, .05) (measured 0.909; z-blind learner 0.626, the best
#                    z-blind gain 0.669)


def _quick(monkeypatch=None, blind=False):
    from continuous.crosscheck.lqr import run_lqr_check

    if blind:  # break the z-conditioning: every network sees z = 0
        import continuous.td3 as td3

        orig_p, orig_c = td3.policy, td3.critic_values
        monkeypatch.setattr(td3, "policy", lambda a, o, z: orig_p(a, o, z * 0.0))
        monkeypatch.setattr(td3, "critic_values",
                            lambda c, o, z, a, **kw: orig_c(c, o, z * 0.0, a, **kw))
    return run_lqr_check(QUICK_STEPS, seed=0, n_relabel=0, hidden=(64, 64))


def test_quick_td3_beats_the_z_blind_optimum_and_a_z_blind_learner_fails(monkeypatch):
    # where z moves the optimum most, a z-conditioned low level must beat the best z-blind
    # linear gain; a learner whose networks ignore z cannot
    res = _quick()
    print("quick LQR:", np.round(res.return_ratio, 3), np.round(res.cost_learned, 3))
    hard = 1  # z = (.05, 1, .05): the best z-blind linear gain reaches 0.67 of the optimum
    assert res.return_ratio[hard] >= QUICK_HARD and res.return_ratio.mean() >= QUICK_RATIO, res
    bad = _quick(monkeypatch, blind=True)
    print("z-blind LQR:", np.round(bad.return_ratio, 3), np.round(bad.cost_learned, 3))
    assert bad.return_ratio[hard] < QUICK_HARD or bad.return_ratio.mean() < QUICK_RATIO, bad


def test_crosscheck_cli_writes_json_and_fails_an_untrained_low_level(tmp_path, capsys):
    # 300 steps are all random actions (learning_starts = 300): the check must report FAIL,
    # exit 1, and still write every number; bad input exits 2 with one line
    import json

    from smorl.cli import main

    out = tmp_path / "lqr.json"
    png = tmp_path / "lqr.png"
    assert main(["continuous", "crosscheck", "lqr", "--steps", "300", "--json", str(out),
                 "--set", "td3.target=mean", "--set", "env_kwargs=horizon=7",
                 "--plot", str(png)]) == 1
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the figure, even for a failed run
    data = json.loads(out.read_text())
    assert data["check"] == "lqr" and data["passed"] is False
    assert data["runs"][0]["target"] == "mean"  # --set reached the training run
    assert data["runs"][0]["horizon"] == 7  # and the env it trains on
    # the check's own settings are recorded with the numbers
    assert data["runs"][0]["z_sampling"] == "arcsine" and data["runs"][0]["policy_noise"] == 0
    assert len(data["runs"][0]["return_ratio"]) == len(HELD_OUT_Z)
    assert "FAIL" in capsys.readouterr().err
    assert main(["continuous", "crosscheck", "meta", "--backup", "hard"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--backup" in err[0]
    assert main(["continuous", "crosscheck", "lqr", "--steps", "0"]) == 2
    for bad in ("td3.target", "td3.nope=1", "td3.target=max", "meta.actor_q=max"):
        capsys.readouterr()
        assert main(["continuous", "crosscheck", "lqr", "--steps", "300", "--set", bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and bad.split("=")[0] in err[0], (bad, err)
