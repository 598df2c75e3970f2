"""``smorl continuous baseline``: the flat TD3-PID-Lagrangian, best-fixed-z and near/far
switching-rule baselines.

The library part lives in :mod:`continuous.baselines`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from continuous.baselines import (
    best_fixed_z,
    confirm_fixed_z,
    evaluate_fixed_z,
)
from continuous.flat import train_td3_lagrangian
from smorl.errors import EXIT_INFEASIBLE, InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The three methods, one subcommand each."""
    sub = parser.add_subparsers(
        dest="method", metavar="{td3-lagrangian,fixed-z,near-far}", parser_class=type(parser)
    )
    _add_flat_arguments(sub)
    _add_fixed_arguments(sub)
    _add_near_far_arguments(sub)


def _add_flat_arguments(sub) -> None:
    """``td3-lagrangian``: the training options plus the flat learner's own two."""
    p = sub.add_parser(
        "td3-lagrangian",
        help="flat TD3 with a PID-Lagrangian penalty",
        description="flat TD3 + PID Lagrangian on w_task·r − λ c, the same "
        "budget (sum of the stage budgets) and constraint",
    )
    from continuous.cli import train as train_cli

    train_cli.add_arguments(p)
    p.add_argument(
        "--train-weights",
        default=None,
        metavar="W1,...,Wd",
        help="weights of the reward channels in the task value the flat learner maximises "
        "(default meta.w_task; e.g. add the dense progress channel); the reported task "
        "return stays w_task·r",
    )
    p.add_argument(
        "--pid-start",
        type=int,
        default=None,
        metavar="STEPS",
        help="the PID measures and updates λ only on episodes ending after this many env "
        "steps (default 0: from the first episode; stage1_steps + stage2_steps: when the "
        "hierarchical run's Stage 3 starts; with --resume: the run's own)",
    )


def _add_fixed_arguments(sub) -> None:
    """``fixed-z RUN_DIR``: the grid, the search, confirmation and test episodes."""
    p = sub.add_parser(
        "fixed-z",
        help="best fixed z for a run's frozen low level",
        description="evaluate a grid of fixed z with a trained low level; pick "
        "the best feasible one",
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="a hierarchical training run")
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--zgrid",
        type=int,
        default=3,
        help="product grid linspace(0,1,N)^d (default 3: 81 z for d = 4)",
    )
    g.add_argument("--z-file", default=None, metavar="Z.npy", help="(n, d) array of z")
    p.add_argument("--episodes", type=int, default=2, help="episodes per z (default 2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation episodes")
    p.add_argument(
        "--confirm",
        type=int,
        default=0,
        metavar="N",
        help="re-evaluate the best candidates on N fresh episodes each (default 0: off); "
        "the best of many few-episode means overstates its return",
    )
    p.add_argument(
        "--confirm-top",
        type=int,
        default=5,
        metavar="K",
        help="candidates to re-evaluate with --confirm (default 5)",
    )
    p.add_argument(
        "--test",
        type=int,
        default=0,
        metavar="M",
        help="with --confirm: measure the held-out best once more on M episodes that chose "
        "nothing (default 0: off); the held-out best is a maximum over --confirm-top means "
        "of the episodes that measure it, so it still overstates its return",
    )
    p.add_argument(
        "--thresholds",
        default=None,
        metavar="B1,B2,...",
        help="also pick (and, with --confirm, re-evaluate) the best fixed z at each of these "
        "cost budgets, for plot --figure switching (default: only the run's b)",
    )
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--out", required=True, metavar="DIR", help="writes DIR/fixed_z.json")


def _add_near_far_arguments(sub) -> None:
    """``near-far RUN_DIR --fixed FIXED_Z.json``: the candidates, rule and protocol."""
    p = sub.add_parser(
        "near-far",
        help="best two-z switching rule (near the obstacles / elsewhere) for a frozen low "
        "level",
        description="search rules that take z_near at decisions near the obstacles and "
        "z_far elsewhere, with candidates from a fixed-z search of the same low level; "
        "confirm and test the best feasible one like fixed-z",
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="a hierarchical training run")
    p.add_argument("--fixed", required=True, metavar="FIXED_Z.json",
                   help="a fixed_z.json of this run's low level (its table gives the "
                   "candidates; its tested best, if any, is printed beside the rule's)")
    p.add_argument("--near-top", type=int, default=15, metavar="N",
                   help="z_near candidates: the N best search returns with search cost <= b "
                   "(default 15)")
    p.add_argument("--far-top", type=int, default=5, metavar="F",
                   help="z_far candidates: the F best search returns at any cost (default 5)")
    p.add_argument("--far-pool", choices=("all", "feasible"), default="all",
                   help="draw z_far from all z (default) or from those with search cost <= b "
                   "(then the rules include the fixed z)")
    p.add_argument("--margin", type=float, default=0.0, metavar="M",
                   help="'near' = within M metres of the obstacles' region (default 0)")
    p.add_argument("--every", type=int, default=None, metavar="N",
                   help="decide every N steps (default: the run's meta.K); a finer N "
                   "measures what faster switching could gain")
    p.add_argument("--episodes", type=int, default=10, help="search episodes per rule "
                   "(default 10)")
    p.add_argument("--confirm", type=int, default=50, metavar="N",
                   help="re-measure the best rules on N fresh episodes each (default 50)")
    p.add_argument("--confirm-top", type=int, default=5, metavar="K",
                   help="rules to re-measure (default 5)")
    p.add_argument("--test", type=int, default=200, metavar="M",
                   help="test the held-out best rule on M more episodes (default 200)")
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation episodes")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--out", required=True, metavar="DIR", help="writes DIR/near_far.json")


def _floats(text: str, flag: str) -> list[float]:
    """A comma-separated list of numbers given to ``flag`` (empty items skipped)."""
    try:
        return [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise InputError(f"not a comma-separated list of numbers: {text!r}", flag,
                         "argument") from None


def _parse_thresholds(text: str | None) -> list[float]:
    """``--thresholds B1,B2,...``: finite, non-negative, distinct cost budgets."""
    import math

    if text is None:
        return []
    vals = _floats(text, "--thresholds")
    if not vals or any(not math.isfinite(v) or v < 0 for v in vals):
        raise InputError(f"need finite budgets >= 0, got {text!r}", "--thresholds", "argument")
    if len({f"{v:g}" for v in vals}) != len(vals):
        raise InputError(f"repeated budget in {text!r}", "--thresholds", "argument")
    return sorted(vals)


def run(args: argparse.Namespace) -> int:
    if args.method is None:
        raise InputError("choose td3-lagrangian or fixed-z", "method", "argument")
    if args.method == "td3-lagrangian":
        return _run_flat(args)
    if args.method == "near-far":
        return _run_near_far(args)
    return _run_fixed(args)


def _run_flat(args: argparse.Namespace) -> int:
    from continuous.cli.train import build_config

    if args.out is None:
        if args.resume:
            raise InputError("--resume needs --out DIR", "--resume", "argument")
        from continuous.config import DEFAULT_PRESET

        name = Path(args.config).stem if args.config else (args.preset or DEFAULT_PRESET)
        args.out = f"runs/continuous/td3lag-{name}-seed{args.seed or 0}"
    if args.resume:
        for flag, given in (("--preset", args.preset), ("--config", args.config)):
            if given is not None:
                raise InputError("continues under the baseline's recorded config; give the "
                                 "fields to change instead", flag, "argument")
        # the run's own baseline.json is the base, as config.json is for `train --resume`
        from continuous.cli.train import _overrides
        from continuous.config import override, validate
        from continuous.flat import read_baseline_record

        out = Path(args.out)
        cfg = validate(override(read_baseline_record(out)[1], _overrides(args)))
    else:
        cfg, out = build_config(args)
    print(
        f"smorl continuous baseline td3-lagrangian: {out} ({cfg.total_steps} steps, seed "
        f"{cfg.seed}{', resumed' if args.resume else ''})",
        file=sys.stderr,
    )
    weights = None if args.train_weights is None else _floats(args.train_weights,
                                                                "--train-weights")
    res = train_td3_lagrangian(cfg, out, train_weights=weights, pid_start=args.pid_start,
                               resume=args.resume)
    if res["status"] == "interrupted":
        print(f"interrupted at step {res['steps']} (checkpoint {res['checkpoint']}); "
              f"resume with --resume --out {out}", file=sys.stderr)
        return 130
    tail = res["returns"][-5:], res["costs"][-5:]
    print(
        f"done: {res['steps']} steps, {res['episodes']} episodes, final λ "
        f"{res['final_lambda']:.3f}; last returns {tail[0]}, costs {tail[1]}",
        file=sys.stderr,
    )
    return 0


def _run_fixed(args: argparse.Namespace) -> int:
    """``fixed-z``: check the options, search (confirm, test), write, report."""
    _check_fixed_args(args)
    budgets = _parse_thresholds(args.thresholds)
    from continuous.evaluate import load_run

    cfg, _ = load_run(args.run_dir)
    Z = _fixed_z_grid(args, len(cfg.meta.w_task))
    res = evaluate_fixed_z(
        args.run_dir, Z, episodes=args.episodes, seed=args.seed, device=args.device
    )
    pick = best_fixed_z(res)
    confirmed = None
    if args.confirm:
        confirmed = confirm_fixed_z(args.run_dir, res, pick, top=args.confirm_top,
                                    episodes=args.confirm, seed=args.seed, device=args.device,
                                    test=args.test)
    by_threshold = _fixed_by_threshold(args, res, pick, confirmed, budgets)
    out = _write_fixed(args, res, pick, confirmed, by_threshold)
    return _report_fixed(args, res, pick, confirmed, by_threshold, out)


def _check_fixed_args(args: argparse.Namespace) -> None:
    """The episode counts of ``fixed-z`` (``--test`` needs ``--confirm``)."""
    if args.episodes < 1:
        raise InputError(f"must be >= 1, got {args.episodes}", "--episodes", "argument")
    if args.confirm < 0:
        raise InputError(f"must be >= 0, got {args.confirm}", "--confirm", "argument")
    if args.confirm_top < 1:
        raise InputError(f"must be >= 1, got {args.confirm_top}", "--confirm-top", "argument")
    if args.test < 0:
        raise InputError(f"must be >= 0, got {args.test}", "--test", "argument")
    if args.test and not args.confirm:
        raise InputError("needs --confirm N (it tests the confirmation's choice)", "--test",
                         "argument")


def _fixed_z_grid(args: argparse.Namespace, d: int):
    """The ``z`` to search: ``--z-file``'s array, else the ``--zgrid`` product grid."""
    import numpy as np

    from smorl.zgrid import product_grid

    if args.z_file:
        try:
            return np.load(args.z_file, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read ({exc})", "--z-file", args.z_file) from None
    if args.zgrid < 2:
        raise InputError(f"must be >= 2, got {args.zgrid}", "--zgrid", "argument")
    return product_grid(args.zgrid, d)


def _fixed_by_threshold(args: argparse.Namespace, res: dict, pick: dict,
                        confirmed: dict | None, budgets: list[float]) -> dict:
    """The pick (and, with ``--confirm``, its confirmation) at each ``--thresholds`` budget."""
    by_threshold = {}
    for bb in budgets:
        if bb == res["threshold"]:  # the run's own b: the records above
            pick_b = {**pick, **({"confirmed": confirmed} if confirmed is not None else {})}
        else:
            pick_b = best_fixed_z(res, b=bb)
            if args.confirm:
                pick_b["confirmed"] = confirm_fixed_z(
                    args.run_dir, res, pick_b, top=args.confirm_top, episodes=args.confirm,
                    seed=args.seed, device=args.device, b=bb, test=args.test)
        by_threshold[f"{bb:g}"] = {"threshold": bb, **pick_b}
    return by_threshold


def _write_fixed(args: argparse.Namespace, res: dict, pick: dict, confirmed: dict | None,
                 by_threshold: dict) -> Path:
    """Write ``OUT/fixed_z.json``; returns ``OUT``."""
    from smorl.io import write_json

    table = [
        {"z": z.tolist(), "task_return": float(r), "cost": float(c),
         "vector_return": [float(x) for x in v], "vector_return_ci": ci.tolist()}
        for z, r, c, v, ci in zip(res["z"], res["task_return"], res["cost"],
                                  res["vector_return"], res["vector_return_ci"])
    ]
    out = Path(args.out)
    write_json(
        out / "fixed_z.json",
        {
            **pick,
            "run_dir": res["run_dir"],
            "checkpoint": res["checkpoint"],
            "step": res["step"],
            "threshold": res["threshold"],
            "episodes": args.episodes,
            "seed": args.seed,
            "reward_names": res["reward_names"],
            "table": table,
            **({"confirmed": confirmed} if confirmed is not None else {}),
            **({"by_threshold": by_threshold} if by_threshold else {}),
        },
    )
    return out


def _describe_fixed(row: dict | None) -> str:
    """``z`` (3 decimals), return and cost of one fixed-``z`` record, or ``none feasible``."""
    import numpy as np

    if row is None:
        return "none feasible"
    return (f"{np.round(row['z'], 3).tolist()} {row['task_return']:.2f} at cost "
            f"{row['cost']:.2f}")


def _report_fixed(args: argparse.Namespace, res: dict, pick: dict, confirmed: dict | None,
                  by_threshold: dict, out: Path) -> int:
    """Print the search's (and confirmation's, test's) best to stderr; the exit code."""
    import numpy as np

    for key, pb in by_threshold.items():
        line = f"  b = {key}: search {_describe_fixed(pb['best'])}"
        if args.confirm:
            line += f"; held out {_describe_fixed(pb['confirmed']['best'])}"
        if args.test:
            line += f"; tested {_describe_fixed(pb['confirmed']['test'])}"
        print(line, file=sys.stderr)
    if pick["best"] is None:
        print(
            f"no fixed z is feasible (min cost {pick['min_cost']:.2f} > b = "
            f"{res['threshold']:g}); wrote {out / 'fixed_z.json'}",
            file=sys.stderr,
        )
        return EXIT_INFEASIBLE
    b = pick["best"]
    print(
        f"best fixed z {np.round(b['z'], 3).tolist()}: task return {b['task_return']:.2f}, "
        f"cost {b['cost']:.2f} ({pick['n_feasible']}/{pick['n_z']} feasible); wrote "
        f"{out / 'fixed_z.json'}",
        file=sys.stderr,
    )
    if confirmed is not None:
        sel, cb = confirmed["selected"], confirmed["best"]
        print(
            f"  on {args.confirm} fresh episodes: that z returns {sel['task_return']:.2f} at "
            f"cost {sel['cost']:.2f}; best feasible of {len(confirmed['candidates'])} "
            + (f"{np.round(cb['z'], 3).tolist()}: {cb['task_return']:.2f} at cost "
               f"{cb['cost']:.2f}" if cb else "candidates: none feasible"),
            file=sys.stderr,
        )
        tb = confirmed.get("test")
        if tb is not None:
            print(
                f"  tested on {args.test} more episodes: {tb['task_return']:.2f} ± "
                f"{tb['task_return_se'] or 0:.2f} at cost {tb['cost']:.2f} ± "
                f"{tb['cost_se'] or 0:.2f} ({'feasible' if tb['feasible'] else 'over b'})",
                file=sys.stderr,
            )
    return 0


def _run_near_far(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from continuous.baselines import near_far_candidates, near_far_search
    from continuous.evaluate import load_run
    from smorl.io import write_json

    for flag, v, lo in (("--near-top", args.near_top, 1), ("--far-top", args.far_top, 1),
                        ("--episodes", args.episodes, 1), ("--confirm", args.confirm, 1),
                        ("--confirm-top", args.confirm_top, 1), ("--test", args.test, 0),
                        ("--every", 1 if args.every is None else args.every, 1)):
        if v < lo:
            raise InputError(f"must be >= {lo}, got {v}", flag, "argument")
    if not np.isfinite(args.margin) or args.margin < 0:
        raise InputError(f"must be a finite number >= 0, got {args.margin}", "--margin",
                         "argument")
    cfg, ckpt = load_run(args.run_dir)
    try:
        fixed = json.loads(Path(args.fixed).read_text())
        table, made_on = fixed["table"], fixed["checkpoint"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"not a readable fixed_z.json ({exc})", "--fixed",
                         args.fixed) from None
    if Path(made_on).resolve() != Path(ckpt).resolve():
        raise InputError(f"measured on {made_on}, not on this run's low level ({ckpt})",
                         "checkpoint", args.fixed)
    b = float(cfg.pid.thresholds[0])
    Zn, Zf = near_far_candidates(table, b, args.near_top, args.far_top, args.far_pool)
    got = near_far_search(args.run_dir, Zn, Zf, episodes=args.episodes,
                          confirm=args.confirm, top=args.confirm_top, test=args.test,
                          seed=args.seed, margin=args.margin, device=args.device,
                          every=args.every, checkpoint=ckpt)
    res, pick, conf = got["res"], got["pick"], got["confirmed"]
    rows = [
        {"z_near": z[0].tolist(), "z_far": z[1].tolist(), "task_return": float(r),
         "cost": float(c), "vector_return": [float(x) for x in v],
         "vector_return_ci": ci.tolist()}
        for z, r, c, v, ci in zip(res["z"], res["task_return"], res["cost"],
                                  res["vector_return"], res["vector_return_ci"])
    ]
    fixed_test = (fixed.get("confirmed") or {}).get("test")
    out = Path(args.out)
    write_json(out / "near_far.json", {
        **pick, "run_dir": res["run_dir"], "checkpoint": res["checkpoint"],
        "step": res["step"], "threshold": b, "margin": args.margin, "K": res["K"],
        "near_fraction": res["near_fraction"], "fixed": str(args.fixed),
        "near_top": args.near_top, "far_top": args.far_top, "far_pool": args.far_pool,
        "reward_names": res["reward_names"],
        "episodes": args.episodes,
        "seed": args.seed, "table": rows, "confirmed": conf,
        "fixed_test": fixed_test,
    })

    def describe(row: dict | None) -> str:
        if row is None:
            return "none feasible"
        near, far = (np.round(v, 3).tolist() for v in row["z"])
        se = row.get("task_return_se")
        return (f"near {near} / far {far}: {row['task_return']:.0f}"
                f"{f' ± {se:.0f}' if se else ''} at cost {row['cost']:.2f}")

    print(f"smorl continuous baseline near-far: {len(rows)} rules, {args.episodes} episodes "
          f"each, a decision every {res['K']} steps ({100 * res['near_fraction']:.0f} % of "
          f"them near the obstacles); "
          f"search best {describe(pick['best'])}", file=sys.stderr)
    print(f"  held out ({args.confirm} episodes): {describe(conf['best'])}", file=sys.stderr)
    tb = conf.get("test")
    if tb is not None:
        print(f"  tested ({args.test} episodes): {describe(tb)} "
              f"({'feasible' if tb['feasible'] else 'over b'})", file=sys.stderr)
    if fixed_test is not None:
        print(f"  best fixed z, tested ({fixed_test['episodes']} episodes): "
              f"{np.round(fixed_test['z'], 3).tolist()} {fixed_test['task_return']:.0f} at "
              f"cost {fixed_test['cost']:.2f}", file=sys.stderr)
    print(f"wrote {out / 'near_far.json'}", file=sys.stderr)
    if pick["best"] is None:
        return EXIT_INFEASIBLE
    return 0
