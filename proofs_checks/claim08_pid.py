"""Claim 8: the PID Lagrangian (docs/math.md §7, Stooke et al. 2020) on a tabular CMDP.

Three parts:

1. *Convention.* With ``K_P = K_D = 0``, :class:`smorl.pid.PIDLagrangian` is projected
   gradient ascent ``λ ← max(0, λ + K_I (J − b))``: both are run on the same random cost
   sequence (with random EMA factors, which must then not matter) and compared.
2. *Convergence.* An entropy-regularised learner on a seeded Garnet CMDP (soft policy
   over actions, temperature ``α``) is driven by the controller. Its equilibrium
   multiplier ``λ*`` is the root of ``C(π_λ) = b``, ``π_λ`` the soft-optimal policy for
   reward ``w_task·R + λ·R_cost`` (bisection, independent of the controller). The learner
   lags: each update it moves its logits ``θ ← (1 − η) θ + η Q^π_λ/α`` (a damped soft
   policy iteration step, exact soft ``Q^π``); the cost fed to the controller is the
   exact ``C(π)``. Starting from the unconstrained soft optimum (cost above ``b``, as in
   the paper's Stage 3), the integral-only multiplier must converge to ``λ*``.
   The same on the exact soft **meta-policy** (option SMDP of :mod:`tabular.exact.options`,
   best response ``ω_λ`` from :func:`tabular.exact.meta.soft_solve` each update): the integral
   multiplier must converge to ``λ*`` of :func:`tabular.exact.meta.solve_meta`.
3. *Stooke's claim.* With ``K_P > 0`` the cost overshoot is smaller. Overshoot =
   ``max_t (C_t − b)_+`` over the updates after the cost first reaches ``b`` (the
   re-violation of an oscillating loop); the total violation ``Σ_t (C_t − b)_+`` is
   reported too. Gains are set from the measured slope ``s = |dC(π_λ)/dλ|`` at ``λ*``:
   ``K_I = η/s`` and ``K_P ∈ {0.5/s, 1/s}`` (a fixed protocol, not tuned per instance).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from proofs_checks.base import PAPER, CheckResult
from smorl.boltzmann import boltzmann
from smorl.pid import PIDConfig, PIDLagrangian
from smorl.reference import eval_dense, soft_q_of_policy, soft_vi
from tabular.exact.meta import meta_costs, min_cost, soft_solve, solve_meta
from tabular.exact.options import option_models
from tabular.gridworld import garnet, set_binding_thresholds

#: PID(K_P=K_D=0) vs projected gradient ascent, max abs difference.
PGA_TOL = 1e-12
#: |λ_T − λ*| / max(1, λ*) after the run.
CONVERGENCE_TOL = 1e-6
#: PID λ vs solve_meta's λ* (its root finder stops at |C − b| ≤ 1e-8).
META_TOL = 1e-6
#: bisection stops at this width.
BISECT_TOL = 1e-12
#: learner temperature, relative to rewards in [0, 1].
ALPHA = 0.05
#: learner lag: logits step per update.
ETA = 0.1


def _pga_part(rng: np.random.Generator) -> float:
    costs = rng.normal(1.0, 1.0, size=500)
    b, k_i = 0.8, 0.05
    pid = PIDLagrangian(
        PIDConfig(
            k_p=0.0,
            k_d=0.0,
            k_i=k_i,
            a_p=float(rng.uniform(0, 0.9)),
            a_d=float(rng.uniform(0, 0.9)),
            d_delay=3,
        ),
        b,
    )
    lam, err = 0.0, 0.0
    for j in costs:
        lam = max(0.0, lam + k_i * (j - b))
        err = max(err, abs(pid.update(j) - lam))
    return err


def _meta_part(rng: np.random.Generator, quick: bool) -> dict:
    """PID (integral only) against the library's soft meta-policy λ*."""
    cmdp = garnet(10 if quick else 15, 3, d=3, n_costs=1, gamma=0.9, rng=rng)
    Z, K, alpha = rng.random((6, 3)), 3, 0.1
    models = option_models(cmdp, Z, K)
    # threshold halfway between the least switching cost and the cost of ω at λ = 0
    c0 = float(meta_costs(cmdp, models, soft_solve(cmdp, models, alpha, 0.0).omega_u)[0][0])
    c_min = float(min_cost(cmdp, models)[0])
    cmdp = cmdp.with_thresholds([c_min + 0.5 * (c0 - c_min)])
    models = option_models(cmdp, Z, K)
    ref = solve_meta(cmdp, Z, K, alpha, models=models)
    b = float(cmdp.thresholds[0])

    def cost(lam: float) -> float:
        sol = soft_solve(cmdp, models, alpha, np.array([lam]), tol=1e-12)
        return float(meta_costs(cmdp, models, sol.omega_u)[0][0])

    lam_star = float(ref.lam[0])
    h = 1e-4 * max(1.0, lam_star)
    slope = abs(cost(lam_star + h) - cost(max(0.0, lam_star - h))) / (
        lam_star + h - max(0.0, lam_star - h)
    )
    pid = PIDLagrangian(PIDConfig(k_i=0.5 / slope), b)
    lam = 0.0
    for _ in range(60 if quick else 100):
        lam = pid.update(cost(lam))
    return {
        "status": ref.status,
        "lambda_star_solve_meta": lam_star,
        "lambda_pid": lam,
        "rel_err": abs(lam - lam_star) / max(1.0, lam_star),
        "slope": slope,
    }


def check(*, quick: bool = False, seed: int = 0, out_dir: Path | None = None) -> CheckResult:
    rng = np.random.default_rng(seed)
    err_pga = _pga_part(rng)
    meta = _meta_part(np.random.default_rng([seed, 8]), quick)

    cmdp = set_binding_thresholds(
        garnet(12 if quick else 20, 4, d=3, n_costs=1, gamma=0.9, rng=rng), 0.5
    )
    P, R, g, mu = cmdp.P_dense(), cmdp.R, cmdp.gamma, cmdp.mu
    k, b = int(cmdp.cost_dims[0]), float(cmdp.thresholds[0])

    def reward(lam: float) -> np.ndarray:
        return R @ cmdp.w_task + lam * R[:, :, k]

    def cost(pi: np.ndarray) -> float:
        return float(-mu @ eval_dense(R, P, g, pi)[:, k])

    def c_of(lam: float) -> float:
        return cost(soft_vi(reward(lam), P, g, ALPHA)[1])

    c0 = c_of(0.0)
    lo, hi = 0.0, 1.0
    while c_of(hi) > b:
        hi *= 2.0
        if hi > 1e6:
            raise RuntimeError("claim 8 instance is infeasible for the soft learner")
    while hi - lo > BISECT_TOL * max(1.0, hi):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if c_of(mid) > b else (lo, mid)
    lam_star = 0.5 * (lo + hi)
    h = 1e-4 * max(1.0, lam_star)
    slope = abs(c_of(lam_star + h) - c_of(max(0.0, lam_star - h))) / (
        lam_star + h - max(0.0, lam_star - h)
    )

    T = 400 if quick else 800
    q0, _ = soft_vi(reward(0.0), P, g, ALPHA)

    def run(k_p: float) -> tuple[np.ndarray, np.ndarray]:
        pid = PIDLagrangian(PIDConfig(k_p=k_p, k_i=ETA / slope), b)
        theta = q0 / ALPHA
        cs, ls = np.zeros(T), np.zeros(T)
        for t in range(T):
            pi = boltzmann(theta, 1.0, axis=1)
            cs[t] = cost(pi)
            ls[t] = pid.update(cs[t])
            q = soft_q_of_policy(reward(ls[t]), P, g, ALPHA, pi)
            theta = (1 - ETA) * theta + ETA * q / ALPHA
        return cs, ls

    runs = {}
    for name, kp in (("kp0", 0.0), ("kp0.5", 0.5 / slope), ("kp1", 1.0 / slope)):
        cs, ls = run(kp)
        below = np.nonzero(cs <= b)[0]
        first = int(below[0]) if below.size else T
        runs[name] = {
            "k_p": kp,
            "lambda_final": float(ls[-1]),
            "lambda_rel_err": float(abs(ls[-1] - lam_star) / max(1.0, lam_star)),
            "overshoot": float(np.max(np.maximum(cs[first:] - b, 0.0), initial=0.0)),
            "total_violation": float(np.sum(np.maximum(cs - b, 0.0))),
            "first_feasible_update": first,
            "lambda_max": float(ls.max()),
        }
    converged = (
        max(r["lambda_rel_err"] for r in runs.values()) <= CONVERGENCE_TOL
        and meta["rel_err"] <= META_TOL
        and meta["lambda_star_solve_meta"] > 0
    )
    stooke = runs["kp0.5"]["overshoot"] < runs["kp0"]["overshoot"]
    sub = {
        "pga_equivalence": err_pga <= PGA_TOL,
        "converges_to_lambda_star": converged,
        "kp_reduces_overshoot": stooke,
    }
    passed = all(sub.values())
    return CheckResult(
        claim=8,
        title="PID: K_P=K_D=0 is PGA; converges to λ*; K_P>0 smaller overshoot",
        description=(
            f"PGA equivalence on 500 random costs; Garnet S={cmdp.S}, A={cmdp.A}, b={b:.4g} "
            f"(C at λ=0: {c0:.4g}); soft learner α={ALPHA}, lag η={ETA}, {T} updates, exact "
            f"costs; K_I=η/s with s=|dC/dλ|={slope:.4g}; K_P in {{0, 0.5/s, 1/s}}."
        ),
        measured={
            "sub_verdicts": sub,
            "pga_max_abs_diff": err_pga,
            "lambda_star": lam_star,
            "slope_dC_dlambda": slope,
            "threshold": b,
            "cost_at_lambda0": c0,
            "meta_policy": meta,
            **runs,
        },
        tolerance={
            "pga": PGA_TOL,
            "lambda_rel": CONVERGENCE_TOL,
            "bisection": BISECT_TOL,
            "meta_lambda_rel": META_TOL,
        },
        passed=bool(passed),
        kind=PAPER,
        notes=(
            f"λ_PID/λ* − 1: flat {runs['kp0']['lambda_rel_err']:.1e}, meta-policy "
            f"{meta['rel_err']:.1e}; "
            f"overshoot {runs['kp0']['overshoot']:.3g} (K_P=0) vs "
            f"{runs['kp0.5']['overshoot']:.3g} (K_P=0.5/s), {runs['kp1']['overshoot']:.3g} "
            f"(K_P=1/s); total violation {runs['kp0']['total_violation']:.3g} vs "
            f"{runs['kp0.5']['total_violation']:.3g}"
        ),
    )
