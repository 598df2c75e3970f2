"""A vector-reward linear–quadratic regulator whose optimum is known for every ``z``.

Description
    A point mass (double integrator) on ``axes`` independent axes (default 1; 2 gives the
    planar point mass), sampled at ``dt``: state ``x = [p, v]`` (positions, then
    velocities), action ``u`` (an acceleration), exact zero-order-hold dynamics::

        x' = A x + B u,   A = [[I, dt·I], [0, I]],   B = [[dt²/2·I], [dt·I]]

    The reward is a **vector** of ``d = 3`` negated quadratic costs
    ``r_i = −(xᵀ Q_i x + uᵀ R_i u)``:

    ============  =========================  ===================
    channel       ``Q_i``                    ``R_i``
    ============  =========================  ===================
    ``position``  ``diag(I, 0)``             ``ρ·I``
    ``velocity``  ``diag(0, I)``             ``ρ·I``
    ``effort``    ``0``                      ``I``
    ============  =========================  ===================

    For weights ``z ∈ [0,1]^3`` the scalarised reward is ``z·r = −(xᵀQ_z x + uᵀR_z u)``
    with ``Q_z = Σ z_i Q_i`` and ``R_z = Σ z_i R_i = (ρ z_1 + ρ z_2 + z_3)·I``. The small
    ``ρ`` on the first two channels keeps ``R_z ≻ 0`` away from ``z = 0`` (where every
    reward vanishes and every policy is optimal): ``R_z / ‖Q_z‖ ≥ ρ`` for all ``z ≠ 0``.
    The optimal policy of ``max E[Σ_t γ^t z·r_t]`` is linear, ``u = −K_z x``, with value
    ``−xᵀP_z x`` (:func:`discounted_lqr`); each channel's value under any linear policy
    solves a discounted Lyapunov equation (:func:`channel_values`). This is the
    known-answer problem for the TD3 low level (``continuous.crosscheck.lqr``).

Action Space
    ``Box(−u_max, u_max, (axes,))``; ``u_max`` (default 3) is chosen so that the optimal
    action ``−K_z x_t`` stays inside the box along every optimal trajectory from the
    start distribution, for the held-out ``z`` of the cross-check and 200 random ``z``
    (tested): the optimum is never clipped.

Observation Space
    ``Box(−inf, inf, (2·axes,))``: the state ``x`` itself.

Rewards
    ``[position, velocity, effort]`` as an ``ndarray`` (MO-Gymnasium convention, with a
    ``reward_space`` attribute); each component by name in ``info``.

Starting State
    ``p ~ U[−1, 1]^axes``, ``v ~ U[−0.5, 0.5]^axes``.

Episode End
    Truncates after ``horizon`` steps (default 50; the learner bootstraps on truncation,
    so it learns the infinite-horizon value). **Terminates** when the next state leaves the
    box ``max_j |x_j| ≤ bound`` (default 3), with a terminal reward that adds, per channel,
    the value of handing over to a fixed stabilising controller there::

        r_i += −x'ᵀ M_i x'      (M_i: channel values of the gain K_ref, z_ref = (½, ½, ½))

    This keeps the states an untrained policy visits (and the rewards) bounded without
    changing the optimum: for every ``z``, ``z·(−x'ᵀM x') = V_z^{K_ref}(x') ≤ V_z^*(x')``, so
    leaving the box is never better than continuing optimally, and the optimal trajectories
    from the start distribution never reach the boundary (tested for the held-out ``z``).
    Hence the optimal value from every start state is still ``−xᵀP_z x``.

Arguments
    ``dt`` (0.1), ``rho`` (0.1), ``u_max`` (3.0), ``horizon`` (50), ``bound`` (3.0),
    ``gamma`` (0.95: the discount of the hand-over values, which must be the learner's),
    ``axes`` (1 or 2).

Randomness only through ``self.np_random`` after ``super().reset(seed=seed)``.
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import gymnasium as gym
import numpy as np

REWARD_NAMES = ("position", "velocity", "effort")
#: Default discount of the terminal hand-over values; the optimum is unchanged by the
#: terminal reward when the learner uses this same γ (the env argument ``gamma``).
TERMINAL_GAMMA = 0.95


class LQRSolution(NamedTuple):
    """Discounted LQR optimum for one ``z``: ``u = −K x``, value ``−xᵀ P x``."""

    P: np.ndarray
    K: np.ndarray


def discounted_lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                   gamma: float) -> LQRSolution:
    """Optimum of ``min Σ_t γ^t (xᵀQx + uᵀRu)`` s.t. ``x' = Ax + Bu``.

    Discounting is absorbed by ``A ← √γ A``, ``B ← √γ B`` (the undiscounted problem on the
    scaled system has the same cost for every policy); then ``P`` solves the discrete
    algebraic Riccati equation ``P = Q + γAᵀPA − γ²AᵀPB(R + γBᵀPB)⁻¹BᵀPA`` and
    ``K = γ(R + γBᵀPB)⁻¹BᵀPA``.
    """
    from scipy.linalg import solve_discrete_are

    g = np.sqrt(gamma)
    P = solve_discrete_are(g * A, g * B, Q, R)
    P = 0.5 * (P + P.T)
    K = gamma * np.linalg.solve(R + gamma * B.T @ P @ B, B.T @ P @ A)
    return LQRSolution(P, K)


def channel_values(A: np.ndarray, B: np.ndarray, Qs: np.ndarray, Rs: np.ndarray, K: np.ndarray,
                   gamma: float) -> np.ndarray:
    """``M_i`` with ``V_i(x) = −xᵀ M_i x`` for the linear policy ``u = −Kx``, ``(d, n, n)``.

    ``M_i = Q_i + KᵀR_iK + γ (A − BK)ᵀ M_i (A − BK)`` (a discounted Lyapunov equation).
    """
    from scipy.linalg import solve_discrete_lyapunov

    Acl = np.sqrt(gamma) * (A - B @ K)
    return np.stack([solve_discrete_lyapunov(Acl.T, Q + K.T @ R @ K) for Q, R in zip(Qs, Rs)])


class VectorLQREnv(gym.Env):
    """See the module docstring."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, dt: float = 0.1, rho: float = 0.1, u_max: float = 3.0,
                 horizon: int = 50, bound: float = 3.0,
                 gamma: float = TERMINAL_GAMMA, axes: int = 1):
        if not dt > 0 or not rho > 0 or not u_max > 0 or not bound > 0:
            raise ValueError("dt, rho, u_max and bound must be > 0")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.dt, self.rho, self.u_max, self.horizon = float(dt), float(rho), float(u_max), \
            int(horizon)
        if axes not in (1, 2):
            raise ValueError(f"axes must be 1 or 2, got {axes}")
        n = self.axes = int(axes)
        In, Zn = np.eye(n), np.zeros((n, n))
        self.A = np.block([[In, dt * In], [Zn, In]])
        self.B = np.vstack([0.5 * dt * dt * In, dt * In])
        one, zero = np.ones(n), np.zeros(n)
        self.Q = np.stack([np.diag(np.r_[one, zero]), np.diag(np.r_[zero, one]),
                           np.zeros((2 * n, 2 * n))])
        self.R = np.stack([rho * In, rho * In, In])
        self.reward_dim = 3
        self.reward_names = REWARD_NAMES
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2 * n,), np.float32)
        self.action_space = gym.spaces.Box(-u_max, u_max, (n,), np.float32)
        self.reward_space = gym.spaces.Box(-np.inf, 0.0, (3,), np.float32)
        self.bound = float(bound)
        #: per-channel terminal values (the hand-over controller of the docstring)
        self.z_ref = np.full(3, 0.5)
        self.gamma = float(gamma)
        self.M_ref = self.channel_values(self.optimum(self.z_ref, self.gamma).K, self.gamma)
        self._x = np.zeros(2 * n)
        self._t = 0

    # ---------------------------------------------------------------- exact answers

    def weighted(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Q_z, R_z)`` of the scalarised reward ``z·r``."""
        z = np.asarray(z, dtype=float)
        return np.tensordot(z, self.Q, 1), np.tensordot(z, self.R, 1)

    def optimum(self, z: np.ndarray, gamma: float) -> LQRSolution:
        """The discounted LQR optimum of ``z·r`` (:func:`discounted_lqr`)."""
        Qz, Rz = self.weighted(z)
        return discounted_lqr(self.A, self.B, Qz, Rz, gamma)

    def channel_values(self, K: np.ndarray, gamma: float) -> np.ndarray:
        """Per-channel ``M_i`` of the linear policy ``u = −Kx`` (:func:`channel_values`)."""
        return channel_values(self.A, self.B, self.Q, self.R, K, gamma)

    def sample_starts(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` start states from the start distribution, ``(n, 2·axes)``."""
        k = self.axes
        return np.hstack([rng.uniform(-1.0, 1.0, (n, k)), rng.uniform(-0.5, 0.5, (n, k))])

    def rewards(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Reward vectors ``(…, 3)`` of states ``x (…, 2·axes)`` and actions ``u (…, axes)``."""
        xq = np.einsum("...i,kij,...j->...k", x, self.Q, x)
        ur = np.einsum("...i,kij,...j->...k", u, self.R, u)
        return -(xq + ur)

    # ---------------------------------------------------------------- gym API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._x = self.sample_starts(self.np_random, 1)[0]
        self._t = 0
        return self._x.astype(np.float32), {}

    def step(self, action):
        u = np.clip(np.asarray(action, dtype=float), -self.u_max, self.u_max)
        r = self.rewards(self._x, u)
        self._x = self.A @ self._x + self.B @ u
        self._t += 1
        terminated = bool(np.max(np.abs(self._x)) > self.bound)
        if terminated:
            r = r - np.einsum("i,kij,j->k", self._x, self.M_ref, self._x)
        info = dict(zip(REWARD_NAMES, map(float, r)))
        return (self._x.astype(np.float32), r.astype(np.float32), terminated,
                self._t >= self.horizon, info)
