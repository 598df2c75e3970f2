"""Ground-truth fronts of MO-Gymnasium's finite environments, against the fronts they state.

    python -m benchmarks.bench_mo_gym [--gamma G]

For each env (:mod:`tabular.mo_gym`): the model's size (``S`` states with the absorbing
terminal, ``A`` actions, ``d`` objectives) and discount; the number of extreme points of
:func:`tabular.exact.fronts.lp_front` (the convex front over all policies); the size of
:func:`tabular.mo_gym.deterministic_pareto_front` (the non-dominated returns of deterministic
policies, deterministic envs only); the size of the env's own ``pareto_front(gamma)``; whether
they match (``lp_front`` vs :func:`~tabular.mo_gym.convex_coverage_set` of the stated front,
and the deterministic front vs the stated front, both as sets in the max-norm) with the
largest deviation; and the wall seconds of the whole row (model build and fronts). Prints a
markdown table (docs/tabular.md, "Ground-truth fronts of MO-Gymnasium's finite
environments"). About 10 s.

four-room (0.6 M states, 2.4 M state-actions) is built and sized but its front is not
computed: each exact weighted solve costs seconds (policy iteration) to minutes (the LP),
and the front needs hundreds of them.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tabular.exact.fronts import lp_front
from tabular.mo_gym import (
    build_model,
    convex_coverage_set,
    deterministic_pareto_front,
    set_distance,
)

#: A front matches the stated one when every point is within this (max-norm, as sets).
MATCH_TOL = 1e-9
#: (env id, kwargs, whether to compute its fronts)
ENVS: tuple[tuple[str, dict, bool], ...] = (
    ("deep-sea-treasure-v0", {}, True),
    ("deep-sea-treasure-concave-v0", {}, True),
    ("deep-sea-treasure-mirrored-v0", {}, True),
    ("fruit-tree-v0", {"depth": 5}, True),
    ("fruit-tree-v0", {"depth": 6}, True),
    ("fruit-tree-v0", {"depth": 7}, True),
    ("resource-gathering-v0", {}, True),
    ("breakable-bottles-v0", {}, True),
    ("fishwood-v0", {}, True),
    ("four-room-v0", {}, False),
)


def row(env_id: str, kwargs: dict, fronts: bool, gamma: float | None) -> list[str]:
    """One table row (see the module docstring)."""
    t = time.perf_counter()
    model = build_model(env_id, kwargs, gamma)
    c = model.cmdp
    name = env_id + "".join(f" {k}={v}" for k, v in kwargs.items())
    n_lp = n_det = n_env = "—"
    match = "—"
    if fronts:
        lp = lp_front(c, return_policies=False).points
        n_lp = str(len(lp))
        # the deterministic front: deterministic dynamics with a small front only (fishwood's
        # paths are all non-dominated: 2^199 of them)
        det = None
        if model.deterministic and not env_id.startswith("fishwood"):
            det = deterministic_pareto_front(c)
            n_det = str(len(det))
        if hasattr(model.env, "pareto_front"):
            stated = np.array(model.env.pareto_front(c.gamma))
            n_env = str(len(stated))
            pairs = [(lp, convex_coverage_set(stated))]
            if det is not None:
                pairs.append((det, stated))
            dev = max(set_distance(a, b) for a, b in pairs)
            same = dev <= MATCH_TOL and all(len(a) == len(b) for a, b in pairs)
            match = f"{'yes' if same else 'no'} ({dev:.1e})"
    secs = time.perf_counter() - t
    return [name, str(c.S), str(c.A), str(c.d), f"{c.gamma:g}", n_lp, n_det, n_env, match,
            f"{secs:.2f}"]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--gamma", type=float, default=None,
                    help="discount for every env (default: each env's, 0.99)")
    args = ap.parse_args(argv)
    head = ["env", "S", "A", "d", "γ", "lp_front vertices", "deterministic front",
            "stated front", "match (max dev)", "s"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for env_id, kwargs, fronts in ENVS:
        print("| " + " | ".join(row(env_id, kwargs, fronts, args.gamma)) + " |", flush=True)


if __name__ == "__main__":
    main()
