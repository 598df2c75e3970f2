"""``smorl continuous front FILE`` — the multi-objective view of a fixed-z (or near/far) table.

Reads the ``table`` of a ``fixed_z.json`` (``baseline fixed-z``) or ``near_far.json``
(``baseline near-far``): one policy per row with its mean vector return (every reward
channel, costs negated, so every channel is maximised). Prints and optionally writes:

* the non-dominated rows (``smorl.pareto.pareto_mask``);
* the hypervolume of their vector returns (moocore, via ``smorl.pareto.hypervolume``)
  above a stated reference point: ``--reference``, or by default
  ``smorl.pareto.default_reference_point`` (10 % of the range below the worst row per
  channel);
* the expected utility ``EU = mean_w max_row w·V(row)`` over a stated weight set: the
  equally spaced weights of the simplex with ``--eu-divisions`` steps per channel
  (default 4), in the channels' own units (as MORL-Baselines computes it).

Bad input (a JSON without such a table, rows of different lengths, a bad reference):
one line, exit 2, nothing written.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="fixed_z.json or near_far.json")
    parser.add_argument("--reference", metavar="r1,...,rd",
                        help="hypervolume reference point, e.g. --reference=-10,-5,-3,-2 (the "
                             "= keeps a leading minus from reading as a flag; default: 10%% of "
                             "the range below the worst row per channel)")
    parser.add_argument("--eu-divisions", type=int, default=4, metavar="N",
                        help="EU weights: the simplex lattice with N steps per channel "
                             "(default 4)")
    parser.add_argument("--json", metavar="OUT", help="also write the result as JSON")


def simplex_lattice(d: int, n: int):
    """All weights ``w ≥ 0``, ``Σ w = 1`` with entries in ``{0, 1/n, …, 1}`` (Das–Dennis)."""
    import itertools

    import numpy as np

    rows = [c for c in itertools.product(range(n + 1), repeat=d) if sum(c) == n]
    return np.array(rows, dtype=float) / n


def front_of_table(path: str, reference=None, divisions: int = 4) -> dict:
    import numpy as np

    from smorl.errors import InputError
    from smorl.io import read_json
    from smorl.pareto import default_reference_point, hypervolume, pareto_mask

    data = read_json(path)
    table = data.get("table") if isinstance(data, dict) else None
    if not isinstance(table, list) or not table:
        raise InputError("no 'table' of policies (expected the fixed_z.json or near_far.json "
                         "of `smorl continuous baseline`)", None, path)
    try:
        V = np.array([row["vector_return"] for row in table], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise InputError("table rows without a 'vector_return' of equal length (written by "
                         "an older smorl? rerun the baseline)", "table", path) from None
    if V.ndim != 2 or not np.all(np.isfinite(V)):
        raise InputError("vector returns must be finite rows of equal length", "table", path)
    if divisions < 1:
        raise InputError(f"must be >= 1, got {divisions}", "--eu-divisions", "argument")
    d = V.shape[1]
    names = list(data.get("reward_names") or [f"r{i}" for i in range(d)])
    ref = default_reference_point(V) if reference is None else np.asarray(reference, float)
    if ref.shape != (d,):
        raise InputError(f"expected {d} numbers, got {ref.size}", "--reference", "argument")
    keep = np.nonzero(pareto_mask(V))[0]
    W = simplex_lattice(d, divisions)
    eu = float(np.mean(np.max(W @ V[keep].T, axis=1)))
    key = "z" if "z" in table[0] else "z_near"
    return {
        "file": str(path), "reward_names": names, "n_rows": len(table),
        "non_dominated": [{"index": int(i), **{k: table[i][k] for k in (key, "z_far")
                                                if k in table[i]},
                           "vector_return": V[i].tolist()} for i in keep],
        "reference_point": ref.tolist(), "hypervolume": hypervolume(V[keep], ref),
        "expected_utility": eu, "eu_weights": f"simplex lattice, {divisions} steps per "
                                               f"channel ({len(W)} weights)",
    }


def run(args: argparse.Namespace) -> int:
    from tabular.cli.common import parse_floats

    ref = parse_floats(args.reference, "--reference")
    res = front_of_table(args.file, ref, args.eu_divisions)
    names = res["reward_names"]
    print(f"{len(res['non_dominated'])} of {res['n_rows']} policies non-dominated "
          f"(channels {', '.join(names)}; costs negated)")
    print(" ".join(f"{n:>12s}" for n in names))
    for row in res["non_dominated"]:
        print(" ".join(f"{v:12.4g}" for v in row["vector_return"]))
    print(f"hypervolume {res['hypervolume']:.6g} above reference "
          f"{[round(r, 4) for r in res['reference_point']]}; expected utility "
          f"{res['expected_utility']:.6g} over the {res['eu_weights']}", file=sys.stderr)
    if args.json:
        from smorl.io import write_json

        write_json(args.json, res)
    return 0
