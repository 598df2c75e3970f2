"""The paper's Algorithm 1 with tables: three stages on a tabular CMDP (docs/math.md §8).

The grid ``Z`` (``(nz, d)``) plays the role of ``[0, 1]^d``: the low level is a vector
Q-table over ``Z`` (:mod:`tabular.learn.low`), the meta-policy a logits table over ``Z``
with a vector critic table (:mod:`tabular.learn.high`), and the multiplier a PID
Lagrangian (:mod:`smorl.pid`, docs/math.md §7). Training runs in *rounds*: ``n_envs`` copies
of the CMDP start from ``μ`` and run ``horizon`` steps (a truncation, not a termination:
the last option bootstraps). Every ``K`` steps a new ``z`` is drawn.

Stages (the step budget is split by ``stage_fractions``):

1. **Low level alone.** ``z`` uniform on ``Z`` every ``K`` steps; ε-greedy actions by
   ``z·Q_lo``; every step stores ``(s, z, a, r, s', δ)`` in ``D_LL`` and runs relabelled
   vector Q-learning updates. The meta-policy is not trained.
2. **Joint, λ = 0.** ``z ~ ω(·|s)``; the low level keeps learning (ε-greedy); every
   option's SMDP transition ``(s, z, r^K, k, s', δ)`` (:class:`smorl.smdp.SMDPAccumulator`)
   goes to ``D_HL``, followed by critic and actor updates.
3. **Constraints on, low level frozen** (greedy, no exploration, no updates; with a
   learned low level ``D_HL`` is emptied and the critic's step sizes restart, since the
   options just changed — ``reset_high_at_stage3``). After every
   ``pid.update_every`` rounds the PID controller gets the mean sampled *discounted* episode
   cost ``Σ_t γ^t c_t`` of the episodes since its last update (an estimate of
   ``C(ω) = μ·ψ_c``, docs/math.md §6; the truncation bias is at most ``γ^H c_max/(1−γ)``).

``low_level="exact"`` skips Stage 1 and runs Stages 2–3 on the canonical options ``π_z``
(docs/math.md §4) instead of the learned table: the Stage 3 setting with a perfect low level,
which isolates the meta-policy learner for the comparison with the exact answer.

Everything random flows from the one ``np.random.Generator`` passed to :func:`learn`:
the same seed gives identical results.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from smorl.boltzmann import boltzmann, entropy, total_variation
from smorl.errors import InputError
from smorl.pid import PIDConfig, PIDLagrangianVector
from smorl.smdp import SMDPAccumulator
from tabular.learn.high import (
    BACKUPS,
    HighLevelConfig,
    MetaTables,
    actor_update,
    critic_update,
    objective,
)
from tabular.learn.high import new_buffer as new_hi_buffer
from tabular.learn.low import (
    LowLevelConfig,
    VectorQ,
    sample_categorical,
    vector_q_update,
)
from tabular.learn.low import new_buffer as new_lo_buffer
from tabular.learn.sim import VecCMDP
from tabular.model import TabularCMDP

LOW_LEVELS = ("learned", "exact")


@dataclass(frozen=True)
class LearnConfig:
    """Everything that defines one tabular run of Algorithm 1."""

    K: int = 5
    """Steps per high-level decision."""
    alpha: float = 1.0
    """Entropy temperature of the meta-policy (Eq. 4)."""
    backup: str = "soft"
    """Critic backup: ``soft`` (entropy to go in the target) or ``paper`` (Eq. 1 as printed)."""
    steps: int = 400_000
    """Environment steps over all stages (summed over the ``n_envs`` copies)."""
    stage_fractions: tuple[float, float, float] = (0.4, 0.2, 0.4)
    """Share of ``steps`` for Stages 1, 2, 3 (Stage 1's share is dropped for exact options)."""
    low_level: str = "learned"
    """``learned`` (vector Q-learning) or ``exact`` (the canonical options π_z, docs/math.md §4)."""
    n_envs: int = 32
    """Copies of the CMDP stepped together (one round = ``n_envs`` episodes)."""
    horizon: int | None = None
    """Episode length (truncation); a multiple of ``K`` keeps every option whole.
    ``none``: the multiple of ``K`` nearest ``5/(1−γ)`` (``γ^H ≈ e^{−5}``)."""
    low: LowLevelConfig = field(default_factory=LowLevelConfig)
    """Low-level (vector Q-learning) settings."""
    high: HighLevelConfig = field(default_factory=HighLevelConfig)
    """High-level (critic table + logits actor) settings."""
    pid: PIDConfig = field(default_factory=lambda: PIDConfig(k_i=1.0))
    """PID Lagrangian (docs/math.md §7); one controller per constraint, one update per
    ``pid.update_every`` rounds (the cost estimate averages their episodes). Empty
    ``pid.thresholds`` and ``pid.cost_dims``: the CMDP's."""
    log_every: int = 1
    """Rounds per ``history`` row."""
    reset_high_at_stage3: bool = True
    """With a learned low level, empty ``D_HL`` and restart the critic's step-size counts
    when the low level freezes: the Stage-2 transitions came from other (still learning,
    ε-greedy) options, so they are samples of a different SMDP."""

    def __post_init__(self) -> None:
        def bad(problem: str, name: str) -> InputError:
            return InputError(problem, name, "config")

        if int(self.K) != self.K or self.K < 1:
            raise bad(f"must be a positive integer, got {self.K}", "K")
        if not self.alpha > 0:
            raise bad(f"must be > 0, got {self.alpha}", "alpha")
        if self.backup not in BACKUPS:
            raise bad(f"must be one of {', '.join(BACKUPS)}, got {self.backup!r}", "backup")
        if self.low_level not in LOW_LEVELS:
            raise bad(f"must be one of {', '.join(LOW_LEVELS)}, got {self.low_level!r}",
                      "low_level")
        for name in ("steps", "n_envs", "log_every"):
            if getattr(self, name) < 1:
                raise bad(f"must be >= 1, got {getattr(self, name)}", name)
        if self.horizon is not None and self.horizon < 1:
            raise bad(f"must be >= 1 or none, got {self.horizon}", "horizon")
        if (len(self.stage_fractions) != 3 or min(self.stage_fractions) < 0
                or sum(self.stage_fractions) <= 0):
            raise bad(f"must be 3 non-negative numbers with a positive sum, got "
                      f"{self.stage_fractions}", "stage_fractions")
        if self.pid.measure != "discounted":
            raise bad("the tabular learner measures the discounted cost C(ω): must be "
                      "discounted", "pid.measure")

    def resolve(self, cmdp: TabularCMDP) -> LearnConfig:
        """This config on ``cmdp``: the default horizon filled in, the constraint checked."""
        pid = self.pid
        if pid.cost_dims and tuple(pid.cost_dims) != tuple(int(k) for k in cmdp.cost_dims):
            raise InputError(f"must be empty or the CMDP's {cmdp.cost_dims.tolist()}",
                             "pid.cost_dims", "config")
        if pid.thresholds and len(pid.thresholds) != cmdp.m:
            raise InputError(f"needs {cmdp.m} thresholds (one per constraint), got "
                             f"{len(pid.thresholds)}", "pid.thresholds", "config")
        if self.horizon is not None:
            return self
        return replace(self, horizon=default_horizon(cmdp.gamma, self.K))

    def stage_rounds(self) -> tuple[int, int, int]:
        """Rounds per stage: ``ceil(steps / (n_envs·horizon))`` split by the fractions."""
        if self.horizon is None:
            raise ValueError("horizon is not set: use LearnConfig.resolve(cmdp) first")
        total = max(1, math.ceil(self.steps / (self.n_envs * self.horizon)))
        f = np.array(self.stage_fractions, dtype=float)
        if self.low_level == "exact":
            f[0] = 0.0
        if f.sum() <= 0:
            raise ValueError("stage_fractions leave no stage to run")
        f = f / f.sum()
        n1 = round(total * f[0])
        n2 = round(total * f[1])
        return n1, n2, max(0, total - n1 - n2)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class LearnResult:
    """The outcome of :func:`learn`.

    Attributes:
        config: the run's :class:`LearnConfig`.
        z: ``(nz, d)`` the grid.
        omega: ``(S, nz)`` the learned meta-policy ``softmax(θ)``.
        lam: ``(m,)`` the final multipliers.
        tables: the critic/actor tables.
        q_lo: the low-level table (``None`` for exact options).
        option_policies: ``(nz, S, A)`` the low-level policies in force in Stage 3
            (greedy in ``Q_lo``, or the canonical ``π_z``).
        history: one dict per logged round (``step, stage, lambda, cost, entropy`` and
            ``tv`` when a reference ω* was given).
        decision_visits: ``(S,)`` decision states counted over Stage 3.
        stage3_costs: ``(rounds, m)`` the sampled discounted cost of every Stage-3 round.
    """

    config: LearnConfig
    z: np.ndarray
    omega: np.ndarray
    lam: np.ndarray
    tables: MetaTables
    q_lo: VectorQ | None
    option_policies: np.ndarray
    history: list[dict]
    decision_visits: np.ndarray
    stage3_costs: np.ndarray

    def actor_q(self, cmdp: TabularCMDP) -> np.ndarray:
        """The actor's objective ``Q(s, z)`` ``(S, nz)`` at the final ``λ``."""
        return objective(self.tables.psi, cmdp.w_task, cmdp.cost_dims, self.lam,
                         cmdp.thresholds, self.config.backup)

    def residual(self, cmdp: TabularCMDP) -> float:
        """Max over visited decision states of ``TV(ω, softmax(Q/α))``: actor vs own critic."""
        target = boltzmann(self.actor_q(cmdp), self.config.alpha, axis=1)
        tv = total_variation(self.omega, target, axis=1)
        seen = self.decision_visits > 0
        return float(tv[seen].max()) if np.any(seen) else float(tv.max())


def default_horizon(gamma: float, K: int) -> int:
    """The multiple of ``K`` nearest ``5/(1−γ)`` (``γ^H ≈ e^{−5}``), at least ``K``."""
    return max(K, round(5.0 / (1.0 - gamma) / K) * K)


def weighted_tv(omega: np.ndarray, omega_ref: np.ndarray, weights: np.ndarray) -> float:
    """``Σ_s w_s TV(ω(·|s), ω_ref(·|s)) / Σ_s w_s``."""
    w = np.asarray(weights, dtype=float)
    return float(np.dot(w, total_variation(omega, omega_ref, axis=1)) / w.sum())


def canonical_policies(cmdp: TabularCMDP, z: np.ndarray) -> np.ndarray:
    """``(nz, S, A)``: the canonical option ``π_z`` of every grid point (docs/math.md §4)."""
    from tabular.exact.options import option_policies

    opts = option_policies(cmdp, z)
    return opts.policies[opts.option_of_z]


def learn(
    cmdp: TabularCMDP,
    z: np.ndarray,
    config: LearnConfig,
    rng: np.random.Generator,
    reference_omega: np.ndarray | None = None,
    progress: Callable[[int], None] | None = None,
    reference_for_options: Callable[[np.ndarray], np.ndarray] | None = None,
) -> LearnResult:
    """Run the three stages of Algorithm 1 (module docstring).

    Args:
        cmdp: the CMDP.
        z: ``(nz, d)`` grid of scalarizations in ``[0, 1]^d``.
        config: the run's settings.
        rng: the only source of randomness.
        reference_omega: optional exact ``ω*`` ``(S, nz)``; adds ``tv`` (visitation-weighted
            over each round's decision states) to ``history``.
        progress: called with the number of environment steps of every finished round.
        reference_for_options: with a learned low level, called once when it freezes with
            its greedy policies ``(nz, S, A)``; the returned ``(S, nz)`` (the exact ω* over
            *those* options) replaces ``reference_omega`` for the Stage-3 ``tv``.
    """
    z = np.asarray(z, dtype=float)
    nz, d = z.shape
    if d != cmdp.d:
        raise ValueError(f"z must have shape (nz, {cmdp.d}), got {z.shape}")
    config = config.resolve(cmdp)
    if config.pid.thresholds:
        cmdp = cmdp.with_thresholds(np.asarray(config.pid.thresholds, float))
    S, A, m, gamma, K = cmdp.S, cmdp.A, cmdp.m, cmdp.gamma, int(config.K)
    n, H = config.n_envs, config.horizon
    cost_dims = cmdp.cost_dims
    env = VecCMDP(cmdp)
    n1, n2, n3 = config.stage_rounds()

    exact = config.low_level == "exact"
    q_lo = None if exact else VectorQ.zeros(S, z, A)
    pi_exact = canonical_policies(cmdp, z) if exact else None
    lo_buf = None if exact else new_lo_buffer(config.low.buffer_size, d)
    tables = MetaTables.zeros(S, nz, d)
    hi_buf = new_hi_buffer(config.high.buffer_size, d)
    pid = PIDLagrangianVector(config.pid, cmdp.thresholds)
    lam = np.zeros(m)

    def q_of(psi_rows: np.ndarray) -> np.ndarray:
        return objective(psi_rows, cmdp.w_task, cost_dims, lam, cmdp.thresholds, config.backup)

    def close_option(s_start: np.ndarray, iz: np.ndarray, acc: SMDPAccumulator,
                     s_now: np.ndarray) -> None:
        """Store the options that end now in ``D_HL`` and update the critic and actor."""
        hi_buf.add(s=s_start, iz=iz, ret=np.broadcast_to(acc.ret, (n, d)),
                   steps=np.full(n, acc.steps), s2=s_now, done=np.zeros(n))
        for _ in range(config.high.updates_per_decision):
            critic_update(rng, tables, hi_buf, config.high, gamma, config.alpha, config.backup)
            actor_update(rng, tables, hi_buf, config.high, config.alpha, q_of)

    history: list[dict] = []
    visits3 = np.zeros(S)
    stage3_costs: list[np.ndarray] = []
    pending_costs: list[np.ndarray] = []
    total_steps = 0
    for rnd in range(n1 + n2 + n3):
        stage = 1 if rnd < n1 else (2 if rnd < n1 + n2 else 3)
        lo_learning = not exact and stage < 3
        eps = config.low.epsilon if lo_learning else 0.0
        if stage < 3:
            lam = np.zeros(m)
        elif rnd == n1 + n2 and not exact:
            if config.reset_high_at_stage3:
                hi_buf.size = hi_buf.pos = 0
                tables.counts[:] = 0.0
            if reference_for_options is not None:
                reference_omega = reference_for_options(q_lo.policies())
        s = env.reset(rng, n)
        acc = SMDPAccumulator(gamma, d)
        disc_cost = np.zeros((n, m))
        disc = 1.0
        visits = np.zeros(S)
        iz = s_start = None

        for t in range(H):
            if t % K == 0:
                if t > 0 and stage >= 2:
                    close_option(s_start, iz, acc, s)
                iz = rng.integers(0, nz, size=n) if stage == 1 else tables.sample(rng, s)
                s_start = s
                acc.reset()
                np.add.at(visits, s, 1.0)
            if exact:
                a = sample_categorical(rng, pi_exact[iz, s])
            else:
                a = q_lo.act(rng, s, iz, eps)
            s2, r = env.step(rng, s, a)
            if lo_learning:
                lo_buf.add(s=s, iz=iz, a=a, r=r, s2=s2, done=np.zeros(n))
                for _ in range(config.low.updates_per_step):
                    vector_q_update(rng, q_lo, lo_buf, config.low, gamma)
            acc.add(r)
            if m:
                disc_cost += disc * (-r[:, cost_dims])
            disc *= gamma
            s = s2
        if stage >= 2:
            close_option(s_start, iz, acc, s)
        total_steps += n * H
        cost = disc_cost.mean(axis=0)
        if stage == 3:
            visits3 += visits
            stage3_costs.append(cost)
            pending_costs.append(cost)
            if m and len(pending_costs) >= config.pid.update_every:
                lam = pid.update(np.mean(pending_costs, axis=0))
                pending_costs = []
        if rnd % config.log_every == 0 or rnd == n1 + n2 + n3 - 1:
            om = tables.omega()
            w = visits / visits.sum()
            row = {"step": total_steps, "stage": stage, "lambda": lam.tolist(),
                   "cost": cost.tolist(), "entropy": float(np.dot(w, entropy(om, axis=1)))}
            if reference_omega is not None:
                row["tv"] = weighted_tv(om, reference_omega, w)
            history.append(row)
        if progress is not None:
            progress(n * H)

    option_pols = pi_exact if exact else q_lo.policies()
    return LearnResult(
        config=config, z=z, omega=tables.omega(), lam=lam.copy(), tables=tables, q_lo=q_lo,
        option_policies=option_pols, history=history, decision_visits=visits3,
        stage3_costs=np.array(stage3_costs, dtype=float).reshape(len(stage3_costs), m),
    )


# ------------------------------------------------------------ exact cross-check
def models_for_policies(cmdp: TabularCMDP, z: np.ndarray, K: int, policies: np.ndarray):
    """:class:`~tabular.exact.options.OptionModels` of arbitrary per-``z`` low-level policies.

    ``policies`` ``(nz, S, A)`` (e.g. the greedy policies of a learned ``Q_lo``); the
    ``K``-step models are those of :mod:`tabular.exact.options`: ``R^K = Σ_{k<K} γ^k P^k R_π``,
    ``P^K = P_π^K``, kept for the distinct policies only.
    """
    from tabular.exact.options import models_from_policies

    keys: dict[bytes, int] = {}
    distinct: list[np.ndarray] = []
    option_of_z = np.empty(len(z), dtype=int)
    for i, pi in enumerate(np.asarray(policies, dtype=float)):
        k = pi.tobytes()
        if k not in keys:
            keys[k] = len(distinct)
            distinct.append(pi)
        option_of_z[i] = keys[k]
    return models_from_policies(cmdp, z, K, np.stack(distinct), option_of_z)


def omega_per_option(omega: np.ndarray, option_of_z: np.ndarray, n_options: int) -> np.ndarray:
    """``(U, S)``: the probability ``ω`` gives each distinct option (summed over its ``z``'s)."""
    out = np.zeros((n_options, omega.shape[0]))
    np.add.at(out, option_of_z, np.asarray(omega).T)
    return out


@dataclass(frozen=True)
class CrossCheck:
    """Learned vs exact (docs/math.md §6) on the same grid, ``K``, ``α`` and backup.

    Attributes:
        values: ``(d,)`` exact value of the learned ``ω`` over the options in force.
        costs: ``(m,)`` exact cost ``C(ω)`` of the learned ``ω``.
        sampled_costs: ``(m,)`` mean sampled discounted cost over the last quarter of Stage 3.
        lam, lam_exact: ``(m,)`` learned and exact multipliers.
        tv_visits: TV(ω, ω*) weighted by the Stage-3 decision-state visits.
        tv_occupancy: TV weighted by the exact discounted decision occupancy of ``ω*``.
        tv_max: the largest TV over visited decision states.
        exact_costs: ``(m,)`` ``C(ω*)``.
        thresholds: ``(m,)`` ``b``.
    """

    values: np.ndarray
    costs: np.ndarray
    sampled_costs: np.ndarray
    lam: np.ndarray
    lam_exact: np.ndarray
    tv_visits: float
    tv_occupancy: float
    tv_max: float
    exact_costs: np.ndarray
    thresholds: np.ndarray

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def cross_check(cmdp: TabularCMDP, result: LearnResult, exact, exact_models=None) -> CrossCheck:
    """Compare a :class:`LearnResult` with the exact :class:`~tabular.exact.meta.MetaSolution`.

    ``exact_models`` are the option models ``exact`` was solved on (default: the
    canonical options, :func:`tabular.exact.options.option_models`); pass
    :func:`models_for_policies` of ``result.option_policies`` to compare a learned low
    level's meta-policy with the exact optimum *over its own options*.
    """
    from tabular.exact.meta import evaluate_meta
    from tabular.exact.options import option_models

    cfg = result.config
    models = models_for_policies(cmdp, result.z, cfg.K, result.option_policies)
    V, _ = evaluate_meta(models, omega_per_option(result.omega, models.option_of_z,
                                                  models.n_options))
    values = cmdp.mu @ V
    if exact_models is None:
        exact_models = option_models(cmdp, result.z, cfg.K)
    occ = exact.decision_occupancy(cmdp, exact_models)
    visits = result.decision_visits
    tv = total_variation(result.omega, exact.omega, axis=1)
    tail = result.stage3_costs[-max(1, len(result.stage3_costs) // 4):]
    return CrossCheck(
        values=values, costs=-values[cmdp.cost_dims],
        sampled_costs=tail.mean(axis=0) if len(tail) else np.zeros(cmdp.m),
        lam=result.lam, lam_exact=np.asarray(exact.lam, float),
        tv_visits=weighted_tv(result.omega, exact.omega, visits) if visits.sum() else np.nan,
        tv_occupancy=weighted_tv(result.omega, exact.omega, occ),
        tv_max=float(tv[visits > 0].max()) if visits.sum() else float(tv.max()),
        exact_costs=np.asarray(exact.costs, float), thresholds=cmdp.thresholds.copy(),
    )
