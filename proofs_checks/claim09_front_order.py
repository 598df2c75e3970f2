"""Claim 9: ``F_fixed ⊑ F_switch ⊑ F_LP`` (docs/math.md §3), with the hypervolume gaps.

On seeded Garnet CMDPs (``d = 3``: two objectives and one cost; binding threshold) and
the grid ``Z = {0, ½, 1}^3``, the three fronts come from
:func:`tabular.exact.compare.compare_fronts` (OLS with the LP as oracle). Then, independently
(own occupancy LPs through :func:`scipy.optimize.linprog`, own ``K``-step option models):

* **Dominance, exactly.** For every point ``p`` of ``F_fixed``:
  ``max t`` s.t. some feasible switching meta-policy has ``V_O ≥ p + t·1`` (LP on the
  option SMDP); ``t* ≥ −DOMINANCE_TOL`` means ``p`` is weakly dominated by ``F_switch``.
  The same for every extreme point of ``F_switch`` against the flat LP (``F_LP``).
* **Exactness of the reported fronts** (docs/math.md §3's check): for random weights ``w`` on
  the simplex, ``max_{p∈front} w·p`` equals the LP optimum for ``w`` (flat for ``F_LP``,
  option SMDP for ``F_switch``).
* **Hypervolume.** The fronts are polytopes reported by their extreme points; with two
  objectives the exact hypervolume of a polytope front is the staircase of its extreme
  points plus the triangles under the edges between consecutive ones. ``F_fixed`` is a
  finite set (its staircase). Ordering ``HV_fixed ≤ HV_switch ≤ HV_LP`` is checked on
  these exact values at the reference point of ``compare_fronts``, and they are compared
  with ``compare_fronts``' own ``hypervolume_hull`` (a Qhull computation in any dimension).
  The hypervolume indicator of the extreme points alone (``hypervolume``) is listed too — it
  is *not* monotone under ``⊑`` (many switch vertices along one LP edge add area), and
  the number of instances where it inverts the order is reported.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import linprog

from proofs_checks.base import CONVENTION, CheckResult
from smorl.pareto import hypervolume, pareto_mask
from smorl.reference import option_models as dense_option_models
from smorl.zgrid import product_grid
from tabular.exact.compare import compare_fronts
from tabular.exact.planning import canonical_option
from tabular.gridworld import garnet, set_binding_thresholds

#: t* ≥ −DOMINANCE_TOL·max(1, |p|) counts as weakly dominated.
DOMINANCE_TOL = 1e-7
#: |max_front w·p − LP(w)| relative.
SUPPORT_TOL = 1e-7
#: compare_fronts' hypervolume vs the exact 2-D value, relative to max(1, HV_LP).
LIB_HV_TOL = 1e-9
#: HV ordering may be violated by this (relative to HV_LP) from rounding.
HV_TOL = 1e-9


def _lp(
    P: np.ndarray,
    R: np.ndarray,
    mu: np.ndarray,
    gamma: float,
    k: int,
    b: float,
    obj: np.ndarray,
    p: np.ndarray | None = None,
    w: np.ndarray | None = None,
) -> float:
    """Occupancy LP: ``max t`` s.t. ``V_O ≥ p + t`` (if ``p``) or ``max w·V_O`` (if ``w``)."""
    S, A, _ = R.shape
    n = S * A
    E = np.zeros((S, n))
    E[np.repeat(np.arange(S), A), np.arange(n)] = 1.0
    flow = E - gamma * P.reshape(n, S).T
    cost = -R[:, :, k].reshape(1, n)
    RO = R[:, :, obj].reshape(n, len(obj)).T  # (|O|, n)
    if p is not None:
        A_eq = np.hstack([flow, np.zeros((S, 1))])
        A_ub = np.vstack([np.hstack([cost, [[0.0]]]), np.hstack([-RO, np.ones((len(obj), 1))])])
        b_ub = np.concatenate([[b], -p])
        c = np.zeros(n + 1)
        c[-1] = -1.0
        bounds = [(0, None)] * n + [(None, None)]
        res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=mu, bounds=bounds, method="highs")
    else:
        res = linprog(
            -(w @ RO),
            A_ub=cost,
            b_ub=[b],
            A_eq=flow,
            b_eq=mu,
            bounds=[(0, None)] * n,
            method="highs",
        )
    if res.status != 0:
        return -np.inf
    return float(-res.fun)


def hull_hypervolume_2d(points: np.ndarray, ref: np.ndarray) -> float:
    """Exact HV of the downward closure of ``conv(points)`` above ``ref`` (2 objectives).

    ``points`` are the extreme points of a polytope front: consecutive non-dominated
    extreme points (sorted by the first objective) are joined by edges of the front, so
    the area is the staircase plus ``½ Δx Δy`` per edge.
    """
    pts = np.asarray(points, float).reshape(-1, 2)
    pts = pts[np.all(pts > ref, axis=1)]
    if len(pts) == 0:
        return 0.0
    pts = pts[pareto_mask(pts)]
    pts = pts[np.argsort(pts[:, 0])]
    tri = 0.5 * np.sum(np.diff(pts[:, 0]) * -np.diff(pts[:, 1]))
    return float(hypervolume(pts, ref) + tri)


def _instances(seed: int, quick: bool):
    rng = np.random.default_rng(seed)
    specs = [(8, 1), (8, 3)] if quick else [(8, 1), (8, 3), (10, 2), (10, 5)]
    for S, K in specs:
        c = set_binding_thresholds(garnet(S, 3, d=3, n_costs=1, gamma=0.9, rng=rng), 0.5)
        yield c, K


def check(*, quick: bool = False, seed: int = 0, out_dir: Path | None = None) -> CheckResult:
    rng = np.random.default_rng([seed, 9])
    Z = product_grid(3, 3)
    rows = []
    worst_dom = worst_sup = worst_lib = 0.0
    hv_ok = True
    vertex_inversions = 0
    for cmdp, K in _instances(seed, quick):
        comp = compare_fronts(cmdp, Z, K)
        O, ref = comp.objectives, comp.reference_point
        k, b = int(cmdp.cost_dims[0]), float(cmdp.thresholds[0])
        P, R = cmdp.P_dense(), cmdp.R
        opts = []
        for z in Z:
            pi = canonical_option(cmdp, z)
            if not any(np.array_equal(pi, o) for o in opts):
                opts.append(pi)
        RK, PK = dense_option_models(R, P, cmdp.gamma, np.array(opts), K)
        Rs, Ps, gK = np.transpose(RK, (1, 0, 2)), np.transpose(PK, (1, 0, 2)), cmdp.gamma**K

        dom_fixed = min(
            (
                _lp(Ps, Rs, cmdp.mu, gK, k, b, O, p=p) / max(1.0, np.max(np.abs(p)))
                for p in comp.fixed.points
            ),
            default=np.inf,
        )
        dom_switch = min(
            (
                _lp(P, R, cmdp.mu, cmdp.gamma, k, b, O, p=p) / max(1.0, np.max(np.abs(p)))
                for p in comp.switch.points
            ),
            default=np.inf,
        )
        sup = 0.0
        for w in rng.dirichlet(np.ones(len(O)), size=4 if quick else 8):
            for pts, (PP, RR, gg) in (
                (comp.lp.points, (P, R, cmdp.gamma)),
                (comp.switch.points, (Ps, Rs, gK)),
            ):
                opt = _lp(PP, RR, cmdp.mu, gg, k, b, O, w=w)
                sup = max(sup, abs(float(np.max(pts @ w)) - opt) / max(1.0, abs(opt)))
        hv = {
            "fixed": hypervolume(comp.fixed.points, ref),
            "switch": hull_hypervolume_2d(comp.switch.points, ref),
            "lp": hull_hypervolume_2d(comp.lp.points, ref),
        }
        tol = HV_TOL * max(1.0, hv["lp"])
        ordered = hv["fixed"] <= hv["switch"] + tol and hv["switch"] <= hv["lp"] + tol
        pts_hv = {
            n: float(f.hypervolume)
            for n, f in (("fixed", comp.fixed), ("switch", comp.switch), ("lp", comp.lp))
        }
        # F_fixed is a finite set (points); F_LP and F_switch are polytopes (hull volume)
        lib_hv = {
            n: float(f.hypervolume if n == "fixed" else f.hypervolume_hull)
            for n, f in (("fixed", comp.fixed), ("switch", comp.switch), ("lp", comp.lp))
        }
        worst_lib = max(worst_lib, max(abs(lib_hv[n] - hv[n]) / max(1.0, hv["lp"]) for n in hv))
        inverted = pts_hv["switch"] > pts_hv["lp"] + tol
        hv_ok &= ordered
        vertex_inversions += int(inverted)
        worst_dom = max(worst_dom, max(0.0, -dom_fixed), max(0.0, -dom_switch))
        worst_sup = max(worst_sup, sup)
        rows.append(
            {
                "S": cmdp.S,
                "K": K,
                "n_options": comp.n_options,
                "n_points": {
                    "fixed": len(comp.fixed.points),
                    "switch": len(comp.switch.points),
                    "lp": len(comp.lp.points),
                },
                "min_t_fixed_in_switch": dom_fixed,
                "min_t_switch_in_lp": dom_switch,
                "support_rel_err": sup,
                "reference_point": ref,
                "hv_exact": hv,
                "hv_gap_switch_minus_fixed": hv["switch"] - hv["fixed"],
                "hv_gap_lp_minus_switch": hv["lp"] - hv["switch"],
                "hv_compare_fronts": lib_hv,
                "hv_extreme_points_only": pts_hv,
                "rescued_z": len(comp.rescued),
            }
        )
    sub = {
        "F_fixed ⊑ F_switch ⊑ F_LP (exact LPs)": worst_dom <= DOMINANCE_TOL,
        "fronts exact at random weights": worst_sup <= SUPPORT_TOL,
        "exact HV ordered": bool(hv_ok),
        "compare_fronts HV = exact HV": worst_lib <= LIB_HV_TOL,
    }
    passed = all(sub.values())
    gaps = [(r["hv_gap_switch_minus_fixed"], r["hv_gap_lp_minus_switch"]) for r in rows]
    return CheckResult(
        claim=9,
        title="F_fixed ⊑ F_switch ⊑ F_LP, hypervolume gaps",
        description=(
            f"{len(rows)} Garnet CMDPs (d=3: 2 objectives + 1 cost, binding b), Z={{0,½,1}}^3, "
            f"K in {[r['K'] for r in rows]}; fronts from tabular.exact.compare.compare_fronts; "
            "dominance and support checked with independent occupancy LPs; exact 2-D "
            "polytope hypervolumes at compare_fronts' reference point."
        ),
        measured={
            "sub_verdicts": sub,
            "max_dominance_violation": worst_dom,
            "max_support_rel_err": worst_sup,
            "max_rel_diff_hv_vs_compare": worst_lib,
            "extreme_point_hv_inversions": vertex_inversions,
            "instances": rows,
        },
        tolerance={
            "dominance": DOMINANCE_TOL,
            "support": SUPPORT_TOL,
            "hv": HV_TOL,
            "hv_vs_compare": LIB_HV_TOL,
        },
        passed=bool(passed),
        kind=CONVENTION,
        notes=(
            "HV gaps (switch−fixed, LP−switch): "
            + ", ".join(f"({a:.3g}, {c:.3g})" for a, c in gaps)
            + f"; compare_fronts HV vs exact {worst_lib:.1e}; HV of extreme points alone has "
            f"switch > LP in {vertex_inversions}/{len(rows)}"
        ),
    )
