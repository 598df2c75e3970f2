"""The random-class study of docs/experiments.md: on ten Garnet CMDPs, the share of the
constrained task optimum that fixed z, switching every K steps and a switching budget B
recover (exact, :func:`tabular.exact.interventions.class_study`).

    python -m experiments.interventions_random_class --instances 10
"""

from __future__ import annotations

import argparse

import numpy as np

from tabular.exact.interventions import class_study


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="the random-class study of the README: "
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
