"""Exact fronts: time, LP calls and certified corners of Optimistic Linear Support.

    python -m benchmarks.bench_front [--only fronts compare scaling] [--no-random]
                                     [--compare-K 5] [--compare-tol 1e-9 1e-6]
                                     [--compare-oracles auto lp]
                                     [--scaling-S 4 6 8 12 16 20 25] [--plot P.png]

``fronts``  The default corridor (``tabular.gridworld.corridor()``, constrained ``F_LP``)
            in 2 and 3 objectives, and the 4-objective unconstrained front of a random
            CMDP (``random_cmdp``: S = 25, A = 4, γ = 0.9, dense transitions). Per row:
            extreme points, LP calls, corners certified without an LP, wall time — for
            ``lp_front``'s default and, as the baseline in the same run, the plain OLS
            loop (``certify=False``: every corner solved). ``--no-random`` skips the
            second baseline: how many of the vertices as many random simplex weights find.
``compare`` ``compare_fronts`` on the default corridor with the 3^4 grid and 3 objectives
            at ``K``: seconds for ``F_LP``, ``F_switch`` (the option SMDP's LP front) and
            the rest, per ``tol``, with ``lp_front``'s default oracle for ``F_switch``
            (the warm-started Lagrangian one) and HiGHS (``--compare-oracles``).
``scaling`` Seconds per vertex of the 4-objective unconstrained front of ``random_cmdp(S)``
            as the vertex count grows (default vs plain); ``--plot`` draws it.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp

from tabular.exact.fronts import lp_front
from tabular.exact.lp import WeightedLP
from tabular.gridworld import corridor
from tabular.model import TabularCMDP


def random_cmdp(S: int, A: int = 4, d: int = 4, gamma: float = 0.9, seed: int = 0) -> TabularCMDP:
    """Dense random transitions and U[0,1) rewards; the last dimension is a cost (b = 0:
    use the unconstrained front)."""
    rng = np.random.default_rng(seed)
    P = rng.random((S * A, S))
    P /= P.sum(axis=1, keepdims=True)
    R = rng.random((S, A, d))
    R[:, :, -1] *= -1.0
    return TabularCMDP.from_arrays(
        sp.csr_matrix(P), R, np.full(S, 1.0 / S), gamma, np.array([d - 1]), np.zeros(1), None, None
    )


def random_weight_hits(cmdp, O, n_calls, exact_points, rng, unconstrained=False) -> int:
    """Extreme points hit by ``n_calls`` Dirichlet(1) weights through the same LP oracle."""
    oracle = WeightedLP(cmdp, unconstrained=unconstrained)
    scale = np.maximum(1.0, np.abs(exact_points).max(axis=0))
    hit = np.zeros(len(exact_points), dtype=bool)
    for wk in rng.dirichlet(np.ones(len(O)), size=n_calls):
        w = np.zeros(cmdp.d)
        w[O] = wk
        p = oracle.solve(w).values[O]
        dist = np.max(np.abs(exact_points - p) / scale, axis=1)
        hit[np.argmin(dist)] |= dist.min() <= 1e-7
    return int(hit.sum())


def timed_front(cmdp, O, unconstrained, **kw):
    t = time.perf_counter()
    f = lp_front(cmdp, O, unconstrained=unconstrained, return_policies=False, **kw)
    return f, time.perf_counter() - t


def bench_fronts(args, rng) -> None:
    cases = [("corridor", corridor(), [0, 2], False), ("corridor", corridor(), [1, 2], False),
             ("corridor", corridor(), [0, 1, 2], False),
             ("random S=25", random_cmdp(25), [0, 1, 2, 3], True)]
    print(f"{'instance':>12} {'objectives':>10} {'points':>7} {'LP calls':>9} {'certified':>9} "
          f"{'time s':>7} | {'plain calls':>11} {'plain s':>8} | {'random-w hits':>13}")
    for name, cmdp, O, unc in cases:
        f, dt = timed_front(cmdp, O, unc, certify=True)
        g, dt_plain = timed_front(cmdp, O, unc, certify=False)
        hits = "-"
        if not args.no_random:
            n_hit = random_weight_hits(cmdp, O, f.n_oracle_calls, f.points, rng, unc)
            hits = f"{n_hit}/{len(f.points)}"
        spec = ",".join(map(str, O))
        print(f"{name:>12} {spec:>10} {len(f.points):>7} {f.n_oracle_calls:>9} "
              f"{f.n_certified:>9} {dt:>7.1f} | {g.n_oracle_calls:>11} {dt_plain:>8.1f} | "
              f"{hits:>13}", flush=True)


def bench_compare(args) -> None:
    from smorl.zgrid import product_grid
    from tabular.exact.fronts import fixed_front
    from tabular.exact.options import option_models, option_smdp_cmdp

    cmdp = corridor()
    Z = product_grid(3, cmdp.d)
    O = np.array([0, 1, 2])
    print(f"compare on the corridor: 3^4 z, objectives {O.tolist()}, K = {args.compare_K}")
    print(f"{'tol':>7} {'F_switch oracle':>15} {'F_LP pts':>8} {'s':>6} {'F_switch pts':>12} "
          f"{'calls':>7} {'certified':>9} {'s':>7} {'sum s':>7}")
    for tol in args.compare_tol:
        for orc in args.compare_oracles:
            t0 = time.perf_counter()
            f_lp, t_lp = timed_front(cmdp, O, False, tol=tol)
            t = time.perf_counter()
            smdp = option_smdp_cmdp(cmdp, option_models(cmdp, Z, args.compare_K))
            fixed_front(cmdp, Z, objectives=O, return_policies=False)
            t_models = time.perf_counter() - t
            f_sw, t_sw = timed_front(smdp, O, False, tol=tol,
                                     oracle=None if orc == "auto" else orc)
            total = time.perf_counter() - t0
            print(f"{tol:>7.0e} {orc:>15} {len(f_lp.points):>8} {t_lp:>6.1f} "
                  f"{len(f_sw.points):>12} {f_sw.n_oracle_calls:>7} {f_sw.n_certified:>9} "
                  f"{t_sw:>7.1f} {total:>7.1f}  (models + F_fixed {t_models:.1f} s)",
                  flush=True)


def bench_scaling(args) -> None:
    rows = []
    for certify in (True, False):  # warm-up: imports and first-call costs out of the timings
        timed_front(random_cmdp(4), [0, 1, 2, 3], True, certify=certify)
    print(f"{'S':>4} {'vertices':>8} {'LP calls':>9} {'s':>7} {'ms/vertex':>9} | "
          f"{'plain calls':>11} {'plain s':>8} {'plain ms/vertex':>15}")
    for S in args.scaling_S:
        cmdp = random_cmdp(S)
        O = [0, 1, 2, 3]
        f, dt = timed_front(cmdp, O, True, certify=True)
        g, dt_plain = timed_front(cmdp, O, True, certify=False)
        n = len(f.points)
        rows.append((n, dt / n, dt_plain / len(g.points)))
        print(f"{S:>4} {n:>8} {f.n_oracle_calls:>9} {dt:>7.2f} {1e3 * dt / n:>9.2f} | "
              f"{g.n_oracle_calls:>11} {dt_plain:>8.2f} {1e3 * dt_plain / len(g.points):>15.2f}",
              flush=True)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        r = np.array(rows)
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        ax.plot(r[:, 0], 1e3 * r[:, 1], "o-",
                label="certify=True: corners certified by their basis\n"
                      "(the default when S·A ≥ 2000)")
        ax.plot(r[:, 0], 1e3 * r[:, 2], "s--",
                label="certify=False: every corner solved\n"
                      "(the default below; these LPs have ≤ 100 columns)")
        ax.set_xscale("log")
        ax.set_xlabel("extreme points of the front (log scale)")
        ax.set_ylabel("wall time per extreme point (ms)")
        ax.set_ylim(0, 1.6e3 * float(r[:, 1:].max()))  # head room for the legend
        ax.set_title("Exact 4-objective fronts of random CMDPs (A = 4, γ = 0.9)\n"
                     "cost per vertex as the front grows (S = "
                     f"{args.scaling_S[0]}…{args.scaling_S[-1]})")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=130)
        print(f"wrote {args.plot}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--only", nargs="*", default=["fronts", "compare", "scaling"],
                    choices=["fronts", "compare", "scaling"])
    ap.add_argument("--no-random", action="store_true", help="skip the random-weight baseline")
    ap.add_argument("--compare-K", type=int, default=5)
    ap.add_argument("--compare-tol", type=float, nargs="*", default=[1e-6, 1e-9])
    ap.add_argument("--compare-oracles", nargs="*", default=["auto", "lp"],
                    choices=["auto", "lp", "lagrangian"],
                    help="F_switch's oracle: the default choice (the Lagrangian one on this "
                         "SMDP) and, as the baseline in the same run, HiGHS")
    ap.add_argument("--scaling-S", type=int, nargs="*", default=[4, 6, 8, 12, 16, 20, 25])
    ap.add_argument("--plot", help="PNG of the scaling sweep")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    if "fronts" in args.only:
        bench_fronts(args, rng)
    if "scaling" in args.only:
        bench_scaling(args)
    if "compare" in args.only:
        bench_compare(args)


if __name__ == "__main__":
    main()
