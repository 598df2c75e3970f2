"""``smorl tabular compare`` — fronts of the LP, fixed and switching scalarizations.

The fronts are those of docs/math.md §3.

JSON (docs/formats.md): ``lp, fixed, switch``, each ``{points, hypervolume}``, and one shared
``reference_point``; plus ``objectives, objective_names, K, n_options, rescued`` (grid
points whose fixed policy violates the constraint yet which the task-optimal feasible
switching meta-policy uses: ``index, z, fixed_cost, switch_share``) and
``switch_optimum``. Exit 3 if the CMDP itself is infeasible (JSON with ``min_cost``).
``--max-calls`` (per LP front) and ``--time-limit`` (both fronts together): a front they
stop has ``"status": "incomplete"`` with its ``gap_bound``, so has the whole JSON, and the
exit code is 4.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from smorl.errors import EXIT_INCOMPLETE, EXIT_INFEASIBLE
from smorl.io import write_json
from tabular.cli.common import (
    add_cmdp_argument,
    add_limit_arguments,
    add_objectives_argument,
    add_tol_argument,
    add_z_arguments,
    load,
    load_z,
    positive_int,
    report_incomplete,
    resolve_objectives,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_cmdp_argument(p)
    p.add_argument("--K", type=positive_int("--K"), required=True, help="steps per option")
    add_z_arguments(p)
    add_objectives_argument(p)
    add_tol_argument(p)
    add_limit_arguments(p, "LP front")
    p.add_argument("--json", required=True, metavar="OUT", help="output JSON (written atomically)")
    p.add_argument("--plot", metavar="P.png", help="the three fronts overlaid in 2-D projections")


def run(args: argparse.Namespace) -> int:
    cmdp = load(args)
    Z = load_z(args, cmdp.d)
    obj = resolve_objectives(args.objectives, cmdp)
    from tabular.exact.compare import compare_fronts

    res = compare_fronts(cmdp, Z, args.K, objectives=obj, tol=args.tol,
                         max_calls=args.max_calls, time_limit=args.time_limit)
    out = res.to_json(Z, cmdp.thresholds)
    out["tol"] = args.tol
    out["objective_names"] = [cmdp.reward_names[i] for i in obj]
    if res.status == "infeasible":
        from tabular.exact.lp import solve_cmdp

        out["status"] = "infeasible"
        out["min_cost"] = solve_cmdp(cmdp).min_cost
        write_json(args.json, out)
        print(f"infeasible: least achievable cost {np.asarray(out['min_cost']).tolist()} > "
              f"b = {cmdp.thresholds.tolist()}", file=sys.stderr)
        return EXIT_INFEASIBLE
    out["status"] = res.status
    if args.plot:
        from tabular.plots.meta import plot_compare

        plot_compare(cmdp, res, args.plot)
    write_json(args.json, out)
    print(f"K={res.K}, {len(Z)} z ({res.n_options} distinct options); reference point "
          f"{np.round(res.reference_point, 4).tolist()}", file=sys.stderr)
    for name in ("lp", "fixed", "switch"):
        f = getattr(res, name)
        print(f"  {name:6s} {len(f.points):4d} extreme points  hypervolume {f.hypervolume:.6g}"
              f"  (of the hull: {f.hypervolume_hull:.6g})", file=sys.stderr)
    print(f"  rescued z (infeasible as fixed, used by the switching optimum): "
          f"{len(res.rescued)}", file=sys.stderr)
    if res.status == "incomplete":
        report_incomplete("compare", [("F_LP", res.lp), ("F_switch", res.switch)])
        return EXIT_INCOMPLETE
    return 0
