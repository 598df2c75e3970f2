"""The flat TD3-Lagrangian baseline (``smorl continuous baseline td3-lagrangian``).

The single-policy CMDP answer: flat TD3 (no meta-policy, no preference ``z``) maximising
``w_task·r − λ·c`` with ``λ`` from the PID Lagrangian (``smorl.pid``, docs/math.md §7) on
the mean undiscounted episodic cost, threshold ``b`` and gains from the config's ``pid``
section. Budget: the same total environment steps as the hierarchical run
(``stage1_steps + stage2_steps + stage3_steps``), the same networks, batch and update
ratio (``td3`` section).

It is the low level's own learner (:class:`continuous.lowlevel.LowLevelLearner`) asked a
different question: the reward is the 2-vector ``r̃ = [train_weights·r, −c]`` and every
update is scalarised with the current ``z_λ = [1, λ]/(1 + λ)`` (:func:`z_lambda`), so
``z_λ·ψ`` is the Lagrangian ``Q_task − λ Q_cost`` divided by ``1 + λ`` (same greedy action;
twin-min on it) and the two critic outputs are the reward and cost critics of a standard
TD3-Lagrangian. No relabeling (``z_λ`` is not a preference to generalise over) and raw
rewards; the actor also sees ``z_λ`` as an input. The run directory holds
``baseline.json``, ``progress.csv`` (the hierarchical trainer's keys, so ``smorl
continuous plot`` draws it beside it), TensorBoard events, checkpoints and, at the end,
``result.json``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from continuous import checkpoint as ckpt
from continuous.config import (
    TrainConfig,
    config_from_data,
    to_dict,
    validate,
    validate_against_env,
)
from continuous.logger import Logger
from continuous.lowlevel import LowLevelLearner
from continuous.resume import RESUMABLE_CHANGES, config_record, diff_fields
from continuous.runtime import env_dims, episode_seed, make_env
from smorl.errors import InputError
from smorl.io import read_json, write_json
from smorl.pid import PIDLagrangianVector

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


def z_lambda(lam: Any) -> np.ndarray:
    """``[1, λ_1, …, λ_m] / (1 + Σλ)``: the scalarisation whose value is the Lagrangian."""
    lam = np.atleast_1d(np.asarray(lam, dtype=np.float64))
    return np.concatenate([[1.0], lam]) / (1.0 + lam.sum())


def read_baseline_record(run_dir: str | Path) -> tuple[dict[str, Any], TrainConfig]:
    """``(record, config)``: ``baseline.json`` of a flat-baseline run directory and its
    validated :class:`~continuous.config.TrainConfig`; every problem is one
    :class:`InputError` naming the file (and the field)."""
    path = Path(run_dir) / "baseline.json"
    if not path.exists():
        raise InputError("no baseline.json: not a flat-baseline run", "--out", str(run_dir))
    rec = read_json(path)
    if not isinstance(rec, dict) or rec.get("method") != "td3-lagrangian":
        raise InputError("not a td3-lagrangian record", "method", str(path))
    for key in ("config", "train_weights", "pid_start"):
        if key not in rec:
            raise InputError("missing (written by an older version, which could not "
                             "resume)", key, str(path))
    return rec, config_from_data(rec["config"], str(path), "config")


def train_td3_lagrangian(cfg: TrainConfig, run_dir: str | Path, env_fn=None,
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
    cfg = validate(cfg)
    run_dir = Path(run_dir)
    loaded = None
    if resume:
        train_weights, pid_start, loaded = _resume_record(cfg, run_dir, train_weights,
                                                          pid_start)
    elif (run_dir / "baseline.json").exists() or ckpt.checkpoints_newest_first(run_dir):
        raise InputError("already holds a run; pass --resume or choose another --out",
                         "--out", str(run_dir))
    run = FlatRun(cfg, run_dir, env_fn, train_weights, 0 if pid_start is None else pid_start,
                  loaded)
    return run.train(stop_at)


def _resume_record(cfg: TrainConfig, run_dir: Path, train_weights: Any,
                   pid_start: int | None) -> tuple[Any, Any, tuple]:
    """The recorded ``(train_weights, pid_start)`` of the run being resumed and its newest
    valid checkpoint; a config or argument that differs where a resume may not change is
    an :class:`InputError`. A longer budget is recorded in ``baseline.json``."""
    info_path = run_dir / "baseline.json"
    record, saved = read_baseline_record(run_dir)
    bad = [k for k in diff_fields(config_record(saved), config_record(cfg))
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
    _, loaded = ckpt.load_newest_valid(run_dir, map_location="cpu", set_aside_damaged=True)
    if config_record(saved) != config_record(cfg):  # e.g. a longer budget: record it
        write_json(info_path, {**record, "config": to_dict(cfg),
                               "total_steps": cfg.total_steps})
    return record["train_weights"], record["pid_start"], loaded


class FlatRun:
    """State holder of one flat TD3-Lagrangian run (built fresh or from ``loaded``)."""

    def __init__(self, cfg: TrainConfig, run_dir: Path, env_fn, train_weights: Any,
                 pid_start: int, loaded: tuple | None):
        self.cfg, self.run_dir, self.pid_start = cfg, run_dir, pid_start
        if cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        device = torch.device(cfg.device)
        self.env = env_fn() if env_fn is not None else make_env(cfg.env_id, cfg.env_kwargs)
        obs_dim, act_dim, d = env_dims(self.env)
        validate_against_env(cfg, d)
        self.cost_dims = [int(k) for k in cfg.pid.cost_dims]
        self.w_task = np.asarray(cfg.meta.w_task, dtype=np.float64)
        self.w_train = self._check_args(train_weights, pid_start, d)
        self.act_low = self.env.action_space.low.astype(np.float64)
        self.act_high = self.env.action_space.high.astype(np.float64)
        self.rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 1]))
        self.tgen = torch.Generator(device=device)
        self.tgen.manual_seed(cfg.seed)
        init_gen = torch.Generator().manual_seed(cfg.seed + 1_000_003)
        self.learner = LowLevelLearner(obs_dim, 1 + len(self.cost_dims), act_dim, cfg.td3,
                                       self.rng, self.tgen, init_gen, device, store_z=False,
                                       scale_rewards=False)
        self.pid = PIDLagrangianVector(cfg.pid, np.array(cfg.pid.thresholds))
        self.step, self.episode = 0, 0
        self.window: list[list[float]] = []
        self.next_log, self.next_ckpt = cfg.log_every, cfg.checkpoint_every
        self.returns: list[float] = []
        self.costs: list[float] = []
        self.resumed = loaded is not None
        logger_state = self._restore(loaded) if loaded is not None else self._record()
        self.logger = Logger(run_dir, FLAT_LOG_KEYS, cfg.tensorboard, logger_state)

    def _check_args(self, train_weights: Any, pid_start: int, d: int) -> np.ndarray:
        """The training weights (``w_task`` by default), after checking both arguments."""
        w_train = (self.w_task if train_weights is None
                   else np.asarray(train_weights, dtype=np.float64))
        if w_train.shape != (d,) or not np.all(np.isfinite(w_train)):
            raise InputError(f"need {d} finite weights, one per reward channel, got "
                             f"{w_train.tolist()}", "--train-weights", "argument")
        if int(pid_start) != pid_start or pid_start < 0:
            raise InputError(f"must be a step count >= 0, got {pid_start}", "--pid-start",
                             "argument")
        if np.any(w_train[self.cost_dims] != 0):
            raise InputError(f"the cost channel(s) {self.cost_dims} must have weight 0 (λ "
                             f"prices them), got {w_train.tolist()}", "--train-weights",
                             "argument")
        return w_train

    # ------------------------------------------------------------ records and checkpoints

    def _record(self) -> None:
        """A fresh run: write ``baseline.json`` (what :func:`read_baseline_record` reads)."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        write_json(self.run_dir / "baseline.json", {
            "method": "td3-lagrangian",
            "label": "flat TD3-Lagrangian",
            "total_steps": self.cfg.total_steps,
            "threshold": float(self.cfg.pid.thresholds[0]),
            "train_weights": self.w_train.tolist(),
            "pid_start": int(self.pid_start),
            "config": to_dict(self.cfg),
        })

    def _restore(self, loaded: tuple) -> dict:
        tensors, arrays, meta = loaded
        self.learner.state.load_state_dict(tensors["td3"])
        self.tgen.set_state(tensors["torch_rng"].cpu())
        self.learner.buf.load_state_dict({k[4:]: v for k, v in arrays.items()
                                          if k.startswith("buf/")})
        self.returns = [float(x) for x in arrays["returns"]]
        self.costs = [float(x) for x in arrays["costs"]]
        self.rng.bit_generator.state = meta["np_rng"]
        self.pid.load_state_dict(meta["pid"])
        self.step, self.episode = int(meta["global_step"]), int(meta["episode"])
        self.window = [list(map(float, c)) for c in meta["pid_window"]]
        self.next_log, self.next_ckpt = int(meta["next_log"]), int(meta["next_ckpt"])
        return meta["logger"]

    def save(self, pin: bool = False) -> Path:
        arrays = {f"buf/{k}": v for k, v in self.learner.buf.state_dict().items()}
        arrays["returns"] = np.asarray(self.returns, dtype=np.float64)
        arrays["costs"] = np.asarray(self.costs, dtype=np.float64)
        meta = {"global_step": self.step, "episode": self.episode,
                "np_rng": self.rng.bit_generator.state, "pid": self.pid.state_dict(),
                "pid_window": self.window, "next_log": self.next_log,
                "next_ckpt": self.next_ckpt, "logger": self.logger.state_dict(),
                "config": config_record(self.cfg)}
        tensors = {"td3": self.learner.state.state_dict(), "torch_rng": self.tgen.get_state()}
        return ckpt.save_checkpoint(self.run_dir, self.step, tensors, arrays, meta,
                                    keep=self.cfg.keep_checkpoints, pin=pin)

    # ------------------------------------------------------------ training

    def train(self, stop_at: int | None) -> dict[str, Any]:
        """Run to ``total_steps`` (or ``stop_at``, or a signal) and return the summary."""
        cfg = self.cfg
        stop_signal: list[int] = []
        old_handlers = ckpt.install_stop_handler(stop_signal.append)
        status, path = "done", None
        start_step = self.step
        self._t_last, self._s_last = time.perf_counter(), self.step
        try:
            while self.step < cfg.total_steps:
                if stop_signal or (stop_at is not None and self.step >= stop_at):
                    status, path = "interrupted", self.save()
                    break
                ended = self._episode()
                if self.step >= self.next_log or self.step >= cfg.total_steps:
                    self._dump()
                if self.step >= self.next_ckpt and self.step < cfg.total_steps and ended:
                    self.next_ckpt = (self.step // cfg.checkpoint_every + 1) \
                        * cfg.checkpoint_every
                    self.save()
                    ckpt.fault_point("flat_episode")  # SMORL_FAULT=flat_episode:n (crash tests)
            if status == "done" and self.resumed and self.step == start_step:
                path = ckpt.latest_checkpoint(self.run_dir)  # a finished run: nothing to do
            elif status == "done":
                path = self.save(pin=True)
        finally:
            ckpt.restore_handlers(old_handlers)
            self.logger.close()
            self.env.close()
        summary = {"method": "td3-lagrangian", "status": status, "steps": self.step,
                   "episodes": self.episode, "final_lambda": float(self.pid.lam[0]),
                   "checkpoint": str(path), "returns": self.returns, "costs": self.costs}
        if status == "done" and not (self.step == start_step
                                     and (self.run_dir / "result.json").exists()):
            write_json(self.run_dir / "result.json", summary)
        return summary

    def _episode(self) -> bool:
        """Run one episode (or to the budget's end); True when it ended in the env."""
        cfg, t, cd = self.cfg, self.cfg.td3, self.cost_dims
        obs, _ = self.env.reset(seed=episode_seed(cfg.seed, self.episode))
        ep_task, ep_cost, ep_len = 0.0, np.zeros(len(cd)), 0
        while True:
            zl = z_lambda(self.pid.lam).astype(np.float32)
            a = self.learner.act(obs, zl, explore=True, random=self.step < t.learning_starts)
            env_a = self.act_low + 0.5 * (a + 1.0) * (self.act_high - self.act_low)
            next_obs, r, term, trunc, _ = self.env.step(env_a.astype(self.env.action_space.dtype))
            r = np.asarray(r, dtype=np.float64)
            if not (np.all(np.isfinite(r)) and np.all(np.isfinite(next_obs))):
                raise FloatingPointError(f"non-finite reward or observation at step {self.step}")
            self.learner.buf.add(obs=obs, act=a, rew=np.concatenate([[self.w_train @ r], r[cd]]),
                                 next_obs=next_obs, terminated=float(term))
            ep_task += float(self.w_task @ r)
            ep_cost -= r[cd]
            ep_len += 1
            self.step += 1
            obs = next_obs
            if self.step > t.learning_starts:
                for _ in range(t.updates_per_step):
                    info = self.learner.update(z=zl)
                    self.logger.record("losses/ll_critic", info["critic_loss"])
                    if "actor_loss" in info:
                        self.logger.record("losses/ll_actor", info["actor_loss"])
            if term or trunc or self.step >= cfg.total_steps:
                break
            if self.step >= self.next_log:
                self._dump()
        if term or trunc:
            self._end_episode(ep_task, ep_cost, ep_len)
        return bool(term or trunc)

    def _end_episode(self, ep_task: float, ep_cost: np.ndarray, ep_len: int) -> None:
        self.logger.record("charts/episodic_task_return", ep_task)
        self.logger.record("charts/episodic_cost", ep_cost[0])
        self.logger.record("charts/episodic_length", ep_len)
        self.returns.append(float(ep_task))
        self.costs.append(float(ep_cost[0]))
        self.episode += 1
        if self.step > self.pid_start:  # episodes that end after the PID's start step
            self.window.append(list(ep_cost))
        if len(self.window) >= self.cfg.pid.update_every:
            measured = np.mean(np.array(self.window), axis=0)
            self.pid.update(measured)
            self.logger.record("lagrange/measured_cost", float(measured[0]))
            self.window = []

    def _dump(self) -> None:
        now = time.perf_counter()
        self.logger.record("charts/episodes", self.episode)
        self.logger.record("charts/steps_per_s",
                           (self.step - self._s_last) / max(now - self._t_last, 1e-9))
        self.logger.record("lagrange/lambda", float(self.pid.lam[0]))
        self.logger.dump(self.step)
        self.next_log = (self.step // self.cfg.log_every + 1) * self.cfg.log_every
        self._t_last, self._s_last = time.perf_counter(), self.step
