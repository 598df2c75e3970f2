"""``smorl continuous crosscheck lqr|meta``: the continuous learners against known answers.

``lqr``  trains the TD3 low level with the corridor's trainer (Stage 1) on the vector-reward
         LQR and compares it, on held-out ``z``, with the closed-form optimum
         (:mod:`continuous.crosscheck.lqr`).
``meta`` trains the meta-policy (frozen smooth low level, Stage-3 setting) on a tabular CMDP
         and compares it with the exact in-family optimum, λ* and the soft optimum over all
         densities (:mod:`continuous.crosscheck.meta`).

Prints learned vs exact with the tolerances; ``--json OUT`` writes every number; exit 0
when every run passes, 1 when one fails (like ``smorl checks``), 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys


def _ints(text: str) -> list[int]:
    try:
        return [int(t) for t in text.split(",") if t != ""]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("which", choices=("lqr", "meta"), help="which learner to check")
    parser.add_argument("--seeds", type=_ints, default=[0], help="comma-separated seeds "
                        "(default 0)")
    parser.add_argument("--steps", type=int, default=None,
                        help="env steps of each training run (default: the check's full "
                             "budget; lqr 60000, meta 90000 with λ fixed and 180000 with "
                             "the PID)")
    parser.add_argument("--no-relabel", action="store_true",
                        help="lqr: train without preference relabeling (the ablation)")
    parser.add_argument("--backup", default="soft,paper",
                        help="meta: comma-separated critic backups (default soft,paper)")
    parser.add_argument("--mode", default="fixed,pid",
                        help="meta: λ fixed at λ* and/or learned by the PID (default fixed,pid)")
    parser.add_argument("--diagnose", action="store_true",
                        help="meta: also split the error into critic and actor parts "
                             "(exact soft-greedy policies against the learned and the exact "
                             "critic)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="a config field of the check's training runs, as `train` takes "
                             "it (repeatable), e.g. --set td3.target=mean or --set "
                             "meta.actor_q=mean; the check's other settings stay")
    parser.add_argument("--no-cache", action="store_true",
                        help="meta: recompute the exact reference instead of reading it from "
                             "$SMORL_CACHE (default ~/.cache/smorl), keyed by every input and "
                             "the solver's source")
    parser.add_argument("--json", default=None, metavar="OUT", help="write every number here")
    parser.add_argument("--plot", default=None, metavar="PNG",
                        help="lqr: learned vs optimal cost per held-out z; meta: learned vs "
                             "exact densities")


def run(args: argparse.Namespace) -> int:
    from smorl.errors import InputError
    from smorl.io import write_json

    if args.steps is not None and args.steps < 1:
        raise InputError("must be >= 1", "--steps", "argument")
    overrides = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"expected FIELD=VALUE, got {item!r}", "--set", "argument")
        overrides[key.strip()] = value.strip()
    results = []
    if args.which == "lqr":
        from continuous.crosscheck.lqr import STEPS, format_check, run_lqr_check

        steps = args.steps or STEPS
        for seed in args.seeds:
            r = run_lqr_check(steps, seed, 0 if args.no_relabel else 3, overrides=overrides)
            print(format_check(r), file=sys.stderr)
            results.append(r)
        if args.plot:
            from continuous.crosscheck.plots import plot_lqr

            plot_lqr(results, args.plot)
    else:
        from continuous.crosscheck.meta import (
            check_cmdp,
            default_cache_dir,
            exact_reference,
            format_check,
            format_diagnosis,
            run_meta_check,
        )

        backups = [b for b in args.backup.split(",") if b]
        modes = [m for m in args.mode.split(",") if m]
        for b in backups:
            if b not in ("soft", "paper"):
                raise InputError(f"must be soft or paper, got {b!r}", "--backup", "argument")
        for m in modes:
            if m not in ("fixed", "pid"):
                raise InputError(f"must be fixed or pid, got {m!r}", "--mode", "argument")
        cmdp = check_cmdp()
        runs = []
        for b in backups:
            ref = exact_reference(cmdp, 3, 0.05, b,
                                  cache=None if args.no_cache else default_cache_dir())
            for m in modes:
                for seed in args.seeds:
                    r, theta = run_meta_check(b, m, seed, args.steps, reference=ref, cmdp=cmdp,
                                              return_theta=True, diagnose=args.diagnose,
                                              overrides=overrides)
                    print(format_check(r), file=sys.stderr)
                    if r.diagnosis is not None:
                        print(format_diagnosis(r.diagnosis), file=sys.stderr)
                    results.append(r)
                    runs.append((r, theta, ref))
        if args.plot:
            from continuous.crosscheck.plots import plot_meta_densities

            plot_meta_densities(runs, args.plot)
    ok = all(r.passed() for r in results)
    if args.json:
        write_json(args.json, {"check": args.which, "passed": ok,
                               "runs": [r.to_dict() for r in results]})
    print(f"{sum(r.passed() for r in results)}/{len(results)} runs pass", file=sys.stderr)
    return 0 if ok else 1
