"""Steps/s of the PointObstacle corridor against raw MuJoCo stepping of the same model.

``python -m benchmarks.bench_env [--steps N] [--repeats R] [--vector-steps M]``
(about a minute with the defaults).

The baseline is what the env cannot avoid doing: set ``ctrl``, ``mj_step`` ×
``frame_skip`` and one ``mj_multiRay`` of ``n_rays`` rays, on the env's own model.
Baseline and env are timed in adjacent chunks of the same run, in CPU time of this
process (``time.process_time``) so that other jobs on a shared machine count less; the
ratio reported is the median over pairs of adjacent chunks, the rates the best chunk
(wall-clock rates too). Goal: env / raw ≥ 0.6. Then the vector-env scaling (wall clock,
as the workers are other processes): ``SyncVectorEnv`` and ``AsyncVectorEnv`` of
``ScalarizeReward``-wrapped envs with 1 and 2 sub-envs (Gymnasium's vector envs need a
scalar reward).
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np


def _raw_rate(env, actions: np.ndarray) -> float:
    import mujoco

    m, d = env.model, env.data
    pnt = np.array([0.0, 0.0, env._ray_z])
    vec = env._ray_vec.copy()
    geomid = np.zeros(env.n_rays, dtype=np.int32)
    dist = np.zeros(env.n_rays)
    body, n, cutoff, fs = env._agent_body, env.n_rays, env.lidar_range, env.frame_skip
    ctrl, qpos = d.ctrl, d.qpos
    t, c = time.perf_counter(), time.process_time()
    for a in actions:
        ctrl[:] = a
        mujoco.mj_step(m, d, fs)
        pnt[:2] = qpos[:2]
        mujoco.mj_multiRay(m, d, pnt, vec, None, 1, body, geomid, dist, None, n, cutoff)
    return _rates(len(actions), t, c)


def _rates(n: int, t: float, c: float) -> tuple[float, float]:
    """(CPU-time rate, wall-clock rate) of ``n`` steps started at ``t`` / ``c``."""
    cpu = max(time.process_time() - c, 1e-9)
    return n / cpu, n / (time.perf_counter() - t)


def _env_rate(env, actions: np.ndarray) -> float:
    step = env.step
    t, c = time.perf_counter(), time.process_time()
    for a in actions:
        step(a)
    return _rates(len(actions), t, c)


def _vector_rate(kind: str, n_envs: int, steps: int) -> float:
    import gymnasium as gym

    import continuous

    cls = gym.vector.SyncVectorEnv if kind == "sync" else gym.vector.AsyncVectorEnv
    from continuous.envs.wrappers import ScalarizeReward

    w = [1.0, 0.0, 0.0, 0.0]
    envs = cls([lambda: ScalarizeReward(gym.make(continuous.ENV_ID), w) for _ in range(n_envs)])
    try:
        envs.reset(seed=0)
        rng = np.random.default_rng(0)
        actions = rng.uniform(-1, 1, (steps, n_envs, 2)).astype(np.float32)
        for a in actions[:50]:
            envs.step(a)
        t = time.perf_counter()
        for a in actions:
            envs.step(a)
        return steps * n_envs / (time.perf_counter() - t)
    finally:
        envs.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=200, help="steps per timed chunk")
    p.add_argument("--repeats", type=int, default=50, help="paired (raw, env) chunks")
    p.add_argument("--vector-steps", type=int, default=1000, help="vector steps per config")
    args = p.parse_args(argv)
    # The vector reward is the MO-Gymnasium convention; Gymnasium's checker warns once.
    warnings.filterwarnings("ignore", message=".*reward returned by `step\\(\\)`")

    import gymnasium as gym

    import continuous
    from continuous.envs.point_obstacle import PointObstacleCorridorEnv

    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (args.steps, 2)).astype(np.float32)
    raw_env = PointObstacleCorridorEnv()
    raw_env.reset(seed=0)
    env = PointObstacleCorridorEnv()
    env.reset(seed=0)
    made = gym.make(continuous.ENV_ID)
    made.reset(seed=0)
    names = ("raw", "env", "gym.make")
    cpu, wall = dict.fromkeys(names, 0.0), dict.fromkeys(names, 0.0)
    paired: dict[str, list[float]] = {"env": [], "gym.make": []}
    load0 = os.getloadavg()[0]
    made_steps = 0
    for i in range(args.repeats):
        # Adjacent chunks see the same machine load: their ratio is the robust number.
        order = names if i % 2 == 0 else names[::-1]
        rates = {}
        for k in order:
            if k == "raw":
                rates[k] = _raw_rate(raw_env, actions)
            elif k == "env":
                rates[k] = _env_rate(env, actions)
            else:
                if made_steps + len(actions) >= 1000:  # stay clear of the truncation
                    made.reset()
                    made_steps = 0
                rates[k] = _env_rate(made, actions)
                made_steps += len(actions)
        for k, (c, w) in rates.items():
            cpu[k], wall[k] = max(cpu[k], c), max(wall[k], w)
        for k in paired:
            paired[k].append(rates[k][0] / rates["raw"][0])

    print(
        f"PointObstacleCorridor, frame_skip={env.frame_skip}, n_rays={env.n_rays}, "
        f"{env.n_obstacles} obstacles; {args.repeats} paired chunks of {args.steps} steps; "
        f"load average {load0:.1f} → {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )
    print(
        f"{'what':<42}{'best steps/s':>13}{'best steps/s':>14}{'median paired':>15}\n"
        f"{'':<42}{'(CPU time)':>13}{'(wall)':>14}{'ratio (CPU)':>15}"
    )
    labels = {
        "raw": "raw: mj_step × frame_skip + mj_multiRay",
        "env": "PointObstacleCorridorEnv.step",
        "gym.make": "gym.make(...).step (with wrappers)",
    }
    for k in names:
        med = float(np.median(paired[k])) if k in paired else 1.0
        print(f"{labels[k]:<42}{cpu[k]:>13.0f}{wall[k]:>14.0f}{med:>15.2f}")
    ratio = float(np.median(paired["env"]))
    print(f"goal env/raw >= 0.60 (median paired, CPU time): {'PASS' if ratio >= 0.6 else 'FAIL'}")

    if args.vector_steps > 0:
        print()
        print(f"{'vector env (wall clock, best of 3)':<36}{'n_envs':>7}{'env steps/s':>13}"
              f"{'vs 1 env':>10}")  # fmt: skip
        for kind in ("sync", "async"):
            base = None
            for n in (1, 2):
                r = max(_vector_rate(kind, n, args.vector_steps) for _ in range(3))
                base = base or r
                print(f"{kind.capitalize() + 'VectorEnv + ScalarizeReward':<36}{n:>7}{r:>13.0f}"
                      f"{r / base:>10.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
