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
``garnet``  The scale targets on Garnet CMDPs (``tabular.gridworld.garnet``: A = 4,
            branching 3, γ = 0.9, U[0,1) rewards, seed 0), exact (``tol = 1e-9``): 4
            objectives at S = 50 without and with one binding constraint (5 reward
            dims, the last a cost, b halfway between its least and its free value), 3
            objectives at S = 200, and the sweep S = 25, 50, …, 400 for 3 and 4
            objectives (unconstrained). Per instance: vertices, corners, oracle calls,
            seconds, and as the baseline timed in the same run the seconds of one cold
            HiGHS solve of the same LP through ``scipy.optimize.linprog`` (the ratio is
            front seconds per vertex over that solve). ``--time-limit`` stops an
            instance as ``incomplete`` with its certified gap bound. Each instance is a
            JSON in ``--out`` (rerunning skips finished ones); ``--plot`` draws the sweep.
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


def garnet_instance(S: int, n_obj: int, constrained: bool, seed: int = 0) -> TabularCMDP:
    """The benchmark's Garnet: ``n_obj`` objectives (+ one binding cost if constrained)."""
    from tabular.gridworld import garnet, set_binding_thresholds

    d = n_obj + 1 if constrained else n_obj
    cmdp = garnet(S, 4, d=d, n_costs=1, branching=3, gamma=0.9,
                  rng=np.random.default_rng(seed))
    return set_binding_thresholds(cmdp) if constrained else cmdp


def cold_highs_seconds(cmdp: TabularCMDP, O, unconstrained: bool, reps: int = 5) -> float:
    """Median seconds of one cold ``scipy.optimize.linprog(method="highs")`` solve of the
    occupancy LP at the uniform weight over ``O`` (the same LP the front's oracle solves)."""
    from scipy.optimize import linprog

    S, A = cmdp.S, cmdp.A
    E = sp.csr_matrix((np.ones(S * A), (np.arange(S * A), np.repeat(np.arange(S), A))),
                      shape=(S * A, S))
    A_eq = (E - cmdp.gamma * cmdp.P).T.tocsr()
    Rf = cmdp.R.reshape(S * A, cmdp.d)
    w = np.zeros(cmdp.d)
    w[list(O)] = 1.0 / len(O)
    kw = {}
    if cmdp.m and not unconstrained:
        kw = dict(A_ub=-Rf[:, cmdp.cost_dims].T, b_ub=cmdp.thresholds)
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        res = linprog(-(Rf @ w), A_eq=A_eq, b_eq=cmdp.mu, bounds=(0, None), method="highs", **kw)
        times.append(time.perf_counter() - t)
        assert res.status == 0, res.message
    return float(np.median(times))


def bench_garnet(args) -> None:
    import json
    import os

    from smorl.io import write_json

    os.makedirs(args.out, exist_ok=True)
    cases = [(50, 4, False), (50, 4, True), (200, 3, False)]
    cases += [(S, k, False) for k in (3, 4) for S in args.garnet_S]
    seen = set()
    print(f"{'S':>4} {'obj':>3} {'constr':>6} {'status':>10} {'vertices':>8} {'corners':>8} "
          f"{'calls':>7} {'s':>8} {'gap bound':>9} {'HiGHS s':>8} {'ratio':>6}")
    for S, k, con in cases:
        if (S, k, con) in seen:
            continue
        seen.add((S, k, con))
        path = os.path.join(args.out, f"garnet_S{S}_d{k}{'_c1' if con else ''}.json")
        if os.path.exists(path):
            with open(path) as fh:
                r = json.load(fh)
        else:
            cmdp = garnet_instance(S, k, con)
            O = list(range(k))
            lp_s = cold_highs_seconds(cmdp, O, not con)
            t = time.perf_counter()
            f = lp_front(cmdp, O, unconstrained=not con, return_policies=False,
                         time_limit=args.time_limit)
            dt = time.perf_counter() - t
            r = dict(S=S, objectives=k, constrained=con, status=f.status,
                     vertices=len(f.points), corners=f.n_corners, calls=f.n_oracle_calls,
                     seconds=dt, gap_bound=f.gap_bound, highs_seconds=lp_s,
                     ratio=dt / max(len(f.points), 1) / lp_s, time_limit=args.time_limit)
            write_json(path, r)
        print(f"{r['S']:>4} {r['objectives']:>3} {r['constrained']!s:>6} {r['status']:>10} "
              f"{r['vertices']:>8} {r['corners']:>8} {r['calls']:>7} {r['seconds']:>8.1f} "
              f"{r['gap_bound']:>9.1e} {r['highs_seconds']:>8.4f} {r['ratio']:>6.2f}",
              flush=True)
    if args.garnet_plot:
        plot_garnet(args.out, args.garnet_S, args.garnet_plot)


def plot_garnet(out: str, sizes, path: str) -> None:
    import json
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.4))
    for k, marker, color in ((3, "o", "C0"), (4, "s", "C1")):
        rows = []
        for S in sizes:
            f = os.path.join(out, f"garnet_S{S}_d{k}.json")
            if os.path.exists(f):
                with open(f) as fh:
                    rows.append(json.load(fh))
        if not rows:
            continue
        S_ = np.array([r["S"] for r in rows])
        done = np.array([r["status"] == "optimal" for r in rows])
        for ax, key in zip(axes, ("seconds", "vertices")):
            y = np.array([r[key] for r in rows], float)
            ax.plot(S_[done], y[done], marker + "-", color=color,
                    label=f"{k} objectives: exact front")
            if (~done).any():
                last = np.nonzero(done)[0][-1:]
                idx = np.concatenate([last, np.nonzero(~done)[0]])
                ax.plot(S_[idx], y[idx], ":", color=color)
                ax.plot(S_[~done], y[~done], marker, color=color, mfc="white",
                        label=f"{k} objectives: stopped at the "
                              f"{rows[int(np.nonzero(~done)[0][0])]['time_limit']:.0f} s "
                              "limit (incomplete)")
    axes[0].set_ylabel("wall time, s (log scale; stopped runs: incl. the bound)")
    axes[1].set_ylabel("extreme points (log scale; stopped runs: found so far)")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(list(sizes), [str(S) for S in sizes])
        ax.minorticks_off()
        ax.set_xlabel("states S (log scale; A = 4, branching 3)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="lower right")
    axes[0].set_title("Time of the exact front")
    axes[1].set_title("Size of the exact front")
    fig.suptitle("Unconstrained fronts of Garnet CMDPs (γ = 0.9), exact to 1e-9, one core")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    print(f"wrote {path}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--only", nargs="*", default=["fronts", "compare", "scaling", "garnet"],
                    choices=["fronts", "compare", "scaling", "garnet"])
    ap.add_argument("--garnet-S", type=int, nargs="*", default=[25, 50, 100, 200, 400])
    ap.add_argument("--time-limit", type=float, default=900.0,
                    help="garnet: seconds per instance before it stops as incomplete")
    ap.add_argument("--garnet-plot", help="PNG of the garnet sweep (log-log)")
    ap.add_argument("--out", default="benchmarks/results/front_garnet",
                    help="garnet: a JSON per instance (finished ones are not rerun)")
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
    if "garnet" in args.only:
        bench_garnet(args)


if __name__ == "__main__":
    main()
