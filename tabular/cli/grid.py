"""``smorl tabular grid`` — write the corridor gridworld (or a Garnet CMDP) as ``.npz``."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from smorl.errors import InputError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="F.npz", help="output file (written atomically)")
    p.add_argument(
        "--kind",
        choices=("corridor", "garnet"),
        default="corridor",
        help="corridor gridworld (default) or a random Garnet CMDP",
    )
    g = p.add_argument_group("corridor")
    g.add_argument("--length", type=int, default=12, help="corridor length in cells (default 12)")
    g.add_argument("--width", type=int, default=7, help="corridor width in cells (default 7)")
    g.add_argument(
        "--obstacles",
        type=int,
        default=8,
        help="obstacle cells clustered in the centre (default 8)",
    )
    g.add_argument(
        "--slip",
        type=float,
        default=0.1,
        help="probability of a uniformly random action (default 0.1)",
    )
    g.add_argument(
        "--goal-reward", type=float, default=10.0, help="reward for reaching the goal (default 10)"
    )
    c = p.add_argument_group("both")
    c.add_argument("--gamma", type=float, default=0.95, help="discount in [0, 1) (default 0.95)")
    c.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="cost threshold b (corridor default 0.02; garnet default: binding, "
        "halfway between the least and the unconstrained cost)",
    )
    c.add_argument(
        "--seed", type=int, default=0, help="seed of the layout / random CMDP (default 0)"
    )
    r = p.add_argument_group("garnet")
    r.add_argument("--states", type=int, default=50, help="garnet: number of states (default 50)")
    r.add_argument("--actions", type=int, default=4, help="garnet: number of actions (default 4)")
    r.add_argument(
        "--dims", type=int, default=3, help="garnet: reward dimensions incl. costs (default 3)"
    )
    r.add_argument("--costs", type=int, default=1, help="garnet: cost dimensions (default 1)")
    r.add_argument(
        "--branching", type=int, default=3, help="garnet: successors per (s, a) (default 3)"
    )


def run(args: argparse.Namespace) -> int:
    from tabular.gridworld import corridor, garnet, set_binding_thresholds

    if not 0.0 <= args.gamma < 1.0:
        raise InputError(f"must be in [0, 1), got {args.gamma}", "--gamma", "argument")
    if args.threshold is not None and not (np.isfinite(args.threshold) and args.threshold >= 0):
        raise InputError(
            f"must be a non-negative number, got {args.threshold}", "--threshold", "argument"
        )
    try:
        if args.kind == "corridor":
            if not 0.0 <= args.slip <= 1.0:
                raise InputError(f"must be in [0, 1], got {args.slip}", "--slip", "argument")
            cmdp = corridor(
                length=args.length,
                width=args.width,
                n_obstacles=args.obstacles,
                slip=args.slip,
                gamma=args.gamma,
                threshold=0.02 if args.threshold is None else args.threshold,
                goal_reward=args.goal_reward,
                seed=args.seed,
            )
        else:
            for name in ("states", "actions", "dims", "branching"):
                if getattr(args, name) < 1:
                    raise InputError(
                        f"must be >= 1, got {getattr(args, name)}", f"--{name}", "argument"
                    )
            if not 0 <= args.costs < args.dims:
                raise InputError(f"must be in [0, --dims), got {args.costs}", "--costs", "argument")
            cmdp = garnet(
                args.states,
                args.actions,
                args.dims,
                args.costs,
                args.branching,
                args.gamma,
                rng=np.random.default_rng(args.seed),
            )
            if args.costs:
                cmdp = (
                    set_binding_thresholds(cmdp)
                    if args.threshold is None
                    else cmdp.with_thresholds(np.full(args.costs, args.threshold))
                )
    except ValueError as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(str(exc), None, "argument") from None
    cmdp.save(args.out)
    print(
        f"wrote {args.out}: S={cmdp.S} A={cmdp.A} d={cmdp.d} m={cmdp.m} "
        f"gamma={cmdp.gamma} b={cmdp.thresholds.tolist()}",
        file=sys.stderr,
    )
    return 0
