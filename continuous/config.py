"""Typed configuration of the hierarchical learner (one docstring per field).

A run is described by one :class:`TrainConfig` (nested: :class:`TD3Config` for the low
level, :class:`MetaConfig` for the meta-policy, :class:`smorl.pid.PIDConfig` for the Lagrangian).
Presets are values of that dataclass (:data:`PRESETS`); the CLI exposes every field as
``--section.field VALUE`` and :func:`validate` rejects bad values with
:class:`smorl.errors.InputError` naming the field (exit 2).

Presets
-------
``smoke``
    Tiny networks and budgets (2 k + 2 k + 2 k environment steps): exercises every stage,
    PID updates, checkpoints and logs in well under 5 minutes on a 2-core CPU. One torch
    thread: on a shared 2-core machine two threads contend catastrophically (measured
    ~0.6 vs ~9 updates/s under load).
``paper``
    The full run of the paper's Figure 3. The paper states neither budgets nor network
    sizes, so we use TD3's standard settings (256×256 MLPs, batch 256, one update per
    environment step, replay 10^6, Fujimoto et al. 2018) with 3 extra relabelled ``z`` per
    transition (a 1024-row update), ``K = 5`` and ``α = 2`` (paper §3.3, §4.1), and
    500 k environment steps per stage (500 episodes of 1000 steps each): enough for TD3
    to master a point-mass navigation task in Stage 1, and for hundreds of PID updates
    (one per episode) in Stage 3.
``cpu``
    The recommended run on a CPU (about 25 minutes per run on one core here): 64×64
    networks, 450 k + 100 k + 1.8 M steps, the low level whose ``z`` expresses safety
    (SiLU, per-channel reward std, collisions ×2), ``K = 25``, the meta critic's linear
    ``z`` head from Stage 3, the averaged actor reported, and the PID aimed at
    ``b − 0.15`` with its integral clamped and λ ≤ 5 000. Stage-3 cost ≤ b in 6 of 6 runs
    (docs/experiments.md).

Every other setting that a documented result used is a TOML file under
``experiments/configs/`` (``train --config FILE``, read by :func:`load_config_file`).
"""

from __future__ import annotations

import ast
import math
import os
from dataclasses import dataclass, field, replace
from typing import Any

# the machinery (flags, overrides, JSON) is shared with the tabular learner: smorl.config
from smorl.config import from_dict, override, to_dict  # noqa: F401 (re-exported)
from smorl.conventions import CORRIDOR_COST_DIMS, CORRIDOR_W_TASK
from smorl.errors import InputError
from smorl.pid import PIDConfig


@dataclass(frozen=True)
class TD3Config:
    """The low level: TD3 with twin vector critics and preference relabeling (paper §3.2)."""

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor and of each critic."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor π(s, z)."""
    critic_lr: float = 3e-4
    """Adam learning rate of the twin vector critics ψ_lo(s, z, a)."""
    gamma: float = 0.99
    """Per-step discount of the low level."""
    tau: float = 0.005
    """Polyak factor of the target networks (target ← (1−τ) target + τ online)."""
    policy_noise: float = 0.2
    """Std of the target-policy smoothing noise (in normalised action units [-1, 1])."""
    noise_clip: float = 0.5
    """Clip of the target-policy smoothing noise."""
    policy_delay: int = 2
    """The actor and the targets are updated once every this many critic updates."""
    expl_noise: float = 0.1
    """Std of the Gaussian exploration noise on actions (Stages 1–2; Stage 3 acts greedily)."""
    batch_size: int = 256
    """Transitions sampled per update (before relabeling)."""
    n_relabel: int = 3
    """Extra ``z`` per sampled transition, drawn from the buffer's stored ``z`` (0 = off)."""
    buffer_size: int = 1_000_000
    """Capacity of the low-level replay buffer (transitions)."""
    learning_starts: int = 10_000
    """Environment steps of uniformly random actions before the first update."""
    updates_per_step: int = 1
    """Gradient updates per environment step (the update-to-data ratio)."""
    activation: str = "relu"
    """Hidden nonlinearity of the actor and critics: ``relu`` (TD3's), ``silu`` or ``elu``
    (smooth: the critic's action gradient is continuous)."""
    target: str = "min"
    """Bootstrap of the twin critics: ``min`` (TD3's clipped double Q: the vector of the
    critic whose ``z·ψ`` is lower) or ``mean`` (their average: no selection bias)."""
    reward_norm: str = "none"
    """Per-channel scale of the reward the low level learns from: ``none`` (raw, the paper's)
    or ``std`` (each channel divided by the running standard deviation of its per-step
    reward over the transitions collected so far, so that ``z_k = 1`` means the same
    weight on every channel). The buffer, the returns and the constraint stay in raw
    units; only the low level's scalarisation ``z·(s ⊙ r)`` and its critic see ``s ⊙ r``."""
    reward_scale: tuple[float, ...] = ()
    """Fixed per-channel multipliers applied after ``reward_norm`` (empty = all 1)."""
    z_sampling: str = "uniform"
    """How Stage 1 draws each decision's ``z`` (and so the ``z`` that relabeling reuses):
    ``uniform`` on ``[0,1]^d`` (the paper's) or ``arcsine``, each weight from Beta(½, ½),
    whose density grows towards 0 and 1 (beyond the paper): more training ``z`` near the
    cube's faces and edges, where a weight near 0 makes the optimum change fastest."""
    bf16: bool = False
    """Run the update's forward passes under bf16 autocast (fp32 weights; ~4× faster matmuls
    on CPUs with AMX)."""


@dataclass(frozen=True)
class MetaConfig:
    """The high level: entropy-regularised meta-policy ω(z|s) on [0,1]^d (paper §3.1)."""

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor and of each vector critic ψ_hi(s, z)."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 3e-4
    """Adam learning rate of the twin vector critics."""
    alpha: float = 2.0
    """Entropy coefficient α (fixed; the paper's settings are 2 and 0.2)."""
    stage3_alpha: float = 0.0
    """Beyond the paper: the entropy coefficient of Stage 3 (0: :attr:`alpha`, as in the
    paper). Stage 2 still trains the low level under the meta-policy's ``z``, so Stage 2's
    α shapes the low level too (a narrow Stage 2 leaves it competent on fewer ``z``); with
    this field a run keeps a broad Stage 2 and narrows ω in Stage 3 only. Stages 1–2 never
    read it, so it may change on resume until Stage 3 begins: one Stage-2 run branches
    into several Stage-3 α."""
    K: int = 5
    """Environment steps per high-level decision (option length) in Stages 2–3, and in
    Stage 1 unless ``stage1_K`` is set."""
    stage1_K: int = 0
    """Environment steps per decision in Stage 1, where each decision draws ``z`` at random
    for the low level to learn under (0: ``K``). A low level trained with one interval can
    serve a meta-policy deciding at another: a finished Stage 1 branches into a new ``K``
    when ``stage1_K`` keeps its interval (``--meta.K 5 --meta.stage1_K 25`` on a Stage 1
    run at K = 25)."""
    tau: float = 0.005
    """Polyak factor of the target critics."""
    batch_size: int = 256
    """High-level transitions per update."""
    buffer_size: int = 200_000
    """Capacity of the high-level replay buffer (decisions)."""
    learning_starts: int = 1_000
    """High-level transitions collected before the first meta update."""
    updates_per_decision: int = 1
    """Meta updates (critic and actor) per high-level decision."""
    w_task: tuple[float, ...] = CORRIDOR_W_TASK
    """Task weights w_task on the reward vector (paper: goal only)."""
    z_gain: float = 1.0
    """The critics see ``z_gain · z``: the actor climbs the critics' gradient in ``z``,
    which a ``z`` drowned among the observation's inputs leaves flat."""
    actor_q: str = "min"
    """How the actor reads the twin critics: ``min`` (SAC's: the lower ``J_λ`` of the two) or
    ``mean`` (their average). The min is lowest where the twins disagree, in ω's tails
    where the critics have seen few decisions, so it pulls ω narrower than the optimum;
    the mean has no such pull."""
    critic_norm: str = "none"
    """Units of the critics: ``none`` (raw returns) or ``std`` (channel ``k`` divided by
    the per-step standard deviation of reward ``k`` over the low level's transitions —
    with a given, frozen low level over every env step — frozen when the meta-policy
    first updates), so that the squared error weighs a rare collision like a goal.
    ``J_λ``, ``λ`` and the actor's loss stay in raw units."""
    backup: str = "paper"
    """Critic target: ``paper`` (Eq. 1 as printed: no entropy term) or ``soft`` (SAC's: an
    extra critic channel carries the discounted entropy bonus to go, so the actor's
    fixed point is the optimum of Eq. 4)."""
    critic: str = "learned"
    """What the actor climbs: ``learned`` (the meta-policy's own twin critics, the paper)
    or ``low_level`` (beyond the paper: the low level's twin vector critics at its own
    action, ``ψ_lo(s, z, π(s, z))`` in raw units — the value of *holding* ``z`` from ``s``
    on, learned from every env step and relabelled ``z``; the actor's optimum is then a
    soft generalised policy improvement over the fixed-``z`` policies, whose value is at
    least the best fixed ``z``'s. The meta critics are not trained)."""
    value_clip: bool = False
    """With ``critic = low_level``: clip each channel of ``ψ_lo`` to the range its
    discounted return can take, ``[low_k, high_k]/(1 − γ)`` from the env's
    ``reward_space`` bounds (channels with an infinite bound are not clipped). The true
    value lies in that interval, so clipping never increases a channel's error; it
    removes the impossible values (a negative collision count, a negative goal reward)
    that a critic extrapolates at ``z`` its actor stands still for."""
    explore: float = 0.0
    """Beyond the paper: at the start of Stage 3 this fraction of the decisions draws ``z``
    uniformly from ``[0, 1]^d`` instead of from ω (stored in the replay buffer like any
    decision), falling linearly to 0 halfway through Stage 3
    (:data:`continuous.trainer.EXPLORE_UNTIL`). The critics then see the whole cube, not
    only ω's mode — in particular the safe ``z`` that a meta-policy fitted at λ = 0 in
    Stage 2 never visits (0 = off, the paper)."""
    actor_avg: float = 0.0
    """Beyond the paper: average the actor's weights over the Stage-3 updates (rate
    ``max(τ̄, 1/(n + 1))`` at the ``n``-th update: the uniform mean of the first ``1/τ̄``
    iterates, then an exponential average over about the last ``1/τ̄``) and report the
    averaged ω̄ — ``eval``, Figure 4 and the known-answer check read it; training acts with
    the online ω and never reads ω̄. A constrained cost is a steep function of the policy
    near ``λ*``, so the final iterate's SGD noise, which this averages out, shows in it
    magnified (0 = off, the paper: report the last iterate)."""
    act_avg: bool = False
    """Beyond the paper: in Stage 3 *act* with the averaged actor ω̄ of :attr:`actor_avg`
    (which this needs), not with the last iterate ω. The PID then measures and holds the
    cost of the policy that is reported, and the decisions stored are ω̄'s; the critics and
    ω still learn as before (off-policy, with ω's own next-decision ``z'``). Before the
    first Stage-3 update ω̄ is ω. False = act with ω, the paper."""
    z_head: bool = False
    """Beyond the paper: from the start of Stage 3 each critic is ``MLP(s, z) + W z + c``
    with a linear head on ``z`` (zero at that point, so the critic is unchanged there, and
    trained with it). A critic trained by TD on noisy decisions learns the weak effect of
    ``z`` on a rare cost last: on the corridor its collision channel's slope along
    ``z_collision`` was 3.5× flatter than the decisions' own least-squares slope. The
    head gives the average slope a direct path; measured in training it helps only
    partly (0.012 fewer collisions per decision where probes show 0.047, see
    docs/experiments.md). Stage 2 (λ = 0) does not use it."""
    z_head_fit: str = "sgd"
    """How :attr:`z_head` is fitted: ``sgd`` (with the critic, by its loss) or ``lstsq``
    (beyond the paper: every :data:`continuous.meta_policy.Z_HEAD_REFIT_EVERY` updates, set
    ``W, c`` by least squares of what the MLP leaves of the TD targets, ``y − MLP(s, z)``,
    on ``[z, 1]`` over the last :data:`continuous.meta_policy.Z_HEAD_WINDOW` decisions; the
    MLP then trains on
    ``y − W z − c``). Gradient steps shrink a weak slope on a noisy rare cost. Measured
    on the corridor (collisions per decision from ``z_collision = 0`` to 1, where probed
    decisions show 0.047 ± 0.004): with probes the critic's slope goes from 0.023 (SGD)
    to 0.034 (least squares). On the run's own decisions, where ``z`` follows the state,
    the fit is confounded too (0.009)."""
    probes: int = 0
    """Beyond the paper: at every Stage-3 decision, also run this many counterfactual
    options from a snapshot of the simulator (``z ~ U[0,1]^d`` each; the env is put back
    afterwards, random stream included) and store them as decisions. The critics then see
    several ``z`` from the same state under the same obstacle motion, so the effect of
    ``z`` on a rare cost is not buried under the variation between states. Needs an env
    with ``get_state``/``set_state``; Stage 3 then simulates ``(1 + probes)·K`` steps per
    decision (the budget counts the real ones). 0 = off, the paper."""

    def alpha_in(self, stage: int) -> float:
        """The entropy coefficient of ``stage`` (:attr:`stage3_alpha` in Stage 3 when set,
        else :attr:`alpha`)."""
        return self.stage3_alpha if stage == 3 and self.stage3_alpha else self.alpha


def corridor_pid(**changes: Any) -> PIDConfig:
    """The corridor's PID Lagrangian: one constraint on the collision channel, b = 2
    collisions per episode (the paper's), measured undiscounted, λ capped at 100."""
    base = PIDConfig(k_p=0.1, k_i=0.01, lambda_max=100.0, cost_dims=CORRIDOR_COST_DIMS,
                     thresholds=(2.0,), measure="undiscounted")
    return replace(base, **changes)


@dataclass(frozen=True)
class TrainConfig:
    """One three-stage training run (paper §3.4, Algorithm 1)."""

    env_id: str = "smorl/PointObstacleCorridor-v0"
    """Gymnasium id of a vector-reward env (``module:Id`` imports the module first)."""
    env_kwargs: str = ""
    """Keyword arguments of the env, ``key=value`` pairs separated by commas, values as
    Python literals (``collision_mode='per_step',clearance=0.5``); empty = the defaults."""
    seed: int = 0
    """Seed of every random stream (networks, replay sampling, noise, episode resets)."""
    device: str = "cpu"
    """Torch device: ``cpu`` or ``cuda``."""
    stage1_steps: int = 500_000
    """Stage 1 budget (env steps): low level alone, z ~ U[0,1]^d."""
    stage2_steps: int = 500_000
    """Stage 2 budget (env steps): joint training, λ = 0."""
    stage3_steps: int = 500_000
    """Stage 3 budget (env steps): low level frozen, PID Lagrangian on."""
    log_every: int = 5_000
    """Env steps between log rows (CSV + TensorBoard)."""
    checkpoint_every: int = 50_000
    """Env steps between periodic checkpoints (also at every stage boundary)."""
    keep_checkpoints: int = 2
    """How many checkpoints to keep on disk (the newest ones)."""
    torch_threads: int = 0
    """``torch.set_num_threads`` for the run (0 = leave torch's default)."""
    progress: bool = True
    """Show a progress bar on stderr."""
    tensorboard: bool = True
    """Also write TensorBoard event files (CSV is always written)."""
    select_episodes: int = 50
    """At the end of Stage 3, choose the policy to deploy (``smorl continuous select``):
    held-out episodes per candidate; 0 = no selection."""
    select_last: int = 5
    """Candidates of that selection: the last N Stage-3 policy snapshots (online and
    averaged actor each)."""
    td3: TD3Config = field(default_factory=TD3Config)
    """Low-level TD3 settings."""
    meta: MetaConfig = field(default_factory=MetaConfig)
    """Meta-policy settings."""
    pid: PIDConfig = field(default_factory=corridor_pid)
    """PID Lagrangian settings (Stage 3); empty ``cost_dims`` = unconstrained."""

    @property
    def total_steps(self) -> int:
        return self.stage1_steps + self.stage2_steps + self.stage3_steps

    def decision_interval(self, stage: int) -> int:
        """Environment steps per decision in ``stage`` (``meta.stage1_K`` in Stage 1 when
        set, else ``meta.K``)."""
        if stage == 1 and self.meta.stage1_K:
            return self.meta.stage1_K
        return self.meta.K

    def stage_of(self, step: int) -> int:
        """The stage (1, 2 or 3) that the env step with index ``step`` belongs to."""
        if step < self.stage1_steps:
            return 1
        if step < self.stage1_steps + self.stage2_steps:
            return 2
        return 3


_SMOKE = TrainConfig(
    select_episodes=0,
    stage1_steps=2_000,
    stage2_steps=2_000,
    stage3_steps=2_000,
    log_every=500,
    checkpoint_every=2_000,
    torch_threads=1,
    td3=TD3Config(hidden=(64, 64), batch_size=64, n_relabel=3, buffer_size=20_000,
                  learning_starts=500),
    meta=MetaConfig(hidden=(64, 64), batch_size=64, buffer_size=5_000, learning_starts=100),
)

# The recommended setting on a CPU (docs/experiments.md): the smoke networks, a Stage 1 at
# which the low level's safe z are fast (450 k), a long Stage 3 for the slow PID loop
# (1.8 M), the low level whose z expresses safety (SiLU, per-channel reward std,
# collisions x2), the meta-policy settings measured best on the corridor (K = 25, critics
# in std units, z gain 4, rates 1e-3, a linear z head from Stage 3, the averaged actor
# reported) and the PID aimed 0.15 under b with its integral clamped at λ ≤ 5 000.
# Measured: Stage-3 cost <= b in 6 of 6 runs; earlier settings are config files under
# experiments/configs/.
_CPU = TrainConfig(
    stage1_steps=450_000, stage2_steps=100_000, stage3_steps=1_800_000,
    log_every=5_000, checkpoint_every=50_000, torch_threads=1,
    td3=TD3Config(hidden=(64, 64), batch_size=64, n_relabel=3, buffer_size=300_000,
                  learning_starts=5_000, activation="silu", reward_norm="std",
                  reward_scale=(1.0, 1.0, 1.0, 2.0)),
    meta=MetaConfig(hidden=(64, 64), batch_size=64, buffer_size=100_000, learning_starts=500,
                    K=25, critic_norm="std", z_gain=4.0, actor_lr=1e-3, critic_lr=1e-3,
                    z_head=True, actor_avg=0.001),
    pid=corridor_pid(k_p=0.5, k_i=2.0, lambda_max=5000.0, target_margin=0.15,
                     integral_cap=True),
)

#: The three named starting points (``train --preset``); every other setting a documented
#: result used is a file under experiments/configs/ (``train --config FILE``).
PRESETS: dict[str, TrainConfig] = {
    "smoke": _SMOKE,
    "cpu": _CPU,
    "paper": TrainConfig(),
}


#: The preset ``train`` starts from when neither ``--preset`` nor ``--config`` is given.
DEFAULT_PRESET = "cpu"

#: Fields beyond the paper's method and TD3's standard settings, set only by experiment
#: files under experiments/configs/ and by the known-answer checks: ``train --help`` and
#: docs/config.md list them apart, after the fields a user of the presets needs.
ADVANCED_FIELDS = (
    "progress", "keep_checkpoints",
    "td3.target", "td3.z_sampling", "td3.bf16",
    "meta.stage3_alpha", "meta.stage1_K", "meta.updates_per_decision",
    "meta.actor_q", "meta.backup", "meta.critic",
    "meta.value_clip", "meta.explore", "meta.act_avg",
    "meta.z_head_fit", "meta.probes",
    "pid.k_i_decay", "pid.a_p", "pid.a_d", "pid.d_delay", "pid.lambda_init",
    "pid.update_every", "pid.measure",
)


#: The key of a config file that names the preset its fields apply to.
CONFIG_FILE_PRESET_KEY = "preset"


def config_file_overrides(path: str | os.PathLike,
                          preset: str | None = None) -> tuple[str, dict[str, Any]]:
    """``(preset name, dotted overrides)`` of a TOML config file: its ``preset`` key (the
    base; ``paper`` when absent, ``preset`` given here replaces it) and its fields — top-level
    keys for :class:`TrainConfig`'s own fields, tables ``[td3]``, ``[meta]``, ``[pid]`` for
    the sections (the dotted names of the ``--section.field`` flags). Every problem (no
    file, not TOML, an unknown preset or field, a bad value) is one :class:`InputError`
    naming the file and the field."""
    base_name, overrides, _ = _read_config_file(path, preset)
    return base_name, overrides


def load_config_file(path: str | os.PathLike, preset: str | None = None) -> TrainConfig:
    """The validated :class:`TrainConfig` of a TOML config file (``train --config FILE``;
    the format and errors of :func:`config_file_overrides`)."""
    return _read_config_file(path, preset)[2]


def _read_config_file(path: str | os.PathLike,
                      preset: str | None) -> tuple[str, dict[str, Any], TrainConfig]:
    from smorl.config import flatten_mapping, read_toml

    source = str(path)
    data = read_toml(source)
    base_name = data.pop(CONFIG_FILE_PRESET_KEY, "paper")
    if preset is not None:
        base_name = preset
    if base_name not in PRESETS:
        raise InputError(f"unknown preset {base_name!r} (one of {', '.join(sorted(PRESETS))})",
                         CONFIG_FILE_PRESET_KEY, source)
    overrides = flatten_mapping(data)
    try:
        return base_name, overrides, validate(override(PRESETS[base_name], overrides))
    except InputError as exc:
        raise InputError(exc.problem, exc.field, source) from None


# ---------------------------------------------------------------- validation


def _bad(problem: str, name: str) -> InputError:
    return InputError(problem, name, "config")


def load_run_config(run_dir: str | os.PathLike) -> TrainConfig:
    """The validated config of a run directory; every problem is an :class:`InputError`
    naming ``DIR/config.json`` and the field (missing file, not JSON, not an object, an
    unknown field — e.g. from another version —, a wrong type or value)."""
    from pathlib import Path

    from smorl.io import read_json

    path = Path(run_dir) / "config.json"
    if not path.exists():
        raise InputError("no config.json: not a run directory", "DIR", str(run_dir))
    return config_from_data(read_json(path), str(path))


#: Config fields removed from smorl: ``dotted name → (the value every run had unless it set
#: the field, the measurement that retired it)``. A run directory written before the removal
#: still loads, evaluates and resumes when it left the field at that value (the key is
#: dropped); one that set another value is refused in one line, since this version no longer
#: computes what that run did. docs/config.md lists them.
RETIRED_FIELDS: dict[str, tuple[Any, str]] = {
    "td3.lr_decay": (1.0, "docs/crosscheck_history.md, The LQR check: 0.05 gave return ratio "
                          "0.90–0.999, critic error 0.04–1.14 vs 0.954–0.998 / 0.04–0.68"),
    "td3.z_gain": (1.0, "docs/crosscheck_history.md, The LQR check: 4 gave 0.957–0.997 / "
                        "0.07–0.95, no gain over 0.954–0.998 / 0.04–0.68"),
    "td3.z_input": ("cube", "docs/crosscheck_history.md, The LQR check: simplex (z/Σz) "
                            "did not help, worst error 51 % with the twin-min, 15 % with the "
                            "mean"),
    "meta.lr_decay": (1.0, "docs/crosscheck_history.md, Fixes tried on the meta-policy: 0.1 "
                           "passed 0 of 3 runs (cost 8 / 16 / 7 % off b)"),
    "meta.log_std_min": (-5.0, "never varied in a documented result; now "
                               "continuous.meta_policy.LOG_STD_MIN"),
    "meta.log_std_max": (2.0, "never varied in a documented result; now "
                              "continuous.meta_policy.LOG_STD_MAX"),
    "meta.activation": ("relu", "docs/crosscheck_history.md, The meta-policy check: silu "
                                "improved the paper backup but worsened the soft one "
                                "(1.6 % / 3 % to 5.3 % / 41 %)"),
    "meta.target": ("min", "docs/crosscheck_history.md, The meta-policy check: mean at "
                           "180 000 steps passed 7 of 12 against 9 of 12 with min"),
    "meta.n_critics": (2, "docs/crosscheck_history.md, Fixes tried on the meta-policy: REDQ "
                          "with 10 critics, cost 11 / 14 / 0.5 % off b, 1 of 3 runs pass"),
    "meta.target_samples": (1, "docs/crosscheck_history.md, Fixes tried on the paper "
                               "backup's narrow, safe miss: 8 draws gave objective error "
                               "3.5 % against 2.0 %"),
    "meta.explore_until": (0.5, "only ever used at 0.5; now continuous.trainer.EXPLORE_UNTIL"),
    "meta.z_head_window": (20000, "only ever used at 20 000; now "
                                  "continuous.meta_policy.Z_HEAD_WINDOW"),
}


def strip_retired(data: object, source: str, prefix: str | None = None) -> object:
    """``data`` (a config as parsed JSON) without the :data:`RETIRED_FIELDS` it holds at their
    old default; a retired field set to anything else is an :class:`InputError` naming
    ``source`` and the field (under ``prefix``)."""
    if not isinstance(data, dict):
        return data
    import copy

    out = copy.deepcopy(data)
    for dotted, (default, why) in RETIRED_FIELDS.items():
        *path, name = dotted.split(".")
        node = out
        for part in path:
            node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, dict) or name not in node:
            continue
        value = node.pop(name)
        same = (list(value) == list(default) if isinstance(default, tuple | list)
                and isinstance(value, tuple | list) else value == default)
        if not same:
            where = ".".join(f for f in (prefix, dotted) if f)
            raise InputError(f"set to {value!r}, but the field was removed ({why}); this "
                             f"version cannot reproduce that run", where, source)
    return out


def config_from_data(data: object, source: str, prefix: str | None = None) -> TrainConfig:
    """The validated :class:`TrainConfig` of parsed JSON ``data``; a problem is one
    :class:`InputError` naming ``source`` and the field (under ``prefix``, where the
    config is one key of a larger record)."""

    def field(name: str | None) -> str | None:
        return ".".join(f for f in (prefix, name) if f) or None

    data = strip_retired(data, source, prefix)
    try:
        return validate(from_dict(TrainConfig, data))
    except InputError as exc:
        raise InputError(exc.problem, field(exc.field), source) from None
    except (TypeError, ValueError, AttributeError) as exc:
        raise InputError(f"invalid ({type(exc).__name__}: {exc})", field(None),
                         source) from None


def validate(cfg: TrainConfig) -> TrainConfig:
    """Reject bad values with an :class:`InputError` naming the field; return ``cfg``."""
    for check in (_check_run, _check_td3, _check_meta_options, _check_meta_numbers,
                  _check_pid):
        check(cfg)
    return cfg


def _pos_int(name: str, v: int, minimum: int = 1) -> None:
    if not isinstance(v, int) or v < minimum:
        raise _bad(f"must be an integer >= {minimum}, got {v!r}", name)

def _finite(name: str, v: float) -> None:
    if not math.isfinite(v):
        raise _bad(f"must be finite, got {v!r}", name)

def _in_open01(name: str, v: float, right_closed: bool = False) -> None:
    _finite(name, v)
    ok = 0.0 < v <= 1.0 if right_closed else 0.0 < v < 1.0
    if not ok:
        raise _bad(f"must lie in (0, 1{']' if right_closed else ')'}, got {v!r}", name)

def _positive(name: str, v: float, allow_zero: bool = False) -> None:
    _finite(name, v)
    if v < 0 or (v == 0 and not allow_zero):
        raise _bad(f"must be {'>=' if allow_zero else '>'} 0, got {v!r}", name)


def _check_run(cfg: TrainConfig) -> None:
    for name in ("stage1_steps", "stage2_steps", "stage3_steps"):
        _pos_int(name, getattr(cfg, name), 0)
    if cfg.total_steps < 1:
        raise _bad("the three stage budgets sum to 0", "stage1_steps")
    _pos_int("log_every", cfg.log_every)
    _pos_int("checkpoint_every", cfg.checkpoint_every)
    _pos_int("keep_checkpoints", cfg.keep_checkpoints)
    _pos_int("select_last", cfg.select_last)
    _pos_int("select_episodes", cfg.select_episodes, minimum=0)
    if cfg.select_episodes == 1:
        raise _bad("must be 0 (no selection) or >= 2 (a confidence bound needs a spread)",
                   "select_episodes")
    _pos_int("torch_threads", cfg.torch_threads, 0)
    if cfg.device not in ("cpu", "cuda") and not cfg.device.startswith("cuda:"):
        raise _bad(f"must be 'cpu' or 'cuda', got {cfg.device!r}", "device")
    if not cfg.env_id:
        raise _bad("must not be empty", "env_id")
    parse_env_kwargs(cfg.env_kwargs)


def _check_td3(cfg: TrainConfig) -> None:
    t = cfg.td3
    if not t.hidden or any(h < 1 for h in t.hidden):
        raise _bad(f"widths must be >= 1, got {t.hidden}", "td3.hidden")
    _positive("td3.actor_lr", t.actor_lr)
    _positive("td3.critic_lr", t.critic_lr)
    _in_open01("td3.gamma", t.gamma)
    _in_open01("td3.tau", t.tau, right_closed=True)
    _positive("td3.policy_noise", t.policy_noise, allow_zero=True)
    _positive("td3.noise_clip", t.noise_clip, allow_zero=True)
    _positive("td3.expl_noise", t.expl_noise, allow_zero=True)
    _pos_int("td3.policy_delay", t.policy_delay)
    _pos_int("td3.batch_size", t.batch_size)
    _pos_int("td3.n_relabel", t.n_relabel, 0)
    _pos_int("td3.buffer_size", t.buffer_size)
    _pos_int("td3.learning_starts", t.learning_starts, 0)
    _pos_int("td3.updates_per_step", t.updates_per_step, 0)
    if t.reward_norm not in ("none", "std"):
        raise _bad(f"must be none or std, got {t.reward_norm!r}", "td3.reward_norm")
    if not all(math.isfinite(v) and v >= 0 for v in t.reward_scale):
        raise _bad(f"must be finite numbers >= 0, got {t.reward_scale}", "td3.reward_scale")
    if t.target not in ("min", "mean"):
        raise _bad(f"must be min or mean, got {t.target!r}", "td3.target")
    if t.z_sampling not in ("uniform", "arcsine"):
        raise _bad(f"must be uniform or arcsine, got {t.z_sampling!r}", "td3.z_sampling")
    if t.activation not in ("relu", "silu", "elu"):
        raise _bad(f"must be relu, silu or elu, got {t.activation!r}", "td3.activation")


def _check_meta_options(cfg: TrainConfig) -> None:
    m = cfg.meta
    if not m.hidden or any(h < 1 for h in m.hidden):
        raise _bad(f"widths must be >= 1, got {m.hidden}", "meta.hidden")
    _positive("meta.actor_lr", m.actor_lr)
    _positive("meta.critic_lr", m.critic_lr)
    if m.actor_q not in ("min", "mean"):
        raise _bad(f"must be min or mean, got {m.actor_q!r}", "meta.actor_q")
    if m.critic not in ("learned", "low_level"):
        raise _bad(f"must be learned or low_level, got {m.critic!r}", "meta.critic")
    if not 0.0 <= m.explore <= 1.0:
        raise _bad(f"must be in [0, 1], got {m.explore}", "meta.explore")
    _pos_int("meta.probes", m.probes, 0)
    if not (math.isfinite(m.actor_avg) and 0.0 <= m.actor_avg <= 1.0):
        raise _bad(f"must be in [0, 1], got {m.actor_avg}", "meta.actor_avg")
    if m.act_avg and m.actor_avg == 0:
        raise _bad("acts with the averaged actor, so it needs --meta.actor_avg > 0",
                   "meta.act_avg")
    if m.z_head_fit not in ("sgd", "lstsq"):
        raise _bad(f"must be sgd or lstsq, got {m.z_head_fit!r}", "meta.z_head_fit")
    if m.z_head_fit != "sgd" and not m.z_head:
        raise _bad("fits the z head, so it needs --meta.z_head true", "meta.z_head_fit")
    if m.z_head and m.critic != "learned":
        raise _bad("is a head on the meta critics, which --meta.critic low_level does not "
                   "train", "meta.z_head")
    if m.value_clip and m.critic != "low_level":
        raise _bad("clips the low level's values, so it needs --meta.critic low_level",
                   "meta.value_clip")


def _check_meta_numbers(cfg: TrainConfig) -> None:
    m = cfg.meta
    _positive("meta.alpha", m.alpha)
    _positive("meta.stage3_alpha", m.stage3_alpha, allow_zero=True)
    _pos_int("meta.K", m.K)
    _pos_int("meta.stage1_K", m.stage1_K, 0)
    _in_open01("meta.tau", m.tau, right_closed=True)
    _pos_int("meta.batch_size", m.batch_size)
    _pos_int("meta.buffer_size", m.buffer_size)
    _pos_int("meta.learning_starts", m.learning_starts, 0)
    _pos_int("meta.updates_per_decision", m.updates_per_decision, 0)
    if not m.w_task or not all(math.isfinite(w) for w in m.w_task):
        raise _bad(f"must be finite numbers, got {m.w_task}", "meta.w_task")
    _positive("meta.z_gain", m.z_gain)
    if m.critic_norm not in ("none", "std"):
        raise _bad(f"must be none or std, got {m.critic_norm!r}", "meta.critic_norm")
    if m.backup not in ("paper", "soft"):
        raise _bad(f"must be 'paper' or 'soft', got {m.backup!r}", "meta.backup")


def _check_pid(cfg: TrainConfig) -> None:
    p = cfg.pid  # PIDConfig checks its own fields; here what the corridor run adds
    if len(p.thresholds) != len(p.cost_dims):
        raise _bad(f"needs one threshold per cost dim {p.cost_dims}, got {p.thresholds}",
                   "pid.thresholds")
    for name in ("k_p", "k_i", "k_d", "lambda_init", "a_p", "a_d"):
        _finite(f"pid.{name}", getattr(p, name))
    if p.lambda_max is not None:
        _finite("pid.lambda_max", p.lambda_max)


def parse_env_kwargs(text: str) -> dict[str, Any]:
    """``"a=1,b='x'"`` → ``{"a": 1, "b": "x"}`` (values are Python literals; a bare word
    is a string). A malformed entry is an :class:`InputError` naming ``env_kwargs``."""
    out: dict[str, Any] = {}
    if not text.strip():
        return out
    for item in text.split(","):
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key.isidentifier():
            raise _bad(f"expected key=value, got {item.strip()!r}", "env_kwargs")
        if key in out:
            raise _bad(f"{key!r} given twice", "env_kwargs")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            if not value.replace("_", "").isalnum():
                raise _bad(f"{key}: not a literal: {value!r}", "env_kwargs") from None
            out[key] = value
    return out


def validate_against_env(cfg: TrainConfig, d: int) -> None:
    """Checks that need the env's reward dimension ``d``."""
    if cfg.td3.reward_scale and len(cfg.td3.reward_scale) != d:
        raise _bad(f"has {len(cfg.td3.reward_scale)} entries but the env's reward has {d}",
                   "td3.reward_scale")
    if len(cfg.meta.w_task) != d:
        raise _bad(f"has {len(cfg.meta.w_task)} entries but the env's reward has {d}",
                   "meta.w_task")
    for k in cfg.pid.cost_dims:
        if k >= d:
            raise _bad(f"cost dim {k} out of range for reward dimension {d}", "pid.cost_dims")
