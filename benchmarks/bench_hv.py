"""Hypervolume: moocore vs this package's slicing code, on the same point sets.

    python -m benchmarks.bench_hv [--sizes 3:1000 4:1000] [--seed 0] [--oracle-limit 600]

Points: ``n`` draws on the positive orthant of the unit sphere in ``k`` objectives (all
mutually non-dominated, the hard case), reference ``−0.1``. For each set: wall seconds of
:func:`smorl.pareto.hypervolume` (moocore) and :func:`smorl.pareto.hypervolume_slicing`
(the exact slicing code the package used before, kept as the test oracle), their ratio,
the relative difference, and the hull hypervolume of :func:`tabular.exact.compare.hull_hypervolume`
(Qhull on the pruned corners) with its time. The slicing code is skipped above
``--oracle-limit`` estimated seconds (it grows like ``n^(k−1)``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from smorl.pareto import hypervolume, hypervolume_slicing
from tabular.exact.compare import hull_hypervolume


def sphere_points(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    x = np.abs(rng.normal(size=(n, k)))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def timed(fn, *args, repeat: int = 1):
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - t)
    return out, best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", nargs="*", default=["3:1000", "4:1000"], help="k:n pairs")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--oracle-limit", type=float, default=600.0,
                    help="skip the slicing code when a smaller run predicts more seconds")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    hypervolume(np.ones((1, 2)), np.zeros(2))  # import moocore outside the timings
    print(f"{'k':>2} {'n':>6} {'moocore s':>10} {'slicing s':>10} {'ratio':>8} "
          f"{'rel diff':>9} {'hull HV s':>10}")
    for spec in args.sizes:
        k, n = (int(t) for t in spec.split(":"))
        X = sphere_points(n, k, rng)
        ref = np.full(k, -0.1)
        hv, t_moo = timed(hypervolume, X, ref, repeat=5)
        # predict the slicing time from a quarter of the points (n^(k-1) growth)
        _, t_small = timed(hypervolume_slicing, X[: max(2, n // 4)], ref)
        if t_small * 4 ** (k - 1) <= args.oracle_limit:
            hv_s, t_sl = timed(hypervolume_slicing, X, ref)
            ratio, diff = f"{t_sl / t_moo:8.0f}", f"{abs(hv - hv_s) / hv_s:9.1e}"
            t_sl_s = f"{t_sl:10.2f}"
        else:
            ratio, diff, t_sl_s = "-", "-", f">{args.oracle_limit:.0f} est"
        _, t_hull = timed(hull_hypervolume, X, ref)
        print(f"{k:>2} {n:>6} {t_moo:>10.5f} {t_sl_s:>10} {ratio:>8} {diff:>9} {t_hull:>10.3f}",
              flush=True)


if __name__ == "__main__":
    main()
