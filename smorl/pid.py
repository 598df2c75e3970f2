"""PID Lagrangian multiplier (Stooke, Achiam & Abbeel 2020), exactly as docs/math.md §7.

Once per update period, with measured cost ``J`` and threshold ``b``::

    Δ      = J − (b − margin)                       # margin = target_margin, 0 by default
    I      ← max(0, I + K_I,n·Δ)                    # anti-windup by projection
    I      ← min(I, λ_max)                          # only with integral_cap and a cap
    P_ema  ← a_p·P_ema + (1 − a_p)·Δ                # smoothed error
    C_ema  ← a_d·C_ema + (1 − a_d)·J                # smoothed cost
    D      = max(0, C_ema − C_ema from d_delay updates ago)
    λ      = max(0, K_P·P_ema + I + K_D·D)          # optionally capped at λ_max

``K_I,n = K_I`` (constant, the default) or ``K_I/(1 + n/n₀)`` at the ``n``-th update
(``k_i_decay = n₀``). With ``K_P = K_D = 0`` this is projected gradient ascent on ``λ``
with step ``K_I,n``.
The delay queue starts filled with the initial ``C_ema`` (0), so ``D`` is measured
against 0 for the first ``d_delay`` updates, as in the authors' code. Several
constraints get one independent controller each (:class:`PIDLagrangianVector`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass, field

import numpy as np

from smorl.errors import InputError

#: what the controller may measure per episode (docs/math.md §7).
MEASURES = ("undiscounted", "discounted")


def _check_margin(margin: float, threshold: float) -> None:
    """``target_margin`` may not exceed a threshold: the controller would aim below 0."""
    if threshold < margin:
        raise InputError(f"{margin} exceeds the threshold {threshold}: the controller would "
                         "aim at a negative cost", "target_margin", "config")


@dataclass(frozen=True)
class PIDConfig:
    """The PID Lagrangian of a run (docs/math.md §7): gains, filters, cap, update period,
    and the constraint it enforces. One controller per constraint, all with these gains.

    ``cost_dims`` and ``thresholds`` left empty mean "the problem's own" (a tabular CMDP
    file carries both); the continuous corridor sets them here.
    """

    k_p: float = 0.0
    """Proportional gain on the smoothed error ``P_ema``."""
    k_i: float = 0.01
    """Integral gain (the step size of plain gradient ascent when ``k_p = k_d = 0``)."""
    k_i_decay: float | None = None
    """``none``: ``K_I`` is constant (Stooke et al.). A number ``n₀ > 0``: update ``n``
    (counted from 0) uses ``K_I / (1 + n/n₀)``, a Robbins–Monro step (its sum diverges, the
    sum of its squares does not), so the last ``λ`` settles instead of jittering with the
    cost measurement's noise."""
    k_d: float = 0.0
    """Derivative gain on the rise of the smoothed cost over ``d_delay`` updates."""
    a_p: float = 0.0
    """EMA factor of the error for the P term (0 = no smoothing)."""
    a_d: float = 0.0
    """EMA factor of the cost for the D term (0 = no smoothing)."""
    d_delay: int = 1
    """The D term compares ``C_ema`` with its value this many updates ago (≥ 1)."""
    lambda_init: float = 0.0
    """Initial multiplier (used as the initial integral ``I``)."""
    lambda_max: float | None = None
    """Cap on ``λ`` (``none``: no cap)."""
    integral_cap: bool = False
    """Beyond Stooke et al.: also clamp the integral ``I`` to ``lambda_max``. Without it the
    integral keeps growing while ``λ`` sits at its cap and the cost stays over ``b``
    (wind-up), so once the cost falls under ``b``, ``λ`` stays at the cap until the excess
    has been integrated away; with it ``λ`` falls on the first update under ``b``. Off by
    default (the authors' form); nothing to do without a cap."""
    target_margin: float = 0.0
    """Beyond Stooke et al.: the controller drives the measured cost to ``b − target_margin``
    instead of ``b``; the constraint itself (what evaluation, figures and the reported
    "cost ≤ b" judge) stays ``b``. A controller aimed at ``b`` leaves a run's late cost on
    either side of ``b`` by chance when the measurement is noisy; a margin of about the
    spread of the late cost buys "cost ≤ b" for a little return. Must not exceed ``b``."""
    update_every: int = 1
    """Update period: finished episodes (continuous) or rounds of episodes (tabular) per
    PID update; the measured cost averages them."""
    cost_dims: tuple[int, ...] = ()
    """Indices of the (negated) cost dimensions of the reward vector (empty: the
    problem's own)."""
    thresholds: tuple[float, ...] = ()
    """Thresholds ``b``, one per cost dimension (empty: the problem's own)."""
    measure: str = "discounted"
    """Cost measured per episode: ``discounted`` (Σ_t γ^t c_t from the episode's start,
    the CMDP constraint C(ω) ≤ b of docs/math.md §1 when episodes start from μ) or
    ``undiscounted`` (Σ_t c_t, the paper's budget of collisions per episode)."""

    def __post_init__(self) -> None:
        # JSON gives lists; keep the frozen config hashable and comparable
        object.__setattr__(self, "cost_dims", tuple(int(k) for k in self.cost_dims))
        object.__setattr__(self, "thresholds", tuple(float(b) for b in self.thresholds))
        def bad(problem: str, name: str) -> InputError:
            return InputError(problem, name, "config")

        for name in ("k_p", "k_i", "k_d", "lambda_init", "target_margin"):
            if not getattr(self, name) >= 0:
                raise bad(f"must be >= 0, got {getattr(self, name)}", name)
        for name in ("a_p", "a_d"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise bad(f"must be in [0, 1), got {getattr(self, name)}", name)
        if self.d_delay < 1:
            raise bad(f"must be >= 1, got {self.d_delay}", "d_delay")
        if self.update_every < 1:
            raise bad(f"must be >= 1, got {self.update_every}", "update_every")
        if self.k_i_decay is not None and not self.k_i_decay > 0:
            raise bad(f"must be > 0 or none, got {self.k_i_decay}", "k_i_decay")
        if self.lambda_max is not None and not self.lambda_max > 0:
            raise bad(f"must be > 0 or none, got {self.lambda_max}", "lambda_max")
        if self.measure not in MEASURES:
            raise bad(f"must be one of {', '.join(MEASURES)}, got {self.measure!r}", "measure")
        if any(k < 0 for k in self.cost_dims):
            raise bad(f"must be non-negative indices, got {self.cost_dims}", "cost_dims")
        if any(not b >= 0 for b in self.thresholds):
            raise bad(f"must be >= 0, got {self.thresholds}", "thresholds")
        for b in self.thresholds:
            _check_margin(self.target_margin, b)
        if self.thresholds and self.cost_dims and len(self.thresholds) != len(self.cost_dims):
            raise bad(f"{len(self.thresholds)} thresholds for {len(self.cost_dims)} cost dims",
                      "thresholds")


@dataclass
class PIDLagrangian:
    """One controller; :meth:`update` returns the new ``λ``. State round-trips via dicts."""

    config: PIDConfig
    threshold: float
    integral: float = field(init=False)
    p_ema: float = field(init=False, default=0.0)
    c_ema: float = field(init=False, default=0.0)
    delay: deque = field(init=False)
    lam: float = field(init=False)
    n_updates: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        _check_margin(self.config.target_margin, self.threshold)  # also the problem's own b
        self.integral = float(self.config.lambda_init)
        self.delay = deque([0.0] * self.config.d_delay, maxlen=self.config.d_delay)
        self.lam = float(self.config.lambda_init)

    @property
    def target(self) -> float:
        """The cost the controller aims at: ``b − target_margin``."""
        return self.threshold - self.config.target_margin

    def update(self, cost: float) -> float:
        """One PID step with measured cost ``J``; returns ``λ``."""
        c = self.config
        cost = float(cost)
        err = cost - self.target
        k_i = c.k_i if c.k_i_decay is None else c.k_i / (1.0 + self.n_updates / c.k_i_decay)
        self.integral = max(0.0, self.integral + k_i * err)
        if c.integral_cap and c.lambda_max is not None:
            self.integral = min(self.integral, c.lambda_max)
        self.p_ema = c.a_p * self.p_ema + (1.0 - c.a_p) * err
        self.c_ema = c.a_d * self.c_ema + (1.0 - c.a_d) * cost
        deriv = max(0.0, self.c_ema - self.delay[0])
        self.delay.append(self.c_ema)
        lam = max(0.0, c.k_p * self.p_ema + self.integral + c.k_d * deriv)
        if c.lambda_max is not None:
            lam = min(lam, c.lambda_max)
        self.lam = lam
        self.n_updates += 1
        return lam

    def state_dict(self) -> dict:
        """Everything needed to resume exactly (plain Python types)."""
        return {
            "config": {k: list(v) if isinstance(v, tuple) else v  # as JSON stores it
                       for k, v in asdict(self.config).items()},
            "threshold": self.threshold,
            "integral": self.integral,
            "p_ema": self.p_ema,
            "c_ema": self.c_ema,
            "delay": list(self.delay),
            "lam": self.lam,
            "n_updates": self.n_updates,
        }

    @classmethod
    def from_state_dict(cls, state: dict) -> PIDLagrangian:
        pid = cls(PIDConfig(**state["config"]), float(state["threshold"]))
        pid.load_state_dict(state)
        return pid

    def load_state_dict(self, state: dict) -> None:
        self.integral = float(state["integral"])
        self.p_ema = float(state["p_ema"])
        self.c_ema = float(state["c_ema"])
        self.delay = deque((float(v) for v in state["delay"]), maxlen=self.config.d_delay)
        self.lam = float(state["lam"])
        self.n_updates = int(state["n_updates"])


@dataclass
class PIDLagrangianVector:
    """One :class:`PIDLagrangian` per constraint."""

    config: PIDConfig
    thresholds: np.ndarray
    controllers: list[PIDLagrangian] = field(init=False)

    def __post_init__(self) -> None:
        self.thresholds = np.atleast_1d(np.asarray(self.thresholds, dtype=float))
        self.controllers = [PIDLagrangian(self.config, float(b)) for b in self.thresholds]

    @property
    def lam(self) -> np.ndarray:
        return np.array([c.lam for c in self.controllers])

    def update(self, costs) -> np.ndarray:
        costs = np.atleast_1d(np.asarray(costs, dtype=float))
        if costs.shape != self.thresholds.shape:
            raise ValueError(f"expected {self.thresholds.size} costs, got {costs.shape}")
        return np.array([c.update(j) for c, j in zip(self.controllers, costs)])

    def state_dict(self) -> dict:
        return {"controllers": [c.state_dict() for c in self.controllers]}

    def load_state_dict(self, state: dict) -> None:
        for c, s in zip(self.controllers, state["controllers"], strict=True):
            c.load_state_dict(s)
