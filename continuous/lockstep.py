"""Several training runs in one process, stepped in lockstep (``smorl continuous sweep
--batch N``).

Small networks on a CPU spend most of a TD3 update in Python and dispatch overhead, not
in arithmetic. ``R`` runs that share their low-level settings (seeds, α, PID or
meta-policy settings may differ) can therefore share one update: their actors form one
ensemble of ``R`` members and their twin critics one of ``2R``
(:func:`continuous.td3.td3_update_runs`), and one batched forward pass chooses all ``R``
actions of an env step.

**How.** Each run is an ordinary :class:`~continuous.trainer.Trainer` (its own env,
replay buffers, random streams, meta-policy, PID, logs and checkpoints) running in its
own thread. Its two low-level calls — the action at every env step and the TD3 update
after it — go to a :class:`LockstepServer` in the main thread, which waits until every
live run has posted its call, computes them all at once and hands each run its answer.
Every run takes one env step per round, so the calls line up; the meta-policy's decisions
and updates stay per run. In Stage 3 the low level is frozen: each run acts with its own
copy of it (synced at the stage boundary's checkpoint), and the runs no longer wait for
each other. Only one run thread works at a time (it holds a baton, which it hands
on while it waits for the server and at each decision boundary), so no state is shared
by two threads at once and the threads do not convoy on the GIL.

**Independence.** Run ``r`` draws everything from its own streams (replay indices and
exploration noise from its NumPy Generator, target-policy noise from its torch
Generator), and every batched operation acts on each member's slice alone (batched
matrix products, element-wise Adam, a loss that is the sum of the runs' losses). So a
run's numbers do not depend on the other runs in its batch: changing one run's seed
leaves the others bit-identical (tested). On this machine's CPU build the batched run
is also bit-identical to the same run trained alone (tested; a different BLAS may round
differently).

**Checkpoints** stay per run, in today's format: before a run saves, its slice of the
ensemble (weights, targets, Adam moments) is copied back into its own networks, so
``eval``, ``branch`` and ``train --resume`` of a single run work on a batched run's
directory, and a batch resumes from its runs' checkpoints. Runs that resume from
different steps are trained as separate batches.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import torch

from continuous.config import TrainConfig
from continuous.nets import EnsembleMLP, make_adam
from continuous.td3 import TD3State, policy_runs, td3_update_runs
from smorl.errors import InputError

#: Config fields that must agree between the runs of one batch (everything the shared
#: low-level update and the lockstep schedule read); the other fields may differ.
SHARED_FIELDS = ("env_id", "env_kwargs", "device", "stage1_steps", "stage2_steps",
                 "stage3_steps", "td3")

#: The TD3 modules stacked over runs, and how many members each run has in them.
_MODULES = (("actor", 1), ("actor_target", 1), ("critic", 2), ("critic_target", 2))
_OPTS = (("actor_opt", "actor"), ("critic_opt", "critic"))

#: Seconds the server waits between checks for a signal while runs are working.
_POLL_S = 0.5


def batch_key(cfg: TrainConfig) -> tuple:
    """Runs with equal keys may share a batch (:data:`SHARED_FIELDS`)."""
    return tuple(repr(getattr(cfg, f)) for f in SHARED_FIELDS)


def _stacked_module(parts: list[EnsembleMLP]) -> EnsembleMLP:
    """One ensemble whose members are the members of ``parts``, in order (copies)."""
    first = parts[0]
    dims = [first.weights[0].shape[1], *(w.shape[2] for w in first.weights)]
    net = EnsembleMLP(sum(p.n for p in parts), dims[0], tuple(dims[1:-1]), dims[-1],
                      torch.Generator().manual_seed(0), first.weights[0].device,
                      first.activation)
    with torch.no_grad():
        for i, (w, b) in enumerate(net._layers):
            w.copy_(torch.cat([p._layers[i][0] for p in parts], 0))
            b.copy_(torch.cat([p._layers[i][1] for p in parts], 0))
    net.requires_grad_(first.weights[0].requires_grad)
    return net


class LockstepServer:
    """The runs' TD3 learners as one ensemble, serving the runs' low-level calls.

    ``trainers`` must share :data:`SHARED_FIELDS` and their step counter. The ``i``-th
    stacked run owns member ``i`` of the actors and ``2i, 2i + 1`` of the critics; when a
    run stops before the others (interrupted at a different decision), the ensemble is
    rebuilt from the runs still training.
    """

    def __init__(self, trainers: list):
        self.trainers = trainers
        t0 = trainers[0]
        self.cfg = t0.cfg.td3
        self.device = t0.device
        self._cond = threading.Condition()
        # at most one run thread works at a time: the holder of the baton. Waiting for the
        # server or at a decision boundary hands it on. (Runs that all computed at once
        # would convoy on the GIL, which MuJoCo releases at every step: 3x slower.)
        self._baton = threading.Lock()
        self._pending: dict[int, list] = {}
        self._live = set(range(len(trainers)))
        self.members: list[int] = []
        self._stack(list(range(len(trainers))))
        for r, t in enumerate(trainers):
            t.batch_client = _Client(self, r)

    # -------------------------------------------------------------- run ↔ ensemble

    def _stack(self, runs: list[int]) -> None:
        """Build the ensemble from the own networks and optimisers of ``runs``."""
        ts = [self.trainers[r] for r in runs]
        nets = {name: _stacked_module([getattr(t.td3, name) for t in ts])
                for name, _ in _MODULES}
        self.state = TD3State(nets["actor"], nets["actor_target"], nets["critic"],
                              nets["critic_target"],
                              make_adam(nets["actor"].parameters(), self.cfg.actor_lr),
                              make_adam(nets["critic"].parameters(), self.cfg.critic_lr),
                              n_updates=ts[0].td3.n_updates)
        for opt_name, _ in _OPTS:
            states = [getattr(t.td3, opt_name).state_dict() for t in ts]
            if not states[0]["state"]:
                continue  # no update yet
            opt = getattr(self.state, opt_name)
            merged = opt.state_dict()
            merged["state"] = {
                i: {"step": st["step"].clone(),
                    **{k: torch.cat([s["state"][i][k] for s in states], 0)
                       for k in ("exp_avg", "exp_avg_sq")}}
                for i, st in states[0]["state"].items()}
            opt.load_state_dict(merged)
        self.members = list(runs)

    def sync_out(self, r: int) -> None:
        """Copy run ``r``'s slice of the ensemble into its own networks and optimisers (so
        its checkpoint is that of a single run)."""
        i = self.members.index(r)
        td3 = self.trainers[r].td3
        with torch.no_grad():
            for name, per in _MODULES:
                mine, stacked = getattr(td3, name), getattr(self.state, name)
                for (w, b), (W, B) in zip(mine._layers, stacked._layers):
                    w.copy_(W[per * i : per * (i + 1)])
                    b.copy_(B[per * i : per * (i + 1)])
        for opt_name, module in _OPTS:
            per = dict(_MODULES)[module]
            src = getattr(self.state, opt_name).state_dict()
            dst = getattr(td3, opt_name)
            own = dst.state_dict()
            own["state"] = {
                k: {"step": st["step"].clone(),
                    **{m: st[m][per * i : per * (i + 1)].clone()
                       for m in ("exp_avg", "exp_avg_sq")}}
                for k, st in src["state"].items()}
            for g_own, g_src in zip(own["param_groups"], src["param_groups"]):
                g_own["lr"] = g_src["lr"]
            dst.load_state_dict(own)
        td3.n_updates = self.state.n_updates

    # -------------------------------------------------------------- requests

    def call(self, r: int, kind: str, payload):
        """From run ``r``'s thread: post a call and wait for its answer."""
        done = threading.Event()
        box = [kind, payload, None, done]
        self._baton.release()
        with self._cond:
            self._pending[r] = box
            self._cond.notify()
        done.wait()
        self._baton.acquire()
        if isinstance(box[2], BaseException):
            raise box[2]
        return box[2]

    def start(self) -> None:
        """From a run's thread, before it works: wait for the baton."""
        self._baton.acquire()

    def pause(self) -> None:
        """From a run's thread at a decision boundary: let another run work."""
        self._baton.release()
        time.sleep(0)
        self._baton.acquire()

    def finish(self, r: int) -> None:
        """Run ``r`` has stopped (done, interrupted or failed): stop waiting for it."""
        self._baton.release()
        with self._cond:
            self._live.discard(r)
            self._cond.notify()

    def serve(self) -> None:
        """Answer rounds of calls until every run has finished (main thread)."""
        while True:
            with self._cond:
                while self._live and len(self._pending) < len(self._live):
                    self._cond.wait(_POLL_S)
                if not self._live:
                    return
                round_, self._pending = self._pending, {}
                live = sorted(self._live)
            if live != self.members:
                for r in live:
                    self.sync_out(r)
                self._stack(live)
            kinds = {box[0] for box in round_.values()}
            try:
                if len(kinds) != 1:
                    raise RuntimeError(f"lockstep: the runs' schedules diverged (calls "
                                       f"{sorted(kinds)} in one round)")
                payloads = [round_[r][1] for r in live]
                answers = (self._act if kinds == {"act"} else self._update)(payloads)
            except BaseException as exc:  # each waiting run raises it
                answers = [exc] * len(live)
            for r, a in zip(live, answers):
                round_[r][2] = a
                round_[r][3].set()

    def _act(self, payloads: list) -> list[np.ndarray]:
        obs = torch.as_tensor(np.stack([p[0] for p in payloads]).astype(np.float32),
                              device=self.device).unsqueeze(1)
        z = torch.as_tensor(np.stack([p[1] for p in payloads]).astype(np.float32),
                            device=self.device).unsqueeze(1)
        with torch.no_grad():
            a = policy_runs(self.state.actor, obs, z)[:, 0].cpu().numpy()
        return list(a.astype(np.float64))

    def _update(self, payloads: list) -> list[dict]:
        gens = [self.trainers[r].tgen for r in self.members]
        return td3_update_runs(self.state, [p[0] for p in payloads],
                               [p[1] for p in payloads], self.cfg, gens)


class _Client:
    """What a trainer holds in place of its own low-level computation (``batch_client``)."""

    def __init__(self, server: LockstepServer, r: int):
        self.server, self.r = server, r

    def act(self, obs: np.ndarray, z: np.ndarray) -> np.ndarray:
        return self.server.call(self.r, "act", (np.asarray(obs), np.asarray(z)))

    def update(self, batch, extra) -> dict:
        return self.server.call(self.r, "update", (batch, extra))

    def sync_out(self) -> None:
        self.server.sync_out(self.r)

    def pause(self) -> None:
        self.server.pause()


# ---------------------------------------------------------------- driver


def check_batchable(trainers: list) -> None:
    """What grouping by :func:`batch_key` and step does not cover: runs that read their
    own TD3 networks outside the two batched calls cannot share a batch."""
    for t in trainers:
        if t.frozen_low_level is not None:
            raise InputError("a run with a given low level cannot be batched", None, "batch")
        if t.cfg.meta.critic == "low_level":  # reads the run's own (stale) TD3 networks
            raise InputError("meta.critic = low_level runs cannot be batched", "meta.critic",
                             "batch")


def train_batch(cfgs: list[TrainConfig], run_dirs: list[str | Path],
                resume: bool | list[bool] = False,
                stop_at: int | None = None, env_fns: list | None = None) -> list:
    """Train the runs ``cfgs`` (into ``run_dirs``) in lockstep; one
    :class:`~continuous.runtime.TrainResult` per run, in order. ``resume`` is one flag
    for all runs or one per run.

    Runs whose configs differ in :data:`SHARED_FIELDS`, or that resume from different
    steps, are trained one group after another. SIGINT/SIGTERM stop every run at its next
    decision with a checkpoint, as for a single run.
    """
    from continuous.trainer import Trainer

    if len(cfgs) != len(run_dirs):
        raise ValueError("one run directory per config")
    if len({str(Path(d).resolve()) for d in run_dirs}) != len(run_dirs):
        raise InputError("two runs share a directory", "--out", "batch")
    flags = list(resume) if isinstance(resume, (list, tuple)) else [bool(resume)] * len(cfgs)
    results: list = [None] * len(cfgs)
    pending = list(range(len(cfgs)))
    stop: list[int | None] = [None]
    running: list = []  # the trainers of the group being trained (the handler stops them)
    old = _install_signals(stop, running)
    try:
        while pending and stop[0] is None:
            group = _next_group(pending, cfgs, run_dirs, flags, env_fns, Trainer)
            try:
                check_batchable([t for _, t in group])
                running[:] = [t for _, t in group]
                out = _run_group(running, stop_at)
            finally:
                for _, t in group:
                    t.close()
            for (i, _), res in zip(group, out):
                results[i] = res
            done = {i for i, _ in group}
            pending = [i for i in pending if i not in done]
    finally:
        _restore_signals(old)
    from continuous.runtime import TrainResult

    for i in pending:  # a signal came before their group started: nothing changed
        results[i] = TrainResult("interrupted", 0, "not started (signal); train again to "
                                 "start or resume it", None)
    errors = [r for r in results if isinstance(r, BaseException)]
    if errors:
        raise errors[0]
    return results


def _next_group(pending: list[int], cfgs, run_dirs, flags: list[bool], env_fns,
                trainer_cls):
    """Open the pending runs and keep the first group of batchable ones (same
    :func:`batch_key` and step); the others are closed again (they train later)."""
    opened: list = []
    try:
        for i in pending:
            opened.append((i, trainer_cls(cfgs[i], run_dirs[i], resume=flags[i],
                                          env_fn=env_fns[i] if env_fns else None)))
    except BaseException:
        for _, t in opened:
            t.close()
        raise
    key = lambda t: (batch_key(t.cfg), t.global_step)  # noqa: E731
    k0 = key(opened[0][1])
    group = [(i, t) for i, t in opened if key(t) == k0]
    for _, t in opened:
        if key(t) != k0:
            t.close()
    return group


def _run_group(group: list, stop_at: int | None) -> list:
    server = LockstepServer(group)
    results: list = [None] * len(group)

    def work(r: int) -> None:
        server.start()
        try:
            results[r] = group[r].run(stop_at=stop_at)
        except BaseException as exc:  # handed to the caller after the others finish
            results[r] = exc
        finally:
            server.finish(r)

    threads = [threading.Thread(target=work, args=(r,), name=f"run{r}", daemon=True)
               for r in range(len(group))]
    for th in threads:
        th.start()
    server.serve()
    for th in threads:
        th.join()
    return results


def _install_signals(stop: list, running: list):
    """SIGINT/SIGTERM (main thread): every running run checkpoints and stops at its next
    decision; groups not started yet are not started."""
    from continuous.checkpoint import install_stop_handler

    def on_signal(signum):
        stop[0] = signum
        for t in running:
            t._stop_signal = signum

    return install_stop_handler(on_signal)


def _restore_signals(old) -> None:
    from continuous.checkpoint import restore_handlers

    restore_handlers(old)


__all__ = ["SHARED_FIELDS", "LockstepServer", "batch_key", "train_batch"]
