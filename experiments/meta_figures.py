"""Figures (a)–(d) of the exact meta-policy on the default corridor (docs/tabular.md):
``python -m experiments.meta_figures --out docs/figures``."""

from __future__ import annotations

import argparse
import os

import numpy as np

from tabular.plots.meta import plot_alpha_sweep, plot_compare, plot_meta_policy


def main(argv: list[str] | None = None) -> int:
    """Draw figures (a)–(d) on the default corridor into ``--out``."""
    from smorl.zgrid import product_grid
    from tabular.exact.compare import compare_fronts
    from tabular.exact.meta import solve_meta
    from tabular.gridworld import corridor

    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("--out", default="docs/figures")
    p.add_argument("--zgrid", type=int, default=3)
    p.add_argument("--K", type=int, default=5)
    p.add_argument("--alpha", type=float, default=0.2)
    p.add_argument("--objectives", default="0,2", help="front objectives for plot (c)")
    a = p.parse_args(argv)
    cmdp = corridor()
    Z = product_grid(a.zgrid, cmdp.d)
    sol = solve_meta(cmdp, Z, a.K, a.alpha)
    plot_meta_policy(cmdp, sol, os.path.join(a.out, "meta_policy.png"))
    plot_alpha_sweep(cmdp, Z, a.K, os.path.join(a.out, "meta_alpha_sweep.png"))
    obj = np.array([int(x) for x in a.objectives.split(",")])
    res = [compare_fronts(cmdp, Z, K, objectives=obj) for K in (1, a.K)]
    plot_compare(cmdp, res, os.path.join(a.out, "meta_fronts.png"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
