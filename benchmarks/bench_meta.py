"""Exact soft meta solve (options + λ*) on corridor grids vs a dense implementation.

For each size: a corridor with about ``S`` states, the product grid ``Z`` of
``linspace(0,1,4)^4`` (nz = 256), ``K = 5``, α = 1, and a binding threshold (half the
cost of ``ω_0``, chosen in an untimed warm-up on a copy of the CMDP). Timed cold: the
options ``π_z`` (policy iteration for every z), the K-step models, and the λ* search
(:func:`tabular.exact.meta.solve_meta`).

Dense baseline — the same algorithm on dense arrays, no deduplication of options:
per z a dense policy iteration (``numpy.linalg.solve``), ``P^K_z`` by
``numpy.linalg.matrix_power`` and ``R^K_z``; each backup costs ``nz`` dense
``(S, S)`` mat-vecs. Holding all ``P^K_z`` needs ``nz·S²·8`` bytes (8 GB at S = 2000), so
the baseline is timed on ``--dense-sample`` grid points and scaled linearly in nz (every
stage is linear in nz): ``T_dense = nz·t_option + n_backups·nz·t_matvec``, where
``n_backups`` is the number of backups the sparse solver actually used. Both are timed
in the same run. Usage::

    python -m benchmarks.bench_meta [--sizes 1000,2000] [--dense-max 2500]   # default < 5 min
    python -m benchmarks.bench_meta --sizes 2000,10000                      # the README sizes
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from smorl import reference
from smorl.zgrid import product_grid
from tabular.exact.meta import solve_meta
from tabular.exact.options import OptionModels, option_models
from tabular.gridworld import corridor_of_size

_COUNT = {"backups": 0}
_orig_apply = OptionModels.apply_PK


def _counting_apply(self, V):
    _COUNT["backups"] += 1
    return _orig_apply(self, V)


def dense_option(P: np.ndarray, R: np.ndarray, gamma: float, z: np.ndarray, K: int):
    """Dense policy iteration + matrix power: ``(P^K_z, R^K_z)`` (:mod:`smorl.reference`)."""
    return reference.option_model(P, R, gamma, reference.canonical_option(P, R, gamma, z), K)


def bench_size(n_states: int, K: int, alpha: float, dense_max: int, sample: int) -> dict:
    base = corridor_of_size(n_states)
    Z = product_grid(4, base.d)
    warm = solve_meta(base, Z, K, alpha, lam=np.zeros(base.m))  # untimed: pick a binding b
    cmdp = base.with_thresholds(0.5 * warm.costs)
    _COUNT["backups"] = 0
    t0 = time.perf_counter()
    models = option_models(cmdp, Z, K)
    t1 = time.perf_counter()
    sol = solve_meta(cmdp, Z, K, alpha, models=models)
    t2 = time.perf_counter()
    out = dict(S=cmdp.S, nz=len(Z), U=models.n_options, K=K, alpha=alpha,
               t_options=t1 - t0, t_solve=t2 - t1, t_total=t2 - t0,
               backups=_COUNT["backups"], lam=float(sol.lam[0]),
               gap=float(sol.costs[0] - cmdp.thresholds[0]), residual=sol.residual,
               lambda_evals=sol.lambda_evaluations, evaluations=models.n_evaluations)
    if dense_max >= cmdp.S:
        P = cmdp.P_dense()
        idx = np.random.default_rng(0).choice(len(Z), size=sample, replace=False)
        ta = time.perf_counter()
        PKs = [dense_option(P, cmdp.R, cmdp.gamma, Z[i], K)[0] for i in idx]
        tb = time.perf_counter()
        V = np.random.default_rng(1).random(cmdp.S)
        reps = 5
        tc = time.perf_counter()
        for _ in range(reps):
            for PK in PKs:
                PK @ V
        td = time.perf_counter()
        t_opt = (tb - ta) / sample
        t_mv = (td - tc) / (reps * sample)
        out.update(dense_t_option=t_opt, dense_t_matvec=t_mv,
                   dense_total=len(Z) * t_opt + out["backups"] * len(Z) * t_mv)
        out["speedup"] = out["dense_total"] / out["t_total"]
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sizes", default="1000,2000",
                   help="comma-separated state counts (the full run: 2000,10000)")
    p.add_argument("--K", type=int, default=5)
    p.add_argument("--alpha", type=float, default=1.0)
    p.add_argument("--dense-max", type=int, default=2500)
    p.add_argument("--dense-sample", type=int, default=6)
    a = p.parse_args(argv)
    OptionModels.apply_PK = _counting_apply
    try:
        print(f"{'S':>6} {'nz':>4} {'U':>4} {'options s':>10} {'λ* solve s':>10} {'total s':>8} "
              f"{'backups':>7} {'λ evals':>7} {'dense s (est.)':>14} {'speedup':>8}")
        for n in (int(x) for x in a.sizes.split(",")):
            r = bench_size(n, a.K, a.alpha, a.dense_max, a.dense_sample)
            dense = f"{r['dense_total']:14.1f}" if "dense_total" in r else f"{'—':>14}"
            sp = f"{r['speedup']:7.1f}×" if "speedup" in r else f"{'—':>8}"
            print(f"{r['S']:6d} {r['nz']:4d} {r['U']:4d} {r['t_options']:10.2f} "
                  f"{r['t_solve']:10.2f} {r['t_total']:8.2f} {r['backups']:7d} "
                  f"{r['lambda_evals']:7d} {dense} {sp}   "
                  f"(λ* = {r['lam']:.6g}, C − b = {r['gap']:.1e}, residual {r['residual']:.1e})",
                  flush=True)
    finally:
        OptionModels.apply_PK = _orig_apply
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
