"""Checkpoint and resume rules of a training run: which config fields may change when a
run resumes or branches, how a checkpoint is checked against ``config.json``, and the
layout of the hierarchical trainer's checkpoint (what :func:`save_trainer` writes and
:func:`restore_trainer` reads back).

**Exact resumption.** Every random draw comes from two explicit streams (a NumPy
Generator and a torch Generator) saved in checkpoints together with networks,
optimisers, targets, replay buffers, PID state, counters and the logger window. Each
episode is reset with its own seed (:func:`continuous.runtime.episode_seed`) and the
actions of the current episode are saved, so a checkpoint taken mid-episode is resumed
by replaying them in a freshly reset env (checked against the saved observation). This
needs only that the env is deterministic given its reset seed and the actions.

**Branching.** A config field that the stages before a checkpoint never read may change
when the run resumes from it (:func:`resumable_changes`): one Stage-1 run branches into
several α, one Stage-2 run into several PID settings, and each continuation equals a
fresh run with the new values (tested).
"""

from __future__ import annotations

import json
import warnings
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from continuous import checkpoint as ckpt
from continuous.config import TrainConfig, load_run_config, strip_retired, to_dict, validate
from continuous.runtime import episode_seed
from smorl.errors import InputError
from smorl.io import write_json

if TYPE_CHECKING:
    from continuous.trainer import Trainer

#: Config fields that may differ between a run and its resumption.
RESUMABLE_CHANGES = {"device", "progress", "tensorboard", "torch_threads", "stage1_steps",
                     "stage2_steps", "stage3_steps", "log_every", "checkpoint_every",
                     "keep_checkpoints", "select_episodes", "select_last"}


#: Config fields that Stages 1–2 never read (the PID Lagrangian's settings; λ is 0 before
#: Stage 3). A run resumed from a checkpoint taken before Stage 3 began may change them:
#: one Stage-2 run branches into several thresholds, or into runs with λ held fixed
#: (``k_p = k_i = 0``, ``lambda_init = λ``), and each continuation equals a fresh run with
#: the new values (the controller saved before Stage 3 has never updated, so it is rebuilt
#: from the new config; see :meth:`Trainer._load_pid`).
PRE_STAGE3_INVARIANT = {
    f"pid.{f}" for f in ("thresholds", "k_p", "k_i", "k_i_decay", "k_d", "a_p", "a_d",
                         "lambda_max", "integral_cap", "target_margin", "update_every", "measure",
                         "lambda_init", "d_delay")
} | {"meta.explore", "meta.probes", "meta.z_head", "meta.actor_avg", "meta.act_avg",
     "meta.z_head_fit", "meta.stage3_alpha"}


#: Config fields that Stage 1 never reads (the meta-policy's learning, and PRE_STAGE3_INVARIANT):
#: a Stage-1 checkpoint may branch into several α.
STAGE1_INVARIANT = PRE_STAGE3_INVARIANT | {
    "meta.alpha", "meta.actor_lr", "meta.critic_lr", "meta.tau", "meta.batch_size",
    "meta.learning_starts", "meta.updates_per_decision", "meta.buffer_size", "meta.z_gain",
    "meta.critic_norm", "meta.actor_q", "meta.critic", "meta.value_clip",
}


def config_record(cfg: TrainConfig) -> dict:
    """``to_dict(cfg)`` as it reads back from JSON (tuples as lists), for comparisons."""
    return json.loads(json.dumps(to_dict(cfg)))


def check_config_record(cfg: TrainConfig, recorded: dict | None, step: int,
                        path: str) -> None:
    """``config.json`` (``cfg``) must still describe the checkpoint at ``step``: the config
    it recorded may differ only in fields that may change on resume (``None``: a
    checkpoint from before records, nothing to check)."""
    if recorded is None:
        return
    recorded = strip_retired(recorded, path)
    allowed = resumable_changes(cfg, step, recorded)
    bad = [k for k in diff_fields(recorded, config_record(cfg)) if k not in allowed
           and not _added_since(recorded, cfg, k)]
    if bad:
        raise InputError(f"differs from the config recorded in the checkpoint at step {step} "
                         f"({', '.join(bad)}): edited or damaged", bad[0], path)


def _added_since(recorded: dict, cfg: TrainConfig, dotted: str) -> bool:
    """``dotted`` is a config field the checkpoint's record does not have (added to smorl
    after the checkpoint was written) and ``cfg`` holds its default: the same behaviour as
    the run had, so not a difference."""
    node = recorded
    for part in dotted.split(".")[:-1]:
        node = node.get(part) if isinstance(node, dict) else None
    if not isinstance(node, dict) or dotted.split(".")[-1] in node:
        return False
    value, default = cfg, TrainConfig()
    for part in dotted.split("."):
        value, default = getattr(value, part, None), getattr(default, part, None)
    return value == default


def load_networks(td3, meta, tensors: dict, path: str) -> None:
    """Load a checkpoint's low level and meta-policy; a shape mismatch with the networks
    that ``config.json`` (``path``) describes is one :class:`InputError`."""
    try:
        td3.load_state_dict(tensors["td3"])
        meta.load_state_dict(tensors["meta"])
    except (RuntimeError, KeyError, ValueError) as exc:
        raise InputError(f"the checkpoint's networks do not fit this config "
                         f"({str(exc).splitlines()[0][:160]})", None, path) from None


def resumable_changes(saved: TrainConfig, step: int,
                      given: TrainConfig | dict | None = None) -> set[str]:
    """Config fields that may differ from ``saved`` when a run resumes at ``step`` (as
    ``given``). Before Stage 2, ``meta.K`` and ``meta.stage1_K`` may change together when
    Stage 1's interval stays (Stage 1 reads only that; ``given`` holds the new values)."""
    allowed = set(RESUMABLE_CHANGES)
    if step <= saved.stage1_steps:
        allowed |= STAGE1_INVARIANT  # nothing has read them yet: branch the run here
        if given is not None and _stage1_interval(given) == _stage1_interval(saved):
            allowed |= {"meta.K", "meta.stage1_K"}
    elif step <= saved.stage1_steps + saved.stage2_steps:
        allowed |= PRE_STAGE3_INVARIANT
    return allowed


def _stage1_interval(cfg: TrainConfig | dict) -> int:
    """Stage 1's steps per decision of a config or of its JSON record (a record from before
    ``meta.stage1_K`` existed: ``meta.K``)."""
    if isinstance(cfg, TrainConfig):
        return cfg.decision_interval(1)
    meta = cfg.get("meta", {})
    return int(meta.get("stage1_K") or meta.get("K", 0))


def diff_fields(a: dict, b: dict, prefix: str = "") -> list[str]:
    out = []
    for k in a.keys() | b.keys():
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out.extend(diff_fields(va, vb, prefix + k + "."))
        elif va != vb:
            out.append(prefix + k)
    return sorted(out)


# ---------------------------------------------------------------- the trainer's checkpoint


def save_trainer(tr: Trainer, pin: bool = False) -> Path:
    """Write a checkpoint of everything at the current decision boundary (``pin``: never
    pruned, see :func:`continuous.checkpoint.branch_run`)."""
    if tr.batch_client is not None:
        tr.batch_client.sync_out()  # this run's slice of the batch's ensemble
    tensors = {"td3": tr.td3.state_dict(), "meta": tr.meta.state_dict(),
               "torch_rng": tr.tgen.get_state()}
    arrays = {f"ll/{k}": v for k, v in tr.ll_buf.state_dict().items()}
    arrays.update({f"hl/{k}": v for k, v in tr.hl_buf.state_dict().items()})
    arrays["obs"] = np.asarray(tr.obs if tr.obs is not None else np.zeros(0))
    arrays["ep_ret"] = tr.ep_ret
    arrays["ep_disc_cost"] = tr.ep_disc_cost
    if tr.meta_scale is not None:
        arrays["meta_scale"] = tr.meta_scale
    arrays["rew_stats"] = tr.low.stats_state()
    arrays["ep_actions"] = (np.stack(tr.ep_actions) if tr.ep_actions
                            else np.zeros((0, tr.act_dim)))
    meta = {
        "global_step": tr.global_step, "episode": tr.episode, "stage": tr.stage,
        "need_reset": tr.need_reset, "ep_len": tr.ep_len,
        "np_rng": tr.rng.bit_generator.state, "pid": tr.pid.state_dict(),
        "pid_window": tr.pid_window, "recent": list(tr.recent),
        "next_log": tr.next_log, "next_ckpt": tr.next_ckpt,
        "logger": tr.logger.state_dict(), "d": tr.d,
        "config": config_record(tr.cfg),  # what config.json must say on resume
    }
    path = ckpt.save_checkpoint(tr.run_dir, tr.global_step, tensors, arrays, meta,
                                keep=tr.cfg.keep_checkpoints, pin=pin)
    tr._saved_step = tr.global_step
    return path


def restore_trainer(tr: Trainer, loaded: tuple) -> dict:
    """Restore everything from a loaded checkpoint ``(tensors, arrays, meta)``."""
    tensors, arrays, meta = loaded
    load_networks(tr.td3, tr.meta, tensors, str(tr.run_dir / "config.json"))
    # Adam's saved param groups carry the learning rate of the run that wrote them; the
    # resumed config's rates apply (they may differ on a branch, STAGE1_INVARIANT)
    for opt, lr in ((tr.td3.actor_opt, tr.cfg.td3.actor_lr),
                    (tr.td3.critic_opt, tr.cfg.td3.critic_lr),
                    (tr.meta.actor_opt, tr.cfg.meta.actor_lr),
                    (tr.meta.critic_opt, tr.cfg.meta.critic_lr)):
        for group in opt.param_groups:
            group["lr"] = lr
    try:
        tr.tgen.set_state(tensors["torch_rng"].cpu())
    except RuntimeError:  # the run moved between CPU and CUDA: streams cannot carry over
        warnings.warn("torch RNG state not restorable on this device; reseeded (the "
                      "resumed run is no longer bit-identical)", stacklevel=2)
        tr.tgen.manual_seed(tr.cfg.seed + int(meta["global_step"]))
    tr.ll_buf.load_state_dict({k[3:]: v for k, v in arrays.items() if k.startswith("ll/")})
    tr.hl_buf.load_state_dict({k[3:]: v for k, v in arrays.items() if k.startswith("hl/")})
    if "meta_scale" in arrays:
        tr.high.set_scale(arrays["meta_scale"])
    if "rew_stats" in arrays:
        tr.low.load_stats(arrays["rew_stats"])
    tr.rng.bit_generator.state = meta["np_rng"]
    _load_pid(tr, meta["pid"])
    tr.global_step = int(meta["global_step"])
    tr.episode = int(meta["episode"])
    tr.stage = int(meta["stage"])
    tr.pid_window = [list(map(float, c)) for c in meta["pid_window"]]
    tr.recent = deque((tuple(r) for r in meta["recent"]), maxlen=20)
    tr.next_log = int(meta["next_log"])
    tr.next_ckpt = int(meta["next_ckpt"])
    tr.need_reset = bool(meta["need_reset"])
    if not tr.need_reset:
        replay_episode(tr, arrays, int(meta["ep_len"]))
    return meta["logger"]


def _load_pid(tr: Trainer, state: dict) -> None:
    """Restore the PID controllers, unless none has updated yet: before Stage 3 the
    saved controller is the initial state of the config it was built with, and the
    fresh one built from the current config (a branch may change ``lambda_init`` and
    ``d_delay`` there) is what a fresh run would have."""
    if all(int(c["n_updates"]) == 0 for c in state["controllers"]):
        return
    tr.pid.load_state_dict(state)


def replay_episode(tr: Trainer, arrays: dict, ep_len: int) -> None:
    """Rebuild the mid-episode env state: reset with the episode's seed, replay actions."""
    obs, _ = tr.option_env.reset(seed=episode_seed(tr.cfg.seed, tr.episode))
    actions = arrays["ep_actions"]
    for a in actions:
        obs, *_ = tr.env.step(a.astype(tr.env.action_space.dtype))
    saved = arrays["obs"]
    if obs.shape != saved.shape or not np.array_equal(np.asarray(obs), saved):
        warnings.warn("the env did not reproduce the saved mid-episode state; the "
                      "interrupted episode is dropped and a new one starts", stacklevel=2)
        tr.episode += 1
        tr.need_reset = True
        return
    tr.option_env._obs = obs
    tr.obs = obs
    tr.ep_ret = np.asarray(arrays["ep_ret"], dtype=np.float64).copy()
    tr.ep_disc_cost = np.asarray(arrays.get("ep_disc_cost", np.zeros(len(
        tr.cost_dims))), dtype=np.float64).copy()
    tr.ep_len = ep_len
    tr.ep_actions = [a for a in actions]


def record_resumed_config(tr: Trainer) -> None:
    """Rewrite ``config.json`` with the resumed config (e.g. new stage budgets); the
    replaced versions go to ``config_history.json`` with the step they applied up to."""
    path = tr.run_dir / "config.json"
    old, new = json.loads(path.read_text()), to_dict(tr.cfg)
    if old == new:
        return
    hist_path = tr.run_dir / "config_history.json"
    hist = json.loads(hist_path.read_text()) if hist_path.exists() else []
    hist.append({"until_step": int(tr.global_step), "config": old})
    write_json(hist_path, hist)
    write_json(path, new)


def resumed_config(run_dir: Path, given: TrainConfig, step: int,
                   recorded: dict | None = None) -> TrainConfig:
    """``given``, checked against the run's ``config.json`` and against the config the
    checkpoint recorded (``recorded``; catches a config.json edited or damaged since)."""
    saved = load_run_config(run_dir)
    path = str(run_dir / "config.json")
    check_config_record(saved, recorded, step, path)
    allowed = resumable_changes(saved, step, given)
    bad = [k for k in diff_fields(to_dict(saved), to_dict(given)) if k not in allowed]
    if bad:
        raise InputError(f"differs from the run being resumed ({', '.join(bad)})",
                         bad[0], path)
    return validate(given)
