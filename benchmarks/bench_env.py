"""Steps/s of the PointObstacle corridor against raw MuJoCo stepping of the same model.

``python -m benchmarks.bench_env [--steps N] [--repeats R] [--vector-steps M]``

The baseline is what the env cannot avoid doing: set ``ctrl``, ``mj_step`` ×
``frame_skip`` and one ``mj_multiRay`` of ``n_rays`` rays, on the env's own model.
Baseline and env are timed in alternation in the same run (the best of ``R`` repeats
each), so machine noise hits both alike. Goal: env / raw ≥ 0.6. Then the vector-env
scaling: ``SyncVectorEnv`` and ``AsyncVectorEnv`` with 1 and 2 sub-envs.
"""

from __future__ import annotations

import argparse
import time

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
    t = time.perf_counter()
    for a in actions:
        ctrl[:] = a
        mujoco.mj_step(m, d, fs)
        pnt[:2] = qpos[:2]
        mujoco.mj_multiRay(m, d, pnt, vec, None, 1, body, geomid, dist, None, n, cutoff)
    return len(actions) / (time.perf_counter() - t)


def _env_rate(env, actions: np.ndarray) -> float:
    step = env.step
    t = time.perf_counter()
    for a in actions:
        step(a)
    return len(actions) / (time.perf_counter() - t)


def _vector_rate(kind: str, n_envs: int, steps: int) -> float:
    import gymnasium as gym

    import continuous

    cls = gym.vector.SyncVectorEnv if kind == "sync" else gym.vector.AsyncVectorEnv
    envs = cls([lambda: gym.make(continuous.ENV_ID) for _ in range(n_envs)])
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
    p.add_argument("--steps", type=int, default=1000, help="steps per timed repeat")
    p.add_argument("--repeats", type=int, default=15, help="alternating repeats (best is kept)")
    p.add_argument("--vector-steps", type=int, default=2000, help="vector steps per config")
    args = p.parse_args(argv)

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
    best = {"raw": 0.0, "env": 0.0, "gym.make": 0.0}
    for _ in range(args.repeats):
        best["raw"] = max(best["raw"], _raw_rate(raw_env, actions))
        best["env"] = max(best["env"], _env_rate(env, actions))
        made.reset()  # stay clear of the 1000-step truncation
        best["gym.make"] = max(best["gym.make"], _env_rate(made, actions[:900]))

    print(
        f"PointObstacleCorridor, frame_skip={env.frame_skip}, n_rays={env.n_rays}, "
        f"{env.n_obstacles} obstacles; best of {args.repeats} × {args.steps} steps"
    )
    print(f"{'what':<34}{'steps/s':>10}{'ratio':>8}")
    print(f"{'raw mj_step×fs + mj_multiRay':<34}{best['raw']:>10.0f}{1.0:>8.2f}")
    print(
        f"{'env.step (PointObstacleCorridorEnv)':<34}{best['env']:>10.0f}"
        f"{best['env'] / best['raw']:>8.2f}"
    )
    print(
        f"{'gym.make(...).step (wrapped)':<34}{best['gym.make']:>10.0f}"
        f"{best['gym.make'] / best['raw']:>8.2f}"
    )
    verdict = "PASS" if best["env"] / best["raw"] >= 0.6 else "FAIL"
    print(f"goal env/raw >= 0.60: {verdict}")

    if args.vector_steps > 0:
        print()
        print(f"{'vector env':<22}{'n_envs':>7}{'env steps/s':>13}{'vs 1 env':>10}")
        for kind in ("sync", "async"):
            base = None
            for n in (1, 2):
                r = _vector_rate(kind, n, args.vector_steps)
                base = base or r
                print(f"{kind + 'VectorEnv':<22}{n:>7}{r:>13.0f}{r / base:>10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
