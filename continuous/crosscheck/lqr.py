"""Known answer for the TD3 low level: vector-reward LQR (``smorl/VectorLQR-v0``).

The low level is trained by the corridor's own trainer (:class:`continuous.trainer.Trainer`,
Stage 1 only: ``z ~ U[0,1]^d`` per decision, preference relabeling as configured) on
:mod:`continuous.envs.lqr`, whose optimum for every ``z`` is the discounted LQR
``u = −K_z x`` with value ``−xᵀP_z x``. It is then compared, on held-out ``z``
(:data:`HELD_OUT_Z`, none of them a training point of measure > 0) and fixed start states
drawn from the start distribution, against three exact numbers:

``return_ratio``
    ``E[xᵀP_z x] / E[−G_z(π)]``: the optimal discounted cost over the learned greedy
    policy's (both positive, 1 = optimal). ``G_z(π) = z·G(π)``, ``G(π)`` the per-channel
    discounted return of the greedy ``π(·|·, z)`` from the same start states. The dynamics
    are deterministic, so one rollout of :data:`EVAL_HORIZON` steps per start state is the
    exact return up to ``γ^H`` (≈ 2e-7).
``critic_error``
    ``|E[z·ψ(s, z, π(s, z))] − E[−xᵀP_z x]| / E[xᵀP_z x]`` (critic 1 of the twin vector
    critic, at the start states).
``channel_error``
    per channel ``i``: ``|E[ψ_i(s, z, π(s, z))] − E[G_i(π)]| / max(|E[G_i(π)]|, floor)``
    with ``floor = CHANNEL_FLOOR·E[−G_z(π)]/Σz`` — the vector critic against the exact
    per-channel value *of the learned policy* (not of the optimum). The floor keeps a
    channel whose value is nearly 0 (e.g. effort when ``z_effort`` is large) from turning a
    negligible absolute error into a large relative one.

Thresholds (:data:`THRESHOLDS`): ``return_ratio ≥ 0.97``, ``critic_error ≤ 0.05``,
``channel_error ≤ 0.10`` on every held-out ``z``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from continuous.config import MetaConfig, TD3Config, TrainConfig
from smorl.pid import PIDConfig

#: Held-out scalarisations (position, velocity, effort): corners of the trade-off and
#: interior points; ``z_effort ≥ 0.05`` keeps ``R_z`` well away from 0.
HELD_OUT_Z = np.array([
    [1.0, 0.0, 0.05],
    [0.05, 1.0, 0.05],
    [0.9, 0.1, 0.2],
    [0.2, 0.9, 0.3],
    [0.5, 0.5, 0.5],
    [0.3, 0.3, 1.0],
])
#: Discount of the LQR check (its effective horizon is 20 steps = 2 s).
GAMMA = 0.95
#: Steps of each evaluation rollout (γ^H ≈ 2e-7: the truncated tail is negligible).
EVAL_HORIZON = 300
#: Start states per held-out z (the same states for the learner and the optimum).
EVAL_STARTS = 256
#: Relative floor of the per-channel error (see the module docstring).
CHANNEL_FLOOR = 0.1
#: Pass thresholds of the full check (``make slow``).
THRESHOLDS = {"return_ratio": 0.97, "critic_error": 0.05, "channel_error": 0.10}


#: Env steps of the full check (Stage 1 only). At 40 000 every (held-out z, seed) pair met
#: the return target but seeds 1 and 2 missed the channel target at z = (.05, 1, .05)
#: (10.6 / 10.1 %); at 60 000 all 18 pairs meet all three targets (docs/continuous.md).
STEPS = 60_000
#: Budget of the relabeling ablation (``test_slow_relabeling_helps_at_the_same_budget``):
#: where it was measured.
ABLATION_STEPS = 40_000
#: Length of the training episodes (the env's truncation; the learner bootstraps there, so
#: the value it learns is the infinite-horizon one either way). The evaluation's start
#: states are the rarest states of a long episode: one in ``horizon`` transitions starts
#: from the start distribution. 10 instead of the env's 50: with the twins' mean as
#: target, every (z, seed) pair reaches ≥ 0.991 of the optimum (worst 0.927 with 50) and the
#: worst critic error falls from 12–22 % to 6–9 % per seed (docs/continuous.md).
TRAIN_HORIZON = 10
#: Hidden widths of the full check: the trainer's default (256×256). With the twin-min target
#: and episodes of 50, at 64×64 three of 18 (z, seed) pairs missed the 0.97 return target and
#: the critic was off by up to 68 %; at 256×256 every pair reached ≥ 0.971 and the critic
#: error fell to ≤ 38 % (docs/continuous.md).
HIDDEN = (256, 256)


def lqr_config(steps: int = STEPS, seed: int = 0, n_relabel: int = 3,
               hidden: tuple[int, ...] = HIDDEN, horizon: int = TRAIN_HORIZON,
               **td3: object) -> TrainConfig:
    """The Stage-1-only run of the check.

    Differences from the trainer's TD3 defaults, each measured on this check (docs/continuous.md,
    "Known answers"): ``activation = silu`` (a ReLU critic's action gradient is piecewise
    constant: at one fixed z ReLU reached 0.88 of the optimum after 30 k steps and 0.81
    after 80 k, SiLU 0.998 after 30 k); no target smoothing, ``policy_noise = 0``
    (the critic learns the value of the *smoothed* target policy: TD3's σ = 0.2 adds
    ``u_max²σ² = 0.36`` per step to the effort channel's target, a bias of ~7 over the
    horizon, and even σ = 0.02 left a bias of 0.07, 2–15 % of the effort channel's
    value, the largest single-channel error); learning rates 1e-3 (3e-4 was slower);
    ``target = mean``, the twins' average as the bootstrap (TD3's twin-min made the critic
    pessimistic by up to 25–38 %); and training episodes of :data:`TRAIN_HORIZON` steps
    (with 50, the start states the check is judged on were 2 % of the data, and the mean
    target let the actor exploit its critic down to 0.927 of the optimum on one z); and
    Stage-1 weights from Beta(½, ½) (``z_sampling = arcsine``: more training ``z`` near
    the cube's faces, where the critic missed most).
    """
    t = TD3Config(hidden=hidden, gamma=GAMMA, batch_size=256, n_relabel=n_relabel,
                  buffer_size=max(steps, 1), learning_starts=min(2_000, steps),
                  expl_noise=0.1, activation="silu", policy_noise=0.0, noise_clip=0.0,
                  actor_lr=1e-3, critic_lr=1e-3, target="mean", z_sampling="arcsine")
    t = replace(t, **td3)
    return TrainConfig(
        env_id="smorl/VectorLQR-v0", env_kwargs=f"horizon={int(horizon)}", seed=seed,
        stage1_steps=steps, stage2_steps=0, stage3_steps=0, log_every=max(1, steps // 20),
        checkpoint_every=max(steps, 1), keep_checkpoints=1, torch_threads=1, progress=False,
        tensorboard=False, td3=t,
        meta=MetaConfig(hidden=(16,), w_task=(1.0, 0.0, 0.0)),
        pid=PIDConfig(cost_dims=(), thresholds=()),
    )


@dataclass(frozen=True)
class LQRCheck:
    """Learned vs exact on each held-out ``z`` (rows of ``z``).

    Attributes:
        z: ``(n, 3)`` held-out scalarisations.
        cost_opt, cost_learned: ``E[xᵀP_z x]`` and ``E[−z·G(π)]`` (positive costs).
        critic: ``E[z·ψ(s, z, π(s, z))]``.
        channels_learned, channels_critic: ``(n, 3)`` ``E[G_i(π)]`` and ``E[ψ_i]``.
        return_ratio, critic_error: ``(n,)``; channel_error ``(n, 3)``.
        cost_fixed: ``E[−z·G]`` of the best z-blind linear policy (the LQR gain of
            ``z = (½, ½, ½)``), a reference for how much z must move the policy.
        steps, seed, n_relabel, target, horizon, z_sampling, policy_noise: the training
            run (``target`` is :attr:`TD3Config.target`, the critics' bootstrap;
            ``horizon`` the training episodes' length, after which the learner
            bootstraps; ``z_sampling`` and ``policy_noise`` as in :class:`TD3Config`). The
            last four default to the values of JSON written before they were recorded.
    """

    z: np.ndarray
    cost_opt: np.ndarray
    cost_learned: np.ndarray
    critic: np.ndarray
    channels_learned: np.ndarray
    channels_critic: np.ndarray
    return_ratio: np.ndarray
    critic_error: np.ndarray
    channel_error: np.ndarray
    cost_fixed: np.ndarray
    steps: int
    seed: int
    n_relabel: int
    target: str = "min"
    horizon: int = 50
    z_sampling: str = "uniform"
    policy_noise: float = 0.02

    def passed(self, thresholds: dict[str, float] = THRESHOLDS) -> bool:
        return bool(self.return_ratio.min() >= thresholds["return_ratio"]
                    and self.critic_error.max() <= thresholds["critic_error"]
                    and self.channel_error.max() <= thresholds["channel_error"])

    def to_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


def rollout_returns(env, act_fn, x0: np.ndarray, z: np.ndarray, gamma: float,
                    horizon: int = EVAL_HORIZON) -> np.ndarray:
    """Per-channel discounted returns ``(n, 3)`` of ``u = act_fn(x, z)`` from ``x0 (n, 2·axes)``.

    Vectorised over start states, on the env's exact dynamics with its action clipping.
    """
    x = np.asarray(x0, dtype=float).copy()
    G = np.zeros((len(x), env.reward_dim))
    disc = 1.0
    for _ in range(horizon):
        u = np.clip(act_fn(x, z), -env.u_max, env.u_max)
        G += disc * env.rewards(x, u)
        x = x @ env.A.T + u @ env.B.T
        disc *= gamma
    return G


def evaluate_low_level(td3_state, env, z_set: np.ndarray = HELD_OUT_Z, seed: int = 12345,
                       n_starts: int = EVAL_STARTS, gamma: float = GAMMA) -> dict:
    """The exact comparison of the module docstring for a trained TD3 state."""
    import torch

    from continuous.td3 import critic_values, policy

    rng = np.random.default_rng(seed)
    x0 = env.sample_starts(rng, n_starts)
    scale = env.u_max  # the trainer maps the actor's [−1, 1] onto [−u_max, u_max]

    def act(x, z):
        with torch.no_grad():
            o = torch.as_tensor(x, dtype=torch.float32)
            zt = torch.as_tensor(np.broadcast_to(z, (len(x), len(z))).copy(), dtype=torch.float32)
            return scale * policy(td3_state.actor, o, zt).double().numpy()

    fixed_K = env.optimum(np.full(3, 0.5), gamma).K
    rows = []
    for z in np.asarray(z_set, dtype=float):
        opt = env.optimum(z, gamma)
        cost_opt = float(np.mean(np.einsum("ni,ij,nj->n", x0, opt.P, x0)))
        G = rollout_returns(env, act, x0, z, gamma)
        Gf = rollout_returns(env, lambda x, _z, K=fixed_K: -x @ K.T, x0, z, gamma)
        with torch.no_grad():
            o = torch.as_tensor(x0, dtype=torch.float32)
            zt = torch.as_tensor(np.broadcast_to(z, (len(x0), len(z))).copy(),
                                 dtype=torch.float32)
            a = policy(td3_state.actor, o, zt)
            psi = critic_values(td3_state.critic, o, zt, a)[0].double().numpy()  # critic 1
        rows.append((cost_opt, float(np.mean(-(G @ z))), float(np.mean(psi @ z)),
                     G.mean(0), psi.mean(0), float(np.mean(-(Gf @ z)))))
    cost_opt = np.array([r[0] for r in rows])
    cost_learned = np.array([r[1] for r in rows])
    critic = np.array([r[2] for r in rows])
    ch_l = np.array([r[3] for r in rows])
    ch_c = np.array([r[4] for r in rows])
    z_arr = np.asarray(z_set, dtype=float)
    floor = CHANNEL_FLOOR * cost_learned / z_arr.sum(1)
    denom = np.maximum(np.abs(ch_l), floor[:, None])
    return {
        "z": z_arr, "cost_opt": cost_opt, "cost_learned": cost_learned, "critic": critic,
        "channels_learned": ch_l, "channels_critic": ch_c,
        "return_ratio": cost_opt / cost_learned,
        "critic_error": np.abs(critic + cost_opt) / cost_opt,
        "channel_error": np.abs(ch_c - ch_l) / denom,
        "cost_fixed": np.array([r[5] for r in rows]),
    }


def run_lqr_check(steps: int = STEPS, seed: int = 0, n_relabel: int = 3,
                  run_dir: str | Path | None = None, overrides: dict[str, str] | None = None,
                  **td3: object) -> LQRCheck:
    """Train the low level on the LQR env with the corridor's trainer and compare it.

    ``overrides``: dotted config fields as on the command line (``{"td3.target": "mean"}``),
    applied after ``td3`` and validated."""
    import tempfile

    from continuous.config import parse_env_kwargs, validate
    from continuous.envs.lqr import VectorLQREnv
    from continuous.trainer import Trainer
    from smorl.config import override

    cfg = validate(override(lqr_config(steps, seed, n_relabel, **td3), overrides or {}))
    env = VectorLQREnv(**parse_env_kwargs(cfg.env_kwargs))  # the trained problem, as set
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, run_dir if run_dir is not None else Path(tmp) / "run")
        try:
            result = trainer.run()
            if result.status != "done":
                raise RuntimeError(f"LQR training did not finish: {result.message}")
            res = evaluate_low_level(trainer.td3, env, gamma=cfg.td3.gamma)
        finally:
            trainer.close()
    return LQRCheck(**res, steps=steps, seed=seed, n_relabel=n_relabel, target=cfg.td3.target,
                    horizon=env.horizon, z_sampling=cfg.td3.z_sampling,
                    policy_noise=cfg.td3.policy_noise)


def format_check(res: LQRCheck, thresholds: dict[str, float] = THRESHOLDS) -> str:
    """A table: one row per held-out z, learned vs exact, with the tolerances."""
    lines = [f"LQR low level, seed {res.seed}, {res.steps} steps, n_relabel {res.n_relabel}"
             f" (pass: return_ratio >= {thresholds['return_ratio']}, critic_error <= "
             f"{thresholds['critic_error']}, channel_error <= {thresholds['channel_error']})",
             f"{'z':>18}  {'opt cost':>9} {'learned':>9} {'z-blind':>9} {'ratio':>6} "
             f"{'critic err':>10} {'channel err (pos, vel, eff)':>28}"]
    for i, z in enumerate(res.z):
        ch = ", ".join(f"{e:.3f}" for e in res.channel_error[i])
        lines.append(f"{np.array2string(z, precision=2):>18}  {res.cost_opt[i]:9.4f} "
                     f"{res.cost_learned[i]:9.4f} {res.cost_fixed[i]:9.4f} "
                     f"{res.return_ratio[i]:6.3f} {res.critic_error[i]:10.3f} {ch:>28}")
    lines.append("PASS" if res.passed(thresholds) else "FAIL")
    return "\n".join(lines)
