"""Switching-budget fronts on the default corridor: the nested Lagrangian, fast vs plain.

    python -m benchmarks.bench_interventions [--budget 0.25] [--tol 1e-6] [--no-baseline]
                                             [--study]

The budget SMDP of ``tabular.exact.interventions`` for the default corridor
(``tabular.gridworld.corridor()``, 2^4 grid, K = 5: 2 280 states, 31 920 columns,
1.1 M nonzeros; HiGHS did not finish one budget's task LP in 10 minutes). One budget's
front in (goal, energy) by ``lp_front`` with

* ``fast``: :class:`tabular.exact.lagrangian.NestedLagrangian` as shipped (column
  generation over the known policies, warm outer bracket, value-iteration start,
  low-rank solves, the repeated-rows product), and, as the baseline in the same run,
* ``plain``: the same class with all of those off — the nested Eisner–Severance search
  of both multipliers, every policy iteration from the bracket's policy, every new
  policy factorised (the per-channel value cache stays on: it cannot be turned off).

Per row: seconds, queries, extreme points, inner solves, LU factorisations, low-rank
solves, new policies; then the ratio and the largest support-function gap between the
two fronts (objectives rescaled to unit range; both are ``tol``-fronts, so it is at most
about ``tol``). ``--study`` also times the whole ``interventions`` study the docs report
(K = 1, 2, 5, 10 on the 2^4 and 3^4 grids, six budgets with their fronts).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _budget_smdp(budget: float):
    from smorl.zgrid import product_grid
    from tabular.exact.interventions import switching_budget_cmdp
    from tabular.exact.options import option_models
    from tabular.gridworld import corridor

    cmdp = corridor()
    models = option_models(cmdp, product_grid(2, cmdp.d), 5)
    aug = switching_budget_cmdp(cmdp, models)
    return cmdp, aug.with_thresholds(np.concatenate([cmdp.thresholds, [budget]]))


def _front(aug, tol: float, plain: bool):
    import tabular.exact.lagrangian as lag
    from tabular.exact.fronts import lp_front

    saved = lag.ORACLE_SWEEPS
    try:
        if plain:
            lag.ORACLE_SWEEPS = 0
        solver = lag.NestedLagrangian(aug)
        if plain:
            solver.column_generation = False
            solver.warm = False
            solver.inner.solver.woodbury_max = 0
            solver.inner.solver._rep = None
        lag.STATS.update(lu=0, lu_time=0.0, gmres=0, woodbury=0)
        t = time.perf_counter()
        f = lp_front(aug, objectives=[0, 2], return_policies=False, tol=tol, oracle=solver)
        dt = time.perf_counter() - t
    finally:
        lag.ORACLE_SWEEPS = saved
    row = {"s": dt, "queries": solver.n_calls, "points": len(f.points),
           "inner": solver.n_inner, "lu": lag.STATS["lu"], "lowrank": lag.STATS["woodbury"],
           "policies": solver.inner._n_added}
    return f.points, row


def _support_gap(a: np.ndarray, b: np.ndarray, n: int = 20001) -> float:
    lo = np.minimum(a.min(0), b.min(0))
    scale = np.maximum(a.max(0), b.max(0)) - lo
    scale = np.where(scale > 0, scale, 1.0)
    t = np.linspace(0, 1, n)
    W = np.stack([t, 1 - t], axis=1)
    ga = (((a - lo) / scale) @ W.T).max(axis=0)
    gb = (((b - lo) / scale) @ W.T).max(axis=0)
    return float(np.max(np.abs(ga - gb)))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=0.25)
    ap.add_argument("--tol", type=float, default=1e-6)
    ap.add_argument("--no-baseline", action="store_true", help="skip the plain search")
    ap.add_argument("--study", action="store_true", help="also time the whole study")
    args = ap.parse_args(argv)

    cmdp, aug = _budget_smdp(args.budget)
    print(f"budget SMDP: S = {aug.S}, columns = {aug.S * aug.A}, nnz = {aug.P.nnz}; "
          f"B = {args.budget}, tol = {args.tol}")
    runs = [("fast", False)] + ([] if args.no_baseline else [("plain", True)])
    out = {}
    print(f"{'oracle':>6} {'s':>7} {'queries':>7} {'points':>6} {'inner':>6} {'LUs':>6} "
          f"{'low-rank':>8} {'policies':>8}")
    for name, plain in runs:
        pts, row = _front(aug, args.tol, plain)
        out[name] = (pts, row)
        print(f"{name:>6} {row['s']:7.1f} {row['queries']:7d} {row['points']:6d} "
              f"{row['inner']:6d} {row['lu']:6d} {row['lowrank']:8d} {row['policies']:8d}",
              flush=True)
    if "plain" in out:
        ratio = out["plain"][1]["s"] / out["fast"][1]["s"]
        gap = _support_gap(out["fast"][0], out["plain"][0])
        print(f"speed-up {ratio:.1f}x; largest support-function gap {gap:.2e} (unit range)")
    if args.study:
        from smorl.zgrid import product_grid
        from tabular.exact.interventions import interventions

        grids = {f"{n}^{cmdp.d}": product_grid(n, cmdp.d) for n in (2, 3)}
        t = time.perf_counter()
        res = interventions(cmdp, grids, [1, 2, 5, 10], [0, 0.1, 0.25, 0.5, 1, np.inf],
                            budget_grid=f"2^{cmdp.d}", budget_K=5, objectives=[0, 2],
                            tol=args.tol)
        dt = time.perf_counter() - t
        ratios = ", ".join(f"{r.budget:g}: {r.hv_ratio:.3f}" for r in res.budget)
        print(f"whole study (8 period rows, 6 budget fronts): {dt:.0f} s; "
              f"budget HV ratios {ratios}")


if __name__ == "__main__":
    main()
