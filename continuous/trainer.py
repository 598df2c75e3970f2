"""The three-stage hierarchical trainer (paper §3.3–3.4, Algorithm 1; docs/math.md §8).

The meta-policy acts on :class:`~continuous.option_env.OptionEnv`: every decision picks
``z`` (Stage 1: ``z ~ U[0,1]^d``; later ``z ~ ω(·|s)``) and the low level runs up to
``K`` steps. After every primitive step the transition goes into the low-level buffer
and TD3 updates (Stages 1–2; the low level is frozen and acts greedily in Stage 3).
After every decision (Stages 2–3) the SMDP transition goes into the high-level buffer
and the meta-policy updates. In Stage 3 the PID Lagrangian (``smorl.pid``) updates
``λ`` from the mean undiscounted episodic cost of the episodes finished since its last
update; ``λ = 0`` before.

Where the rest lives: the low level's TD3 (acting, buffer, update) in
:mod:`continuous.lowlevel`; the meta-policy's replay, critics' units and update in
:mod:`continuous.meta_learner`; what a checkpoint holds and which config fields may change on
resume in :mod:`continuous.resume` (exact resumption, branching); the env, episode seeds,
the run-directory lock and how a run ends in :mod:`continuous.runtime`.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from continuous import checkpoint as ckpt
from continuous.config import TrainConfig, to_dict, validate, validate_against_env
from continuous.logger import Logger
from continuous.lowlevel import LowLevelLearner
from continuous.meta_learner import MetaLearner
from continuous.meta_policy import (
    sample,
    to_numpy_z,
)
from continuous.option_env import OptionEnv, StepRecord
from continuous.resume import record_resumed_config, restore_trainer, resumed_config, save_trainer
from continuous.runtime import (
    NonFiniteError,
    TrainResult,
    check_finite,
    env_dims,
    episode_seed,
    lock_run_dir,
    make_env,
)
from continuous.td3 import critic_values, policy
from smorl.errors import InputError
from smorl.io import write_json
from smorl.pid import PIDLagrangianVector

LOG_KEYS = [
    "charts/stage",
    "charts/episodic_task_return",
    "charts/episodic_cost",
    "charts/episodic_length",
    "charts/episodes",
    "charts/meta_entropy",
    "charts/steps_per_s",
    "lagrange/lambda",
    "lagrange/measured_cost",
    "losses/ll_critic",
    "losses/ll_actor",
    "losses/meta_critic",
    "losses/meta_actor",
    "losses/meta_J",
]
# followed by one "meta/z_mean_k" per reward dimension k (the mean z chosen in the window)

#: Stage 1's draw of each decision's z per :attr:`TD3Config.z_sampling`, with the entropy of
#: one weight's law in nats (U[0, 1]: 0; Beta(½, ½): log(π/4)).
STAGE1_Z = {
    "uniform": (lambda rng, d: rng.random(d), 0.0),
    "arcsine": (lambda rng, d: rng.beta(0.5, 0.5, d), float(np.log(np.pi / 4))),
}

#: The fraction of Stage 3 at which ``meta.explore``'s share of uniform decisions has fallen
#: linearly to 0 (:meth:`Trainer.explore_rate`).
EXPLORE_UNTIL = 0.5


class Trainer:
    """State holder of one run; :meth:`run` trains until done, interrupted or non-finite."""

    def __init__(self, cfg: TrainConfig, run_dir: str | Path, resume: bool = False,
                 env_fn=None, low_level=None):
        cfg = validate(cfg)
        self.run_dir = Path(run_dir)
        self._lock = lock_run_dir(self.run_dir)
        try:
            self._init(cfg, resume, env_fn, low_level)
        except BaseException:
            self._release_lock()
            raise

    def _release_lock(self) -> None:
        if self._lock is not None:
            self._lock.close()  # closing the file releases the flock
            self._lock = None

    def _init(self, cfg: TrainConfig, resume: bool, env_fn, low_level) -> None:
        cfg, loaded = self._open(cfg, resume)
        self.cfg = cfg
        if cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        if cfg.device.startswith("cuda") and not torch.cuda.is_available():
            raise InputError("CUDA is not available on this machine", "device", "config")
        self.device = torch.device(cfg.device)
        try:
            self.env = env_fn() if env_fn is not None else make_env(cfg.env_id, cfg.env_kwargs)
            self.obs_dim, self.act_dim, self.d = env_dims(self.env)
            validate_against_env(cfg, self.d)
        except InputError as exc:
            if not resume:
                raise
            raise InputError(exc.problem, exc.field, str(self.run_dir / "config.json")) from None
        space = self.env.action_space
        self.act_low = np.asarray(space.low, dtype=np.float64)
        self.act_high = np.asarray(space.high, dtype=np.float64)

        self.rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 1]))
        self.tgen = torch.Generator(device=self.device)
        self.tgen.manual_seed(cfg.seed)
        init_gen = torch.Generator().manual_seed(cfg.seed + 1_000_003)
        self.low = LowLevelLearner(self.obs_dim, self.d, self.act_dim, cfg.td3, self.rng,
                                   self.tgen, init_gen, self.device)
        self.high = MetaLearner(self.obs_dim, self.d, cfg, self.rng, self.tgen, init_gen,
                                self.device)
        self.pid = PIDLagrangianVector(cfg.pid, np.array(cfg.pid.thresholds))
        self.cost_dims = self.high.cost_dims
        self.w_task_np = self.high.w_task_np
        # a given low level is frozen: no low-level buffer, no TD3 updates in any stage
        self.frozen_low_level = low_level
        # set by continuous.lockstep when this run trains in a batch: the low level's
        # actions and updates are then computed for all the batch's runs at once
        self.batch_client = None
        self.option_env = OptionEnv(self.env, low_level or self._low_level, cfg.meta.K,
                                    cfg.td3.gamma, self.d, on_step=self._on_step)
        if cfg.meta.probes and not self.option_env.can_probe():
            raise InputError(f"{cfg.env_id} cannot snapshot its state (no get_state/"
                             f"set_state), so it cannot run probes", "meta.probes", "config")

        self._reset_counters()

        logger_state = None
        if resume:
            logger_state = restore_trainer(self, loaded)
            record_resumed_config(self)
        else:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            write_json(self.run_dir / "config.json", to_dict(cfg))
        self._z_keys = [f"meta/z_mean_{k}" for k in range(self.d)]
        self.logger = Logger(self.run_dir, LOG_KEYS + self._z_keys, cfg.tensorboard,
                             logger_state)
        self._t_last = time.perf_counter()
        self._step_last = self.global_step

    def _reset_counters(self) -> None:
        """Counters and episode state of a fresh run (a resume then restores them)."""
        self.global_step = 0
        self.episode = 0
        self.stage = 0
        self.need_reset = True
        self.obs: np.ndarray | None = None
        self.ep_ret = np.zeros(self.d)
        self.ep_disc_cost = np.zeros(len(self.cost_dims))  # Σ_t γ^t c_t of this episode
        self.ep_len = 0
        self.ep_actions: list[np.ndarray] = []
        self.pid_window: list[list[float]] = []
        self.recent: deque = deque(maxlen=20)
        self.next_log = self.cfg.log_every
        self.next_ckpt = self.cfg.checkpoint_every
        self._stop_signal: int | None = None
        self._saved_step = -1
        self._norm_action = np.zeros(self.act_dim)

    def _open(self, cfg: TrainConfig, resume: bool) -> tuple[TrainConfig, tuple | None]:
        """The config to run and, on resume, the newest checkpoint that verifies (damaged
        newer ones are reported and set aside as corrupt-…); a directory that holds a run
        is refused without ``resume``."""
        has_ckpt = bool(ckpt.checkpoints_newest_first(self.run_dir))
        loaded = None
        if resume:
            if not has_ckpt:
                raise InputError("no checkpoint to resume from", "--resume", str(self.run_dir))
            # the newest checkpoint that verifies; damaged newer ones are reported and set
            # aside (kept as corrupt-…)
            _, loaded = ckpt.load_newest_valid(self.run_dir, map_location="cpu",
                                               set_aside_damaged=True)
            cfg = resumed_config(self.run_dir, cfg, int(loaded[2]["global_step"]),
                                 loaded[2].get("config"))
        elif has_ckpt:
            raise InputError("already holds a run; pass --resume or choose another --out",
                             "--out", str(self.run_dir))
        return cfg, loaded

    # ------------------------------------------------------------ acting

    @property
    def lam(self) -> np.ndarray:
        return self.pid.lam if self.stage == 3 else np.zeros(len(self.cost_dims))

    def _scale(self, a_norm: np.ndarray) -> np.ndarray:
        return self.act_low + 0.5 * (a_norm + 1.0) * (self.act_high - self.act_low)

    def _low_level(self, obs: np.ndarray, z: np.ndarray) -> np.ndarray:
        """The low level's action in env units (exploration in Stages 1–2 only)."""
        learning = self.cfg.stage_of(self.global_step) < 3
        # (in Stage 3 the low level is frozen, and this run's own networks were synced with
        # a lockstep batch at the stage boundary's checkpoint: it acts alone)
        a = self.low.act(obs, z, explore=learning,
                         random=learning and self.global_step < self.cfg.td3.learning_starts,
                         client=self.batch_client if learning else None)
        self._norm_action = a
        return self._scale(a).astype(self.env.action_space.dtype)

    def _on_step(self, rec: StepRecord) -> None:
        if not (np.all(np.isfinite(rec.reward)) and np.all(np.isfinite(rec.next_obs))):
            raise NonFiniteError(f"the env returned a non-finite reward or observation at step "
                                 f"{self.global_step}")
        # the low level learns in Stages 1–2, unless it was given (frozen)
        train_low = self.cfg.stage_of(self.global_step) < 3 and self.frozen_low_level is None
        if self.cost_dims:
            disc = self.cfg.td3.gamma ** self.ep_len
            self.ep_disc_cost -= disc * np.asarray(rec.reward, dtype=float)[self.cost_dims]
        if train_low:
            self.low.buf.add(obs=rec.obs, z=rec.z, act=self._norm_action, rew=rec.reward,
                             next_obs=rec.next_obs, terminated=float(rec.terminated))
        # the per-step reward statistics: the low level's transitions, or with a given
        # (frozen) low level every step until meta.critic_norm's scale is frozen
        if train_low or (self.frozen_low_level is not None and self.meta_scale is None):
            self.low.observe_reward(rec.reward)
        self.ep_actions.append(np.asarray(rec.action))
        self.ep_ret += rec.reward
        self.ep_len += 1
        self.global_step += 1
        t = self.cfg.td3
        if train_low and self.global_step > t.learning_starts:
            for _ in range(t.updates_per_step):
                self._ll_update()

    # the meta-policy's state, as the rest of the run (checks, evaluation, tests) reads it
    meta = property(lambda self: self.high.state)
    hl_buf = property(lambda self: self.high.buf)
    meta_scale = property(lambda self: self.high.scale)
    w_task = property(lambda self: self.high.w_task)
    thresholds = property(lambda self: self.high.thresholds)

    # the low level's state, as the rest of the run (lockstep, checks, tests) reads it
    td3 = property(lambda self: self.low.state)
    ll_buf = property(lambda self: self.low.buf)
    rew_mean = property(lambda self: self.low.rew_mean)

    def reward_scale(self) -> np.ndarray:
        """The per-channel factors ``s`` of the reward the low level learns from
        (:meth:`continuous.lowlevel.LowLevelLearner.reward_scale`)."""
        return self.low.reward_scale()

    def _ll_update(self) -> None:
        info = self.low.update(client=self.batch_client)
        check_finite(info, "low-level", self.global_step)
        self.logger.record("losses/ll_critic", info["critic_loss"])
        if "actor_loss" in info:
            self.logger.record("losses/ll_actor", info["actor_loss"])

    def low_level_values(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """``ψ_lo,i(s, z, π(s, z))`` of the low level's twin critics in raw reward units
        (divided by :meth:`reward_scale`), ``(2, B, d)``; differentiable in ``z`` only
        (``meta.critic = low_level``)."""
        a = policy(self.td3.actor, obs, z, detach_params=True)
        q = critic_values(self.td3.critic, obs, z, a, detach_params=True)
        scale = torch.as_tensor(self.reward_scale(), dtype=q.dtype, device=q.device)
        q = q / scale
        if self.cfg.meta.value_clip:
            lo, hi = self._value_bounds(q)
            q = torch.maximum(torch.minimum(q, hi), lo)
        return q

    def _value_bounds(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-channel bounds of a discounted return, ``reward_space`` bounds ``/(1 − γ)``
        (``meta.value_clip``); ``±inf`` where the reward is unbounded."""
        space = self.env.unwrapped.reward_space
        f = 1.0 / (1.0 - self.cfg.td3.gamma)
        lo = torch.as_tensor(np.asarray(space.low, np.float64) * f, dtype=q.dtype)
        hi = torch.as_tensor(np.asarray(space.high, np.float64) * f, dtype=q.dtype)
        return lo.to(q.device), hi.to(q.device)

    def _meta_update(self) -> None:
        info = self.high.update(self.stage, self.lam, self.low.reward_std_scale,
                                self.low_level_values)
        check_finite(info, "meta-policy", self.global_step)
        for key in ("critic_loss", "actor_loss", "J"):
            if key in info:
                self.logger.record(f"losses/meta_{key.removesuffix('_loss')}", info[key])

    def stage_fraction(self, step: int) -> float:
        """How far env step ``step`` lies into its stage: 0 at the stage's first step, 1 at
        its last."""
        c = self.cfg
        bounds = (0, c.stage1_steps, c.stage1_steps + c.stage2_steps, c.total_steps)
        k = c.stage_of(step)
        lo, hi = bounds[k - 1], bounds[k]
        return min(1.0, max(0.0, (step - lo) / max(1, hi - 1 - lo)))

    def explore_rate(self) -> float:
        """``meta.explore`` falling linearly to 0 at :data:`EXPLORE_UNTIL` of Stage 3 (0
        outside Stage 3)."""
        m = self.cfg.meta
        if m.explore == 0.0 or self.cfg.stage_of(self.global_step) != 3:
            return 0.0
        return m.explore * max(0.0, 1.0 - self.stage_fraction(self.global_step) / EXPLORE_UNTIL)

    def _choose_z(self, stage: int) -> np.ndarray:
        if stage == 1:
            draw, entropy = STAGE1_Z[self.cfg.td3.z_sampling]
            self.logger.record("charts/meta_entropy", self.d * entropy)
            z = draw(self.rng, self.d).astype(np.float32)
        else:
            with torch.no_grad():
                o = torch.as_tensor(np.asarray(self.obs, dtype=np.float32), device=self.device)
                zt, logp = sample(self.meta, o.view(1, -1), self.cfg.meta, self.tgen,
                                  averaged=stage == 3 and self.cfg.meta.act_avg)
            self.logger.record("charts/meta_entropy", -float(logp[0]))
            z = to_numpy_z(zt[0])
            eps = self.explore_rate()  # 0 outside Stage 3: no draw, the paper's stream
            if eps > 0.0 and self.rng.random() < eps:  # the logged entropy stays ω's
                z = self.rng.random(self.d).astype(np.float32)
        for key, v in zip(self._z_keys, z.tolist()):
            self.logger.record(key, v)
        return z

    # ------------------------------------------------------------ episodes

    def _reset_episode(self) -> None:
        self.obs, _ = self.option_env.reset(seed=episode_seed(self.cfg.seed, self.episode))
        self.ep_ret = np.zeros(self.d)
        self.ep_disc_cost = np.zeros(len(self.cost_dims))
        self.ep_len = 0
        self.ep_actions = []
        self.need_reset = False

    def _end_episode(self) -> None:
        task = float(self.w_task_np @ self.ep_ret)
        costs = [-float(self.ep_ret[k]) for k in self.cost_dims]
        self.logger.record("charts/episodic_task_return", task)
        if costs:
            self.logger.record("charts/episodic_cost", costs[0])
        self.logger.record("charts/episodic_length", self.ep_len)
        self.recent.append((task, costs[0] if costs else 0.0))
        if costs and self.cfg.stage_of(self.global_step - 1) == 3:
            if self.cfg.pid.measure == "discounted":
                costs = [float(c) for c in self.ep_disc_cost]
            self.pid_window.append(costs)
            if len(self.pid_window) >= self.cfg.pid.update_every:
                measured = np.mean(np.array(self.pid_window), axis=0)
                self.pid.update(measured)
                self.logger.record("lagrange/measured_cost", float(measured[0]))
                self.pid_window = []
        self.episode += 1
        self.need_reset = True

    # ------------------------------------------------------------ main loop

    def run(self, stop_at: int | None = None, callback=None) -> TrainResult:
        """Train to the end of Stage 3 (or ``stop_at`` env steps), checkpointing on the way.

        Stops cleanly (checkpoint, ``interrupted``) on SIGINT/SIGTERM at the next decision
        boundary; stops without a checkpoint (``nonfinite``) if anything becomes NaN/Inf.
        ``callback(trainer)`` is called after every decision (tests use it).
        """
        cfg = self.cfg
        old = self._install_signals()
        bar = None
        if cfg.progress:
            from tqdm import tqdm

            bar = tqdm(total=cfg.total_steps, initial=self.global_step, file=sys.stderr,
                       unit="step", dynamic_ncols=True, mininterval=1.0)
        try:
            while self.global_step < cfg.total_steps:
                if self._stop_signal is not None or (stop_at is not None
                                                      and self.global_step >= stop_at):
                    path = self.save()
                    why = ("signal " + signal.Signals(self._stop_signal).name
                           if self._stop_signal is not None else f"stop_at={stop_at}")
                    return TrainResult("interrupted", self.global_step,
                                       f"stopped at step {self.global_step} ({why}); "
                                       f"resume with --resume", str(path))
                stage = cfg.stage_of(self.global_step)
                if stage != self.stage:
                    first = self.stage == 0
                    self.stage = stage
                    if not first:
                        self.save(pin=True, snapshot=True)  # stage boundary: kept (branching)
                if self.need_reset:
                    self._reset_episode()
                before = self.global_step
                self._decision(stage)
                if self.batch_client is not None:
                    self.batch_client.pause()  # a decision boundary: another run's turn
                if bar is not None:
                    bar.update(self.global_step - before)
                if self.global_step >= self.next_log:
                    row = self._dump_logs()
                    if bar is not None:
                        bar.set_postfix(self._postfix(row), refresh=False)
                if self.global_step >= self.next_ckpt:
                    self.save(snapshot=True)
                    self.next_ckpt = (self.global_step // cfg.checkpoint_every + 1) \
                        * cfg.checkpoint_every
                ckpt.fault_point("decision")  # SMORL_FAULT=decision:n (crash tests)
                if callback is not None:
                    callback(self)
            return self._finish()
        except NonFiniteError as exc:
            last = ckpt.latest_checkpoint(self.run_dir)
            return TrainResult("nonfinite", self.global_step,
                               f"{exc}; stopped without saving; last good checkpoint: {last}",
                               str(last) if last else None)
        except OSError as exc:  # e.g. ENOSPC while writing a checkpoint or the log
            return self._io_error(exc)
        finally:
            if bar is not None:
                bar.close()
            self._restore_signals(old)

    def _finish(self) -> TrainResult:
        """The end of Stage 3: the last log row and a pinned final checkpoint."""
        dumped = self.logger.last_step < self.global_step
        if dumped:
            self._dump_logs()
        if dumped or self._saved_step != self.global_step:
            path = self.save(pin=True, snapshot=True)
        else:
            path = ckpt.latest_checkpoint(self.run_dir)
            ckpt.pin_checkpoint(self.run_dir, path.name, self.global_step)
        return TrainResult("done", self.global_step,
                           f"finished {self.global_step} steps", str(path))

    def _io_error(self, exc: OSError) -> TrainResult:
        """A write failed: the failed checkpoint was written to a temporary directory and
        removed; the previous one is intact, and resume continues from it once the disk is
        fixed."""
        last = ckpt.latest_checkpoint(self.run_dir)
        what = os.strerror(exc.errno) if exc.errno else str(exc)
        return TrainResult("io_error", self.global_step,
                           f"{what} ({exc.filename or self.run_dir}) at step "
                           f"{self.global_step}; the last checkpoint {last} is intact: "
                           f"free space and resume with --resume", str(last) if last else None)

    def _decision(self, stage: int) -> None:
        z = self._choose_z(stage)
        s_start = self.obs
        c = self.cfg
        if stage == 3 and c.meta.probes:
            for _ in range(c.meta.probes):  # counterfactual options from this state
                zp = self.rng.random(self.d).astype(np.float32)
                p_obs, p_ret, p_term, p_k = self.option_env.probe(zp)
                self.hl_buf.add(obs=s_start, z=zp, ret=p_ret, steps=float(p_k),
                                terminated=float(p_term), next_obs=p_obs)
        ends = (c.stage1_steps, c.stage1_steps + c.stage2_steps, c.total_steps)
        boundary = min(e for e in ends if e > self.global_step)
        self.option_env.K = c.decision_interval(stage)
        next_obs, ret, term, trunc, info = self.option_env.step(
            z, max_steps=boundary - self.global_step)
        self.obs = next_obs
        if stage >= 2:
            self.hl_buf.add(obs=s_start, z=z, ret=ret, steps=float(info["steps"]),
                            terminated=float(term), next_obs=next_obs)
            m = self.cfg.meta
            if len(self.hl_buf) >= max(1, m.learning_starts):
                for _ in range(m.updates_per_decision):
                    self._meta_update()
        if term or trunc:
            self._end_episode()

    def _dump_logs(self) -> dict:
        now = time.perf_counter()
        sps = (self.global_step - self._step_last) / max(now - self._t_last, 1e-9)
        self._t_last, self._step_last = now, self.global_step
        self.logger.record("charts/stage", self.stage)
        self.logger.record("charts/episodes", self.episode)
        self.logger.record("charts/steps_per_s", sps)
        if self.cost_dims:
            self.logger.record("lagrange/lambda", float(self.lam[0]))
        row = self.logger.dump(self.global_step)
        self.next_log = (self.global_step // self.cfg.log_every + 1) * self.cfg.log_every
        return row

    def _postfix(self, row: dict) -> dict:
        rec = list(self.recent)
        out = {"stage": self.stage, "sps": f"{row.get('charts/steps_per_s', 0):.0f}"}
        if rec:
            out["ret"] = f"{np.mean([r for r, _ in rec]):.1f}"
            out["cost"] = f"{np.mean([c for _, c in rec]):.2f}"
        if self.cost_dims:
            out["lam"] = f"{self.lam[0]:.2f}"
        return out

    # ------------------------------------------------------------ signals

    def _install_signals(self):
        def on_signal(signum):
            self._stop_signal = signum

        return ckpt.install_stop_handler(on_signal)

    @staticmethod
    def _restore_signals(old) -> None:
        ckpt.restore_handlers(old)

    # ------------------------------------------------------------ checkpoints

    def save(self, pin: bool = False, snapshot: bool = False) -> Path:
        """Write a checkpoint at the current decision boundary (``pin``: never pruned;
        the layout is :func:`continuous.resume.save_trainer`'s). ``snapshot`` (the
        scheduled checkpoints, not those of an interruption, so that the candidates do
        not depend on where a run was stopped): in Stage 3 a policy snapshot
        (:mod:`continuous.policies`) is written first, so that a run resumed from this
        checkpoint finds it (and would rewrite the same networks)."""
        if snapshot and self.stage == 3:
            from continuous.policies import save_policy

            if self.batch_client is not None:
                self.batch_client.sync_out()  # this run's slice of the batch's ensemble
            save_policy(self.run_dir, self.global_step,
                        {"td3": self.td3.state_dict(), "meta": self.meta.state_dict()})
        return save_trainer(self, pin)

    def close(self) -> None:
        self.logger.close()
        self.env.close()
        self._release_lock()


def train(cfg: TrainConfig, run_dir: str | Path, resume: bool = False, env_fn=None,
          stop_at: int | None = None, callback=None, low_level=None,
          on_start=None) -> TrainResult:
    """Build a :class:`Trainer` (fresh or from the run's newest valid checkpoint) and run
    it; ``on_start()`` is called once the run directory and config have been checked."""
    trainer = Trainer(cfg, run_dir, resume=resume, env_fn=env_fn, low_level=low_level)
    if on_start is not None:
        on_start()
    try:
        result = trainer.run(stop_at=stop_at, callback=callback)
    finally:
        trainer.close()
    return finish_run(cfg, run_dir, result, env_fn)


def finish_run(cfg: TrainConfig, run_dir: str | Path, result: TrainResult,
               env_fn=None) -> TrainResult:
    """After a run ends: on ``done``, the policy selection (``cfg.select_episodes > 0``,
    :mod:`continuous.select`); always, ``summary.json`` (:mod:`continuous.summary`)."""
    from continuous.summary import write_summary

    if result.status == "done" and cfg.select_episodes > 0:
        from continuous.select import select_policy

        rec = select_policy(run_dir, last=cfg.select_last, episodes=cfg.select_episodes,
                            seed=cfg.seed, device=cfg.device, env_fn=env_fn)
        s = rec["selected"]
        verdict = ("within b" if rec["feasible"] else
                   f"NO candidate within b = {rec['threshold']:g}: the lowest-cost one, "
                   "feasible false")
        result = replace(result, message=f"{result.message}; selected step {s['step']} "
                         f"({s['actor']} actor), cost {s['cost']:.3f} (UCB "
                         f"{s['cost_ucb']:.3f}): {verdict}")
    write_summary(run_dir, result)
    return result
