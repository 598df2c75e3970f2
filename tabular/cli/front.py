"""``smorl tabular front`` — the exact feasible Pareto front by its extreme points.

The front is that of docs/math.md §3.

JSON: ``objectives[k], points[n][k], reference_point[k], hypervolume`` (+ ``objective_names``,
``n_oracle_calls``, ``n_certified``, ``n_corners``, ``oracle``, ``tol``, ``status``,
``gap_bound``, ``objective_range``, ``stop_reason``, ``seconds``; with ``--env`` an
``environment`` block: ``deterministic_front`` (deterministic envs, or a note why not),
``stated_front`` (the env's ``pareto_front(γ)``), their distances to ours and
``matches_stated_front``). The reference point
defaults to :func:`smorl.pareto.default_reference_point` of the front (10% of the range below
the worst point per objective); ``--reference`` overrides it.

``status`` is ``"optimal"`` (the exact front, exit 0), ``"incomplete"`` (``--max-calls`` or
``--time-limit`` stopped it: the points are exact achievable extreme points of an inner
approximation, ``gap_bound`` bounds what is missing; exit 4) or ``"infeasible"`` (exit 3).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from smorl.errors import EXIT_INCOMPLETE, EXIT_INFEASIBLE
from smorl.io import write_json
from smorl.pareto import default_reference_point, hypervolume
from tabular.cli.common import (
    add_cmdp_argument,
    add_limit_arguments,
    add_tol_argument,
    load,
    parse_floats,
    report_incomplete,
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
    add_limit_arguments(p)
    p.add_argument("--json", required=True, metavar="OUT", help="output JSON (written atomically)")
    p.add_argument("--plot", metavar="P.png", help="2-D projections and a 3-D view of the front")


def run(args: argparse.Namespace) -> int:
    cmdp = load(args)
    objectives = resolve_objectives(
        args.objectives, cmdp, np.arange(cmdp.d) if args.unconstrained else None
    )
    ref = parse_floats(args.reference, "--reference", objectives.size)
    from tabular.exact.fronts import lp_front

    t0 = time.perf_counter()
    res = lp_front(
        cmdp,
        objectives=objectives,
        unconstrained=args.unconstrained,
        progress=sys.stderr.isatty(),
        return_policies=False,
        tol=args.tol,
        max_calls=args.max_calls,
        time_limit=args.time_limit,
    )
    seconds = time.perf_counter() - t0
    names = [cmdp.reward_names[i] for i in objectives]
    out: dict = {
        "status": res.status,
        "objectives": objectives,
        "objective_names": names,
        "tol": args.tol,
    }
    if res.status == "infeasible":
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
        n_corners=res.n_corners,
        oracle=res.oracle,
        gap_bound=res.gap_bound,
        objective_range=res.objective_range,
        stop_reason=res.stop_reason,
        seconds=seconds,
        max_calls=args.max_calls,
        time_limit=args.time_limit,
    )
    if args.plot:
        from tabular.plots.fronts import plot_fronts

        kind = ("incomplete " if res.status == "incomplete" else "") + (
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
    if getattr(args, "env", None):
        from tabular.mo_gym import env_front_report, parse_env_kwargs, parse_env_spec

        out["environment"] = env_front_report(
            parse_env_spec(args.env), parse_env_kwargs(args.env_kwargs), args.gamma,
            res.points)
    write_json(args.json, out)
    env_rep = out.get("environment")
    if env_rep is not None and env_rep.get("matches_stated_front") is not None:
        verdict = "matches" if env_rep["matches_stated_front"] else "does NOT match"
        print(f"{args.env}: our front {verdict} the env's pareto_front(γ) "
              f"(convex parts {env_rep['ccs_vs_stated_convex_part']:.2g} apart)",
              file=sys.stderr)
    if res.status == "incomplete":
        report_incomplete("front", [("front", res)])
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
    return EXIT_INCOMPLETE if res.status == "incomplete" else 0
