"""The corridor gridworld against hand-derived transitions and rewards."""

import numpy as np
import pytest

from tabular.gridworld import corridor, corridor_layout, corridor_of_size, garnet

UP, DOWN, LEFT, RIGHT, STAY = range(5)


def state(c, x, y, g):
    xy, goal = c.extras["state_xy"], c.extras["state_goal"]
    return int(np.nonzero((xy[:, 0] == x) & (xy[:, 1] == y) & (goal == g))[0][0])


def test_deterministic_corridor_hand_derived():
    # 5 x 2 corridor, one obstacle at (2, 1), no slip.
    layout = np.zeros((2, 5), dtype=int)
    layout[1, 2] = 1
    c = corridor(length=5, width=2, slip=0.0, gamma=0.9, goal_reward=7.0, layout=layout)
    P = c.P_dense()
    assert c.S == 2 * 9 and c.A == 5
    # start: left column heading right
    assert c.mu[state(c, 0, 0, 1)] == 0.5 and c.mu[state(c, 0, 1, 1)] == 0.5
    # moving right from (1,1): bumps the obstacle at (2,1) → stays, collision −1, energy −1
    s = state(c, 1, 1, 1)
    assert P[s, RIGHT, s] == 1.0
    np.testing.assert_allclose(c.R[s, RIGHT], [0.0, 0.0, -1.0, -1.0])
    # moving right from (1,0): distance to right column 3 → 2, progress +1
    s = state(c, 1, 0, 1)
    assert P[s, RIGHT, state(c, 2, 0, 1)] == 1.0
    np.testing.assert_allclose(c.R[s, RIGHT], [0.0, 1.0, -1.0, 0.0])
    # up from (1,0) to (1,1): shortest path to x=4 from (1,1) is 4 (around the obstacle) vs 3
    np.testing.assert_allclose(c.R[s, UP], [0.0, -1.0, -1.0, 0.0])
    # wall: down from (1,0) stays, no collision; stay costs no energy
    assert P[s, DOWN, s] == 1.0
    np.testing.assert_allclose(c.R[s, DOWN], [0.0, 0.0, -1.0, 0.0])
    np.testing.assert_allclose(c.R[s, STAY], 0.0)
    # reaching the right column: goal reward and the goal flips to the left end
    s = state(c, 3, 0, 1)
    assert P[s, RIGHT, state(c, 4, 0, 0)] == 1.0
    np.testing.assert_allclose(c.R[s, RIGHT], [7.0, 1.0, -1.0, 0.0])


def test_slip_is_an_expectation_over_uniform_actions():
    layout = np.zeros((1, 4), dtype=int)
    layout[0, 2] = 1  # width 1 with a blocked cell: the ends are disconnected
    with pytest.raises(ValueError, match="layout"):
        corridor(length=4, width=1, layout=layout)
    c = corridor(length=4, width=1, slip=0.5, layout=np.zeros((1, 4), dtype=int))
    s = state(c, 1, 0, 1)
    P = c.P_dense()
    # intended right: w.p. 0.5 + 0.1 right (to x=2), up/down/stay/left 0.1 each: left to x=0
    assert P[s, RIGHT, state(c, 2, 0, 1)] == pytest.approx(0.6)
    assert P[s, RIGHT, state(c, 0, 0, 1)] == pytest.approx(0.1)
    assert P[s, RIGHT, s] == pytest.approx(0.3)
    # expected progress: 0.6·(+1) + 0.1·(−1) = 0.5; energy −1 for the commanded move
    np.testing.assert_allclose(c.R[s, RIGHT, 1:3], [0.5, -1.0])


def test_layout_connected_clustered_and_sizes():
    rng = np.random.default_rng(0)
    m = corridor_layout(30, 6, 20, rng)
    cols = np.nonzero(m.any(axis=0))[0]
    assert m.sum() == 20 and cols.min() >= 9 and cols.max() <= 20  # middle third
    big = corridor_of_size(20_000)
    assert 18_000 <= big.S <= 22_000
    g = garnet(40, 4, d=3, n_costs=2, branching=5, rng=np.random.default_rng(1))
    assert g.m == 2 and np.all(g.R[:, :, 1:] <= 0) and g.P.nnz == 40 * 4 * 5
