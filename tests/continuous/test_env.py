"""The PointObstacle corridor: spaces, determinism, rewards, lidar, collisions, goals,
obstacles, truncation, check_env and the wrappers."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import continuous
from continuous.envs.point_obstacle import (
    PHASE_AFTER,
    PHASE_AMONG,
    PHASE_BEFORE,
    PointObstacleCorridorEnv,
)
from continuous.envs.wrappers import ScalarizeReward
from smorl.conventions import CORRIDOR_REWARD_NAMES

# Default geometry (12 × 3 cells of 1 m): free corridor x ∈ [-6, 6], y ∈ [-1.5, 1.5];
# candidate cells at x = ±5.5, y ∈ {-1, 0, 1}; obstacle_region x ∈ [-3, 3] (middle half).
HALF_L, HALF_W = 6.0, 1.5

# The vector reward is the MO-Gymnasium convention; Gymnasium's passive checker warns.
pytestmark = pytest.mark.filterwarnings("ignore:.*reward returned by `step\\(\\)`")


def _towards_goal(env: PointObstacleCorridorEnv, gain: float = 2.0) -> np.ndarray:
    """A proportional controller on the goal offset (clipped by the env)."""
    return (gain * (env.goal - env.agent_xy)).astype(np.float32)


def _wall_distance(x: float, y: float, theta: float) -> float:
    """Distance along direction θ from (x, y) to the corridor's rectangle boundary."""
    c, s = math.cos(theta), math.sin(theta)
    ts = []
    if abs(c) > 1e-12:
        ts.append(((HALF_L if c > 0 else -HALF_L) - x) / c)
    if abs(s) > 1e-12:
        ts.append(((HALF_W if s > 0 else -HALF_W) - y) / s)
    return min(ts)


def _circle_distance(x, y, theta, cx, cy, r) -> float:
    """First intersection of the ray (x, y) + t(cos θ, sin θ), t ≥ 0, with a circle; inf if none.

    |p + t u − c|² = r²  ⇒  t = b − sqrt(b² − (|p − c|² − r²)),  b = u·(c − p).
    """
    u = (math.cos(theta), math.sin(theta))
    b = u[0] * (cx - x) + u[1] * (cy - y)
    disc = b * b - ((cx - x) ** 2 + (cy - y) ** 2 - r * r)
    if disc < 0 or b - math.sqrt(disc) < 0:
        return math.inf
    return b - math.sqrt(disc)


# --------------------------------------------------------------------------- spaces
def test_registration_and_spaces():
    env = gym.make(continuous.ENV_ID)
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    assert isinstance(u, PointObstacleCorridorEnv)
    assert env.spec.max_episode_steps == 1000
    assert env.observation_space.shape == (70,) and env.observation_space.dtype == np.float32
    assert obs.shape == (70,) and obs.dtype == np.float32
    assert env.action_space.shape == (2,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert u.reward_space.shape == (4,) and u.reward_names == CORRIDOR_REWARD_NAMES
    # Layout [x, y, vx, vy, Δg, lidar, Δlidar]: at reset the ball is at rest, Δlidar = 0.
    np.testing.assert_allclose(obs[:2], u.agent_xy, atol=1e-6)
    np.testing.assert_array_equal(obs[2:4], 0.0)
    np.testing.assert_allclose(obs[4:6], u.goal - u.agent_xy, atol=1e-6)
    assert np.all((obs[6:38] >= 0) & (obs[6:38] <= 1))
    np.testing.assert_array_equal(obs[38:], 0.0)
    # Starts at one end, goal at the other, both near candidate cells (±0.25 noise).
    start, goal = u.agent_xy, u.goal
    assert abs(abs(start[0]) - 5.5) <= 0.25 and abs(abs(goal[0]) - 5.5) <= 0.25
    assert np.sign(start[0]) == -np.sign(goal[0])
    assert info["phase"] == PHASE_BEFORE
    env.close()


# --------------------------------------------------------------------------- determinism
def _rollout(seed: int, n: int = 150):
    env = gym.make(continuous.ENV_ID)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    obs_l, rew_l, obst = [obs], [], []
    for _ in range(n):
        obs, r, *_ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        obs_l.append(obs)
        rew_l.append(r)
        obst.append(env.unwrapped.obstacle_xy)
    env.close()
    return np.array(obs_l), np.array(rew_l), np.array(obst)


def test_determinism_under_seed_and_difference_across_seeds():
    a, b, c = _rollout(7), _rollout(7), _rollout(8)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.allclose(a[0][0], c[0][0])  # different start / goal
    assert not np.allclose(a[2], c[2])  # different obstacle paths


def test_reset_with_same_seed_replays_within_one_env():
    env = PointObstacleCorridorEnv()
    o1, _ = env.reset(seed=3)
    p1 = [env.step(np.array([0.5, -0.2]))[0] for _ in range(30)]
    o2, _ = env.reset(seed=3)
    p2 = [env.step(np.array([0.5, -0.2]))[0] for _ in range(30)]
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(np.array(p1), np.array(p2))


# --------------------------------------------------------------------------- rewards
def test_reward_components_add_up_to_the_vector():
    env = PointObstacleCorridorEnv(n_obstacles=3)
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    reached = 0
    for t in range(400):
        a = _towards_goal(env) + rng.normal(0, 0.3, 2).astype(np.float32)
        if t % 50 == 0:
            a = np.array([2.0, -0.5], dtype=np.float32)  # out of range: clipped to [1, -0.5]
        g, p0 = env.goal, env.agent_xy
        _, r, term, trunc, info = env.step(a)
        p1 = env.agent_xy
        assert not term and not trunc
        # Each component by name, in the paper's order, equals the vector entry.
        comps = np.array([info[k] for k in CORRIDOR_REWARD_NAMES])
        np.testing.assert_allclose(r, comps.astype(np.float32), rtol=0, atol=0)
        assert r.dtype == np.float32 and r.shape == (4,)
        # progress = ‖g − p_t‖ − ‖g − p_{t+1}‖ for the goal the step was taken towards.
        expected = np.linalg.norm(g - p0) - np.linalg.norm(g - p1)
        assert info["progress"] == pytest.approx(expected, abs=1e-12)
        # energy = −‖clip(a)‖²; e.g. a = (2, −0.5) → −(1 + 0.25) = −1.25.
        ac = np.clip(a.astype(np.float64), -1, 1)
        assert info["energy"] == pytest.approx(-float(ac @ ac), abs=1e-12)
        if t % 50 == 0:
            assert info["energy"] == pytest.approx(-1.25)
        # goal = 100 exactly on the steps that end within 0.45 of the goal.
        hit = np.linalg.norm(g - p1) <= 0.45
        assert info["success"] == hit and info["goal"] == (100.0 if hit else 0.0)
        # cost is the negated collision entry, in {0, 1}.
        assert info["cost"] == -info["collision"] and info["cost"] in (0.0, 1.0)
        reached += hit
    assert reached >= 2  # the controller shuttles, so goal rewards did occur


# --------------------------------------------------------------------------- lidar
def test_lidar_equals_analytic_distance_to_walls():
    # No obstacles, range beyond the corridor's diagonal: every ray ends on a wall.
    env = PointObstacleCorridorEnv(n_obstacles=0, lidar_range=20.0)
    x, y = 0.3, -0.4
    obs, _ = env.reset(seed=0, options={"start_xy": (x, y)})
    theta = 2 * np.pi * np.arange(32) / 32
    expected = np.array([_wall_distance(x, y, t) for t in theta])
    # e.g. ray 8 (straight up) meets y = 1.5 at 1.9 m; ray 0 meets x = 6 at 5.7 m.
    assert expected[8] == pytest.approx(1.9) and expected[0] == pytest.approx(5.7)
    np.testing.assert_allclose(obs[6:38] * 20.0, expected, atol=1e-5)
    # With the default 3 m range the same readings saturate at 1.
    env3 = PointObstacleCorridorEnv(n_obstacles=0)
    obs3, _ = env3.reset(seed=0, options={"start_xy": (x, y)})
    np.testing.assert_allclose(obs3[6:38], np.minimum(expected / 3.0, 1.0), atol=1e-6)


def test_lidar_equals_analytic_distance_to_an_obstacle_placed_by_hand():
    x, y, cx, cy, r = 0.3, -0.4, 1.3, -0.4, 0.25
    env = PointObstacleCorridorEnv(n_obstacles=1, obstacle_step_std=0.0, lidar_range=20.0)
    obs, _ = env.reset(seed=0, options={"start_xy": (x, y), "obstacle_xy": [[cx, cy]]})
    theta = 2 * np.pi * np.arange(32) / 32
    expected = np.array(
        [min(_wall_distance(x, y, t), _circle_distance(x, y, t, cx, cy, r)) for t in theta]
    )
    # Hand values: ray 0 hits the disc at 1 − 0.25 = 0.75 m; ray 1 (θ = 11.25°) at
    # cos θ − sqrt(r² − sin² θ) = 0.98079 − sqrt(0.0625 − 0.03806) = 0.82445 m.
    assert expected[0] == pytest.approx(0.75)
    assert expected[1] == pytest.approx(0.82445, abs=1e-5)
    assert expected[31] == pytest.approx(expected[1])
    np.testing.assert_allclose(obs[6:38] * 20.0, expected, atol=1e-5)
    # Δlidar after a step is the change of the readings.
    obs2, *_ = env.step(np.array([0.0, 1.0]))
    np.testing.assert_allclose(obs2[38:], obs2[6:38] - obs[6:38], atol=1e-6)
    assert np.abs(obs2[38:]).max() > 0.005  # the ball moved up, readings changed


# --------------------------------------------------------------------------- collisions
def _push(env, action, n):
    costs, contacts = [], []
    for _ in range(n):
        *_, info = env.step(np.asarray(action, dtype=np.float32))
        costs.append(info["cost"])
        contacts.append(info["in_contact"])
    return np.array(costs), np.array(contacts)


def _mujoco_touches_obstacle(env) -> bool:
    """Whether MuJoCo's contact list holds a particle–obstacle contact."""
    gid = lambda name: mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
    pair = {gid("particle_geom"), gid("obstacle_0")}
    con = env.data.contact
    return any({int(a), int(b)} == pair for a, b in zip(con.geom1, con.geom2))


def test_collision_counted_once_per_onset():
    env = PointObstacleCorridorEnv(n_obstacles=1, obstacle_step_std=0.0)
    env.reset(seed=0, options={"start_xy": (-1.0, 0.0), "obstacle_xy": [[1.0, 0.0]]})
    costs, contacts = _push(env, [1.0, 0.0], 40)  # drive into the disc and keep pushing
    assert contacts.sum() >= 20  # in contact for many steps …
    assert costs.sum() == 1.0  # … but one onset, one unit of cost
    first = int(np.argmax(contacts))
    assert costs[first] == 1.0 and not contacts[:first].any()
    # Contact means surfaces within MuJoCo's margin 0.002 + 0.002: centre distance
    # < 0.1 + 0.25 + 0.004; cross-check with MuJoCo's own contact list.
    assert np.linalg.norm(env.agent_xy - env.obstacle_xy[0]) < 0.354
    assert _mujoco_touches_obstacle(env)
    c_back, k_back = _push(env, [-1.0, 0.0], 15)  # back off: contact ends, no cost
    assert c_back.sum() == 0 and not k_back[-1]
    assert not _mujoco_touches_obstacle(env)
    c_again, _ = _push(env, [1.0, 0.0], 30)  # second onset
    assert c_again.sum() == 1.0


def test_collision_per_step_option():
    env = PointObstacleCorridorEnv(n_obstacles=1, obstacle_step_std=0.0, collision_mode="per_step")
    env.reset(seed=0, options={"start_xy": (-1.0, 0.0), "obstacle_xy": [[1.0, 0.0]]})
    costs, contacts = _push(env, [1.0, 0.0], 40)
    assert contacts.sum() >= 20
    np.testing.assert_array_equal(costs, contacts.astype(float))


def test_walls_cost_nothing():
    env = PointObstacleCorridorEnv(n_obstacles=0)
    env.reset(seed=0, options={"start_xy": (0.0, 0.0)})
    costs, _ = _push(env, [0.0, 1.0], 30)  # pressed against the top wall
    assert env.agent_xy[1] == pytest.approx(HALF_W - 0.1, abs=0.02)
    assert costs.sum() == 0


def test_skipping_the_ground_contact_leaves_the_dynamics_unchanged():
    # The ball has no z joint and condim-1 (frictionless) contacts, so PointMaze's
    # ball–ground contact pushes along z only: with it back, x and y must not change.
    env = PointObstacleCorridorEnv(n_obstacles=0)
    xml = env.xml.replace('contype="0" conaffinity="0"', 'contype="1" conaffinity="0"', 1)
    assert xml != env.xml
    models = [mujoco.MjModel.from_xml_string(x) for x in (env.xml, xml)]
    datas = [mujoco.MjData(m) for m in models]
    rng = np.random.default_rng(2)
    for d in datas:
        d.qpos[:2] = (-5.0, 0.3)
    ncon = [0, 0]
    for _ in range(300):  # 1500 substeps of random forces, hitting walls now and then
        a = rng.uniform(-1, 1, 2)
        for k, (m, d) in enumerate(zip(models, datas)):
            d.ctrl[:] = a
            mujoco.mj_step(m, d, 5)
            ncon[k] = max(ncon[k], d.ncon)
    np.testing.assert_allclose(datas[0].qpos, datas[1].qpos, rtol=0, atol=1e-9)
    np.testing.assert_allclose(datas[0].qvel, datas[1].qvel, rtol=0, atol=1e-9)
    assert ncon[1] > ncon[0]  # the variant really had the extra (ground) contact


# --------------------------------------------------------------------------- goals
def test_goal_flips_ends():
    env = PointObstacleCorridorEnv(n_obstacles=0)
    env.reset(seed=5, options={"start_end": 0})
    assert env.agent_xy[0] < -5 and env.goal[0] > 5
    ends = []
    for _ in range(600):
        _, r, *_, info = env.step(_towards_goal(env))
        if info["success"]:
            assert r[0] == 100.0
            ends.append(np.sign(env.goal[0]))
            left, right = env.candidate_cells
            cells = left if env.goal[0] < 0 else right
            assert np.min(np.abs(cells - env.goal).max(1)) <= 0.25  # a candidate cell ± noise
    assert len(ends) >= 3 and info["goals_reached"] == len(ends)
    assert ends[:3] == [-1.0, 1.0, -1.0]  # after right comes left, then right …
    env.reset(seed=5, options={"start_end": 1})
    assert env.agent_xy[0] > 5 and env.goal[0] < -5


def test_phase_and_near_obstacles_helpers():
    env = PointObstacleCorridorEnv()
    env.reset(seed=0)
    z = env.obstacle_region
    assert (z.x_min, z.x_max, z.y_min, z.y_max) == (-3.0, 3.0, -1.5, 1.5)
    r = env.obstacle_centres  # centres: region shrunk by the radius 0.25
    assert (r.x_min, r.x_max) == (-2.75, 2.75)
    right, left = np.array([5.5, 0.0]), np.array([-5.5, 0.0])
    xs = np.array([[-4.0, 0.0], [0.0, 0.0], [4.0, 0.0]])
    np.testing.assert_array_equal(env.phase(xs, right), [PHASE_BEFORE, PHASE_AMONG, PHASE_AFTER])
    np.testing.assert_array_equal(env.phase(xs, left), [PHASE_AFTER, PHASE_AMONG, PHASE_BEFORE])
    np.testing.assert_array_equal(env.near_obstacles(xs), [False, True, False])
    assert env.near_obstacles(np.array([-3.5, 0.0]), margin=0.6)


# --------------------------------------------------------------------------- obstacles
def test_obstacles_stay_in_region_and_move_by_the_configured_std():
    env = PointObstacleCorridorEnv(obstacle_step_std=0.15)
    env.reset(seed=2)
    reg = env.obstacle_centres
    path = []
    for _ in range(3000):
        env.step(np.zeros(2, dtype=np.float32))
        xy = env.obstacle_xy
        np.testing.assert_array_equal(env.data.mocap_pos[:, :2], xy)
        path.append(xy)
    path = np.array(path)
    assert path[..., 0].min() >= reg.x_min and path[..., 0].max() <= reg.x_max
    assert path[..., 1].min() >= reg.y_min and path[..., 1].max() <= reg.y_max
    # The walk explored the region up to its borders (reflection was exercised).
    assert path[..., 1].min() < reg.y_min + 0.05 and path[..., 1].max() > reg.y_max - 0.05
    # Away from the borders the increments are N(0, 0.15²): check the std to ±5 %.
    inc = np.diff(path, axis=0)
    lo, hi = np.array([reg.x_min, reg.y_min]), np.array([reg.x_max, reg.y_max])
    inside = np.all((path[:-1] > lo + 0.6) & (path[:-1] < hi - 0.6), axis=-1)
    assert inside.sum() > 1000
    assert np.std(inc[inside]) == pytest.approx(0.15, rel=0.05)


def test_slow_default_obstacles_never_overlap_goal_areas():
    env = PointObstacleCorridorEnv()
    env.reset(seed=4)
    for _ in range(1000):
        env.step(np.zeros(2, dtype=np.float32))
        # Disc edges stay at |x| ≤ 3 while goals are within 0.45 + 0.25 of x = ±5.5.
        assert np.abs(env.obstacle_xy[:, 0]).max() + 0.25 <= 3.0 + 1e-12


# --------------------------------------------------------------------------- episodes
def test_truncates_at_1000_steps_never_terminates():
    env = gym.make(continuous.ENV_ID)
    env.reset(seed=0)
    a = np.zeros(2, dtype=np.float32)
    for t in range(1, 1001):
        _, _, term, trunc, _ = env.step(a)
        assert not term
        assert trunc == (t == 1000)
    env.close()


def test_check_env_only_warns_about_the_vector_reward():
    env = gym.make(continuous.ENV_ID).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)  # rendering: test_env_render.py
    msgs = [str(w.message) for w in caught]
    assert all("reward returned by `step()` must be a float" in m for m in msgs), msgs


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_obstacles": -1}, "n_obstacles"),
        ({"n_obstacles": 2.5}, "n_obstacles"),
        ({"n_rays": 0}, "n_rays"),
        ({"lidar_range": 0.0}, "lidar_range"),
        ({"lidar_range": -1.0}, "lidar_range"),
        ({"obstacle_radius": 0.0}, "obstacle_radius"),
        ({"obstacle_step_std": -0.1}, "obstacle_step_std"),
        ({"obstacle_region": (-7.0, -1.0, 0.0, 1.0)}, "obstacle_region"),  # outside
        ({"obstacle_region": (-5.5, -1.0, 0.0, 1.0)}, "obstacle_region"),  # on end cells
        ({"obstacle_region": (-1.0, -2.0, 1.0, 1.0)}, "obstacle_region"),  # too wide
        ({"obstacle_region": (0.0, 0.0, 0.3, 0.3)}, "obstacle_region"),  # too small
        ({"obstacle_region": (0.0, 0.0, 1.0)}, "obstacle_region"),
        ({"frame_skip": 0}, "frame_skip"),
        ({"collision_mode": "always"}, "collision_mode"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_configuration_names_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}:"):
        PointObstacleCorridorEnv(**kwargs)


@pytest.mark.parametrize(
    ("options", "name"),
    [
        ({"start_xy": (9.0, 0.0)}, "start_xy"),  # outside the corridor
        ({"goal_xy": (0.0, 1.45)}, "goal_xy"),  # closer to the wall than the ball's radius
        ({"start_end": 2}, "start_end"),
        ({"obstacle_xy": [[5.0, 0.0]] * 8}, "obstacle_xy"),  # outside the region
        ({"obstacle_xy": [[0.0, 0.0]]}, "obstacle_xy"),  # wrong count
        ({"seed": 3}, "options"),
    ],
)
def test_bad_reset_options_name_the_option(options, name):
    env = PointObstacleCorridorEnv()
    with pytest.raises(ValueError, match=rf"^{name}:"):
        env.reset(seed=0, options=options)


def test_env_pickles_and_replays():
    import pickle

    env = PointObstacleCorridorEnv(n_obstacles=3, obstacle_step_std=0.05)
    clone = pickle.loads(pickle.dumps(env))  # EzPickle: rebuilt from the arguments
    assert clone.n_obstacles == 3 and clone.obstacle_step_std == 0.05
    o1, _ = env.reset(seed=1)
    o2, _ = clone.reset(seed=1)
    a = np.array([0.3, 0.1], dtype=np.float32)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(env.step(a)[0], clone.step(a)[0])


def test_configurable_corridor_size():
    env = PointObstacleCorridorEnv(corridor_length=3, corridor_width=2, obstacle_radius=0.2)
    env.reset(seed=0)
    left, right = env.candidate_cells
    # 3 × 2 free cells centred on 0: columns at x = −1, 0, 1, rows at y = ±0.5.
    np.testing.assert_array_equal(left, [[-1.0, 0.5], [-1.0, -0.5]])
    np.testing.assert_array_equal(right, [[1.0, 0.5], [1.0, -0.5]])
    # Middle half would be |x| ≤ 0.75, but the end columns start at |x| = 0.5.
    assert tuple(env.obstacle_region) == (-0.5, -1.0, 0.5, 1.0)
    assert env.model.ngeom == 1 + 1 + 4 + 8  # ground, ball, 4 merged walls, 8 obstacles


def test_minimal_info_keeps_components_and_cost_only():
    full, lean = PointObstacleCorridorEnv(), PointObstacleCorridorEnv(extra_info=False)
    full.reset(seed=4)
    assert lean.reset(seed=4)[1] == {}
    for _ in range(50):
        a = _towards_goal(full)
        o1, r1, *_, i1 = full.step(a)
        o2, r2, *_, i2 = lean.step(a)
        assert set(i2) == {*CORRIDOR_REWARD_NAMES, "cost"}
        assert all(i1[k] == i2[k] for k in i2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(o1, o2)


def test_configurable_rays_change_the_observation_size():
    env = PointObstacleCorridorEnv(n_rays=8, n_obstacles=0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (6 + 16,) == env.observation_space.shape


# --------------------------------------------------------------------------- wrappers
def test_mo_gymnasium_linear_reward_and_episode_statistics():
    mo_wrappers = pytest.importorskip("mo_gymnasium.wrappers")
    w = np.array([1.0, 0.5, 0.1, 2.0], dtype=np.float32)
    env = mo_wrappers.MORecordEpisodeStatistics(gym.make(continuous.ENV_ID), gamma=1.0)
    lin = mo_wrappers.LinearReward(env, weight=w)
    lin.reset(seed=0)
    total = np.zeros(4)
    rng = np.random.default_rng(0)
    for _ in range(1000):
        _, r, term, trunc, info = lin.step(rng.uniform(-1, 1, 2).astype(np.float32))
        assert r == pytest.approx(float(np.dot(info["vector_reward"], w)), rel=1e-6)
        total += info["vector_reward"]
    assert trunc and not term
    assert info["episode"]["l"] == 1000
    np.testing.assert_allclose(info["episode"]["r"], total, rtol=1e-4, atol=1e-2)


def test_scalarize_reward_wrapper():
    w = [1.0, 0.0, 0.0, 3.0]  # goal − 3 · cost
    env = ScalarizeReward(gym.make(continuous.ENV_ID), w)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        _, r, *_, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        v = info["vector_reward"]
        assert isinstance(r, float)
        assert r == pytest.approx(v[0] + 3.0 * v[3], abs=1e-6)
        assert r == pytest.approx(info["goal"] - 3.0 * info["cost"], abs=1e-6)
    env.set_weights([0.0, 1.0, 0.0, 0.0])
    _, r, *_, info = env.step(np.ones(2, dtype=np.float32))
    assert r == pytest.approx(info["progress"], abs=1e-6)
    with pytest.raises(ValueError, match=r"^weights:"):
        env.set_weights([1.0, 0.0])
    with pytest.raises(ValueError, match=r"^env:"):
        ScalarizeReward(gym.make("CartPole-v1"), [1.0])


def _vector_pair(sync_cls, async_cls, make):
    fns = [make for _ in range(2)]
    sync, asyn = sync_cls(fns), async_cls(fns)
    try:
        o_s, _ = sync.reset(seed=[10, 11])
        o_a, _ = asyn.reset(seed=[10, 11])
        assert o_s.shape == (2, 70) and o_s.dtype == np.float32
        np.testing.assert_array_equal(o_s, o_a)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(25):
            a = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
            step_s, step_a = sync.step(a), asyn.step(a)
            for x, y in zip(step_s[:4], step_a[:4]):
                np.testing.assert_array_equal(x, y)
            np.testing.assert_array_equal(step_s[4]["cost"], step_a[4]["cost"])
            out.append(step_s)
        assert not np.array_equal(out[-1][0][0], out[-1][0][1])  # the two envs differ
        return out
    finally:
        sync.close()
        asyn.close()


def test_gymnasium_vector_envs_with_the_scalarising_wrapper():
    # Gymnasium's vector envs store one float per env: scalarise first.
    w = [1.0, 1.0, 0.0, 2.0]
    out = _vector_pair(
        gym.vector.SyncVectorEnv,
        gym.vector.AsyncVectorEnv,
        lambda: ScalarizeReward(gym.make(continuous.ENV_ID), w),
    )
    for _, r, _, _, info in out:
        assert r.shape == (2,)
        np.testing.assert_allclose(r, info["vector_reward"] @ np.array(w), rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(info["cost"], -info["vector_reward"][:, 3])


def test_mo_gymnasium_sync_vector_env_keeps_the_reward_vector():
    # MOAsyncVectorEnv (mo-gymnasium 1.3) does not run on gymnasium 1.4 (worker
    # signature); for async vector rewards use AsyncVectorEnv + ScalarizeReward and
    # read info["vector_reward"], which the test above checks.
    vec = pytest.importorskip("mo_gymnasium.wrappers.vector")
    envs = vec.MOSyncVectorEnv([lambda: gym.make(continuous.ENV_ID) for _ in range(2)])
    ref = gym.vector.SyncVectorEnv(
        [lambda: ScalarizeReward(gym.make(continuous.ENV_ID), np.zeros(4)) for _ in range(2)]
    )
    try:
        envs.reset(seed=[3, 4])
        ref.reset(seed=[3, 4])
        rng = np.random.default_rng(0)
        for _ in range(25):
            a = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
            _, r, *_, info = envs.step(a)
            *_, info_ref = ref.step(a)
            assert r.shape == (2, 4)
            np.testing.assert_array_equal(r, info_ref["vector_reward"])
            np.testing.assert_array_equal(info["cost"], -r[:, 3])
    finally:
        envs.close()
        ref.close()


def test_snapshot_restores_the_future_exactly():
    """get_state/set_state (meta.probes): after restoring, the same actions give the same
    transitions bit for bit, across a refill of the obstacles' random-walk block and
    through goals and collisions."""
    env = gym.make(continuous.ENV_ID, disable_env_checker=True)
    env.reset(seed=3)
    u = env.unwrapped
    rng = np.random.default_rng(0)
    for _ in range(120):
        u.step(rng.uniform(-1.0, 1.0, 2))
    snap = u.get_state()
    acts = [_towards_goal(u)]  # a goal-seeking start, then random actions
    acts += list(rng.uniform(-1.0, 1.0, (599, 2)))
    first = [u.step(a) for a in acts]
    u.set_state(snap)
    again = [u.step(a) for a in acts]
    for (o1, r1, *_), (o2, r2, *_) in zip(first, again):
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
    # and the snapshot is not a view: stepping on did not change it
    u.set_state(snap)
    np.testing.assert_array_equal(u.step(acts[0])[0], first[0][0])
    env.close()
