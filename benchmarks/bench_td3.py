"""Stage-1 training speed of the hierarchical learner against two baselines, same run.

``python -m benchmarks.bench_td3 [--updates N] [--threads T] [--json OUT]``

1. **ours** (fp32, and with ``td3.bf16`` autocast) — the real trainer
   (``continuous.trainer.Trainer``) in Stage 1 on the corridor (env steps, replay
   sampling, relabeling, one TD3 update per step), steps/s after ``learning_starts``.
2. **bare** — a bare PyTorch TD3 update loop of the same sizes on pre-made random
   tensors: two separate vector critics (``nn.Sequential``), twin-min, target smoothing,
   delayed actor, Polyak; ``rows = batch·(1 + n_relabel)`` rows per update. No env, no
   replay: the physical limit of the update on this CPU. Goal: ours ≥ 0.8× bare.
3. **sb3** — Stable-Baselines3's TD3 on the scalarised corridor (``ScalarizeReward``),
   same network, the same rows per update, one update per step. Goal: ours ≥ 1.5× SB3.
   Skipped if SB3 is not installed (``pip install 'smorl[sb3]'``).
"""

from __future__ import annotations

import argparse
import copy
import shutil
import sys
import tempfile
import time
from dataclasses import replace

import torch
from torch import nn

OBS, D, ACT = 70, 4, 2


class Bare:
    """A plain TD3 loop with vector twin critics on random tensors; ``block(k)`` = k updates."""

    def __init__(self, rows: int, hidden: tuple[int, ...], seed: int = 0):
        torch.manual_seed(seed)

        def mlp(i, o):
            layers, last = [], i
            for h in hidden:
                layers += [nn.Linear(last, h), nn.ReLU()]
                last = h
            return nn.Sequential(*layers, nn.Linear(last, o))

        self.actor = nn.Sequential(mlp(OBS + D, ACT), nn.Tanh())
        self.q1, self.q2 = mlp(OBS + D + ACT, D), mlp(OBS + D + ACT, D)
        self.targets = [copy.deepcopy(m) for m in (self.actor, self.q1, self.q2)]
        self.a_opt = torch.optim.Adam(self.actor.parameters(), lr=3e-4)
        self.c_opt = torch.optim.Adam([*self.q1.parameters(), *self.q2.parameters()], lr=3e-4)
        self.s, self.s2 = torch.randn(rows, OBS), torch.randn(rows, OBS)
        self.z, self.a = torch.rand(rows, D), torch.rand(rows, ACT) * 2 - 1
        self.r, self.done = torch.randn(rows, D), torch.zeros(rows, 1)
        self.rows, self.i = rows, 0
        self.block(3)

    def _update(self) -> None:
        s, s2, z, a, r, done = self.s, self.s2, self.z, self.a, self.r, self.done
        actor_t, q1_t, q2_t = self.targets
        with torch.no_grad():
            noise = (torch.randn(self.rows, ACT) * 0.2).clamp(-0.5, 0.5)
            a2 = (actor_t(torch.cat([s2, z], 1)) + noise).clamp(-1, 1)
            x2 = torch.cat([s2, z, a2], 1)
            v1, v2 = q1_t(x2), q2_t(x2)
            pick = ((v1 * z).sum(1, keepdim=True) <= (v2 * z).sum(1, keepdim=True)).float()
            y = r + 0.99 * (1 - done) * (pick * v1 + (1 - pick) * v2)
        x = torch.cat([s, z, a], 1)
        loss = ((self.q1(x) - y) ** 2).sum(1).mean() + ((self.q2(x) - y) ** 2).sum(1).mean()
        self.c_opt.zero_grad()
        loss.backward()
        self.c_opt.step()
        self.i += 1
        if self.i % 2 == 0:
            act = self.actor(torch.cat([s, z], 1))
            al = -(self.q1(torch.cat([s, z, act], 1)) * z).sum(1).mean()
            self.a_opt.zero_grad()
            al.backward()
            self.a_opt.step()
            with torch.no_grad():
                for m, mt in zip((self.actor, self.q1, self.q2), self.targets):
                    for p, pt in zip(m.parameters(), mt.parameters()):
                        pt.mul_(0.995).add_(p, alpha=0.005)

    def block(self, k: int) -> int:
        for _ in range(k):
            self._update()
        return k


def _env_id() -> str:
    import gymnasium as gym

    import continuous

    try:
        gym.make(continuous.ENV_ID, disable_env_checker=True).close()
        return continuous.ENV_ID
    except Exception as exc:  # the corridor is missing: the stub with the same sizes
        print(f"corridor unavailable ({exc}); using the stub env", file=sys.stderr)
        return "continuous.testing:VectorPoint-v0"


def _env_kwargs(env_id: str) -> dict:
    return {"obs_dim": OBS} if env_id.startswith("continuous.testing") else {}


class Ours:
    """The real trainer in Stage 1; ``block(k)`` = decisions until k more env steps
    (one TD3 update each, after ``warm`` random steps)."""

    def __init__(self, env_id: str, batch: int, n_relabel: int, hidden, warm: int,
                 bf16: bool = False):
        import gymnasium as gym

        from continuous.config import PRESETS
        from continuous.trainer import Trainer

        base = PRESETS["paper"]
        cfg = replace(base, env_id=env_id, stage1_steps=10**9, stage2_steps=0, stage3_steps=0,
                      log_every=10**9, checkpoint_every=10**9, progress=False,
                      tensorboard=False,
                      td3=replace(base.td3, batch_size=batch, n_relabel=n_relabel, hidden=hidden,
                                  learning_starts=warm, buffer_size=100_000, bf16=bf16))
        self.run_dir = tempfile.mkdtemp(prefix="bench_td3_")
        kw = _env_kwargs(env_id)
        self.tr = Trainer(cfg, self.run_dir,
                          env_fn=lambda: gym.make(env_id, disable_env_checker=True, **kw))
        self.block(warm)

    def block(self, k: int) -> int:
        tr = self.tr
        start = tr.global_step
        while tr.global_step < start + k:
            if tr.need_reset:
                tr._reset_episode()
            tr._decision(1)
        return tr.global_step - start

    def close(self) -> None:
        self.tr.close()
        shutil.rmtree(self.run_dir, ignore_errors=True)


class SB3:
    """SB3 TD3 on the scalarised env, same network and rows per update, 1 update/step."""

    def __init__(self, env_id: str, rows: int, hidden, warm: int):
        import gymnasium as gym
        from stable_baselines3 import TD3

        from continuous.envs.wrappers import ScalarizeReward

        env = ScalarizeReward(gym.make(env_id, disable_env_checker=True, **_env_kwargs(env_id)),
                              [1.0, 1.0, 0.1, 1.0])
        self.model = TD3("MlpPolicy", env, learning_rate=3e-4, buffer_size=100_000,
                         learning_starts=warm, batch_size=rows, train_freq=1, gradient_steps=1,
                         policy_kwargs={"net_arch": list(hidden)}, device="cpu", seed=0,
                         verbose=0)
        self.model.learn(total_timesteps=warm)

    def block(self, k: int) -> int:
        before = self.model.num_timesteps
        self.model.learn(total_timesteps=k, reset_num_timesteps=False)
        return self.model.num_timesteps - before


def sb3_available() -> bool:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return False
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=120, help="timed updates per contender")
    ap.add_argument("--block", type=int, default=20,
                    help="updates per turn; contenders take turns (fair under varying load)")
    ap.add_argument("--warm", type=int, default=300, help="random steps before updates")
    ap.add_argument("--batch", type=int, default=256, help="transitions per update")
    ap.add_argument("--relabel", type=int, default=3, help="extra z per transition")
    ap.add_argument("--hidden", default="256,256")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch.set_num_threads (1: two threads on a shared 2-core box contend)")
    ap.add_argument("--no-sb3", action="store_true", help="skip the SB3 comparison")
    ap.add_argument("--json", default=None, help="write the numbers here")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    hidden = tuple(int(h) for h in args.hidden.split(","))
    rows = args.batch * (1 + args.relabel)
    env_id = _env_id()
    contenders = {
        "bare": Bare(rows, hidden),
        "ours": Ours(env_id, args.batch, args.relabel, hidden, args.warm),
        "ours_bf16": Ours(env_id, args.batch, args.relabel, hidden, args.warm, bf16=True),
    }
    if not args.no_sb3 and sb3_available():
        contenders["sb3"] = SB3(env_id, rows, hidden, args.warm)
    done = dict.fromkeys(contenders, 0)
    spent = dict.fromkeys(contenders, 0.0)
    while min(done.values()) < args.updates:
        for name, c in contenders.items():
            t = time.perf_counter()
            done[name] += c.block(args.block)
            spent[name] += time.perf_counter() - t
    rate = {k: done[k] / spent[k] for k in contenders}
    for c in contenders.values():
        if hasattr(c, "close"):
            c.close()
    res = {"env": env_id, "rows": rows, "batch": args.batch, "n_relabel": args.relabel,
           "hidden": list(hidden), "threads": args.threads, "updates": args.updates,
           "rates_per_s": rate,
           "ours_vs_bare": rate["ours"] / rate["bare"],
           "ours_bf16_vs_bare": rate["ours_bf16"] / rate["bare"]}
    sb = rate.get("sb3")
    if sb:
        res["ours_vs_sb3"] = rate["ours"] / sb
        res["ours_bf16_vs_sb3"] = rate["ours_bf16"] / sb
    print(f"env {env_id}; {rows} rows/update ({args.batch} × (1 + {args.relabel})), "
          f"hidden {hidden}, {args.threads} thread(s), {args.updates} updates each in turns "
          f"of {args.block}")
    print(f"  bare TD3 update loop {rate['bare']:8.1f} updates/s")
    print(f"  ours, Stage 1        {rate['ours']:8.1f} steps/s   {res['ours_vs_bare']:.2f}× bare "
          f"(goal ≥ 0.8)")
    print(f"  ours, Stage 1, bf16  {rate['ours_bf16']:8.1f} steps/s   "
          f"{res['ours_bf16_vs_bare']:.2f}× bare (fp32)")
    if sb:
        print(f"  SB3 TD3, scalarised  {sb:8.1f} steps/s   ours {res['ours_vs_sb3']:.2f}×, "
              f"ours bf16 {res['ours_bf16_vs_sb3']:.2f}× SB3 (goal ≥ 1.5)")
    else:
        print("  SB3 not installed: skipped (pip install 'smorl[sb3]')")
    if args.json:
        from smorl.io import write_json

        write_json(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
