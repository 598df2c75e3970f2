"""The MuJoCo point-mass corridor and the hierarchical method on it.

Importing this package registers ``smorl/PointObstacleCorridor-v0`` and the known-answer
problem ``smorl/VectorLQR-v0`` (:mod:`continuous.envs.lqr`) with Gymnasium.
"""

from gymnasium.envs.registration import register, registry

ENV_ID = "smorl/PointObstacleCorridor-v0"

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="continuous.envs.point_obstacle:PointObstacleCorridorEnv",
        max_episode_steps=1000,
        # the passive checker warns on every make() that the reward is a vector (by design);
        # the tests run gymnasium.utils.env_checker.check_env instead
        disable_env_checker=True,
    )

LQR_ENV_ID = "smorl/VectorLQR-v0"

if LQR_ENV_ID not in registry:
    register(id=LQR_ENV_ID, entry_point="continuous.envs.lqr:VectorLQREnv",
             disable_env_checker=True)
