"""``smorl tabular meta`` — the exact Boltzmann meta-policy over a z grid, with λ*.

The objective and fixed points are those of docs/math.md §6.

JSON (docs/formats.md): ``backup, z[nz][d], omega[S][nz], lambda[m], values[d], costs[m],
entropy[S], residual`` plus ``status, message, alpha, K, thresholds, reward_names,
option_of_z, iterations, lambda_evaluations`` and, for ``--zgrid``, ``log_cell_volume``
(``entropy + log_cell_volume`` approximates a continuous meta-policy's differential
entropy). ``--psi`` adds the vector critic ``psi[S][nz][d]``. Exit 3 when no λ reaches b:
the JSON then has ``"status": "infeasible"`` and ``min_cost``, the least cost of any
switching policy over these options. ``--max-iter`` (backups per solve) and
``--time-limit`` (seconds for the λ search): a solve that ends above its tolerance, or a
search stopped by the clock, writes ``"status": "incomplete"`` with ``stop_reason``,
``value_error_bound`` (soft: ``residual/(1−γ^K)``) and ``cost_gap`` (``max |C − b|``) and
exits 4.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from smorl.errors import EXIT_INCOMPLETE, EXIT_INFEASIBLE, InputError
from smorl.io import write_json
from smorl.zgrid import product_grid_cell_volume
from tabular.cli.common import (
    add_cmdp_argument,
    add_z_arguments,
    load,
    load_z,
    positive_float,
    positive_int,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_cmdp_argument(p)
    p.add_argument("--K", type=positive_int("--K"), required=True,
                   help="steps per option (the meta-policy decides every K steps)")
    p.add_argument("--alpha", type=positive_float("--alpha"), required=True,
                   help="entropy temperature α > 0 (stable from 1e-3 to 1e3)")
    add_z_arguments(p)
    p.add_argument("--backup", choices=("soft", "paper"), default="soft",
                   help="soft: exact optimum of Eq. 4 (default); paper: damped fixed point "
                        "ω = softmax(J^ω/α) with the entropy-free critic of Eq. 1")
    p.add_argument("--lambda", dest="lam", metavar="l1,...,lm",
                   help="fixed multipliers instead of searching λ*")
    p.add_argument("--max-iter", type=positive_int("--max-iter"), metavar="N",
                   help="backups per solve (default 100000 soft, 2000 paper); a solve that "
                        "stops above its tolerance makes the result 'incomplete' (exit 4)")
    p.add_argument("--time-limit", type=positive_float("--time-limit"), metavar="SECONDS",
                   help="seconds for the λ search (default: no limit); when it runs out the "
                        "closest λ so far is written as 'incomplete' (exit 4)")
    p.add_argument("--psi", action="store_true", help="also write the vector critic psi[S][nz][d]")
    p.add_argument("--json", required=True, metavar="OUT", help="output JSON (written atomically)")
    p.add_argument("--plot", metavar="P.png",
                   help="gridworld entropy/most-likely-z map and z marginals (corridor files)")
    p.add_argument("--sweep-plot", metavar="P.png",
                   help="also sweep α (12 values, 0.01–30) and plot entropy, cost and λ* against α")


def run(args: argparse.Namespace) -> int:
    cmdp = load(args)
    Z = load_z(args, cmdp.d)
    lam = None
    if args.lam is not None:
        from tabular.cli.common import parse_floats

        lam = parse_floats(args.lam, "--lambda", cmdp.m)
        if np.any(lam < 0):
            raise InputError(f"must be >= 0, got {lam.tolist()}", "--lambda", "argument")
    from tabular.exact.meta import solve_meta
    from tabular.exact.options import option_models

    models = option_models(cmdp, Z, args.K)
    sol = solve_meta(cmdp, Z, args.K, args.alpha, backup=args.backup, lam=lam, models=models,
                     max_iter=args.max_iter, time_limit=args.time_limit)
    out = {
        "status": sol.status,
        "message": sol.message,
        "backup": sol.backup,
        "alpha": sol.alpha,
        "K": sol.K,
        "z": sol.z,
        "omega": sol.omega,
        "lambda": sol.lam,
        "values": sol.values,
        "costs": sol.costs,
        "entropy": sol.entropy,
        "residual": sol.residual,
        "thresholds": cmdp.thresholds,
        "reward_names": list(cmdp.reward_names),
        "option_of_z": sol.option_of_z,
        "n_options": models.n_options,
        "iterations": sol.iterations,
        "lambda_evaluations": sol.lambda_evaluations,
        "stop_reason": sol.stop_reason,
        "value_error_bound": sol.value_error_bound,
        "cost_gap": sol.cost_gap,
        "max_iter": args.max_iter,
        "time_limit": args.time_limit,
    }
    if args.zgrid is not None:
        out["log_cell_volume"] = float(np.log(product_grid_cell_volume(args.zgrid, cmdp.d)))
    if args.psi:
        out["psi"] = sol.psi
    if sol.min_cost is not None:
        out["min_cost"] = sol.min_cost
    if sol.status != "infeasible" and (args.plot or args.sweep_plot):
        from tabular.plots import meta as meta_plots

        if args.plot:
            if "layout" in cmdp.extras:
                meta_plots.plot_meta_policy(cmdp, sol, args.plot)
            else:
                print("smorl tabular meta: --plot needs a gridworld layout; skipped",
                      file=sys.stderr)
        if args.sweep_plot:
            meta_plots.plot_alpha_sweep(cmdp, Z, args.K, args.sweep_plot, backup=args.backup)
    write_json(args.json, out)
    occ_h = float(np.dot(cmdp.mu, sol.entropy))
    print(
        f"{sol.backup} meta-policy, K={sol.K}, α={sol.alpha:g}, {models.nz} z "
        f"({models.n_options} distinct options): status {sol.status}, "
        f"λ = {np.round(sol.lam, 6).tolist()}, costs {np.round(sol.costs, 6).tolist()} "
        f"(b = {cmdp.thresholds.tolist()}), task {cmdp.w_task @ sol.values:.6g}, "
        f"entropy at μ {occ_h:.4g} nats, residual {sol.residual:.2g}",
        file=sys.stderr,
    )
    if sol.status == "infeasible":
        print(
            f"infeasible: the least cost of any switching policy over these options is "
            f"{sol.min_cost.tolist()} > b = {cmdp.thresholds.tolist()}",
            file=sys.stderr,
        )
        return EXIT_INFEASIBLE
    if sol.status == "incomplete":
        verr = (f"value error ≤ {sol.value_error_bound:.3g}, "
                if np.isfinite(sol.value_error_bound) else "")
        print(f"smorl tabular meta: incomplete (not the exact meta-policy) — {sol.stop_reason}; "
              f"{verr}|C − b| = {sol.cost_gap:.3g}; raise --max-iter/--time-limit",
              file=sys.stderr)
        return EXIT_INCOMPLETE
    return 0
