"""The random-class study of docs/experiments.md: on ten Garnet CMDPs, the share of the
constrained task optimum that fixed z, switching every K steps and a switching budget B
recover (exact, :func:`tabular.exact.interventions.interventions` on each).

    python -m experiments.interventions_random_class --instances 10
"""

from __future__ import annotations

import argparse

import numpy as np

from smorl.zgrid import product_grid
from tabular.exact.interventions import interventions
from tabular.gridworld import garnet, set_binding_thresholds
from tabular.model import TabularCMDP


def random_instance(seed: int, S: int = 30, A: int = 4, gamma: float = 0.95,
                    fraction: float = 0.3) -> TabularCMDP:
    """A Garnet CMDP of the random class of docs/tabular.md (rewards ``[task, speed,
    cost]``, one start state, ``b`` at ``fraction`` between the least cost and that of
    the unconstrained task optimum)."""
    c = garnet(S, A, d=3, n_costs=1, branching=3, gamma=gamma, rng=np.random.default_rng(seed))
    mu = np.zeros(c.S)
    mu[0] = 1.0
    c = TabularCMDP.from_arrays(c.P, c.R, mu, c.gamma, c.cost_dims, c.thresholds, None,
                                ("task", "speed", "cost"))
    return set_binding_thresholds(c, fraction)


def class_study(seeds, Ks=(1, 2, 5, 10), budgets=(0.0, 0.1, 0.25, 0.5, 1.0, 2.0, np.inf),
                grid: int = 2, budget_K: int = 5) -> list[dict]:
    """Per random instance: the task and hypervolume ratios per ``K`` and per ``B``."""
    out = []
    for seed in seeds:
        c = random_instance(int(seed))
        res = interventions(c, {f"{grid}^3": product_grid(grid, 3)}, list(Ks), list(budgets),
                            budget_K=budget_K)
        out.append({
            "seed": int(seed),
            "fixed_task": res.fixed[f"{grid}^3"][2] / res.lp_task,
            "K_task": {r.K: r.task_ratio for r in res.period},
            "K_hv": {r.K: r.hv_ratio for r in res.period},
            "B_task": {r.budget: r.task_ratio for r in res.budget},
            "B_switches": {r.budget: r.switches for r in res.budget},
        })
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="the random-class study of docs/tabular.md: "
                                 "fractions of the constrained task optimum per K and per B")
    ap.add_argument("--instances", type=int, default=10)
    args = ap.parse_args(argv)
    rows = class_study(range(args.instances))
    Ks = list(rows[0]["K_task"])
    Bs = list(rows[0]["B_task"])
    print("seed  fixed | " + " ".join(f"K={k:<4}" for k in Ks) + " | "
          + " ".join(f"B={b:<5g}" for b in Bs))
    for r in rows:
        print(f"{r['seed']:>4} {r['fixed_task']:6.3f} | "
              + " ".join(f"{r['K_task'][k]:6.3f}" for k in Ks) + " | "
              + " ".join(f"{r['B_task'][b]:7.3f}" for b in Bs))
    for name, key in (("median", np.median), ("min", np.min)):
        print(f"{name:>6} {key([r['fixed_task'] for r in rows]):5.3f} | "
              + " ".join(f"{key([r['K_task'][k] for r in rows]):6.3f}" for k in Ks) + " | "
              + " ".join(f"{key([r['B_task'][b] for r in rows]):7.3f}" for b in Bs))
    # fraction of what unlimited switching recovers, reached with budget B
    print("share of the unlimited-switching task return reached at B (median / min):")
    for b in Bs:
        sh = [(r["B_task"][b] - r["fixed_task"]) / max(1e-12, r["B_task"][np.inf]
                                                       - r["fixed_task"]) for r in rows]
        sw = np.median([r["B_switches"][b] for r in rows])
        print(f"  B={b:<5g} gap closed {np.median(sh):6.3f} / {np.min(sh):6.3f}  "
              f"(median discounted switches used {sw:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
