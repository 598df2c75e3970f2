"""Claim 6: preference relabeling is sound (paper §3.2, "Off-policy Preference Relabeling").

A vector critic ``ψ(s, a) ∈ R^d`` trained with target ``r + γ ψ(s', a')`` and scalarised
by ``z`` obeys the scalar TD recursion for reward ``z·r`` (linearity), so relabelling
a transition with any ``z̃`` is sound. Measured three ways on a seeded Garnet CMDP:

A. *Evaluation.* For a random stochastic policy ``π``, the vector TD fixed point
   ``ψ = R + γ P Π ψ`` (iterated to convergence) scalarised by ``z`` vs the scalar TD
   fixed point ``q = R·z + γ P Π q`` (iterated separately), for several ``z``.
B. *Control, from relabelled data.* A batch of transitions is collected under one
   preference ``z_0`` (ε-greedy on ``π_{z_0}``, noisy reward vectors); the empirical
   model ``(P̂, R̂)`` of the batch defines the batch-TD fixed point of the relabelled vector
   critic ``ψ_z̃ = R̂ + γ P̂ ψ_z̃(s', argmax_a z̃·ψ_z̃(s', a))`` for each relabelled ``z̃``.
   Its scalarisation ``z̃·ψ_z̃`` is compared with the scalar optimal ``Q*`` for reward
   ``z̃·R̂`` computed by :func:`tabular.exact.planning.value_iteration` on the empirical CMDP.
C. *Against planning.* On the true model, ``μ·max_a z·ψ_z(·, a)`` vs
   ``z·V(π_z)`` from :func:`tabular.exact.planning.canonical_option` / ``policy_return``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from proofs_checks.base import CONVENTION, CheckResult
from tabular.exact.planning import canonical_option, policy_return, value_iteration
from tabular.gridworld import garnet
from tabular.model import TabularCMDP

#: Max abs difference allowed between scalarised vector fixed points and scalar ones.
FIXED_POINT_TOL = 1e-7
#: Iterations stop when the sup-norm change falls below this.
ITER_TOL = 1e-12


def _vector_eval(cmdp: TabularCMDP, pi: np.ndarray) -> np.ndarray:
    """Vector TD fixed point ``ψ(s,a,:)`` of ``π`` by repeated expected TD backups."""
    S, A, g = cmdp.S, cmdp.A, cmdp.gamma
    psi = np.zeros_like(cmdp.R)
    for _ in range(100_000):
        v = np.einsum("sa,sad->sd", pi, psi)
        new = cmdp.R + g * (cmdp.P @ v).reshape(S, A, -1)
        if np.max(np.abs(new - psi)) < ITER_TOL:
            return new
        psi = new
    return psi


def _scalar_eval(cmdp: TabularCMDP, pi: np.ndarray, z: np.ndarray) -> np.ndarray:
    S, A, g = cmdp.S, cmdp.A, cmdp.gamma
    r = cmdp.R @ z
    q = np.zeros((S, A))
    for _ in range(100_000):
        new = r + g * (cmdp.P @ np.sum(pi * q, axis=1)).reshape(S, A)
        if np.max(np.abs(new - q)) < ITER_TOL:
            return new
        q = new
    return q


def _vector_control(P, R: np.ndarray, gamma: float, z: np.ndarray) -> np.ndarray:
    """Relabelled vector Q-learning fixed point: next action greedy on ``z·ψ``."""
    S, A, _ = R.shape
    psi = np.zeros_like(R)
    idx = np.arange(S)
    for _ in range(100_000):
        greedy = np.argmax(psi @ z, axis=1)
        v = psi[idx, greedy]  # (S, d)
        new = R + gamma * (P @ v).reshape(S, A, -1)
        if np.max(np.abs((new - psi) @ z)) < ITER_TOL:
            return new
        psi = new
    return psi


def _collect(
    cmdp: TabularCMDP, z0: np.ndarray, n: int, eps: float, noise: float, rng: np.random.Generator
) -> TabularCMDP:
    """Empirical CMDP of a batch collected under ``π_{z0}`` (ε-greedy), every (s,a) ≥ once."""
    S, A, d = cmdp.S, cmdp.A, cmdp.d
    pi = (1 - eps) * canonical_option(cmdp, z0) + eps / A
    counts = np.zeros((S * A, S))
    rsum = np.zeros((S * A, d))
    P = cmdp.P

    def step(s: int, a: int) -> int:
        row = s * A + a
        lo, hi = P.indptr[row], P.indptr[row + 1]
        s2 = int(rng.choice(P.indices[lo:hi], p=P.data[lo:hi]))
        counts[row, s2] += 1
        rsum[row] += cmdp.R[s, a] + noise * rng.normal(size=d)
        return s2

    for s in range(S):  # coverage: one transition from every (s, a)
        for a in range(A):
            step(s, a)
    s = int(rng.choice(S, p=cmdp.mu))
    for _ in range(n):
        a = int(rng.choice(A, p=pi[s]))
        s = step(s, a)
    nsa = counts.sum(axis=1)
    P_hat = counts / nsa[:, None]
    R_hat = (rsum / nsa[:, None]).reshape(S, A, d)
    return TabularCMDP.from_arrays(
        P_hat.reshape(S, A, S),
        R_hat,
        cmdp.mu,
        cmdp.gamma,
        cmdp.cost_dims,
        cmdp.thresholds,
        cmdp.w_task,
    )


def check(*, quick: bool = False, seed: int = 0, out_dir: Path | None = None) -> CheckResult:
    rng = np.random.default_rng(seed)
    cmdp = garnet(10 if quick else 20, 3, d=3, n_costs=1, gamma=0.9, rng=rng)
    zs = rng.random((4 if quick else 8, cmdp.d))

    # A. evaluation
    pi = rng.dirichlet(np.ones(cmdp.A), size=cmdp.S)
    psi = _vector_eval(cmdp, pi)
    err_eval = max(float(np.max(np.abs(psi @ z - _scalar_eval(cmdp, pi, z)))) for z in zs)

    # B. control from data collected under z0, relabelled with every z
    z0 = zs[0]
    emp = _collect(cmdp, z0, 2_000 if quick else 10_000, eps=0.3, noise=0.1, rng=rng)
    err_ctrl = 0.0
    for z in zs:
        psi_z = _vector_control(emp.P, emp.R, emp.gamma, z)
        q_star = value_iteration(emp, z, tol=1e-12).q
        err_ctrl = max(err_ctrl, float(np.max(np.abs(psi_z @ z - q_star))))

    # C. against the planning module on the true model
    err_plan = 0.0
    for z in zs:
        psi_z = _vector_control(cmdp.P, cmdp.R, cmdp.gamma, z)
        v_vec = float(cmdp.mu @ np.max(psi_z @ z, axis=1))
        v_plan = float(z @ policy_return(cmdp, canonical_option(cmdp, z)))
        err_plan = max(err_plan, abs(v_vec - v_plan))

    passed = max(err_eval, err_ctrl, err_plan) <= FIXED_POINT_TOL
    return CheckResult(
        claim=6,
        title="relabeling: z·(vector TD fixed point) = scalar TD fixed point for z·r",
        description=(
            f"Garnet S={cmdp.S}, A={cmdp.A}, d={cmdp.d}, γ={cmdp.gamma}; {len(zs)} random z in "
            "[0,1]^d. A: policy evaluation; B: control on a batch collected under z_0 "
            "(ε=0.3, reward noise 0.1) and relabelled with every z; C: vs canonical_option/"
            "policy_return on the true model."
        ),
        measured={
            "max_abs_err_evaluation": err_eval,
            "max_abs_err_relabelled_control": err_ctrl,
            "max_abs_err_vs_planning": err_plan,
            "n_z": len(zs),
        },
        tolerance={"fixed_point": FIXED_POINT_TOL},
        passed=bool(passed),
        kind=CONVENTION,
        notes=(
            f"max |z·ψ − q|: evaluation {err_eval:.1e}, relabelled control {err_ctrl:.1e}, "
            f"vs planning {err_plan:.1e}"
        )
        + ("" if passed else " — a scalarised vector fixed point differs from the scalar one"),
    )
