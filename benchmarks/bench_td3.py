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


def bare_td3(rows: int, hidden: tuple[int, ...], updates: int, seed: int = 0) -> float:
    """Updates/s of a plain TD3 loop with vector twin critics on random tensors."""
    torch.manual_seed(seed)

    def mlp(i, o):
        layers, last = [], i
        for h in hidden:
            layers += [nn.Linear(last, h), nn.ReLU()]
            last = h
        return nn.Sequential(*layers, nn.Linear(last, o))

    actor = nn.Sequential(mlp(OBS + D, ACT), nn.Tanh())
    q1, q2 = mlp(OBS + D + ACT, D), mlp(OBS + D + ACT, D)
    actor_t, q1_t, q2_t = (copy.deepcopy(m) for m in (actor, q1, q2))
    a_opt = torch.optim.Adam(actor.parameters(), lr=3e-4)
    c_opt = torch.optim.Adam([*q1.parameters(), *q2.parameters()], lr=3e-4)
    s, s2 = torch.randn(rows, OBS), torch.randn(rows, OBS)
    z, a = torch.rand(rows, D), torch.rand(rows, ACT) * 2 - 1
    r, done = torch.randn(rows, D), torch.zeros(rows, 1)

    def step(i):
        with torch.no_grad():
            noise = (torch.randn(rows, ACT) * 0.2).clamp(-0.5, 0.5)
            a2 = (actor_t(torch.cat([s2, z], 1)) + noise).clamp(-1, 1)
            x2 = torch.cat([s2, z, a2], 1)
            v1, v2 = q1_t(x2), q2_t(x2)
            pick = ((v1 * z).sum(1, keepdim=True) <= (v2 * z).sum(1, keepdim=True)).float()
            y = r + 0.99 * (1 - done) * (pick * v1 + (1 - pick) * v2)
        x = torch.cat([s, z, a], 1)
        loss = ((q1(x) - y) ** 2).sum(1).mean() + ((q2(x) - y) ** 2).sum(1).mean()
        c_opt.zero_grad()
        loss.backward()
        c_opt.step()
        if i % 2 == 0:
            al = -(q1(torch.cat([s, z, actor(torch.cat([s, z], 1))], 1)) * z).sum(1).mean()
            a_opt.zero_grad()
            al.backward()
            a_opt.step()
            with torch.no_grad():
                for m, mt in ((actor, actor_t), (q1, q1_t), (q2, q2_t)):
                    for p, pt in zip(m.parameters(), mt.parameters()):
                        pt.mul_(0.995).add_(p, alpha=0.005)

    for i in range(5):
        step(i)
    t = time.perf_counter()
    for i in range(updates):
        step(i)
    return updates / (time.perf_counter() - t)


def _env_id() -> str:
    import gymnasium as gym

    import continuous

    try:
        gym.make(continuous.ENV_ID, disable_env_checker=True).close()
        return continuous.ENV_ID
    except Exception as exc:  # the corridor is missing: the stub with the same sizes
        print(f"corridor unavailable ({exc}); using the stub env", file=sys.stderr)
        return "continuous.testing:VectorPoint-v0"


def ours(env_id: str, batch: int, n_relabel: int, hidden, updates: int, warm: int,
         bf16: bool = False) -> float:
    """Env steps/s of the real trainer in Stage 1 (after ``warm`` random steps)."""
    from continuous.config import PRESETS
    from continuous.trainer import Trainer

    base = PRESETS["paper"]
    cfg = replace(base, env_id=env_id, stage1_steps=warm + updates, stage2_steps=0,
                  stage3_steps=0, log_every=10**9, checkpoint_every=10**9, progress=False,
                  tensorboard=False,
                  td3=replace(base.td3, batch_size=batch, n_relabel=n_relabel, hidden=hidden,
                              learning_starts=warm, buffer_size=warm + updates + 10,
                              bf16=bf16))
    if env_id.startswith("continuous.testing"):
        import gymnasium as gym

        env_fn = lambda: gym.make(env_id, obs_dim=OBS, disable_env_checker=True)  # noqa: E731
    else:
        env_fn = None
    run_dir = tempfile.mkdtemp(prefix="bench_td3_")
    marks = {}

    def cb(tr):
        if tr.global_step >= warm and "t0" not in marks:
            marks["t0"], marks["s0"] = time.perf_counter(), tr.global_step
        marks["t1"], marks["s1"] = time.perf_counter(), tr.global_step

    try:
        tr = Trainer(cfg, run_dir, env_fn=env_fn)
        tr.run(callback=cb)
        tr.close()
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)
    return (marks["s1"] - marks["s0"]) / (marks["t1"] - marks["t0"])


def sb3(env_id: str, rows: int, hidden, updates: int, warm: int) -> float | None:
    """Env steps/s of SB3 TD3 on the scalarised env (same rows per update), or None."""
    try:
        from stable_baselines3 import TD3
        from stable_baselines3.common.callbacks import BaseCallback
    except ImportError:
        return None
    import gymnasium as gym

    from continuous.envs.wrappers import ScalarizeReward

    kw = {"obs_dim": OBS} if env_id.startswith("continuous.testing") else {}
    env = ScalarizeReward(gym.make(env_id, disable_env_checker=True, **kw), [1.0, 1.0, 0.1, 1.0])
    marks = {}

    class Timer(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps >= warm and "t0" not in marks:
                marks["t0"], marks["s0"] = time.perf_counter(), self.num_timesteps
            marks["t1"], marks["s1"] = time.perf_counter(), self.num_timesteps
            return True

    model = TD3("MlpPolicy", env, learning_rate=3e-4, buffer_size=warm + updates + 10,
                learning_starts=warm, batch_size=rows, train_freq=1, gradient_steps=1,
                policy_kwargs={"net_arch": list(hidden)}, device="cpu", seed=0, verbose=0)
    model.learn(total_timesteps=warm + updates, callback=Timer())
    return (marks["s1"] - marks["s0"]) / (marks["t1"] - marks["t0"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=150, help="timed updates per contender")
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
    res = {"env": env_id, "rows": rows, "batch": args.batch, "n_relabel": args.relabel,
           "hidden": list(hidden), "threads": args.threads, "updates": args.updates}
    res["bare_updates_per_s"] = bare_td3(rows, hidden, args.updates)
    res["ours_steps_per_s"] = ours(env_id, args.batch, args.relabel, hidden, args.updates,
                                   args.warm)
    res["ours_bf16_steps_per_s"] = ours(env_id, args.batch, args.relabel, hidden, args.updates,
                                        args.warm, bf16=True)
    res["sb3_steps_per_s"] = None if args.no_sb3 else sb3(env_id, rows, hidden, args.updates,
                                                          args.warm)
    res["bare_updates_per_s_again"] = bare_td3(rows, hidden, args.updates)
    bare = 0.5 * (res["bare_updates_per_s"] + res["bare_updates_per_s_again"])
    res["ours_vs_bare"] = res["ours_steps_per_s"] / bare
    res["ours_bf16_vs_bare"] = res["ours_bf16_steps_per_s"] / bare
    sb = res["sb3_steps_per_s"]
    res["ours_vs_sb3"] = res["ours_steps_per_s"] / sb if sb else None
    res["ours_bf16_vs_sb3"] = res["ours_bf16_steps_per_s"] / sb if sb else None
    print(f"env {env_id}; {rows} rows/update ({args.batch} × (1 + {args.relabel})), "
          f"hidden {hidden}, {args.threads} threads")
    print(f"  bare TD3 loop       {res['bare_updates_per_s']:8.1f} updates/s "
          f"(again at the end: {res['bare_updates_per_s_again']:.1f})")
    print(f"  ours, Stage 1       {res['ours_steps_per_s']:8.1f} steps/s   "
          f"ratio {res['ours_vs_bare']:.2f}× bare (goal ≥ 0.8)")
    print(f"  ours, Stage 1, bf16 {res['ours_bf16_steps_per_s']:8.1f} steps/s   "
          f"ratio {res['ours_bf16_vs_bare']:.2f}× bare (fp32)")
    if sb:
        print(f"  SB3 TD3 scalarised  {sb:8.1f} steps/s   ours {res['ours_vs_sb3']:.2f}× SB3, "
              f"ours bf16 {res['ours_bf16_vs_sb3']:.2f}× SB3 (goal ≥ 1.5)")
    else:
        print("  SB3 not installed: skipped (pip install 'smorl[sb3]')")
    if args.json:
        from smorl.io import write_json

        write_json(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
