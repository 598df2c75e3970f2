"""Exact CMDP solvers: the occupancy LP vs scipy's HiGHS, and the Lagrangian method.

    python -m benchmarks.bench_lp [--sizes 100 1000 3000] [--lagrangian-sizes 1000 3000]
                                  [--large] [--gamma 0.99]

Instances: ``corridor_of_size(S, gamma)`` (A = 5, d = 4, one constraint) with the
threshold at half the cost of the unconstrained task-optimal policy (binding).

Table 1 — LP wall time (best of ``--repeat``, order alternated) including the model
build: ``solve_cmdp(method="highs-ds")`` against the baseline
``scipy.optimize.linprog(method="highs-ds")`` on the same sparse LP built directly
(both timed in this run; ratio = ours / baseline, goal ≤ 1.2).
Table 2 — the Lagrangian method (``method="lagrangian-pi"``) against the LP: time ratio
and agreement of objective and λ. ``--large`` adds S = 10^5 (Lagrangian only; the LP
takes > 240 s there), with its primal–dual certificate.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from tabular.exact.lp import solve_cmdp
from tabular.exact.planning import q_from_v
from tabular.gridworld import corridor_of_size


def instance(n_states: int, gamma: float):
    cmdp = corridor_of_size(n_states, gamma=gamma)
    free = solve_cmdp(cmdp, unconstrained=True, method="lagrangian-pi")
    return cmdp.with_thresholds(0.5 * free.costs)


def scipy_baseline(cmdp) -> tuple[float, float]:
    """The same LP built directly and solved by scipy's HiGHS dual simplex: (objective, s)."""
    t = time.perf_counter()
    S, A = cmdp.S, cmdp.A
    SA = S * A
    E = sp.csr_matrix((np.ones(SA), (np.arange(SA), np.repeat(np.arange(S), A))), shape=(SA, S))
    A_eq = (E - cmdp.gamma * cmdp.P).T.tocsc()
    Rf = cmdp.R.reshape(SA, cmdp.d)
    res = linprog(
        -(Rf @ cmdp.w_task),
        A_ub=-Rf[:, cmdp.cost_dims].T,
        b_ub=cmdp.thresholds,
        A_eq=A_eq,
        b_eq=cmdp.mu,
        bounds=(0, None),
        method="highs-ds",
    )
    return -res.fun, time.perf_counter() - t


def bellman_residual(cmdp, sol) -> float:
    """max_{s,a} (r_λ + γPv − v): ≤ 0 up to round-off certifies dual feasibility."""
    lam = sol.multipliers
    r = cmdp.R @ cmdp.w_task + sum(l * cmdp.R[:, :, k] for l, k in zip(lam, cmdp.cost_dims))
    q = q_from_v(cmdp, r, sol.state_duals)
    return float(np.max(q - sol.state_duals[:, None]))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--sizes",
        type=int,
        nargs="*",
        default=[100, 1000, 3000],
        help="state counts for the LP vs scipy table",
    )
    ap.add_argument(
        "--lagrangian-sizes",
        type=int,
        nargs="*",
        default=[1000, 3000],
        help="state counts for the Lagrangian vs LP table",
    )
    ap.add_argument("--large", action="store_true", help="also S = 10^5 (Lagrangian)")
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--repeat", type=int, default=3, help="LP vs scipy: best of this many")
    args = ap.parse_args(argv)

    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs (timings are wall)")
    print("## LP (highs-ds via highspy, build included) vs scipy linprog highs-ds")
    print(f"{'S':>7} {'scipy s':>9} {'ours s':>9} {'ratio':>6} {'|Δobj|':>9}")
    for n in args.sizes:
        cmdp = instance(n, args.gamma)
        base_ts, our_ts = [], []
        for rep in range(args.repeat):  # alternate the order; best of the repeats
            if rep % 2 == 0:
                base_obj, t_b = scipy_baseline(cmdp)
                sol = solve_cmdp(cmdp, method="highs-ds")
            else:
                sol = solve_cmdp(cmdp, method="highs-ds")
                base_obj, t_b = scipy_baseline(cmdp)
            base_ts.append(t_b)
            our_ts.append(sol.solve_time)
        base_t, our_t = min(base_ts), min(our_ts)
        print(
            f"{cmdp.S:>7} {base_t:>9.3f} {our_t:>9.3f} {our_t / base_t:>6.2f} "
            f"{abs(sol.objective - base_obj):>9.2e}",
            flush=True,
        )

    print("\n## Lagrangian (lagrangian-pi) vs LP (highs-ds)")
    print(f"{'S':>7} {'LP s':>9} {'lagr s':>9} {'ratio':>6} {'|Δobj|/obj':>10} {'|Δλ|/λ':>9}")
    for n in args.lagrangian_sizes:
        cmdp = instance(n, args.gamma)
        lp = solve_cmdp(cmdp, method="highs-ds")
        lag = solve_cmdp(cmdp, method="lagrangian-pi")
        dobj = abs(lag.objective - lp.objective) / max(1.0, abs(lp.objective))
        dlam = float(
            np.max(np.abs(lag.multipliers - lp.multipliers) / np.maximum(1e-12, lp.multipliers))
        )
        print(
            f"{cmdp.S:>7} {lp.solve_time:>9.3f} {lag.solve_time:>9.3f} "
            f"{lag.solve_time / lp.solve_time:>6.2f} {dobj:>10.1e} {dlam:>9.1e}",
            flush=True,
        )

    if args.large:
        print("\n## S = 10^5, Lagrangian (the LP takes > 240 s here)")
        t = time.perf_counter()
        cmdp = instance(100_000, args.gamma)
        t_inst = time.perf_counter() - t
        c0 = time.process_time()
        sol = solve_cmdp(cmdp)  # auto → lagrangian-pi
        cpu = time.process_time() - c0
        gap = cmdp.mu @ sol.state_duals + cmdp.thresholds @ sol.multipliers - sol.objective
        print(
            f"S={cmdp.S} method={sol.method} wall={sol.solve_time:.1f} s cpu={cpu:.1f} s "
            f"(instance incl. unconstrained solve {t_inst:.1f} s wall)"
        )
        print(
            f"objective={sol.objective:.10g} lambda={sol.multipliers} cost={sol.costs} "
            f"b={cmdp.thresholds}"
        )
        print(
            f"primal-dual gap={gap:.2e}  Bellman residual={bellman_residual(cmdp, sol):.2e}  "
            f"|C-b|={abs(sol.costs[0] - cmdp.thresholds[0]):.2e}"
        )
        print(sol.message)


if __name__ == "__main__":
    main()
