"""Claim 7: the soft dual of the meta-policy problem, and the entropy of ``ω_λ*`` vs ``α``.

Option SMDP (docs/math.md §5–6, soft backup) on a seeded Garnet CMDP, canonical options of a
random ``Z`` (deduplicated: distinct options only), ``K = 3``. Computed here
independently (:mod:`smorl.reference`):
``u_λ = w_task·R^K + λ R^K_cost``, ``Q_λ = u_λ + γ^K P^K V_λ``, ``V_λ = α logΣ_z exp(Q_λ/α)``,
``ω_λ ∝ exp(Q_λ/α)``, the dual ``g(λ) = μ·V_λ + λb`` and ``C(ω) = μ·ψ_c(·, ω)``; λ* and
``ω_λ*`` are compared with :func:`tabular.exact.meta.solve_meta` (the library solver).

1. **Dual.** On a λ grid: central finite differences of ``g`` vs ``b − C(ω_λ)``; second
   differences ``≥ 0`` (convexity); at ``λ*`` (bisection on ``C(ω_λ) = b``) strong duality
   of the soft problem, ``g(λ*) = J_task(ω*) + α Σ_s d(s) H(ω*(·|s))`` (``d`` the
   discounted decision occupancy).
2. **Entropy vs α** for ``α ∈ [1e-7, 1e4]`` (rewards are in ``[0, 1]``), ``λ = λ*(α)``,
   ``H̄ = Σ_s d(s) H(ω(·|s)) / Σ_s d(s)``, at two thresholds: one where the uniform
   meta-policy is feasible and one (binding at every α) where it is not.

   The statement checked (docs/math.md §6.5). At a *fixed* λ: ``α → 0`` gives the hard
   SMDP optimum (``H_distinct → 0``: options with *identical* ``Q(s, ·)`` act alike on
   everything reachable from ``s`` and stay tied at every ``α``, so "→ 0" is judged on the
   entropy over distinct ``Q`` values) and ``α → ∞`` the uniform ``ω`` (``H̄ → log|Z|``).
   With ``λ = λ*(α)`` re-solved at each α the limits are those of the entropy-regularised
   LP, each computed independently with cvxpy (conditional entropy
   ``−Σ rel_entr(x[s,z], Σ_z x)`` over the option-SMDP occupancy polytope with the cost
   row): ``α → 0``: task return → the LP optimum and ``ω`` → the *maximum-entropy optimal*
   meta-policy of the LP (a binding constraint makes that limit randomise, so ``H̄`` does
   not go to 0); ``α → ∞``: ``ω`` → the *maximum-entropy feasible* meta-policy
   (``= log|Z|`` exactly when the uniform meta-policy is feasible).

   Reported, not judged: whether ``H̄`` rises with α along ``λ*(α)`` (it did in every
   instance tried, but nothing proves it in general).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import cvxpy as cp
import numpy as np

from proofs_checks.base import CONVENTION, CheckResult
from smorl.boltzmann import entropy
from smorl.reference import (
    decision_occupancy,
    option_models,
    smdp_vector_values,
    soft_smdp,
)
from tabular.exact.lp import solve_cmdp
from tabular.exact.meta import solve_meta
from tabular.exact.planning import canonical_option
from tabular.gridworld import garnet
from tabular.model import TabularCMDP

#: |FD derivative − (b − C)| relative to max(1, |b − C|).
DERIVATIVE_TOL = 1e-5
#: second differences of g may dip below 0 by this (relative to max(1, |g|)).
CONVEXITY_TOL = 1e-9
#: soft strong duality gap, relative.
SOFT_GAP_TOL = 1e-7
#: H̄ may decrease along the α grid by this much before it counts (the numerical
#: accuracy of ω at α = 1e-7: logits Q/α carry the fixed point's rounding divided by α).
MONOTONE_TOL = 1e-6
#: agreement with :func:`tabular.exact.meta.solve_meta` (λ* relative, ω absolute).
LIB_TOL = 1e-6
#: soft value iteration runs to (relative) machine precision.
SOFT_VI_TOL = 1e-15
#: a state "randomises" when its distinct-Q entropy exceeds this (nats).
RANDOMISED_NATS = 0.05
#: limits: |H̄(α_max) − limit| and |J(α_min) − J_LP| relative.
LIMIT_TOL = 1e-3
#: "H → 0" holds when the distinct-Q mean entropy at the smallest α is below this (nats).
ZERO_NATS = 1e-3
#: Q values within this (relative) are the same value (identical options at s).
Q_TIE_TOL = 1e-9
K_OPT = 3


class _Meta:
    """The soft meta-policy problem of one instance (independent computation)."""

    def __init__(self, cmdp: TabularCMDP, options: np.ndarray, K: int, b: float):
        self.cmdp, self.b, self.k = cmdp, b, int(cmdp.cost_dims[0])
        self.RK, self.PK = option_models(cmdp.R, cmdp.P_dense(), cmdp.gamma, options, K)
        self.gK = cmdp.gamma**K
        self.nz = options.shape[0]

    def solve(self, lam: float, alpha: float) -> dict:
        c = self.cmdp
        u = self.RK @ c.w_task + lam * self.RK[:, :, self.k]
        q, v, om = soft_smdp(u, self.PK, self.gK, alpha, tol=SOFT_VI_TOL)
        psi = smdp_vector_values(self.RK, self.PK, self.gK, om)
        ret = c.mu @ np.einsum("sz,zsd->sd", om, psi)
        d = decision_occupancy(c.mu, self.PK, self.gK, om)
        return {
            "q": q,
            "v": v,
            "omega": om,
            "cost": float(-ret[self.k]),
            "task": float(c.w_task @ ret),
            "g": float(c.mu @ v + lam * self.b),
            "d": d,
        }

    def cost_of(self, omega: np.ndarray) -> float:
        psi = smdp_vector_values(self.RK, self.PK, self.gK, omega)
        return float(-self.cmdp.mu @ np.einsum("sz,zs->s", omega, psi[:, :, self.k]))

    def lambda_star(self, alpha: float) -> float:
        if self.solve(0.0, alpha)["cost"] <= self.b:
            return 0.0
        lo, hi = 0.0, 1.0
        while self.solve(hi, alpha)["cost"] > self.b:
            hi *= 2.0
            if hi > 1e14:
                raise RuntimeError("claim 7: constraint infeasible for the meta-policy")
        for _ in range(200):  # bisection to float resolution (C is steep at tiny α)
            mid = 0.5 * (lo + hi)
            if mid in (lo, hi):
                break
            lo, hi = (mid, hi) if self.solve(mid, alpha)["cost"] > self.b else (lo, mid)
        return hi

    def _smdp(self) -> TabularCMDP:
        c = self.cmdp
        return TabularCMDP.from_arrays(
            np.transpose(self.PK, (1, 0, 2)),
            np.transpose(self.RK, (1, 0, 2)),
            c.mu,
            self.gK,
            c.cost_dims,
            [self.b],
            c.w_task,
        )

    def lp_task(self) -> float:
        """Best switching task return (option-SMDP occupancy LP, stochastic ω)."""
        return float(solve_cmdp(self._smdp(), method="highs-ds").objective)

    def max_entropy(self, optimal_face: bool = False) -> float:
        """``max Σ d H / Σ d`` over feasible meta-policies (cvxpy, exponential cone).

        With ``optimal_face`` only LP-optimal meta-policies count. The optimal face is
        written by complementary slackness with the LP duals ``(v, λ)``: ``x[s,z] = 0``
        unless ``Q_λ(s,z) = v(s)`` (within ``Q_TIE_TOL``), and ``C = b`` when ``λ > 0``;
        only the tight pairs become variables, so the program has a strictly feasible
        point even when the face is a single vertex.
        """
        c, S, nz = self.cmdp, self.cmdp.S, self.nz
        if optimal_face:
            sol = solve_cmdp(self._smdp(), method="highs-ds")
            lam, v = float(sol.multipliers[0]), sol.state_duals
            q = self.RK @ c.w_task + lam * self.RK[:, :, self.k] + self.gK * self.PK @ v
            tight = (v[None, :] - q <= Q_TIE_TOL * max(1.0, np.max(np.abs(v)))).T  # (S, nz)
        else:
            lam, tight = 0.0, np.ones((S, nz), dtype=bool)
        pairs = np.argwhere(tight)
        ss, zz = pairs[:, 0], pairs[:, 1]
        n = len(pairs)
        G = np.zeros((S, n))
        G[ss, np.arange(n)] = 1.0
        F = G - self.gK * self.PK[zz, ss, :].T  # flow rows (S, n)
        cost = -self.RK[zz, ss, self.k]
        x = cp.Variable(n, nonneg=True)
        cons = [
            F @ x == c.mu,
            (cost @ x == self.b) if (optimal_face and lam > 0) else (cost @ x <= self.b),
        ]
        prob = cp.Problem(cp.Maximize(-cp.sum(cp.rel_entr(x, G.T @ (G @ x)))), cons)
        prob.solve(solver=cp.CLARABEL)
        if prob.status != cp.OPTIMAL:
            raise RuntimeError(f"claim 7: maximum-entropy program status {prob.status}")
        return float(prob.value) * (1 - self.gK)


def _distinct_entropy(q: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Per-state entropy of ω after merging options with equal ``Q(s, ·)``."""
    S = omega.shape[0]
    out = np.zeros(S)
    for s in range(S):
        qs = q[:, s]
        scale = Q_TIE_TOL * max(1.0, np.max(np.abs(qs)))
        order = np.argsort(qs)
        groups, cur = [], [order[0]]
        for a, b in itertools.pairwise(order):
            if qs[b] - qs[a] <= scale:
                cur.append(b)
            else:
                groups.append(cur)
                cur = [b]
        groups.append(cur)
        out[s] = entropy(np.array([omega[s, g].sum() for g in groups]))
    return out


def _instance(seed: int, quick: bool):
    rng = np.random.default_rng(seed)
    cmdp = garnet(8 if quick else 10, 3, d=3, n_costs=1, gamma=0.9, rng=rng)
    opts, zs = [], []
    for z in rng.random((8 if quick else 12, 3)):
        p = canonical_option(cmdp, z)
        if not any(np.array_equal(p, o) for o in opts):
            opts.append(p)
            zs.append(z)
    return cmdp, np.array(opts), np.array(zs)


def check(*, quick: bool = False, seed: int = 0, out_dir: Path | None = None) -> CheckResult:
    cmdp, options, zs = _instance(seed, quick)
    probe = _Meta(cmdp, options, K_OPT, 0.0)
    nz = probe.nz
    unif = np.full((cmdp.S, nz), 1.0 / nz)
    c_unif = probe.cost_of(unif)
    c_free = probe.solve(0.0, 1e-6)["cost"]
    c_min = probe.solve(1e7, 1e-6)["cost"]
    b_feasible_uniform = 0.5 * (c_unif + c_free) if c_unif < c_free else c_unif + 0.05 * abs(c_unif)
    b_binding = 0.5 * (c_min + min(c_unif, c_free))
    alphas = np.logspace(-7, 4, 7 if quick else 12)
    sub: dict[str, bool] = {}
    measured: dict = {
        "n_options": nz,
        "log_nz": float(np.log(nz)),
        "cost_uniform": c_unif,
        "cost_unconstrained": c_free,
        "cost_min": c_min,
    }

    # 1. dual: derivative, convexity, soft strong duality (binding threshold)
    meta = _Meta(cmdp, options, K_OPT, b_binding)
    a_dual = 0.1
    ls = meta.lambda_star(a_dual)
    grid = np.linspace(0.0, 3.0 * max(ls, 0.1), 9 if quick else 17)
    h = 1e-5 * max(1.0, grid[-1])
    d_err, g_vals = 0.0, []
    for lam in grid:
        r = meta.solve(lam, a_dual)
        g_vals.append(r["g"])
        fd = (meta.solve(lam + h, a_dual)["g"] - meta.solve(max(0.0, lam - h), a_dual)["g"]) / (
            lam + h - max(0.0, lam - h)
        )
        d_err = max(d_err, abs(fd - (meta.b - r["cost"])) / max(1.0, abs(meta.b - r["cost"])))
    g_vals = np.array(g_vals)
    second = g_vals[2:] - 2 * g_vals[1:-1] + g_vals[:-2]
    conv = float(max(0.0, -second.min()) / max(1.0, np.max(np.abs(g_vals))))
    rs = meta.solve(ls, a_dual)
    primal = rs["task"] + a_dual * float(rs["d"] @ entropy(rs["omega"], axis=1))
    soft_gap = abs(rs["g"] - primal) / max(1.0, abs(primal))
    sub["dual: g' = b − C(ω_λ)"] = d_err <= DERIVATIVE_TOL
    sub["dual: g convex"] = conv <= CONVEXITY_TOL
    sub["dual: soft strong duality at λ*"] = soft_gap <= SOFT_GAP_TOL
    lib = solve_meta(cmdp.with_thresholds([b_binding]), zs, K_OPT, a_dual)
    lib_lam = abs(float(lib.lam[0]) - ls) / max(1.0, ls)
    lib_om = float(np.max(np.abs(lib.omega - rs["omega"])))
    sub["tabular.exact.meta.solve_meta agrees (λ*, ω)"] = lib_lam <= LIB_TOL and lib_om <= LIB_TOL
    measured["dual"] = {
        "tabular_meta_lambda_rel_diff": lib_lam,
        "tabular_meta_omega_max_diff": lib_om,
        "alpha": a_dual,
        "lambda_star": ls,
        "max_rel_derivative_err": d_err,
        "max_convexity_violation": conv,
        "soft_duality_gap": soft_gap,
        "lambda_grid": grid,
        "g": g_vals,
    }

    # 2. entropy vs α, two thresholds
    for name, b in (("uniform_feasible", b_feasible_uniform), ("uniform_infeasible", b_binding)):
        meta = _Meta(cmdp, options, K_OPT, b)
        rows = []
        for a in alphas:
            lam = meta.lambda_star(float(a))
            r = meta.solve(lam, float(a))
            w = r["d"] / r["d"].sum()
            hd = _distinct_entropy(r["q"], r["omega"])
            rows.append(
                {
                    "alpha": float(a),
                    "lambda_star": lam,
                    "cost": r["cost"],
                    "task": r["task"],
                    "H_mean": float(w @ entropy(r["omega"], axis=1)),
                    "H_distinct_mean": float(w @ hd),
                    "randomised_states": int(np.sum((hd > RANDOMISED_NATS) & (w > 1e-9))),
                }
            )
        H = np.array([r["H_mean"] for r in rows])
        decreases = int(np.sum(np.diff(H) < -MONOTONE_TOL))
        uniform_ok = c_unif <= b
        lp = meta.lp_task()
        lim_hi = meta.max_entropy()
        lim_lo = meta.max_entropy(optimal_face=True)
        lo, hi = rows[0], rows[-1]
        errs = {
            "task_small_alpha_vs_lp": abs(lo["task"] - lp) / max(1.0, abs(lp)),
            "H_small_alpha_vs_maxent_optimal": abs(lo["H_mean"] - lim_lo) / max(1.0, lim_lo),
            "H_large_alpha_vs_maxent_feasible": abs(hi["H_mean"] - lim_hi) / max(1.0, lim_hi),
        }
        sub[f"{name}: task → LP optimum (α→0)"] = errs["task_small_alpha_vs_lp"] <= LIMIT_TOL
        sub[f"{name}: H → max-entropy LP-optimal ω (α→0)"] = (
            errs["H_small_alpha_vs_maxent_optimal"] <= LIMIT_TOL
        )
        sub[f"{name}: H → max-entropy feasible ω (α→∞)"] = (
            errs["H_large_alpha_vs_maxent_feasible"] <= LIMIT_TOL
        )
        # the fixed-λ limits (λ held at this threshold's λ* at the middle α)
        lam_fix = rows[len(rows) // 2]["lambda_star"]
        fix_lo = meta.solve(lam_fix, float(alphas[0]))
        fix_hi = meta.solve(lam_fix, float(alphas[-1]))
        w_lo = fix_lo["d"] / fix_lo["d"].sum()
        w_hi = fix_hi["d"] / fix_hi["d"].sum()
        fixed = {
            "lambda": lam_fix,
            "H_distinct_small_alpha": float(w_lo @ _distinct_entropy(fix_lo["q"], fix_lo["omega"])),
            "H_large_alpha": float(w_hi @ entropy(fix_hi["omega"], axis=1)),
        }
        sub[f"{name}: fixed λ: H → 0 (α→0, distinct-Q)"] = (
            fixed["H_distinct_small_alpha"] <= ZERO_NATS
        )
        sub[f"{name}: fixed λ: H → log|Z| (α→∞)"] = abs(
            fixed["H_large_alpha"] - np.log(nz)
        ) <= LIMIT_TOL * np.log(nz)
        measured[name] = {
            "threshold": b,
            "uniform_feasible": bool(uniform_ok),
            "lambda_star_small_alpha": lo["lambda_star"],
            "lp_task": lp,
            "H_maxent_lp_optimal": lim_lo,
            "H_maxent_feasible": lim_hi,
            "H_decreases": decreases,
            "fixed_lambda": fixed,
            **errs,
            "per_alpha": rows,
        }
    measured["sub_verdicts"] = sub
    passed = all(sub.values())
    failing = [k for k, v in sub.items() if not v]
    mb = measured["uniform_infeasible"]
    lo_b = mb["per_alpha"][0]
    return CheckResult(
        claim=7,
        title="soft dual convex with g' = b − C(ω_λ); entropy of ω_λ* vs α",
        description=(
            f"Garnet S={cmdp.S}, A={cmdp.A}, γ={cmdp.gamma}, {nz} distinct canonical options, "
            f"K={K_OPT}; dual tested at α={a_dual} on {len(grid)} λ values; entropy at "
            f"α in logspace(-7, 4, {len(alphas)}) for a threshold where the uniform meta-policy "
            "is feasible and one where it is not."
        ),
        measured=measured,
        tolerance={
            "derivative": DERIVATIVE_TOL,
            "convexity": CONVEXITY_TOL,
            "soft_gap": SOFT_GAP_TOL,
            "monotone": MONOTONE_TOL,
            "randomised_nats": RANDOMISED_NATS,
            "limits": LIMIT_TOL,
            "q_tie": Q_TIE_TOL,
        },
        passed=bool(passed),
        kind=CONVENTION,
        notes=(
            ("" if passed else "fails: " + "; ".join(failing) + " — ")
            + f"binding b: H̄(α=1e-7) {lo_b['H_mean']:.3f} = max-ent LP-optimal "
            f"{mb['H_maxent_lp_optimal']:.3f} ({lo_b['randomised_states']} randomised states), "
            f"H̄(α=1e4) {mb['per_alpha'][-1]['H_mean']:.4f} = max-ent feasible "
            f"{mb['H_maxent_feasible']:.4f} < log|Z| {np.log(nz):.4f}; fixed λ: H_distinct(α=1e-7) "
            f"{mb['fixed_lambda']['H_distinct_small_alpha']:.1e}, H(α=1e4) "
            f"{mb['fixed_lambda']['H_large_alpha']:.4f}; H̄ rises with α: "
            f"{'yes' if mb['H_decreases'] == 0 else 'no'}; dual: g' err {d_err:.1e}, "
            f"soft gap {soft_gap:.1e}"
        ),
    )
