"""``smorl continuous baseline``: two baselines under the same budget and constraint.

``td3-lagrangian`` — the single-policy CMDP answer
    Flat TD3 (no meta-policy, no ``z``) maximising ``w_task·r − λ·c`` with ``λ`` from
    the PID Lagrangian (``smorl.pid``, docs/math.md §7) on the mean undiscounted episodic cost,
    threshold ``b`` and gains from the config's ``pid`` section, active from the first
    episode. Budget: the same total environment steps as the hierarchical run
    (``stage1_steps + stage2_steps + stage3_steps``), the same networks, batch and update
    ratio (``td3`` section). It *reuses* the low level's TD3 (``continuous.td3``) by
    composition: the reward is the 2-vector ``r̃ = [w_task·r, −c]``, and every batch is
    scalarised with the current ``z_λ = [1, λ]/(1 + λ)``, so ``z_λ·ψ`` is the Lagrangian
    ``Q_task − λ Q_cost`` divided by ``1 + λ`` (same greedy action; twin-min on it) and the
    two critic outputs are the reward and cost critics of a standard TD3-Lagrangian. No
    relabeling (``z_λ`` is not a preference to generalise over); the actor also sees
    ``z_λ`` as an input. The run directory holds ``baseline.json``, ``progress.csv``
    (same keys as the hierarchical trainer, so ``smorl continuous plot`` draws it beside
    it), TensorBoard events and checkpoints; ``--resume`` continues it exactly.

``fixed-z RUN_DIR`` — the best fixed scalarisation for the frozen low level
    Loads the trained low level of a hierarchical run (its latest checkpoint; in Stage 3
    it is frozen) and runs it greedily with each ``z`` of a grid held fixed for whole
    episodes (``--zgrid N``: ``linspace(0,1,N)^d``, or ``--z-file Z.npy``); all
    ``(z, episode)`` pairs run in lockstep with one batched actor call per step, with the
    same episode seeds for every ``z``. The best ``z`` is the one with the highest mean
    task return among those whose mean episodic cost is ``≤ b`` (stationary
    scalarisation, docs/math.md §3 ``F_fixed``). Writes ``OUT/fixed_z.json`` (``status``,
    ``best``, ``min_cost``, one row per ``z``); exit 3 with ``"status": "infeasible"`` if
    no ``z`` is feasible. The best of many few-episode means overstates its return and
    understates its cost; ``--confirm N`` re-measures the best candidates on ``N`` other
    episodes (:func:`confirm_fixed_z`), and ``--test M`` measures the best of those once
    more on ``M`` episodes that chose nothing (:func:`retest_fixed_z`). ``plot`` draws the
    tested numbers where there are any, else the held-out ones.

``near-far RUN_DIR --fixed FIXED_Z.json`` — what switching can gain on the same low level
    Two-``z`` rules (``z_near`` at decisions in the obstacles' region, ``z_far``
    elsewhere; :func:`evaluate_near_far`), candidates from a fixed-``z`` search's table
    (:func:`near_far_candidates`), searched, confirmed and tested by the same protocol
    and episode streams (:func:`near_far_search`). A rule is a deterministic meta-policy,
    so its best tested return at cost ``≤ b`` bounds from below what switching can gain
    over the best fixed ``z``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from smorl.errors import InputError

#: CSV keys of the flat baseline (a subset of the hierarchical trainer's, same names).
FLAT_LOG_KEYS = [
    "charts/episodic_task_return",
    "charts/episodic_cost",
    "charts/episodic_length",
    "charts/episodes",
    "charts/steps_per_s",
    "lagrange/lambda",
    "lagrange/measured_cost",
    "losses/ll_critic",
    "losses/ll_actor",
]


# ---------------------------------------------------------------- flat TD3-Lagrangian


def z_lambda(lam: Any) -> Any:
    """``[1, λ_1, …, λ_m] / (1 + Σλ)``: the scalarisation whose value is the Lagrangian."""
    import numpy as np

    lam = np.atleast_1d(np.asarray(lam, dtype=np.float64))
    return np.concatenate([[1.0], lam]) / (1.0 + lam.sum())


def train_td3_lagrangian(cfg, run_dir: str | Path, env_fn=None,
                         train_weights: Any = None, pid_start: int | None = None,
                         resume: bool = False, stop_at: int | None = None) -> dict[str, Any]:
    """Train the flat baseline for ``cfg.total_steps`` env steps; returns a summary.

    ``train_weights`` (default ``w_task``): the weights of the reward channels in the
    task value the learner maximises, ``r̃_0 = train_weights·r`` (e.g. the goal plus the
    dense progress channel the hierarchical low level also learns from). The reported
    task return is ``w_task·r`` either way, so runs with and without shaping compare on
    the same number; cost channels must have weight 0 (λ prices them).

    ``pid_start`` (default 0, active from the first episode): the PID measures and
    updates only on episodes that end after this many env steps; before, λ stays at
    ``pid.lambda_init``. ``stage1_steps + stage2_steps`` switches the constraint on when
    the hierarchical run's Stage 3 does.

    **Checkpoints and resume.** A checkpoint is written at the first episode end after
    every ``checkpoint_every`` steps, at the end, and when SIGINT/SIGTERM arrives (at the
    end of the episode then running, ≤ one episode later) or ``stop_at`` steps are reached
    (tests); the last two return ``status = "interrupted"``. ``resume=True`` continues
    the run in ``run_dir`` from its newest valid checkpoint, exactly: the resumed run's
    episodes, λ and losses equal an uninterrupted run's. Its ``baseline.json`` is the base:
    ``train_weights`` / ``pid_start`` left ``None`` take the recorded values, other values
    and config changes beyond budgets, logging, device and threads are refused. A finished
    run resumed with a longer budget continues from its final checkpoint, which the budget
    may have cut mid-episode: that episode is dropped and replayed from its start (its
    seed), so the continuation is not the straight longer run's from that episode on."""
    import numpy as np
    import torch

    from continuous import checkpoint as ckpt
    from continuous.config import to_dict, validate, validate_against_env
    from continuous.logger import Logger
    from continuous.replay import ReplayBuffer
    from continuous.td3 import TD3Batch, make_td3, policy, td3_update
    from continuous.trainer import (
        RESUMABLE_CHANGES,
        _diff,
        config_record,
        env_dims,
        episode_seed,
        make_env,
    )
    from smorl.io import write_json
    from smorl.pid import PIDLagrangianVector

    cfg = validate(cfg)
    run_dir = Path(run_dir)
    info_path = run_dir / "baseline.json"
    loaded = None
    if resume:
        record, saved = read_baseline_record(run_dir)
        bad = [k for k in _diff(config_record(saved), config_record(cfg))
               if k not in RESUMABLE_CHANGES]
        if bad:
            raise InputError(f"differs from the run being resumed ({', '.join(bad)})",
                             bad[0], str(info_path))
        for name, given, flag in (("train_weights", train_weights, "--train-weights"),
                                  ("pid_start", pid_start, "--pid-start")):
            if given is not None and not np.array_equal(np.asarray(given, dtype=float),
                                                        np.asarray(record[name], dtype=float)):
                raise InputError(f"{given} differs from the run being resumed "
                                 f"({record[name]})", flag, str(info_path))
        train_weights, pid_start = record["train_weights"], record["pid_start"]
        _, loaded = ckpt.load_newest_valid(run_dir, map_location="cpu",
                                           set_aside_damaged=True)
        if config_record(saved) != config_record(cfg):  # e.g. a longer budget: record it
            write_json(info_path, {**record, "config": to_dict(cfg),
                                   "total_steps": cfg.total_steps})
    elif info_path.exists() or ckpt.checkpoints_newest_first(run_dir):
        raise InputError("already holds a run; pass --resume or choose another --out",
                         "--out", str(run_dir))
    pid_start = 0 if pid_start is None else pid_start
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    device = torch.device(cfg.device)
    env = env_fn() if env_fn is not None else make_env(cfg.env_id, cfg.env_kwargs)
    obs_dim, act_dim, d = env_dims(env)
    validate_against_env(cfg, d)
    t, p = cfg.td3, cfg.pid
    cost_dims = [int(k) for k in p.cost_dims]
    m = len(cost_dims)
    w_task = np.asarray(cfg.meta.w_task, dtype=np.float64)
    w_train = w_task if train_weights is None else np.asarray(train_weights, dtype=np.float64)
    if w_train.shape != (d,) or not np.all(np.isfinite(w_train)):
        raise InputError(f"need {d} finite weights, one per reward channel, got "
                         f"{w_train.tolist()}", "--train-weights", "argument")
    if int(pid_start) != pid_start or pid_start < 0:
        raise InputError(f"must be a step count >= 0, got {pid_start}", "--pid-start",
                         "argument")
    if np.any(w_train[cost_dims] != 0):
        raise InputError(f"the cost channel(s) {cost_dims} must have weight 0 (λ prices "
                         f"them), got {w_train.tolist()}", "--train-weights", "argument")
    low = env.action_space.low.astype(np.float64)
    high = env.action_space.high.astype(np.float64)

    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 1]))
    tgen = torch.Generator(device=device)
    tgen.manual_seed(cfg.seed)
    init_gen = torch.Generator().manual_seed(cfg.seed + 1_000_003)
    state = make_td3(obs_dim, 1 + m, act_dim, t, init_gen, device)
    buf = ReplayBuffer(
        t.buffer_size,
        {
            "obs": ((obs_dim,), np.float32),
            "act": ((act_dim,), np.float32),
            "rew": ((1 + m,), np.float32),
            "next_obs": ((obs_dim,), np.float32),
            "terminated": ((), np.float32),
        },
    )
    pid = PIDLagrangianVector(
        p,
        np.array(p.thresholds),
    )
    step, episode = 0, 0
    window: list[list[float]] = []
    next_log, next_ckpt = cfg.log_every, cfg.checkpoint_every
    returns: list[float] = []
    costs: list[float] = []
    logger_state = None
    if loaded is not None:
        tensors, arrays, meta = loaded
        state.load_state_dict(tensors["td3"])
        tgen.set_state(tensors["torch_rng"].cpu())
        buf.load_state_dict({k[4:]: v for k, v in arrays.items() if k.startswith("buf/")})
        returns = [float(x) for x in arrays["returns"]]
        costs = [float(x) for x in arrays["costs"]]
        rng.bit_generator.state = meta["np_rng"]
        pid.load_state_dict(meta["pid"])
        step, episode = int(meta["global_step"]), int(meta["episode"])
        window = [list(map(float, c)) for c in meta["pid_window"]]
        next_log, next_ckpt = int(meta["next_log"]), int(meta["next_ckpt"])
        logger_state = meta["logger"]
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_json(
            info_path,
            {
                "method": "td3-lagrangian",
                "label": "flat TD3-Lagrangian",
                "total_steps": cfg.total_steps,
                "threshold": float(p.thresholds[0]),
                "train_weights": w_train.tolist(),
                "pid_start": int(pid_start),
                "config": to_dict(cfg),
            },
        )
    logger = Logger(run_dir, FLAT_LOG_KEYS, cfg.tensorboard, logger_state)

    def tens(x):
        return torch.as_tensor(x, device=device)

    def save(pin: bool = False) -> Path:
        arrays = {f"buf/{k}": v for k, v in buf.state_dict().items()}
        arrays["returns"] = np.asarray(returns, dtype=np.float64)
        arrays["costs"] = np.asarray(costs, dtype=np.float64)
        meta = {"global_step": step, "episode": episode, "np_rng": rng.bit_generator.state,
                "pid": pid.state_dict(), "pid_window": window, "next_log": next_log,
                "next_ckpt": next_ckpt, "logger": logger.state_dict(),
                "config": config_record(cfg)}
        return ckpt.save_checkpoint(run_dir, step, {"td3": state.state_dict(),
                                                    "torch_rng": tgen.get_state()},
                                    arrays, meta, keep=cfg.keep_checkpoints, pin=pin)

    stop_signal: list[int] = []
    old_handlers = ckpt.install_stop_handler(stop_signal.append)
    status, path = "done", None
    start_step = step
    t_last, s_last = time.perf_counter(), step
    try:
        while step < cfg.total_steps:
            if stop_signal or (stop_at is not None and step >= stop_at):
                status, path = "interrupted", save()
                break
            obs, _ = env.reset(seed=episode_seed(cfg.seed, episode))
            ep_task, ep_cost, ep_len = 0.0, np.zeros(m), 0
            while True:
                zl = z_lambda(pid.lam).astype(np.float32)
                if step < t.learning_starts:
                    a = rng.uniform(-1.0, 1.0, act_dim)
                else:
                    with torch.no_grad():
                        o = tens(np.asarray(obs, dtype=np.float32)).view(1, -1)
                        a = policy(state.actor, o, tens(zl).view(1, -1))[0].cpu().numpy()
                    a = a.astype(np.float64)
                    if t.expl_noise > 0:
                        a = np.clip(a + rng.normal(0.0, t.expl_noise, act_dim), -1.0, 1.0)
                env_a = (low + 0.5 * (a + 1.0) * (high - low)).astype(env.action_space.dtype)
                next_obs, r, term, trunc, _ = env.step(env_a)
                r = np.asarray(r, dtype=np.float64)
                if not (np.all(np.isfinite(r)) and np.all(np.isfinite(next_obs))):
                    raise FloatingPointError(f"non-finite reward or observation at step {step}")
                rt = np.concatenate([[w_train @ r], r[cost_dims]])
                buf.add(obs=obs, act=a, rew=rt, next_obs=next_obs, terminated=float(term))
                ep_task += float(w_task @ r)
                ep_cost -= r[cost_dims]
                ep_len += 1
                step += 1
                obs = next_obs
                if step > t.learning_starts:
                    for _ in range(t.updates_per_step):
                        idx = buf.sample_indices(rng, t.batch_size)
                        b = buf.get(idx)
                        zb = tens(np.broadcast_to(zl, (t.batch_size, 1 + m)).copy())
                        batch = TD3Batch(
                            tens(b["obs"]),
                            zb,
                            tens(b["act"]),
                            tens(b["rew"]),
                            tens(b["next_obs"]),
                            tens(b["terminated"]),
                        )
                        info = td3_update(state, batch, None, t, tgen)
                        logger.record("losses/ll_critic", info["critic_loss"])
                        if "actor_loss" in info:
                            logger.record("losses/ll_actor", info["actor_loss"])
                if term or trunc or step >= cfg.total_steps:
                    break
                if step >= next_log:
                    next_log = _dump(logger, step, episode, pid, cfg, t_last, s_last)
                    t_last, s_last = time.perf_counter(), step
            if term or trunc:
                logger.record("charts/episodic_task_return", ep_task)
                logger.record("charts/episodic_cost", ep_cost[0])
                logger.record("charts/episodic_length", ep_len)
                returns.append(float(ep_task))
                costs.append(float(ep_cost[0]))
                episode += 1
                if step > pid_start:  # episodes that end after the PID's start step
                    window.append(list(ep_cost))
                if len(window) >= p.update_every:
                    measured = np.mean(np.array(window), axis=0)
                    pid.update(measured)
                    logger.record("lagrange/measured_cost", float(measured[0]))
                    window = []
            if step >= next_log or step >= cfg.total_steps:
                next_log = _dump(logger, step, episode, pid, cfg, t_last, s_last)
                t_last, s_last = time.perf_counter(), step
            if step >= next_ckpt and step < cfg.total_steps and (term or trunc):
                next_ckpt = (step // cfg.checkpoint_every + 1) * cfg.checkpoint_every
                save()
                ckpt.fault_point("flat_episode")  # SMORL_FAULT=flat_episode:n (crash tests)
        if status == "done" and loaded is not None and step == start_step:
            path = ckpt.latest_checkpoint(run_dir)  # resumed a finished run: nothing to do
        elif status == "done":
            path = save(pin=True)
    finally:
        ckpt.restore_handlers(old_handlers)
        logger.close()
        env.close()
    summary = {
        "method": "td3-lagrangian",
        "status": status,
        "steps": step,
        "episodes": episode,
        "final_lambda": float(pid.lam[0]),
        "checkpoint": str(path),
        "returns": returns,
        "costs": costs,
    }
    if status == "done" and not (step == start_step and (run_dir / "result.json").exists()):
        write_json(run_dir / "result.json", summary)
    return summary


def read_baseline_record(run_dir: str | Path) -> tuple[dict[str, Any], Any]:
    """``(record, config)``: ``baseline.json`` of a flat-baseline run directory and its
    validated :class:`~continuous.config.TrainConfig`; every problem is one
    :class:`InputError` naming the file (and the field)."""
    import json

    from continuous.config import config_from_data

    path = Path(run_dir) / "baseline.json"
    if not path.exists():
        raise InputError("no baseline.json: not a flat-baseline run", "--out", str(run_dir))
    try:
        rec = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"not valid JSON ({exc})", None, str(path)) from None
    if not isinstance(rec, dict) or rec.get("method") != "td3-lagrangian":
        raise InputError("not a td3-lagrangian record", "method", str(path))
    for key in ("config", "train_weights", "pid_start"):
        if key not in rec:
            raise InputError("missing (written by an older version, which could not "
                             "resume)", key, str(path))
    return rec, config_from_data(rec["config"], str(path), "config")


def _dump(logger, step: int, episode: int, pid, cfg, t_last: float, s_last: int) -> int:
    now = time.perf_counter()
    logger.record("charts/episodes", episode)
    logger.record("charts/steps_per_s", (step - s_last) / max(now - t_last, 1e-9))
    logger.record("lagrange/lambda", float(pid.lam[0]))
    logger.dump(step)
    return (step // cfg.log_every + 1) * cfg.log_every


# ---------------------------------------------------------------- best fixed z


#: Episode-seed streams of the fixed-``z`` evaluation: episode ``e`` of the search starts
#: from ``SeedSequence([seed, SEARCH_STREAM, e])``, the held-out confirmation from
#: ``CONFIRM_STREAM`` — other episodes than those the ``z`` was selected on — and the test
#: of the confirmation's choice from ``TEST_STREAM``, episodes that chose nothing.
SEARCH_STREAM, CONFIRM_STREAM, TEST_STREAM = 55, 56, 57

#: At most this many envs step in lockstep at once; more rows run in blocks of this size
#: on the same envs, each reset with its episode's seed (one corridor env holds ≈ 12 MB:
#: 1 500 of them in each of two processes did not fit in 24 GiB, and memory of closed envs
#: is not returned to the OS). The actor's output for a row does not depend on the block
#: it is batched in (tested), so the numbers do not depend on this size.
MAX_LOCKSTEP_ENVS = 600

#: Envs kept between lockstep rollouts of one process, per ``(env_id, env_kwargs)``: a
#: search, its confirmation and its test are three rollouts, and each building (and
#: closing) its own block once held ≈ 1 000 envs' memory at the confirmation (12.5 GB; one
#: of two processes was killed for memory). Every episode resets its env with its own
#: seed, so which env of the pool runs it does not change its numbers (tested).
_ENV_POOL: dict[tuple[str, str], list] = {}


def evaluate_fixed_z(
    run_dir: str | Path, Z: Any, episodes: int = 2, seed: int = 0, device: str = "cpu",
    env_fn=None, stream: int = SEARCH_STREAM, checkpoint: str | Path | None = None,
) -> dict[str, Any]:
    """Mean task return and cost of the run's frozen low level under each fixed ``z``
    (every ``z`` on the same ``episodes`` episode seeds of ``stream``), from its newest
    checkpoint or the given one."""
    return _rollouts(run_dir, Z, None, episodes, seed, device, env_fn, stream,
                     checkpoint=checkpoint)


def evaluate_near_far(
    run_dir: str | Path, Z_near: Any, Z_far: Any, episodes: int = 2, seed: int = 0,
    device: str = "cpu", env_fn=None, stream: int = SEARCH_STREAM, margin: float = 0.0,
    every: int | None = None, checkpoint: str | Path | None = None,
) -> dict[str, Any]:
    """The frozen low level under a two-``z`` switching rule, one rule per row of
    ``Z_near`` / ``Z_far``: at each of the meta-policy's decision times (every
    ``meta.K`` steps from the episode's start) it takes ``z_near`` where the env's
    ``near_obstacles(xy, margin)`` holds, else ``z_far``. A deterministic, state-dependent
    meta-policy, so it lies in the meta-policy's class; the best such rule is a lower
    bound on what switching can gain over the best fixed ``z`` of the same low level
    (a rule with ``z_near = z_far`` is that fixed ``z``, step for step). ``every``
    decides every that many steps instead of ``meta.K`` (how much finer decisions could
    gain). Also returns ``near_fraction``, the share of decisions taken near the
    obstacles, and ``K``, the steps between decisions."""
    return _rollouts(run_dir, Z_near, Z_far, episodes, seed, device, env_fn, stream, margin,
                     every, checkpoint)


def _rollouts(
    run_dir: str | Path, Z: Any, Z_far: Any | None, episodes: int, seed: int, device: str,
    env_fn, stream: int, margin: float = 0.0, every: int | None = None,
    checkpoint: str | Path | None = None,
) -> dict[str, Any]:
    """Rows of ``Z`` (and, for a near/far rule, ``Z_far``) × ``episodes`` episodes in
    lockstep, one batched actor call per step, the same episode seeds for every row."""
    import numpy as np

    from continuous.evaluate import load_learners
    from continuous.trainer import env_dims

    cfg, path, first, td3, _, _, meta = load_learners(run_dir, device, env_fn, checkpoint)
    d = env_dims(first)[2]
    Zs = [np.asarray(Z, dtype=np.float32)]
    if Z_far is not None:
        Zs.append(np.asarray(Z_far, dtype=np.float32))
    K = _check_rollout_args(run_dir, cfg, first, Zs, d, every)
    n = len(Zs[0]) * episodes
    # flat row i: z index i // episodes, episode i % episodes
    rows = [np.repeat(A, episodes, axis=0) for A in Zs]
    w = np.asarray(cfg.meta.w_task)
    k0 = int(cfg.pid.cost_dims[0])
    total = np.zeros((n, d))
    decisions = near_decisions = 0
    envs = _lockstep_envs(cfg, first, n, env_fn)
    for lo in range(0, n, MAX_LOCKSTEP_ENVS):  # blocks of rows in lockstep (memory)
        hi = min(n, lo + MAX_LOCKSTEP_ENVS)
        seeds = [
            int(np.random.SeedSequence([seed, stream, (lo + j) % episodes]).generate_state(1)[0])
            for j in range(hi - lo)
        ]
        dec, near = _lockstep_block(envs[: hi - lo], seeds, [A[lo:hi] for A in rows],
                                    total[lo:hi], td3.actor, device, K, margin)
        decisions += dec
        near_decisions += near
    first.close()
    if env_fn is not None:  # pooled envs stay open for the next rollout
        for e in envs[1:]:
            e.close()
    m = len(Zs[0])
    ret = (total @ w).reshape(m, episodes)
    cost = (-total[:, k0]).reshape(m, episodes)
    out = {
        "run_dir": str(run_dir),
        "checkpoint": str(path),
        "step": meta["global_step"],
        "threshold": float(cfg.pid.thresholds[0]),
        "episodes": episodes,
        "seed": seed,
        "z": Zs[0],
        "task_return": ret.mean(1),
        "cost": cost.mean(1),
        "per_episode": {"task_return": ret, "cost": cost},
    }
    if Z_far is not None:
        out.update(z_near=Zs[0], z_far=Zs[1], margin=float(margin), K=K,
                   near_fraction=near_decisions / max(decisions, 1))
    return out


def _check_rollout_args(run_dir, cfg, first, Zs: list, d: int, every: int | None) -> int:
    """Check the ``z`` rows (and that a near/far rule has ``near_obstacles``); returns the
    steps between decisions. Closes ``first`` before raising."""
    import numpy as np

    for A in Zs:
        if A.ndim != 2 or A.shape != Zs[0].shape or A.shape[1] != d or np.any(A < 0) \
                or np.any(A > 1):
            first.close()
            raise InputError(f"z must have shape (n, {d}) with entries in [0, 1]", "Z",
                             "argument")
    if len(Zs) > 1 and not hasattr(first.unwrapped, "near_obstacles"):
        first.close()
        raise InputError("a near/far rule needs an env with near_obstacles(xy) (the "
                         "corridor)", "env_id", str(run_dir))
    K = int(cfg.meta.K if every is None else every)
    if K < 1:
        first.close()
        raise InputError(f"must be >= 1, got {K}", "every", "argument")
    return K


def _lockstep_envs(cfg, first, n: int, env_fn) -> list:
    """``first`` and enough more envs for ``min(n, MAX_LOCKSTEP_ENVS)`` rows at once."""
    from continuous.trainer import make_env

    # one block of envs, reused (reset with each episode's seed) by every block of rows
    # and, from the pool, by later rollouts: memory freed by closing envs is not returned
    # to the OS
    need = min(n, MAX_LOCKSTEP_ENVS) - 1
    if env_fn is None:
        pool = _ENV_POOL.setdefault((cfg.env_id, cfg.env_kwargs), [])
        pool.extend(make_env(cfg.env_id, cfg.env_kwargs) for _ in range(need - len(pool)))
        return [first, *pool[:need]]
    return [first, *(env_fn() for _ in range(need))]


def _lockstep_block(envs: list, seeds: list[int], rows: list, total: Any, actor, device: str,
                    K: int, margin: float) -> tuple[int, int]:
    """Run one episode per env (reset with its seed) greedily under its row's ``z`` (for a
    near/far rule, ``rows = [z_near, z_far]``, chosen every ``K`` steps); adds each
    episode's reward vector to its row of ``total``. Returns the number of decisions and
    of those taken near the obstacles."""
    import numpy as np
    import torch

    from continuous.td3 import policy

    space = envs[0].action_space
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    obs = np.stack([e.reset(seed=s)[0] for e, s in zip(envs, seeds)])
    alive = np.ones(len(envs), dtype=bool)
    zz = rows[0].copy()
    decisions = near_decisions = t = 0
    while alive.any():
        idx = np.flatnonzero(alive)
        if len(rows) > 1 and t % K == 0:  # every episode starts at t = 0
            near = np.asarray([bool(envs[i].unwrapped.near_obstacles(obs[i, :2], margin))
                               for i in idx])
            zz[idx] = np.where(near[:, None], rows[0][idx], rows[1][idx])
            decisions += len(idx)
            near_decisions += int(near.sum())
        with torch.no_grad():
            o = torch.as_tensor(obs[idx].astype(np.float32), device=device)
            a = policy(actor, o, torch.as_tensor(zz[idx], device=device))
            a = a.cpu().numpy().astype(np.float64)
        act = (low + 0.5 * (a + 1.0) * (high - low)).astype(space.dtype)
        for j, i in enumerate(idx):
            o2, r, term, trunc, _ = envs[i].step(act[j])
            total[i] += np.asarray(r, dtype=np.float64)
            obs[i] = o2
            if term or trunc:
                alive[i] = False
        t += 1
    return decisions, near_decisions


def best_fixed_z(res: dict[str, Any], b: float | None = None) -> dict[str, Any]:
    """Pick the best feasible ``z`` (highest mean task return with mean cost ≤ b; ``b``
    defaults to the run's threshold)."""
    import numpy as np

    ret, cost = np.asarray(res["task_return"]), np.asarray(res["cost"])
    b = res["threshold"] if b is None else float(b)
    feasible = cost <= b
    out = {
        "status": "ok" if feasible.any() else "infeasible",
        "n_feasible": int(feasible.sum()),
        "n_z": len(ret),
        "min_cost": float(cost.min()),
    }
    i_min = int(np.argmin(cost))
    out["min_cost_z"] = res["z"][i_min].tolist()
    if feasible.any():
        i = int(np.flatnonzero(feasible)[np.argmax(ret[feasible])])
        out["best"] = {
            "z": res["z"][i].tolist(),
            "task_return": float(ret[i]),
            "cost": float(cost[i]),
            "index": i,
        }
    else:
        out["best"] = None
    i_un = int(np.argmax(ret))
    out["best_unconstrained"] = {
        "z": res["z"][i_un].tolist(),
        "task_return": float(ret[i_un]),
        "cost": float(cost[i_un]),
    }
    return out


def _episode_stats(per_r: Any, per_c: Any) -> dict[str, Any]:
    """Means and standard errors of one ``z``'s per-episode task returns and costs."""
    import numpy as np

    n = len(per_r)
    scale = 1.0 / np.sqrt(n)
    return {
        "task_return": float(np.mean(per_r)), "cost": float(np.mean(per_c)),
        "task_return_se": float(np.std(per_r, ddof=1) * scale) if n > 1 else None,
        "cost_se": float(np.std(per_c, ddof=1) * scale) if n > 1 else None,
    }


def confirm_fixed_z(
    run_dir: str | Path, res: dict[str, Any], pick: dict[str, Any], top: int = 5,
    episodes: int = 15, seed: int = 0, device: str = "cpu", env_fn=None,
    b: float | None = None, test: int = 0, evaluate=None,
) -> dict[str, Any]:
    """Re-evaluate the search's ``top`` best feasible ``z`` (by search return; the
    ``top`` least costly ones if none is feasible) on ``episodes`` fresh episodes
    (:data:`CONFIRM_STREAM`).

    The best of many noisy means is biased upwards: the search's ``best`` overstates what
    that ``z`` returns, and understates its cost, by about the spread of its few episodes.
    The held-out means of the same ``z`` are unbiased; ``selected`` is the search's choice
    measured on them, ``best`` the highest held-out return with held-out cost ``≤ b``
    among the candidates (a maximum over ``top`` means, so still optimistic: chosen on the
    same episodes that measure it, its return is overstated and its cost understated by
    about a standard error, which are given). ``test > 0`` measures that choice once more,
    on ``test`` episodes of :data:`TEST_STREAM` that chose nothing: ``test`` holds its
    unbiased return and cost, and ``feasible`` whether that cost is ``≤ b`` (``test`` is
    ``None`` when no candidate was feasible). ``b`` defaults to the run's threshold;
    ``pick`` must be :func:`best_fixed_z` at the same ``b``. ``evaluate(indices,
    episodes, stream)`` measures rows of ``res`` (default: the fixed ``z`` ``res["z"]`` on
    the checkpoint that measured ``res``; :func:`near_far_search` passes its rules)."""
    import numpy as np

    ret, cost = np.asarray(res["task_return"]), np.asarray(res["cost"])
    b = res["threshold"] if b is None else float(b)
    feasible = np.flatnonzero(cost <= b)
    if feasible.size:
        order = feasible[np.argsort(-ret[feasible], kind="stable")]
    else:
        order = np.argsort(cost, kind="stable")
    idx = order[:top]
    if evaluate is None:
        evaluate = _fixed_z_rows(run_dir, res["z"], res["checkpoint"], seed, device, env_fn)
    held = evaluate(idx, episodes, CONFIRM_STREAM)
    per_r, per_c = held["per_episode"]["task_return"], held["per_episode"]["cost"]
    rows = [
        {"z": res["z"][i].tolist(), "index": int(i),
         "search_return": float(ret[i]), "search_cost": float(cost[i]),
         **_episode_stats(per_r[j], per_c[j])}
        for j, i in enumerate(idx)
    ]
    ok = [r for r in rows if r["cost"] <= b]
    chosen = pick.get("best")
    best = max(ok, key=lambda r: r["task_return"]) if ok else None
    out = {
        "threshold": b,
        "episodes": episodes,
        "seed": seed,
        "stream": CONFIRM_STREAM,
        "candidates": rows,
        "selected": next((r for r in rows if chosen and r["index"] == chosen["index"]), None),
        "best": best,
    }
    if test:
        out["test"] = None if best is None else retest_fixed_z(
            run_dir, best, b, episodes=test, seed=seed, evaluate=evaluate)
    return out


def _fixed_z_rows(run_dir, Z, checkpoint, seed: int, device: str, env_fn):
    """``evaluate(indices, episodes, stream)`` of :func:`confirm_fixed_z`: rows of ``Z``
    as fixed ``z`` on the low level of ``checkpoint``."""
    def evaluate(ix, n, stream):
        return evaluate_fixed_z(run_dir, Z[ix], episodes=n, seed=seed, device=device,
                                env_fn=env_fn, stream=stream, checkpoint=checkpoint)
    return evaluate


def retest_fixed_z(
    run_dir: str | Path, row: dict[str, Any], b: float, episodes: int, seed: int = 0,
    device: str = "cpu", env_fn=None, evaluate=None, checkpoint: str | Path | None = None,
) -> dict[str, Any]:
    """The confirmation's choice ``row`` (its ``z`` and grid ``index``) measured on
    ``episodes`` episodes of :data:`TEST_STREAM`: unbiased, since these episodes chose
    nothing; ``feasible`` is whether the tested cost is ``≤ b``. ``evaluate`` as in
    :func:`confirm_fixed_z` (it is given ``[row["index"]]``); default: ``row["z"]`` as a
    fixed ``z`` on ``checkpoint`` (default: the newest)."""
    import numpy as np

    if evaluate is None:
        only = _fixed_z_rows(run_dir, np.asarray([row["z"]], np.float32), checkpoint, seed,
                             device, env_fn)
        got = only(np.asarray([0]), episodes, TEST_STREAM)
    else:
        got = evaluate(np.asarray([row["index"]]), episodes, TEST_STREAM)
    stats = _episode_stats(got["per_episode"]["task_return"][0], got["per_episode"]["cost"][0])
    return {"z": row["z"], "index": row["index"], "episodes": episodes, "seed": seed,
            "stream": TEST_STREAM, **stats, "feasible": bool(stats["cost"] <= b)}


# ---------------------------------------------------------------- near/far switching rule


#: Where a near/far search draws its ``z_far`` candidates from (:func:`near_far_candidates`).
FAR_POOLS = ("all", "feasible")


def near_far_candidates(
    table: list[dict[str, Any]], b: float, near_top: int, far_top: int,
    far_pool: str = "all",
) -> tuple[Any, Any]:
    """The rules a near/far search tries, from a fixed-``z`` search's ``table``: every
    pair of a ``z_near`` among the ``near_top`` best search returns with search cost
    ``≤ b`` (the least costly ones if none is) and a ``z_far`` among the ``far_top`` best
    search returns at any cost (``far_pool = "all"``: fast ``z`` away from the obstacles)
    or among those with search cost ``≤ b`` (``"feasible"``: then the ``z_near`` and
    ``z_far`` lists overlap, and every fixed ``z`` of the shorter list is one of the
    rules). A ``z`` in both lists gives the pair ``(z, z)``, which is that fixed ``z``.
    Returns ``(Z_near, Z_far)``, one row per rule."""
    import numpy as np

    if far_pool not in FAR_POOLS:
        raise InputError(f"must be one of {', '.join(FAR_POOLS)}, got {far_pool!r}",
                         "far_pool", "argument")
    Z = np.asarray([r["z"] for r in table], dtype=np.float32)
    ret = np.asarray([r["task_return"] for r in table], dtype=float)
    cost = np.asarray([r["cost"] for r in table], dtype=float)
    feas = np.flatnonzero(cost <= b)
    safe_first = (feas[np.argsort(-ret[feas], kind="stable")] if feas.size
                  else np.argsort(cost, kind="stable"))
    near = safe_first[:near_top]
    far = (np.argsort(-ret, kind="stable") if far_pool == "all" else safe_first)[:far_top]
    pairs = [(i, j) for i in near for j in far]
    return Z[[i for i, _ in pairs]], Z[[j for _, j in pairs]]


def near_far_search(
    run_dir: str | Path, Z_near: Any, Z_far: Any, episodes: int, confirm: int, top: int,
    test: int, seed: int = 0, margin: float = 0.0, device: str = "cpu", env_fn=None,
    every: int | None = None, checkpoint: str | Path | None = None,
) -> dict[str, Any]:
    """The best near/far rule (:func:`evaluate_near_far`) by the fixed-``z`` protocol:
    search every rule on ``episodes`` episodes, re-measure the ``top`` best feasible on
    ``confirm`` fresh ones, and test the best of those on ``test`` more
    (:func:`confirm_fixed_z`, :func:`retest_fixed_z`), all on one checkpoint (the given
    one, else the newest when the search starts). ``res["z"]`` rows are
    ``[z_near, z_far]``."""
    import numpy as np

    Zn, Zf = np.asarray(Z_near, np.float32), np.asarray(Z_far, np.float32)

    def evaluate(ix, n, stream):
        nonlocal checkpoint  # the search's checkpoint, for the confirmation and test
        got = evaluate_near_far(run_dir, Zn[ix], Zf[ix], episodes=n, seed=seed,
                                device=device, env_fn=env_fn, stream=stream, margin=margin,
                                every=every, checkpoint=checkpoint)
        checkpoint = got["checkpoint"]
        return got

    res = evaluate(np.arange(len(Zn)), episodes, SEARCH_STREAM)
    res["z"] = np.stack([Zn, Zf], axis=1)
    pick = best_fixed_z(res)
    confirmed = (confirm_fixed_z(run_dir, res, pick, top=top, episodes=confirm, seed=seed,
                                 device=device, env_fn=env_fn, test=test, evaluate=evaluate)
                 if confirm else None)
    return {"res": res, "pick": pick, "confirmed": confirmed}
