"""Claim 5: SMDP consistency of the option models (docs/math.md §5).

For options ``π_z`` (canonical, docs/math.md §4) and a meta-policy ``ω(z|s)`` choosing every
``K`` steps, the vector critic solves ``ψ = R^K + γ^K P^K Ω ψ`` with
``R^K_z = Σ_{k<K} γ^k P_z^k R_z`` and ``P^K_z = P_z^K``. Checked on a seeded Garnet CMDP:

* **Consistency.** The flat discounted chain on the augmented state ``(s, z, k)``
  (``k`` = steps since the last decision; at ``k = K − 1`` the next ``z'`` is drawn from
  ``ω(·|s')``) is evaluated with one linear solve on ``S·|Z|·K`` states; its value at
  ``(s, z, 0)`` must equal ``ψ(s, z)`` (all ``d`` dims), and ``μ·Σ_z ω ψ`` equals the flat
  return of the same process. The option models are computed here independently; when
  :mod:`tabular.exact.options` is importable its models are compared too.
* **Contraction.** The policy operator ``T_ω ψ = R^K + γ^K P^K Ω ψ`` and the soft
  optimality operator ``T ψ = u + γ^K P^K α logΣexp(ψ/α)`` are applied to random pairs;
  the measured modulus ``max ‖Tψ₁ − Tψ₂‖∞ / ‖ψ₁ − ψ₂‖∞`` must be ``≤ γ^K`` and is attained
  (``= γ^K``) by a constant shift.
* The literal reading of the paper's Eq. 1 (bootstrap ``(1 − γ)``, undiscounted ``K``-step
  sum) is evaluated the same way and its distance to the flat values is *reported*
  (it is not a consistent SMDP backup; docs/math.md §5 explains the reading we use).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from proofs_checks.base import CONVENTION, CheckResult
from smorl.boltzmann import soft_value
from smorl.reference import option_models
from tabular.exact.planning import canonical_option
from tabular.gridworld import garnet

#: |flat augmented value − SMDP ψ|, relative to max(1, |ψ|).
CONSISTENCY_TOL = 1e-9
#: measured modulus may exceed γ^K by this (rounding).
MODULUS_TOL = 1e-9


def augmented_values(
    R: np.ndarray, P: np.ndarray, gamma: float, options: np.ndarray, omega: np.ndarray, K: int
) -> np.ndarray:
    """Flat values ``(nz, K, S, d)`` of the augmented chain ``(s, z, k)``.

    ``R`` ``(S, A, d)``, ``P`` ``(S, A, S)``, options ``(nz, S, A)``, ``ω`` ``(S, nz)``.
    Index of ``(z, k, s)`` is ``(z·K + k)·S + s``.
    """
    nz, S, _ = options.shape
    d = R.shape[2]
    N = nz * K * S
    T = np.zeros((N, N))
    rew = np.zeros((N, d))
    for i in range(nz):
        Pz = np.einsum("sa,sat->st", options[i], P)
        Rz = np.einsum("sa,sad->sd", options[i], R)
        for k in range(K):
            rows = slice((i * K + k) * S, (i * K + k + 1) * S)
            rew[rows] = Rz
            if k + 1 < K:
                T[rows, (i * K + k + 1) * S : (i * K + k + 2) * S] = Pz
            else:
                for j in range(nz):
                    T[rows, (j * K) * S : (j * K + 1) * S] = Pz * omega[:, j][None, :]
    v = np.linalg.solve(np.eye(N) - gamma * T, rew)
    return v.reshape(nz, K, S, d)


def smdp_values(RK: np.ndarray, PK: np.ndarray, gK: float, omega: np.ndarray) -> np.ndarray:
    """``ψ`` ``(nz, S, d)`` solving ``ψ = R^K + γ^K P^K Ω ψ`` (one linear solve)."""
    nz, S, d = RK.shape
    M = np.zeros((nz * S, nz * S))
    for i in range(nz):
        for j in range(nz):
            M[i * S : (i + 1) * S, j * S : (j + 1) * S] = PK[i] * omega[:, j][None, :]
    psi = np.linalg.solve(np.eye(nz * S) - gK * M, RK.reshape(nz * S, d))
    return psi.reshape(nz, S, d)


def _modulus(op, shape, rng: np.random.Generator, n: int) -> tuple[float, float]:
    worst = 0.0
    for _ in range(n):
        a, b = rng.normal(scale=5.0, size=shape), rng.normal(scale=5.0, size=shape)
        if rng.random() < 0.5:  # also nearby pairs (local behaviour of the soft operator)
            b = a + 1e-3 * rng.normal(size=shape)
        worst = max(worst, np.max(np.abs(op(a) - op(b))) / np.max(np.abs(a - b)))
    a = rng.normal(size=shape)
    shift = float(np.max(np.abs(op(a + 1.0) - op(a))))
    return float(worst), shift


def _options_py_diff(
    cmdp, Z: np.ndarray, K: int, options: np.ndarray, RK: np.ndarray, PK: np.ndarray
) -> float | None:
    """Max abs difference to :func:`tabular.exact.options.option_models` (``None`` if absent)."""
    try:
        from tabular.exact.options import option_models as lib_models
    except ImportError:
        return None
    models = lib_models(cmdp, Z, K)
    diff = float(np.max(np.abs(models.RK_z() - RK)))
    for i in range(len(Z)):
        u = int(models.option_of_z[i])
        diff = max(
            diff,
            float(np.max(np.abs(models.policies[u] - options[i]))),
            float(np.max(np.abs(models.PK(u).toarray() - PK[i]))),
        )
    return diff


def check(*, quick: bool = False, seed: int = 0, out_dir: Path | None = None) -> CheckResult:
    rng = np.random.default_rng(seed)
    cmdp = garnet(8 if quick else 15, 3, d=3, n_costs=1, gamma=0.9, rng=rng)
    P, R, g = cmdp.P_dense(), cmdp.R, cmdp.gamma
    Z = rng.random((3 if quick else 5, cmdp.d))
    options = np.stack([canonical_option(cmdp, z) for z in Z])
    alpha = 0.5
    rows = []
    worst_cons = worst_ret = 0.0
    worst_mod_ratio = worst_random = 0.0
    for K in (1, 3) if quick else (1, 3, 5):
        RK, PK = option_models(R, P, g, options, K)
        gK = g**K
        omega = rng.dirichlet(np.ones(len(Z)), size=cmdp.S)
        psi = smdp_values(RK, PK, gK, omega)
        aug = augmented_values(R, P, g, options, omega, K)
        cons = float(np.max(np.abs(aug[:, 0] - psi)) / max(1.0, np.max(np.abs(psi))))
        ret_smdp = cmdp.mu @ np.einsum("sz,zsd->sd", omega, psi)
        ret_flat = cmdp.mu @ np.einsum("sz,zsd->sd", omega, aug[:, 0])
        ret = float(np.max(np.abs(ret_smdp - ret_flat)))

        def t_pol(x, RK=RK, PK=PK, gK=gK, omega=omega):
            v = np.sum(omega.T * x, axis=0)
            return RK[:, :, 0] + gK * PK @ v

        u = RK @ cmdp.w_task + RK[:, :, cmdp.cost_dims[0]]

        def t_soft(x, u=u, PK=PK, gK=gK):
            return u + gK * PK @ soft_value(x, alpha, axis=0)

        m_pol, s_pol = _modulus(t_pol, (len(Z), cmdp.S), rng, 100 if quick else 300)
        m_soft, s_soft = _modulus(t_soft, (len(Z), cmdp.S), rng, 100 if quick else 300)

        # literal Eq. 1: undiscounted K-step sum, bootstrap (1 − γ)
        RK_und, _ = option_models(R, P, 1.0, options, K)
        psi_lit = smdp_values(RK_und, PK, 1.0 - g, omega)
        lit = float(np.max(np.abs(psi_lit - aug[:, 0])) / max(1.0, np.max(np.abs(psi))))

        worst_cons, worst_ret = max(worst_cons, cons), max(worst_ret, ret)
        worst_mod_ratio = max(worst_mod_ratio, max(m_pol, s_pol) / gK, max(m_soft, s_soft) / gK)
        worst_random = max(worst_random, m_pol / gK, m_soft / gK)
        rows.append(
            {
                "K": K,
                "gamma_K": gK,
                "rel_err_flat_vs_smdp": cons,
                "return_abs_err": ret,
                "modulus_policy_op": m_pol,
                "modulus_soft_op": m_soft,
                "constant_shift_policy_op": s_pol,
                "constant_shift_soft_op": s_soft,
                "paper_eq1_literal_rel_err": lit,
                "options_py_max_abs_diff": _options_py_diff(cmdp, Z, K, options, RK, PK),
            }
        )
    shift_ok = all(
        abs(r["constant_shift_policy_op"] - r["gamma_K"]) <= 1e-9
        and abs(r["constant_shift_soft_op"] - r["gamma_K"]) <= 1e-9
        for r in rows
    )
    opt_ok = all(
        r["options_py_max_abs_diff"] is None or r["options_py_max_abs_diff"] <= 1e-9 for r in rows
    )
    passed = (
        worst_cons <= CONSISTENCY_TOL
        and worst_ret <= CONSISTENCY_TOL
        and worst_mod_ratio <= 1 + MODULUS_TOL
        and shift_ok
        and opt_ok
    )
    return CheckResult(
        claim=5,
        title="option-SMDP values = flat values on (s, z, k); contraction modulus γ^K",
        description=(
            f"Garnet S={cmdp.S}, A={cmdp.A}, γ={g}; {len(Z)} canonical options, random ω, "
            f"K in {[r['K'] for r in rows]}; augmented chain solved exactly; moduli from "
            "random pairs and a constant shift (soft operator α=0.5)."
        ),
        measured={
            "max_rel_err_flat_vs_smdp": worst_cons,
            "max_return_abs_err": worst_ret,
            "max_modulus_over_gamma_K": worst_mod_ratio,
            "max_random_pair_ratio_over_gamma_K": worst_random,
            "per_K": rows,
        },
        tolerance={"consistency": CONSISTENCY_TOL, "modulus": MODULUS_TOL},
        passed=bool(passed),
        kind=CONVENTION,
        notes=(
            f"flat vs SMDP rel err {worst_cons:.1e}; measured modulus/γ^K = "
            f"{worst_mod_ratio:.12f} (random pairs ≤ {worst_random:.3f}); literal Eq. 1 off by "
            f"{max(r['paper_eq1_literal_rel_err'] for r in rows):.2f} (relative)"
        ),
    )
