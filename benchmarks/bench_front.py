"""Exact fronts: LP calls needed by Optimistic Linear Support vs extreme points found.

    python -m benchmarks.bench_front [--objectives 0,2 0,1,2] [--no-random]

On the default corridor (``tabular.gridworld.corridor()``, constrained ``F_LP``). For each
objective set: extreme points of the front, LP calls, calls per point, wall time, and —
as the baseline in the same run — how many of those extreme points the same number of
*random* simplex weights finds (random weights are not exact: they miss vertices).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tabular.fronts import lp_front
from tabular.gridworld import corridor
from tabular.lp import WeightedLP


def random_weight_hits(cmdp, O, n_calls, exact_points, rng) -> int:
    """Extreme points hit by ``n_calls`` Dirichlet(1) weights through the same LP oracle."""
    oracle = WeightedLP(cmdp)
    scale = np.maximum(1.0, np.abs(exact_points).max(axis=0))
    hit = np.zeros(len(exact_points), dtype=bool)
    for wk in rng.dirichlet(np.ones(len(O)), size=n_calls):
        w = np.zeros(cmdp.d)
        w[O] = wk
        p = oracle.solve(w).values[O]
        d = np.max(np.abs(exact_points - p) / scale, axis=1)
        hit[np.argmin(d)] |= d.min() <= 1e-7
    return int(hit.sum())


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--objectives",
        nargs="*",
        default=["0,2", "1,2", "0,1,2"],
        help="objective index sets, comma-separated",
    )
    ap.add_argument("--no-random", action="store_true", help="skip the random-weight baseline")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    cmdp = corridor()
    rng = np.random.default_rng(args.seed)
    print(f"corridor: S={cmdp.S} A={cmdp.A} gamma={cmdp.gamma} b={cmdp.thresholds}")
    print(
        f"{'objectives':>11} {'points':>7} {'LP calls':>9} {'calls/pt':>9} {'time s':>8} "
        f"{'random-w hits':>14}"
    )
    for spec in args.objectives:
        O = [int(i) for i in spec.split(",")]
        t = time.perf_counter()
        f = lp_front(cmdp, O)
        dt = time.perf_counter() - t
        n, c = len(f.points), f.n_oracle_calls
        hits = "-" if args.no_random else f"{random_weight_hits(cmdp, O, c, f.points, rng)}/{n}"
        print(f"{spec:>11} {n:>7} {c:>9} {c / n:>9.2f} {dt:>8.1f} {hits:>14}", flush=True)


if __name__ == "__main__":
    main()
