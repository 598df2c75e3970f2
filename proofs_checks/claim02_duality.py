"""Claim 2: CMDP strong duality, ``LP optimum = min_{λ≥0} max_π L(π, λ)``.

``L(π, λ) = w_task·V(π) − λ(C(π) − b) = w_λ·V(π) + λb`` with
``w_λ = lagrangian_weights(w_task, cost_dims, λ)`` (docs/math.md §1). The dual function
``g(λ) = max_π L(π, λ) = μ·v*_{w_λ} + λb`` is computed by **value iteration**
(:func:`tabular.exact.planning.value_iteration`); ``g`` is convex and piecewise linear in ``λ``
and is minimised over ``λ ∈ [0, λ_hi]`` by bounded Brent (``λ_hi`` doubled until the
greedy policy of ``w_λ`` is feasible, so the minimiser lies inside). The primal optimum
is the occupancy LP (:func:`tabular.exact.lp.solve_cmdp`, HiGHS dual simplex). Measured on
seeded Garnet CMDPs with binding and with slack thresholds (and, in the full run, the
corridor gridworld): the duality gap, weak duality on a λ grid, and the distance of the
dual minimiser to the LP's multiplier.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar

from proofs_checks.base import CONVENTION, CheckResult
from smorl.conventions import lagrangian_weights
from tabular.exact.lp import solve_cmdp
from tabular.exact.planning import policy_return, value_iteration
from tabular.gridworld import corridor, garnet, set_binding_thresholds
from tabular.model import TabularCMDP

#: |min_λ g(λ) − LP| / max(1, |LP|).
GAP_TOL = 1e-7
#: weak duality: g(λ) ≥ LP − WEAK_TOL·max(1,|LP|) on a λ grid.
WEAK_TOL = 1e-8
#: value iteration accuracy.
VI_TOL = 1e-11
#: λ accuracy of the 1-D minimisation.
LAMBDA_XATOL = 1e-11


def dual_function(cmdp: TabularCMDP, lam: float) -> tuple[float, float]:
    """``g(λ)`` by value iteration, and the cost of the greedy maximiser."""
    w = lagrangian_weights(cmdp.w_task, cmdp.cost_dims, np.array([lam]))
    res = value_iteration(cmdp, w, tol=VI_TOL)
    g = float(cmdp.mu @ res.v) + lam * float(cmdp.thresholds[0])
    cost = float(-policy_return(cmdp, res.policy)[cmdp.cost_dims[0]])
    return g, cost


def minimise_dual(cmdp: TabularCMDP) -> tuple[float, float, int]:
    """``(λ*, g(λ*), evaluations)`` by bounded Brent on ``[0, λ_hi]``."""
    b = float(cmdp.thresholds[0])
    hi, n = 1.0, 0
    while True:
        _, c = dual_function(cmdp, hi)
        n += 1
        if c <= b or hi > 1e8:
            break
        hi *= 2.0
    res = minimize_scalar(
        lambda l: dual_function(cmdp, l)[0],
        bounds=(0.0, hi),
        method="bounded",
        options={"xatol": LAMBDA_XATOL, "maxiter": 500},
    )
    lam = float(res.x)
    g0 = dual_function(cmdp, 0.0)[0]
    if g0 <= float(res.fun):  # the minimiser sits on the boundary λ = 0
        return 0.0, g0, n + int(res.nfev) + 1
    return lam, float(res.fun), n + int(res.nfev) + 1


def _instances(rng: np.random.Generator, quick: bool) -> list[tuple[str, TabularCMDP]]:
    out = []
    fracs = (0.3, 0.7, 1.5) if quick else (0.2, 0.5, 0.8, 1.5)
    for i, f in enumerate(fracs):
        base = garnet(15 if quick else 30, 4, d=3, n_costs=1, gamma=0.9, rng=rng)
        out.append((f"garnet{i}_frac{f}", set_binding_thresholds(base, f)))
    if not quick:
        out.append(("corridor", corridor(seed=int(rng.integers(1 << 16)))))
    return out


def check(*, quick: bool = False, seed: int = 0, out_dir: Path | None = None) -> CheckResult:
    rng = np.random.default_rng(seed)
    rows, worst_gap, worst_weak = [], 0.0, 0.0
    for name, cmdp in _instances(rng, quick):
        sol = solve_cmdp(cmdp, method="highs-ds")
        if sol.status != "optimal":
            rows.append({"instance": name, "status": sol.status})
            continue
        lam, g_min, nev = minimise_dual(cmdp)
        lp = float(sol.objective)
        gap = abs(g_min - lp) / max(1.0, abs(lp))
        grid = np.concatenate([[0.0], np.geomspace(1e-3, 10 * max(1.0, lam), 12)])
        weak = max(
            max(0.0, lp - dual_function(cmdp, float(l))[0]) / max(1.0, abs(lp)) for l in grid
        )
        worst_gap, worst_weak = max(worst_gap, gap), max(worst_weak, weak)
        rows.append(
            {
                "instance": name,
                "S": cmdp.S,
                "lp_objective": lp,
                "dual_min": g_min,
                "rel_gap": gap,
                "lambda_dual": lam,
                "lambda_lp": float(sol.multipliers[0]),
                "weak_violation": weak,
                "g_evaluations": nev,
            }
        )
    n_ok = sum(1 for r in rows if "rel_gap" in r)
    passed = n_ok == len(rows) and worst_gap <= GAP_TOL and worst_weak <= WEAK_TOL
    return CheckResult(
        claim=2,
        title="CMDP strong duality: LP = min_λ max_π L (VI inner, 1-D convex outer)",
        description=(
            f"{len(rows)} instances (Garnet, thresholds at fractions of the way from the least "
            "cost to the unconstrained cost, >1 = slack"
            + ("" if quick else "; corridor")
            + "); LP by HiGHS dual simplex; g(λ) by value iteration, minimised by bounded Brent."
        ),
        measured={
            "max_rel_gap": worst_gap,
            "max_weak_duality_violation": worst_weak,
            "instances": rows,
        },
        tolerance={
            "duality_gap": GAP_TOL,
            "weak_duality": WEAK_TOL,
            "value_iteration": VI_TOL,
            "lambda_xatol": LAMBDA_XATOL,
        },
        passed=bool(passed),
        kind=CONVENTION,
        notes=f"max relative duality gap {worst_gap:.2e}"
        if passed
        else "duality gap above tolerance (or an LP was not optimal)",
    )
