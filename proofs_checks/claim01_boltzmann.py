"""Claim 1 (paper Eq. 5): the Boltzmann distribution maximises ``E_ω[J] + αH(ω)``.

For ``J ∈ R^n`` and ``α > 0`` the concave program
``max_{p ∈ Δ_n} F(p) = J·p + α H(p)`` has the unique solution ``p* = softmax(J/α)`` with
value ``α log Σ exp(J/α)`` (Gibbs variational principle). We solve the program
independently with cvxpy (exponential cone: ``H = Σ entr(p)``) for random ``J`` and
``α ∈ [1e-2, 1e2]`` and compare with :func:`smorl.boltzmann.boltzmann` /
:func:`smorl.boltzmann.soft_value`:

* ``F(softmax) ≥ F(p_cvx) − tol`` (no feasible point beats the Boltzmann distribution);
* ``|F(softmax) − α logsumexp(J/α)|`` (the closed-form value);
* ``|F(softmax) − value_cvx|`` relative (the two solutions agree);
* ``TV(softmax, p_cvx)`` reported (the solver's own accuracy limits it at tiny α).
"""

from __future__ import annotations

from pathlib import Path

import cvxpy as cp
import numpy as np

from proofs_checks.base import CONVENTION, CheckResult
from smorl.boltzmann import boltzmann, entropy, soft_value, total_variation

#: Relative gap allowed between the cvxpy optimum and the Boltzmann value.
OBJECTIVE_GAP_TOL = 1e-6
#: Closed form vs evaluating F at the softmax.
CLOSED_FORM_TOL = 1e-9
#: Solver accuracy allowed when cvxpy "beats" the softmax (it must not, beyond this).
BEAT_TOL = 1e-7


def _objective(J: np.ndarray, p: np.ndarray, alpha: float) -> float:
    return float(J @ p + alpha * entropy(p))


def _cvx_solve(J: np.ndarray, alpha: float) -> tuple[np.ndarray, float, str]:
    p = cp.Variable(J.size, nonneg=True)
    prob = cp.Problem(cp.Maximize(J @ p + alpha * cp.sum(cp.entr(p))), [cp.sum(p) == 1])
    solver = cp.CLARABEL if cp.CLARABEL in cp.installed_solvers() else cp.SCS
    prob.solve(solver=solver)
    x = np.maximum(np.asarray(p.value, float), 0.0)
    return x / x.sum(), float(prob.value), solver


def check(*, quick: bool = False, seed: int = 0, out_dir: Path | None = None) -> CheckResult:
    rng = np.random.default_rng(seed)
    sizes = (3, 16) if quick else (2, 5, 16, 81)
    alphas = np.logspace(-2, 2, 5 if quick else 9)
    worst_gap = worst_closed = worst_beat = worst_tv = 0.0
    rows = []
    solver = ""
    for n in sizes:
        J = rng.normal(scale=3.0, size=n)
        for a in alphas:
            pb = boltzmann(J, a)
            f_b = _objective(J, pb, a)
            closed = float(soft_value(J, a))
            p_c, v_c, solver = _cvx_solve(J, a)
            f_c = _objective(J, p_c, a)
            gap = abs(f_b - v_c) / max(1.0, abs(f_b))
            beat = max(0.0, f_c - f_b) / max(1.0, abs(f_b))
            tv = float(total_variation(pb, p_c))
            worst_gap = max(worst_gap, gap)
            worst_closed = max(worst_closed, abs(f_b - closed) / max(1.0, abs(closed)))
            worst_beat = max(worst_beat, beat)
            worst_tv = max(worst_tv, tv)
            rows.append({"n": n, "alpha": float(a), "F_boltzmann": f_b, "F_cvxpy": v_c, "tv": tv})
    passed = (
        worst_gap <= OBJECTIVE_GAP_TOL
        and worst_closed <= CLOSED_FORM_TOL
        and (worst_beat <= BEAT_TOL)
    )
    return CheckResult(
        claim=1,
        title="Eq. 5: Boltzmann maximises E[J] + αH",
        description=(
            f"{len(rows)} problems: random J ~ N(0, 3²) of size {list(sizes)}, α in "
            f"logspace(-2, 2, {len(alphas)}); max J·p + αH(p) on the simplex solved by cvxpy "
            f"({solver}) vs softmax(J/α) and α·logsumexp(J/α)."
        ),
        measured={
            "n_problems": len(rows),
            "max_rel_gap_cvxpy_vs_boltzmann": worst_gap,
            "max_rel_err_closed_form": worst_closed,
            "max_rel_cvxpy_excess_over_boltzmann": worst_beat,
            "max_tv_cvxpy_vs_boltzmann": worst_tv,
            "solver": solver,
        },
        tolerance={
            "objective_gap": OBJECTIVE_GAP_TOL,
            "closed_form": CLOSED_FORM_TOL,
            "cvxpy_excess": BEAT_TOL,
        },
        passed=bool(passed),
        kind=CONVENTION,
        notes=(
            f"max rel gap to cvxpy {worst_gap:.1e}, cvxpy excess {worst_beat:.1e}, "
            f"max TV {worst_tv:.1e}"
        )
        + ("" if passed else " — the softmax is not the entropy-regularised optimum"),
    )
