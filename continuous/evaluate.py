"""Evaluate a trained run: task return, cost, meta-policy entropy, and the ``z`` samples.

The meta-policy samples ``z ~ ω(·|s)`` every ``K`` steps (its stochasticity is the
point); the low level acts greedily. Per episode: the undiscounted task return
``w_task·Σ_t r_t``, the undiscounted cost ``−Σ_t r_t[k]`` of the first cost dimension,
and the entropy — the mean over the episode's decisions of ``−log ω(z|s)`` at the
sampled ``z`` (an unbiased estimate of the differential entropy ``H(ω(·|s))``, nats).
Every decision's state, ``z``, ``log ω`` and Gaussian parameters ``(μ, log σ)`` are kept
for the Figure 4 analysis (the exact density at each state is recoverable from them).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from continuous import checkpoint as ckpt
from continuous.config import TrainConfig, load_run_config
from continuous.meta_policy import gaussian_params, holds_average, log_prob_u, make_meta
from continuous.option_env import OptionEnv
from continuous.resume import check_config_record, load_networks
from continuous.runtime import env_dims, make_env
from continuous.td3 import make_td3, policy
from smorl.errors import InputError


def load_run(run_dir: str | Path, device: str = "cpu"):
    """``(cfg, latest checkpoint path)`` of a run directory (InputError if not a run)."""
    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    found = ckpt.checkpoints_newest_first(run_dir)
    if not found:
        raise InputError("no checkpoint in this run directory", "DIR", str(run_dir))
    return cfg, found[0]


class Learners(NamedTuple):
    """A run's latest checkpoint, loaded: its config and path, a fresh env, the low level
    and the meta-policy with their weights, and the checkpoint's arrays and metadata."""

    cfg: TrainConfig
    path: Path
    env: object
    td3: object
    meta: object
    arrays: dict
    info: dict


def load_learners(run_dir: str | Path, device: str = "cpu", env_fn=None,
                  checkpoint: str | Path | None = None) -> Learners:
    """Build the run's networks from its config and load its newest checkpoint that
    verifies into them (damaged newer ones are reported on stderr, not touched), or the
    given ``checkpoint`` of the run (so that several measurements of one search see the
    same low level while training goes on)."""
    cfg, _ = load_run(run_dir, device)
    cfg_path = str(Path(run_dir) / "config.json")
    try:
        env = env_fn() if env_fn is not None else make_env(cfg.env_id, cfg.env_kwargs)
        obs_dim, act_dim, d = env_dims(env)
    except InputError as exc:  # a field of config.json
        raise InputError(exc.problem, exc.field, cfg_path) from None
    gen = torch.Generator().manual_seed(0)  # overwritten by the checkpoint
    td3 = make_td3(obs_dim, d, act_dim, cfg.td3, gen, device)
    meta = make_meta(obs_dim, d, cfg.meta, gen, device)
    if checkpoint is None:
        path, (tensors, arrays, info) = ckpt.load_newest_valid(run_dir, map_location=device)
    else:
        path = Path(checkpoint)
        if path.resolve().parent != (Path(run_dir) / ckpt.CKPT_DIR).resolve():
            loaded, problem = None, f"not a checkpoint of {run_dir}"
        else:
            loaded, problem = ckpt.load_verified(path, device)
        if problem is not None:
            env.close()
            raise InputError(problem, "checkpoint", str(path))
        tensors, arrays, info = loaded
    check_config_record(cfg, info.get("config"), int(info["global_step"]), cfg_path)
    load_networks(td3, meta, tensors, cfg_path)
    return Learners(cfg, Path(path), env, td3, meta, arrays, info)


#: ``evaluate``'s choices of meta-policy: the averaged actor ω̄ where the run keeps one
#: (``meta.actor_avg``; else the last iterate), or the last iterate ω, which is what
#: training acted with when it stopped.
ACTORS = ("averaged", "online")


#: Two-sided level of the intervals in evaluation JSONs (per-channel means).
CI_LEVEL = 0.95


def mean_ci(x: np.ndarray, level: float = CI_LEVEL) -> tuple[float, float, float]:
    """``(mean, lo, hi)``: the mean of ``x`` and its two-sided Student-t interval (the
    interval is the mean itself for one sample)."""
    from scipy import stats

    x = np.asarray(x, dtype=float)
    m = float(x.mean())
    if x.size < 2:
        return m, m, m
    half = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))
    return m, m - half, m + half


def vector_summary(totals: np.ndarray, names, level: float = CI_LEVEL) -> dict:
    """Per reward channel over episodes (``totals`` ``(n, d)`` undiscounted returns, costs
    negated as in the env): mean and two-sided ``level`` interval, in the style of
    MO-Gymnasium's ``eval_mo`` (one vector return per episode)."""
    rows = [mean_ci(totals[:, j], level) for j in range(totals.shape[1])]
    return {"reward_names": list(names), "mean": [r[0] for r in rows],
            "ci_low": [r[1] for r in rows], "ci_high": [r[2] for r in rows],
            "level": level, "episodes": int(totals.shape[0])}


def reward_names(env, d: int) -> list[str]:
    names = getattr(getattr(env, "unwrapped", env), "reward_names", None)
    return list(names) if names is not None and len(names) == d else [f"r{i}" for i in range(d)]


def rollouts(cfg: TrainConfig, env, td3, meta, seeds, averaged: bool, device: str = "cpu",
             torch_seed: int = 0, record: bool = False):
    """Episodes from the reset seeds ``seeds`` with the meta-policy sampling ``z`` (its
    averaged actor if ``averaged``) and the low level acting greedily. Returns
    ``(totals (n, d) undiscounted vector returns, entropies (n,), records)``."""
    d = env_dims(env)[2]
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)

    def low_level(obs, z):
        with torch.no_grad():
            o = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=device).view(1, -1)
            zt = torch.as_tensor(z, dtype=torch.float32, device=device).view(1, -1)
            a = policy(td3.actor, o, zt)[0].cpu().numpy().astype(np.float64)
        return (low + 0.5 * (a + 1.0) * (high - low)).astype(env.action_space.dtype)

    oenv = OptionEnv(env, low_level, cfg.meta.K, cfg.td3.gamma, d)
    tgen = torch.Generator(device=device)
    tgen.manual_seed(torch_seed)
    rec: dict[str, list] = {k: [] for k in ("obs", "z", "log_prob", "mu", "log_std", "episode",
                                             "t")}
    totals, entropies = [], []
    for ep, s in enumerate(seeds):
        obs, _ = oenv.reset(seed=int(s))
        total = np.zeros(d)
        t = 0
        ent = []
        while True:
            with torch.no_grad():
                o = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=device).view(1, -1)
                mu, log_std = gaussian_params(meta, o, cfg.meta, averaged=averaged)
                eps = torch.randn(mu.shape, generator=tgen, device=mu.device)
                u = mu + log_std.exp() * eps
                logp = float(log_prob_u(u, mu, log_std)[0])
                z = (0.5 * (1.0 + torch.tanh(u)))[0].cpu().numpy().astype(np.float32)
            if record:
                for k, v in (("obs", np.asarray(obs, dtype=np.float32)), ("z", z),
                             ("log_prob", logp), ("mu", mu[0].cpu().numpy()),
                             ("log_std", log_std[0].cpu().numpy()), ("episode", ep), ("t", t)):
                    rec[k].append(v)
            ent.append(-logp)
            obs, _, term, trunc, info = oenv.step(z)
            total += info["undiscounted"]
            t += info["steps"]
            if term or trunc:
                break
        totals.append(total)
        entropies.append(float(np.mean(ent)))
    return np.array(totals).reshape(len(seeds), d), np.array(entropies), rec


def eval_seeds(seed: int, episodes: int, stream: int = 99) -> list[int]:
    """Reset seeds of evaluation episodes: ``SeedSequence([seed, stream, e])`` (training
    uses stream 7, :func:`continuous.runtime.episode_seed`)."""
    return [int(np.random.SeedSequence([seed, stream, ep]).generate_state(1)[0])
            for ep in range(episodes)]


def evaluate(run_dir: str | Path, episodes: int = 10, seed: int = 0, device: str = "cpu",
             env_fn=None, actor: str = "averaged", policy_tensors: dict | None = None,
             stream: int = 99) -> tuple[dict, dict[str, np.ndarray]]:
    """Run ``episodes`` episodes with the meta-policy ``actor`` (one of :data:`ACTORS`);
    returns the JSON summary and the ``z``-sample arrays. ``policy_tensors``: act with
    these ``{"td3", "meta"}`` networks (a policy snapshot) instead of the newest
    checkpoint's. ``stream``: the episode-seed stream (:func:`eval_seeds`; 99 is
    ``eval``'s, :data:`continuous.select.FRESH_STREAM` the experiments' fresh report)."""
    if episodes < 1:
        raise InputError(f"must be >= 1, got {episodes}", "--episodes", "argument")
    if actor not in ACTORS:
        raise InputError(f"must be one of {', '.join(ACTORS)}, got {actor!r}", "--actor",
                         "argument")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError("CUDA is not available on this machine", "--device", "argument")
    cfg, path, env, td3, meta, _, meta_json = load_learners(run_dir, device, env_fn)
    if policy_tensors is not None:
        load_networks(td3, meta, policy_tensors, str(Path(run_dir) / "config.json"))
    d = env_dims(env)[2]
    averaged = actor == "averaged" and holds_average(meta)
    w = np.array(cfg.meta.w_task)
    k0 = int(cfg.pid.cost_dims[0])
    totals, entropies, rec = rollouts(cfg, env, td3, meta, eval_seeds(seed, episodes, stream),
                                      averaged,
                                      device, torch_seed=seed, record=True)
    names = reward_names(env, d)
    env.close()
    arrays = {k: np.asarray(v) for k, v in rec.items()}
    returns = [float(x) for x in totals @ w]
    costs = [0.0 - float(x) for x in totals[:, k0]]
    summary = {
        "run_dir": str(run_dir), "checkpoint": str(path), "step": meta_json["global_step"],
        "episodes": episodes, "seed": seed, "seed_stream": stream,
        "actor": "averaged" if averaged else "online",
        "task_return": float(np.mean(returns)), "cost": float(np.mean(costs)),
        "entropy": float(np.mean(entropies)),
        "task_return_ci": list(mean_ci(np.array(returns))[1:]),
        "cost_ci": list(mean_ci(np.array(costs))[1:]),
        "vector_return": vector_summary(totals, names),
        "per_episode": {"task_return": returns, "cost": costs,
                        "entropy": [float(e) for e in entropies],
                        "vector_return": totals.tolist()},
        "threshold": float(cfg.pid.thresholds[0]),
        "alpha": cfg.meta.alpha_in(int(meta_json["stage"])), "backup": cfg.meta.backup,
    }
    return summary, arrays
