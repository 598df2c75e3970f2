"""OptionEnv: discounted K-step returns, steps executed, termination vs truncation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import TimeLimit

from continuous.option_env import OptionEnv


class Counter(gym.Env):
    """Step t (1-based) gives reward [1, t]; terminates after ``term_at`` steps if set.

    Actions are discrete (a gridworld-like low level returning ints)."""

    def __init__(self, term_at=None):
        self.term_at = term_at
        self.observation_space = gym.spaces.Discrete(100)
        self.action_space = gym.spaces.Discrete(3)
        self.reward_space = gym.spaces.Box(-np.inf, np.inf, (2,))
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return 0, {}

    def step(self, action):
        assert action in (0, 1, 2)
        self.t += 1
        return self.t, np.array([1.0, float(self.t)]), self.t == self.term_at, False, {}


def test_full_option_then_early_termination():
    seen = []
    env = OptionEnv(Counter(term_at=3), lambda obs, z: int(z[0] > 0.5), K=2, gamma=0.5,
                    on_step=lambda rec: seen.append((rec.obs, rec.action, rec.next_obs)))
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.array([1.0, 0.0]))
    # steps 1, 2: [1,1] + 0.5·[1,2] = [1.5, 2]
    assert obs == 2 and info["steps"] == 2 and not term and not trunc
    np.testing.assert_allclose(r, [1.5, 2.0])
    np.testing.assert_allclose(info["undiscounted"], [2.0, 3.0])
    assert info["discount"] == 0.25
    obs, r, term, trunc, info = env.step(np.array([0.0, 0.0]))
    # step 3 terminates the episode after 1 of K=2 steps: return [1, 3], δ = 1
    assert obs == 3 and info["steps"] == 1 and term and not trunc
    np.testing.assert_allclose(r, [1.0, 3.0])
    assert [a for _, a, _ in seen] == [1, 1, 0] and [o for o, _, _ in seen] == [0, 1, 2]


def test_truncation_inside_option():
    env = OptionEnv(TimeLimit(Counter(), max_episode_steps=3), lambda o, z: 0, K=5, gamma=0.5)
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.zeros(2))
    # 3 steps then truncation: [1+0.5+0.25, 1+0.5·2+0.25·3] = [1.75, 2.75]
    assert info["steps"] == 3 and trunc and not term and obs == 3
    np.testing.assert_allclose(r, [1.75, 2.75])
    assert env.action_space.shape == (2,)


def test_probe_is_the_option_that_would_have_run_and_leaves_the_env_as_it_was():
    from continuous.testing import FULL_ID

    env = gym.make(FULL_ID, disable_env_checker=True)
    low = lambda obs, z: np.array([2.0 * z[0] - 1.0, 2.0 * z[1] - 1.0])  # noqa: E731
    oe = OptionEnv(env, low, K=7, gamma=0.9, d=4)
    assert oe.can_probe()
    oe.reset(seed=5)
    oe.step(np.array([0.9, 0.5, 0.5, 0.5]))
    z = np.array([0.2, 0.8, 0.5, 0.5])
    p_obs, p_ret, p_term, p_k = oe.probe(z)
    p2 = oe.probe(z)  # probing twice gives the same answer: the env was put back
    np.testing.assert_array_equal(p2[0], p_obs)
    np.testing.assert_array_equal(p2[1], p_ret)
    obs, ret, term, _, info = oe.step(z)  # the real option from the same state
    np.testing.assert_array_equal(obs, p_obs)
    np.testing.assert_array_equal(ret, p_ret)
    assert (term, info["steps"]) == (p_term, p_k)
    assert not OptionEnv(Counter(), lambda o, z: 0, K=2, gamma=1.0).can_probe()
