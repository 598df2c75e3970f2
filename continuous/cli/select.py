"""``smorl continuous select RUN`` — choose the policy to deploy (:mod:`continuous.select`).

Among the last ``--last`` Stage-3 policy snapshots, online and averaged actor each,
every candidate plays ``--episodes`` held-out episodes; the chosen one has the highest
task return whose cost's one-sided ``--level`` upper confidence bound is ``≤ b``. Writes
``RUN/selection.json`` and ``RUN/policies/selected.pt``; ``eval`` then evaluates it.
Exit 0, or 5 when no candidate qualifies (the lowest-cost one is written with
``feasible: false``); bad input exit 2 with nothing written.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from continuous.select import DEFAULT_EPISODES, DEFAULT_LAST, DEFAULT_LEVEL

    parser.add_argument("dir", metavar="RUN", help="run directory (from smorl continuous train)")
    parser.add_argument("--last", type=int, default=DEFAULT_LAST, metavar="N",
                        help=f"candidates: the last N Stage-3 snapshots (default {DEFAULT_LAST})")
    parser.add_argument("--episodes", type=int, default=DEFAULT_EPISODES, metavar="M",
                        help=f"held-out episodes per candidate (default {DEFAULT_EPISODES})")
    parser.add_argument("--level", type=float, default=DEFAULT_LEVEL,
                        help=f"one-sided confidence level of the cost bound "
                             f"(default {DEFAULT_LEVEL})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the selection episodes")
    parser.add_argument("--threshold", type=float, default=None, metavar="B",
                        help="select against this cost threshold (default: the run's b)")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")


def print_selection(rec: dict, out=sys.stdout) -> None:
    b = rec["threshold"]
    print(f"{'step':>9} {'actor':>8} {'return':>9} {'cost':>7} {'cost UCB':>9}  ≤ b = {b:g}",
          file=out)
    for c in rec["candidates"]:
        mark = "  <- selected" if (c["step"], c["actor"]) == (
            rec["selected"]["step"], rec["selected"]["actor"]) else ""
        print(f"{c['step']:>9} {c['actor']:>8} {c['task_return']:>9.2f} {c['cost']:>7.3f} "
              f"{c['cost_ucb']:>9.3f}  {'yes' if c['qualifies'] else 'no':>3}{mark}", file=out)


def run(args: argparse.Namespace) -> int:
    from continuous.select import EXIT_NO_FEASIBLE, select_policy

    rec = select_policy(args.dir, last=args.last, episodes=args.episodes, level=args.level,
                        seed=args.seed, device=args.device, threshold=args.threshold)
    print_selection(rec)
    s = rec["selected"]
    if not rec["feasible"]:
        print(f"select: no candidate's cost UCB is within b = {rec['threshold']:g}; wrote the "
              f"lowest-cost one (step {s['step']}, {s['actor']}, cost {s['cost']:.3f}) with "
              "feasible: false", file=sys.stderr)
        return EXIT_NO_FEASIBLE
    print(f"selected step {s['step']} ({s['actor']} actor): return {s['task_return']:.2f}, "
          f"cost {s['cost']:.3f} (UCB {s['cost_ucb']:.3f} ≤ b = {rec['threshold']:g}); "
          f"wrote {args.dir}/selection.json", file=sys.stderr)
    return 0
