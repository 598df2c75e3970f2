"""Claim 10: the paper's critic target (no entropy in the backup) vs the soft backup.

docs/math.md §6 offers two fixed points for the meta-policy: **soft** (the exact optimum of
Eq. 4, one entropy bonus per decision) and **paper** (the critic of Eq. 1 carries no
entropy term; ``ω = softmax(J^ω_λ/α)`` with ``J^ω = w_λ·ψ^ω``). This check *measures* how
far apart they are on the corridor (defaults, seed 0), ``Z = {0, ½, 1}^4``, ``K = 5``,
``α = 0.02·goal_reward`` (as claim 11):

* each at its own ``λ*`` (both meet ``C = b``): ``TV(ω_soft(·|s), ω_paper(·|s))``
  (decision-occupancy weighted mean under ``ω_soft``, and max over visited states), task
  return, cost, mean entropy, ``λ*``;
* at the same ``λ`` (the soft ``λ*``): the paper fixed point's cost — how much the
  paper backup violates the constraint if the soft multiplier is used.

The soft solution is :func:`tabular.exact.meta.solve_meta`; the paper fixed point and its
``λ*`` are computed here independently (damped iteration with exact dense evaluation,
:func:`smorl.reference.paper_fixed_point`, Brent's method on ``C(ω_λ) − b``); in the
full run the paper fixed point at the soft ``λ*`` is compared with
``solve_meta(..., backup="paper", lam=λ)`` as well.

Verdict (a measurement): both fixed points converge (residuals below ``FIXED_POINT_TOL``),
both meet the constraint (``|C − b| ≤ COST_TOL·max(1, b)``), and the library's paper
fixed point agrees with ours (full run).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from proofs_checks.base import MEASUREMENT, CheckResult
from smorl.boltzmann import total_variation
from smorl.conventions import lagrangian_weights
from smorl.reference import meta_return, paper_fixed_point
from smorl.zgrid import product_grid
from tabular.exact.meta import solve_meta
from tabular.exact.options import option_models
from tabular.gridworld import corridor

K_PAPER = 5
ALPHA_PER_GOAL = 0.02
#: residual of either fixed point (soft: Bellman residual; paper: max |ω − softmax(J/α)|).
FIXED_POINT_TOL = 1e-8
#: |C − b| relative at λ*.
COST_TOL = 1e-6
#: our paper fixed point vs the library's, max |Δω|.
LIB_TOL = 1e-6
VISITED_TOL = 1e-9


def check(*, quick: bool = False, seed: int = 0, out_dir: Path | None = None) -> CheckResult:
    cmdp = corridor(seed=seed)
    Z = product_grid(3, cmdp.d)
    alpha = ALPHA_PER_GOAL * float(cmdp.extras["goal_reward"])
    models = option_models(cmdp, Z, K_PAPER)
    U, gK, k = models.n_options, models.discount, int(cmdp.cost_dims[0])
    b = float(cmdp.thresholds[0])
    PK = np.stack([models.PK(u).toarray() for u in range(U)])
    lm = np.log(models.multiplicity.astype(float))

    soft = solve_meta(cmdp, Z, K_PAPER, alpha, models=models)
    lam_soft = float(soft.lam[0])

    state = {"omega": None}

    def paper_at(lam: float):
        w = lagrangian_weights(cmdp.w_task, cmdp.cost_dims, [lam])
        om, _, res, it = paper_fixed_point(
            models.RK, PK, gK, w, alpha, lm, state["omega"], tol=FIXED_POINT_TOL * 1e-2
        )
        state["omega"] = om
        return om, res, it, meta_return(models.RK, PK, gK, cmdp.mu, om)

    om_same, res_same, _, ret_same = paper_at(lam_soft)
    lo = hi = lam_soft
    while -paper_at(hi)[3][k] > b:  # bracket the paper λ* around the soft one
        lo, hi = hi, 1.5 * hi
    while -paper_at(lo)[3][k] <= b and lo > 1e-9:
        hi, lo = lo, lo / 1.5
    lam_paper = brentq(
        lambda l: -paper_at(l)[3][k] - b, lo, hi, xtol=1e-12 * max(1.0, hi), rtol=1e-14
    )
    om_p, res_p, it_p, ret_p = paper_at(lam_paper)

    occ = soft.decision_occupancy(cmdp, models)
    vis = occ > VISITED_TOL * occ.max()
    om_soft_u = np.zeros((U, cmdp.S))
    np.add.at(om_soft_u, models.option_of_z, soft.omega.T)
    tv = total_variation(om_soft_u.T, om_p.T, axis=1)  # TV over option classes = over Z
    mult = models.multiplicity.astype(float)[:, None]

    def grid_entropy(om_u: np.ndarray) -> float:
        per_z = om_u / mult  # each grid point of a class gets an equal share
        with np.errstate(divide="ignore", invalid="ignore"):
            h = -np.sum(
                np.where(om_u > 0, om_u * np.log(np.where(om_u > 0, per_z, 1.0)), 0.0), axis=0
            )
        return float(occ @ h / occ.sum())

    lib_diff = None
    if not quick:
        lib = solve_meta(cmdp, Z, K_PAPER, alpha, backup="paper", lam=lam_soft, models=models)
        lib_u = np.zeros((U, cmdp.S))
        np.add.at(lib_u, models.option_of_z, lib.omega.T)
        lib_diff = float(np.max(np.abs(lib_u - om_same)))

    c_soft, c_paper = float(soft.costs[0]), float(-ret_p[k])
    measured = {
        "alpha": alpha,
        "K": K_PAPER,
        "threshold": b,
        "soft": {
            "lambda_star": lam_soft,
            "task": float(cmdp.w_task @ soft.values),
            "cost": c_soft,
            "H_mean": grid_entropy(om_soft_u),
            "residual": float(soft.residual),
        },
        "paper": {
            "lambda_star": float(lam_paper),
            "task": float(cmdp.w_task @ ret_p),
            "cost": c_paper,
            "H_mean": grid_entropy(om_p),
            "residual": res_p,
            "iterations": it_p,
        },
        "tv_mean": float(occ @ tv / occ.sum()),
        "tv_max_visited": float(tv[vis].max()),
        "paper_cost_at_soft_lambda": float(-ret_same[k]),
        "paper_task_at_soft_lambda": float(cmdp.w_task @ ret_same),
        "library_paper_max_abs_diff": lib_diff,
    }
    sub = {
        "fixed points converged": soft.residual <= FIXED_POINT_TOL
        and res_p <= FIXED_POINT_TOL
        and res_same <= FIXED_POINT_TOL,
        "both meet C = b": abs(c_soft - b) <= COST_TOL * max(1.0, b)
        and abs(c_paper - b) <= COST_TOL * max(1.0, b),
        "library paper fixed point agrees": lib_diff is None or lib_diff <= LIB_TOL,
    }
    measured["sub_verdicts"] = sub
    s, p = measured["soft"], measured["paper"]
    return CheckResult(
        claim=10,
        title="paper backup vs soft backup on the corridor (measured)",
        description=(
            f"corridor S={cmdp.S}, b={b:g}, Z={{0,½,1}}^4, K={K_PAPER}, α={alpha:g}; soft = "
            "tabular.exact.meta.solve_meta; paper fixed point and its λ* computed independently."
        ),
        measured=measured,
        tolerance={"fixed_point": FIXED_POINT_TOL, "cost": COST_TOL, "library": LIB_TOL},
        passed=bool(all(sub.values())),
        kind=MEASUREMENT,
        notes=(
            f"TV mean {measured['tv_mean']:.4f} (max {measured['tv_max_visited']:.3f}); "
            f"task soft {s['task']:.4f} vs paper {p['task']:.4f}; λ* {s['lambda_star']:.2f} vs "
            f"{p['lambda_star']:.2f}; H {s['H_mean']:.3f} vs {p['H_mean']:.3f}; paper at soft λ*"
            f" costs {measured['paper_cost_at_soft_lambda']:.5f} (b={b:g})"
        ),
    )
