"""``smorl tabular interventions`` — how often must the meta-policy intervene (exact).

::

    smorl tabular interventions F.npz --K 1,2,5,10 --zgrids 2,3 [--budgets 0,0.5,1,2,inf
        --budget-grid 2 --budget-K 5 [--budget-task-only] [--switch-map M.png]]
        [--objectives 0,2] --json OUT [--plot P.png]

For every grid ``N^d`` in ``--zgrids`` and every ``K``: the switching front
``F_switch(Z, K)``, its hull hypervolume as a fraction of ``F_LP``'s (one reference point
for the whole study) and its best feasible task return as a fraction of the LP optimum's;
``F_fixed(Z)`` as the floor. With ``--budgets``: the fronts ``F_switch(Z, K, B)`` of the
option SMDP with a discounted switching budget ``B`` (``inf``: none), the task optimum's
return, discounted switches and per-state switch probability (:mod:`tabular.exact.interventions`).
The budget LP has ``S·(U+1)`` states (``U`` distinct options), so keep its grid small.

JSON: ``objectives, reference_point, lp{hypervolume_hull, task_return}``,
``fixed{grid: {hypervolume_hull, hv_ratio, task_return}}``, ``period[{grid, K, n_options,
n_points, hv_hull, hv_ratio, task_return, task_ratio}]``, ``budget[{… , budget (null =
inf), switches, status, switch_probability[S], decision_occupancy[S]}]``; the budget
rows describe the least-switching task optimum. Exit 3 if the CMDP is infeasible.
``--max-calls`` (per front) and ``--time-limit`` (all fronts together): the fronts they stop
are listed in ``incomplete_fronts`` (``front, stop_reason, gap_bound``), ``status`` is
``"incomplete"`` and the exit code is 4.
"""

from __future__ import annotations

import argparse
import math
import sys

from smorl.errors import EXIT_INCOMPLETE, EXIT_INFEASIBLE, InputError
from smorl.io import write_json
from tabular.cli.common import (
    add_cmdp_argument,
    add_limit_arguments,
    add_objectives_argument,
    add_tol_argument,
    load,
    resolve_objectives,
)


def _ints(text: str, name: str, lo: int = 1) -> list[int]:
    try:
        vals = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise InputError(f"expected comma-separated integers, got {text!r}", name,
                         "argument") from None
    if not vals or min(vals) < lo or len(set(vals)) != len(vals):
        raise InputError(f"expected distinct integers >= {lo}, got {text!r}", name, "argument")
    return vals


def _budgets(text: str | None) -> list[float]:
    if not text:
        return []
    out = []
    for t in text.split(","):
        t = t.strip()
        try:
            v = math.inf if t in ("inf", "none") else float(t)
        except ValueError:
            raise InputError(f"not a number: {t!r}", "--budgets", "argument") from None
        if not (v >= 0) or math.isnan(v):
            raise InputError(f"budgets must be >= 0 (or inf), got {t!r}", "--budgets",
                             "argument")
        out.append(v)
    return sorted(set(out))


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_cmdp_argument(p)
    p.add_argument("--K", required=True, metavar="K1,K2,...", help="option lengths")
    p.add_argument("--zgrids", default="2", metavar="N1,N2",
                   help="product grids N^d to compare (default 2)")
    p.add_argument("--budgets", metavar="B1,B2,...",
                   help="discounted switching budgets (inf = none) for the budget study")
    p.add_argument("--budget-grid", type=int, metavar="N",
                   help="grid of the budget study (default: the first of --zgrids)")
    p.add_argument("--budget-K", type=int, metavar="K",
                   help="K of the budget study (default: the largest of --K)")
    p.add_argument("--budget-task-only", action="store_true",
                   help="per budget, solve only the task optimum (return, switches, switch "
                        "map), not the front: one LP per budget (the fronts are the slow part "
                        "on large option SMDPs); the budget rows' front fields are null")
    add_objectives_argument(p)
    add_tol_argument(p)
    add_limit_arguments(p)
    p.add_argument("--json", required=True, metavar="OUT", help="output JSON (written atomically)")
    p.add_argument("--plot", metavar="P.png", help="fractions of F_LP against K and against B")
    p.add_argument("--switch-map", metavar="P.png",
                   help="gridworld CMDPs: where the task optimum switches, one panel per "
                        "budget and heading (needs --budgets)")


def run(args: argparse.Namespace) -> int:
    cmdp = load(args)
    Ks = _ints(args.K, "--K")
    grids_n = _ints(args.zgrids, "--zgrids", lo=2)
    for n in grids_n:
        if n ** cmdp.d > 10_000:
            raise InputError(f"{n}^{cmdp.d} grid points is too many (max 10000)", "--zgrids",
                             "argument")
    budgets = _budgets(args.budgets)
    bgrid = args.budget_grid or grids_n[0]
    if bgrid not in grids_n:
        grids_n.append(bgrid)
    bK = args.budget_K or max(Ks)
    if bK < 1:
        raise InputError(f"must be >= 1, got {bK}", "--budget-K", "argument")
    if args.switch_map and not budgets:
        raise InputError("needs --budgets", "--switch-map", "argument")
    if args.switch_map and "layout" not in cmdp.extras:
        raise InputError("the CMDP has no gridworld layout to draw the map on",
                         "--switch-map", "argument")
    obj = resolve_objectives(args.objectives, cmdp)
    from smorl.zgrid import product_grid
    from tabular.exact.lp import solve_cmdp

    base = solve_cmdp(cmdp) if cmdp.m else None
    if base is not None and base.status != "optimal":
        write_json(args.json, {"status": "infeasible", "min_cost": base.min_cost})
        print("infeasible: no policy meets the constraints", file=sys.stderr)
        return EXIT_INFEASIBLE
    from tabular.exact.interventions import interventions

    grids = {f"{n}^{cmdp.d}": product_grid(n, cmdp.d) for n in grids_n}
    res = interventions(cmdp, grids, Ks, budgets, budget_grid=f"{bgrid}^{cmdp.d}",
                        budget_K=bK, objectives=obj, tol=args.tol,
                        budget_fronts=not args.budget_task_only, max_calls=args.max_calls,
                        time_limit=args.time_limit)
    out = res.to_json()
    out["objective_names"] = [cmdp.reward_names[i] for i in obj]
    if args.plot:
        from tabular.plots.meta import plot_interventions

        plot_interventions(cmdp, res, args.plot)
    if args.switch_map:
        from tabular.plots.meta import plot_switch_map

        plot_switch_map(cmdp, res, args.switch_map)
    write_json(args.json, out)
    print(f"F_LP hull hypervolume {res.lp_hv:.6g}, task return {res.lp_task:.6g}")
    print(f"{'grid':>6} {'K':>3} {'options':>7} {'points':>6} {'HV ratio':>9} {'task ratio':>10}")
    for g, (_, ratio, tr) in res.fixed.items():
        print(f"{g:>6} {'fix':>3} {'':>7} {'':>6} {ratio:>9.4f} "
              f"{(tr / res.lp_task if res.lp_task > 0 else float('nan')):>10.4f}")
    for r in res.period:
        print(f"{r.grid:>6} {r.K:>3} {r.n_options:>7} {r.n_points:>6} {r.hv_ratio:>9.4f} "
              f"{r.task_ratio:>10.4f}")
    for r in res.budget:
        print(f"budget {r.budget:>6g} ({r.grid}, K={r.K}): HV ratio {r.hv_ratio:.4f}, task "
              f"ratio {r.task_ratio:.4f}, discounted switches {r.switches:.3f}")
    if res.incomplete:
        bits = "; ".join(f"{f['front']}: stopped at {f['stop_reason']}, gap ≤ "
                         f"{f['gap_bound']:.3g}" for f in res.incomplete)
        print(f"smorl tabular interventions: incomplete (not exact) — {bits} (relative to each "
              "objective's range); raise --max-calls/--time-limit", file=sys.stderr)
        return EXIT_INCOMPLETE
    return 0
