"""``smorl tabular solve`` — the exact CMDP optimum by the occupancy LP (docs/math.md §2).

JSON: ``status, objective, values[d], costs[m], multipliers[m], policy[S][A]`` (+ ``min_cost``
when infeasible, ``method``, ``solve_time``). Exit 3 when the constraint is infeasible.
"""

from __future__ import annotations

import argparse
import sys

from smorl.errors import EXIT_INFEASIBLE
from smorl.io import write_json
from tabular.cli.common import add_cmdp_argument, load, parse_floats


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_cmdp_argument(p)
    p.add_argument(
        "--w", metavar="w1,...,wd", help="objective weights (default: the file's w_task)"
    )
    p.add_argument("--unconstrained", action="store_true", help="ignore the cost constraints")
    p.add_argument("--json", required=True, metavar="OUT", help="output JSON (written atomically)")
    p.add_argument("--plot", metavar="P.png", help="draw the policy and occupancy (gridworlds)")


def run(args: argparse.Namespace) -> int:
    cmdp = load(args)
    w = parse_floats(args.w, "--w", cmdp.d)
    from tabular.exact.lp import solve_cmdp

    sol = solve_cmdp(cmdp, w=w, unconstrained=args.unconstrained)
    out = {
        "status": sol.status,
        "objective": sol.objective,
        "values": sol.values,
        "costs": sol.costs,
        "multipliers": sol.multipliers,
        "policy": sol.policy,
        "method": sol.method,
        "solve_time": sol.solve_time,
        "reward_names": list(cmdp.reward_names),
        "thresholds": cmdp.thresholds,
    }
    if sol.status == "infeasible":
        out["min_cost"] = sol.min_cost
    if args.plot and sol.status == "optimal":
        if "layout" in cmdp.extras:
            from tabular.plots.fronts import plot_corridor_policy

            plot_corridor_policy(
                cmdp,
                sol.policy,
                sol.occupancy,
                args.plot,
                title=f"CMDP optimum (b = {cmdp.thresholds.tolist()})",
            )
        else:
            print("smorl tabular solve: --plot needs a gridworld layout; skipped", file=sys.stderr)
    write_json(args.json, out)
    names = cmdp.reward_names
    print(
        f"status {sol.status}  objective {sol.objective:.6g}  "
        f"({sol.method}, {sol.solve_time:.3f} s)",
        file=sys.stderr,
    )
    if sol.status == "optimal":
        print(
            "values  " + "  ".join(f"{n}={v:.4g}" for n, v in zip(names, sol.values)),
            file=sys.stderr,
        )
        if cmdp.m:
            print(
                f"costs {sol.costs.tolist()} (b = {cmdp.thresholds.tolist()}), "
                f"multipliers {sol.multipliers.tolist()}",
                file=sys.stderr,
            )
        return 0
    print(
        f"infeasible: the least achievable cost is {sol.min_cost.tolist()} "
        f"> b = {cmdp.thresholds.tolist()}",
        file=sys.stderr,
    )
    return EXIT_INFEASIBLE
