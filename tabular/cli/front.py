"""``smorl tabular front`` — the exact feasible Pareto front by its extreme points.

The front is that of docs/math.md §3.

JSON: ``objectives[k], points[n][k], reference_point[k], hypervolume`` (+ ``objective_names``,
``n_oracle_calls``, ``n_certified``, ``oracle``, ``tol``, ``status``). The reference point
defaults to :func:`smorl.pareto.default_reference_point` of the front (10% of the range below
the worst point per objective); ``--reference`` overrides it.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from smorl.errors import EXIT_INFEASIBLE
from smorl.io import write_json
from smorl.pareto import default_reference_point, hypervolume
from tabular.cli.common import (
    add_cmdp_argument,
    add_tol_argument,
    load,
    parse_floats,
    resolve_objectives,
)

#: At most this many front points are printed as a table (all are in the JSON).
MAX_ROWS = 20


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_cmdp_argument(p)
    p.add_argument(
        "--objectives",
        metavar="i,j,...",
        help="reward dimensions of the front (default: every non-cost dimension)",
    )
    p.add_argument(
        "--unconstrained",
        action="store_true",
        help="the unconstrained front (default objectives: all dimensions)",
    )
    p.add_argument("--reference", metavar="r1,...,rk", help="hypervolume reference point")
    add_tol_argument(p)
    p.add_argument("--json", required=True, metavar="OUT", help="output JSON (written atomically)")
    p.add_argument("--plot", metavar="P.png", help="2-D projections and a 3-D view of the front")


def run(args: argparse.Namespace) -> int:
    cmdp = load(args)
    objectives = resolve_objectives(
        args.objectives, cmdp, np.arange(cmdp.d) if args.unconstrained else None
    )
    ref = parse_floats(args.reference, "--reference", objectives.size)
    from tabular.exact.fronts import lp_front

    res = lp_front(
        cmdp,
        objectives=objectives,
        unconstrained=args.unconstrained,
        progress=sys.stderr.isatty(),
        return_policies=False,
        tol=args.tol,
    )
    names = [cmdp.reward_names[i] for i in objectives]
    out: dict = {
        "status": res.status,
        "objectives": objectives,
        "objective_names": names,
        "tol": args.tol,
    }
    if res.status != "optimal":
        from tabular.exact.lp import solve_cmdp

        out.update(
            points=[],
            reference_point=ref if ref is not None else [],
            hypervolume=0.0,
            min_cost=solve_cmdp(cmdp).min_cost,
        )
        write_json(args.json, out)
        print(
            f"infeasible: least achievable cost {out['min_cost'].tolist()} > "
            f"b = {cmdp.thresholds.tolist()}",
            file=sys.stderr,
        )
        return EXIT_INFEASIBLE
    if ref is None:
        ref = default_reference_point(res.points)
    hv = hypervolume(res.points, ref)
    out.update(
        points=res.points,
        reference_point=ref,
        hypervolume=hv,
        n_oracle_calls=res.n_oracle_calls,
        n_certified=res.n_certified,
        oracle=res.oracle,
    )
    if args.plot:
        from tabular.plots.fronts import plot_fronts

        kind = (
            "unconstrained"
            if args.unconstrained or cmdp.m == 0
            else f"feasible (b = {cmdp.thresholds.tolist()})"
        )
        plot_fronts(
            {"LP": res.points},
            names,
            args.plot,
            reference_point=ref,
            title=f"{kind} Pareto front: {len(res.points)} extreme points, HV = {hv:.4g}",
        )
    write_json(args.json, out)
    print(
        f"{len(res.points)} extreme points ({res.n_oracle_calls} {res.oracle} oracle calls, "
        f"{res.n_certified} corners certified without one), hypervolume {hv:.6g}",
        file=sys.stderr,
    )
    header = " ".join(f"{n:>12s}" for n in names)
    print(header)
    shown = res.points if len(res.points) <= MAX_ROWS else res.points[:MAX_ROWS]
    for p in shown:
        print(" ".join(f"{v:12.5g}" for v in p))
    if len(res.points) > MAX_ROWS:
        print(f"... {len(res.points) - MAX_ROWS} more points in {args.json}")
    return 0
