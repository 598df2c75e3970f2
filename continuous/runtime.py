"""What every training loop here needs around its learners: the env it trains on, the seed
of each episode, an exclusive lock on the run directory, and how a run ends.

The hierarchical trainer (:mod:`continuous.trainer`) and the flat TD3-Lagrangian baseline
(:mod:`continuous.baselines`) share these, so that both reset episode ``e`` of seed ``s``
from the same seed and report their end the same way.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from continuous.config import parse_env_kwargs
from continuous.option_env import reward_dim
from smorl.errors import InputError


def make_env(env_id: str, env_kwargs: str = "") -> gym.Env:
    """``gym.make(env_id, **kwargs)`` (``env_kwargs`` as in :attr:`TrainConfig.env_kwargs`);
    an unknown id or a rejected argument is an :class:`InputError`."""
    import continuous  # noqa: F401  (registers the corridor)

    kwargs = parse_env_kwargs(env_kwargs)
    try:
        return gym.make(env_id, disable_env_checker=True, **kwargs)
    except (gym.error.Error, ModuleNotFoundError, ImportError) as exc:
        raise InputError(f"cannot make env: {exc}", "env_id", "config") from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"rejected by the env: {exc}", "env_kwargs", "config") from None


def episode_seed(seed: int, episode: int) -> int:
    """The reset seed of episode ``episode`` (independent of everything else)."""
    return int(np.random.SeedSequence([seed, 7, episode]).generate_state(1)[0])


def env_dims(env: gym.Env) -> tuple[int, int, int]:
    """``(obs_dim, act_dim, d)`` of a Box-observation, Box-action, vector-reward env."""
    d = reward_dim(env)
    if d is None:
        raise InputError("env has no reward_space (a vector reward is required)", "env_id",
                         "config")
    return (int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape)), d)


LOCK_FILE = ".lock"


def lock_run_dir(run_dir: Path):
    """An exclusive lock on ``run_dir/.lock`` held while a trainer uses the directory (the
    OS drops it when the process dies, however it dies). A second trainer on the same
    directory is refused with one line."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        return None
    run_dir.mkdir(parents=True, exist_ok=True)
    fh = open(run_dir / LOCK_FILE, "a+")  # noqa: SIM115 (held open until close())
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.seek(0)
        holder = fh.read().strip()
        fh.close()
        who = f" (pid {holder})" if holder else ""
        raise InputError(f"in use by another training process{who}", "--out",
                         str(run_dir)) from None
    fh.seek(0)
    fh.truncate()
    fh.write(str(os.getpid()))
    fh.flush()
    return fh


class NonFiniteError(RuntimeError):
    """A loss, reward or observation became NaN/Inf."""


@dataclass(frozen=True)
class TrainResult:
    """How a run ended: ``status`` is ``done``, ``interrupted``, ``nonfinite`` or
    ``io_error`` (a write failed, e.g. the disk is full; the last checkpoint is intact)."""

    status: str
    step: int
    message: str
    checkpoint: str | None


def check_finite(info: dict, who: str, step: int) -> None:
    for k, v in info.items():
        if not math.isfinite(v):
            raise NonFiniteError(f"non-finite {who} {k} ({v}) at step {step}")

