"""The Gymnasium env of a TabularCMDP (index and distribution actions)."""

from __future__ import annotations

import numpy as np
import pytest

from tabular.gridworld import corridor, garnet
from tabular.gym_env import TabularCMDPEnv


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


def test_distribution_actions_sample_the_given_policy_and_replay_exactly():
    c = garnet(3, 3, d=2, rng=np.random.default_rng(1))
    env = TabularCMDPEnv(c, horizon=10_000, action_mode="distribution")
    p = np.array([0.2, 0.5, 0.3])
    env.reset(seed=0)
    states = []
    for _ in range(3000):
        states.append(env.state)
        _, r, *_ = env.step(p)
    # the expected reward of the mixture: mean of R[s, a] over a ~ p matches the draws
    env.reset(seed=0)
    a_hist = np.zeros(3)
    for _ in range(3000):
        s = env.state
        _, r, *_ = env.step(p)
        a_hist[np.argmin(np.abs(c.R[s] - r).sum(1))] += 1
    np.testing.assert_allclose(a_hist / a_hist.sum(), p, atol=0.04)
    # same seed, same vectors: the same trajectory (what exact resumption relies on)
    env.reset(seed=0)
    again = []
    for _ in range(3000):
        again.append(env.state)
        env.step(p)
    assert again == states
    with pytest.raises(ValueError):
        env.step(np.array([0.5, 0.6, 0.1]))


def test_snapshot_restores_state_step_count_and_random_stream():
    c = corridor(length=6, width=3, n_obstacles=2, slip=0.2, gamma=0.9, seed=0)
    env = TabularCMDPEnv(c, horizon=8, action_mode="distribution")
    env.reset(seed=4)
    p = np.full(c.A, 1.0 / c.A)
    for _ in range(3):
        env.step(p)
    snap = env.get_state()

    def run(n):
        out = [env.step(p) for _ in range(n)]
        return [(info["state"], r.tolist(), trunc) for _, r, _, trunc, info in out]

    first = run(5)  # reaches the horizon: the step count is part of the snapshot
    assert first[-1][2] and not first[0][2]
    env.set_state(snap)
    assert run(5) == first
    env.set_state(snap)
    env.step(p)  # the snapshot is a copy: stepping on leaves it intact
    env.set_state(snap)
    assert run(5) == first
    assert len({s for s, _, _ in first}) > 1  # the check sees transitions, not one state
