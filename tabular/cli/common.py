"""Argument parsing helpers shared by the ``smorl tabular`` subcommands."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from smorl.errors import InputError
from smorl.zgrid import product_grid, validate_z
from tabular.model import TabularCMDP, load_cmdp


def add_cmdp_argument(p: argparse.ArgumentParser) -> None:
    """The CMDP of a subcommand: a file ``F.npz``, or ``--env mo-gymnasium:ID`` (with
    ``--env-kwargs`` and ``--gamma``) for the exact model of a finite MO-Gymnasium
    environment (:mod:`tabular.mo_gym`); exactly one of the two (checked by :func:`load`)."""
    p.add_argument("cmdp", metavar="F.npz", nargs="?", default=None,
                   help="tabular CMDP file (docs/formats.md format); or give --env")
    g = p.add_argument_group("a finite MO-Gymnasium environment instead of F.npz")
    g.add_argument("--env", metavar="mo-gymnasium:ID",
                   help="build the exact CMDP of this environment, e.g. "
                        "mo-gymnasium:deep-sea-treasure-v0 (time limits are not modelled)")
    g.add_argument("--env-kwargs", metavar="k=v,...",
                   help="constructor arguments of the environment, e.g. depth=7 (values: "
                        "int, float, true/false or text)")
    g.add_argument("--gamma", type=_discount, metavar="G",
                   help="discount of the environment's CMDP (default 0.99); only with --env")


def _discount(text: str) -> float:
    """``--gamma``: a number in ``[0, 1)`` (argparse type; exit 2 with one line otherwise)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--gamma must be a number, got {text!r}") from None
    if not (np.isfinite(v) and 0.0 <= v < 1.0):
        raise argparse.ArgumentTypeError(f"--gamma must be in [0, 1), got {text!r}")
    return v


def load(args: argparse.Namespace) -> TabularCMDP:
    """The CMDP of ``F.npz`` or of ``--env`` (exactly one; ``InputError`` otherwise)."""
    path, env = getattr(args, "cmdp", None), getattr(args, "env", None)
    kwargs, gamma = getattr(args, "env_kwargs", None), getattr(args, "gamma", None)
    if path is not None and env is not None:
        raise InputError(f"give either F.npz ({path}) or --env, not both", "--env", "argument")
    if env is None:
        if path is None:
            raise InputError("a CMDP is required: give F.npz or --env mo-gymnasium:ID",
                             "F.npz", "argument")
        for name, val in (("--env-kwargs", kwargs), ("--gamma", gamma)):
            if val is not None:
                raise InputError("only with --env (a CMDP file carries its own)", name,
                                 "argument")
        return load_cmdp(path)
    from tabular.mo_gym import build_cmdp, parse_env_kwargs, parse_env_spec

    env_id = parse_env_spec(env)
    return build_cmdp(env_id, parse_env_kwargs(kwargs), gamma)


def parse_floats(text: str | None, name: str, length: int | None = None) -> np.ndarray | None:
    """``"1,0,0.5"`` → array; ``InputError`` naming the option on a bad value."""
    if text is None:
        return None
    try:
        vals = np.array([float(t) for t in text.split(",") if t.strip() != ""])
    except ValueError:
        raise InputError(
            f"expected comma-separated numbers, got {text!r}", name, "argument"
        ) from None
    if vals.size == 0 or not np.all(np.isfinite(vals)):
        raise InputError(f"expected finite comma-separated numbers, got {text!r}", name, "argument")
    if length is not None and vals.size != length:
        raise InputError(f"expected {length} numbers, got {vals.size}", name, "argument")
    return vals


def parse_ints(text: str | None, name: str, upper: int) -> np.ndarray | None:
    """``"0,1,2"`` → int array with entries in ``[0, upper)``, distinct."""
    if text is None:
        return None
    try:
        vals = np.array([int(t) for t in text.split(",") if t.strip() != ""], dtype=int)
    except ValueError:
        raise InputError(
            f"expected comma-separated integers, got {text!r}", name, "argument"
        ) from None
    if vals.size == 0:
        raise InputError("expected at least one index", name, "argument")
    if vals.min() < 0 or vals.max() >= upper:
        raise InputError(f"indices must be in [0, {upper}), got {vals.tolist()}", name, "argument")
    if len(set(vals.tolist())) != vals.size:
        raise InputError(f"repeated index in {vals.tolist()}", name, "argument")
    return vals


def add_z_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--z-file", metavar="Z.npy", help="(nz, d) array of scalarizations in [0, 1]")
    g.add_argument(
        "--zgrid",
        type=int,
        metavar="N",
        help="product grid of linspace(0, 1, N) in each dimension, C order",
    )


def load_z(args: argparse.Namespace, d: int) -> np.ndarray:
    """The z grid from ``--z-file`` or ``--zgrid`` (validated)."""
    if args.zgrid is not None:
        if args.zgrid < 1:
            raise InputError(f"must be >= 1, got {args.zgrid}", "--zgrid", "argument")
        if args.zgrid**d > 100_000:
            raise InputError(
                f"{args.zgrid}^{d} grid points is too many (max 100000)", "--zgrid", "argument"
            )
        return product_grid(args.zgrid, d)
    path = args.z_file
    try:
        z = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError("file does not exist", None, path) from None
    except (ValueError, OSError, EOFError):
        raise InputError("not a readable .npy array", None, path) from None
    if not isinstance(z, np.ndarray) or z.dtype.kind not in "biuf":
        raise InputError("must hold a numeric (nz, d) array", "z", path)
    return validate_z(z, d, path)


def positive_float(name: str):
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not np.isfinite(v) or v <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be > 0, got {text!r}")
        return v

    return conv


def front_tolerance(text: str) -> float:
    """``--tol``: a positive finite number (argparse type; exit 2 with one line otherwise)."""
    import argparse
    import math

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--tol must be a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"--tol must be a positive number, got {text!r}")
    return v


def add_tol_argument(p) -> None:
    """``--tol ε`` of the front commands (default :data:`~tabular.exact.fronts.FRONT_TOL`)."""
    from tabular.exact.fronts import FRONT_TOL

    p.add_argument(
        "--tol",
        type=front_tolerance,
        default=FRONT_TOL,
        metavar="EPS",
        help=(
            "front accuracy: the reported points' support function is within EPS of the "
            "exact one at every weight, objectives rescaled to unit range "
            f"(default {FRONT_TOL:g}: exact to the LP's accuracy; 1e-6 gives far fewer points)"
        ),
    )


def positive_int(name: str):
    """argparse type: an integer ≥ 1 (exit 2 with one line otherwise)."""

    def conv(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if v < 1:
            raise argparse.ArgumentTypeError(f"{name} must be >= 1, got {text!r}")
        return v

    return conv


def add_limit_arguments(p, what: str = "front") -> None:
    """``--max-calls N`` and ``--time-limit SECONDS`` of the exact front commands."""
    from tabular.exact.fronts import MAX_CALLS

    p.add_argument(
        "--max-calls", type=positive_int("--max-calls"), default=MAX_CALLS, metavar="N",
        help=f"stop each {what} after N oracle (LP) calls (default {MAX_CALLS}); a stopped run "
             "writes status 'incomplete' with a certified gap_bound and exits 4")
    p.add_argument(
        "--time-limit", type=positive_float("--time-limit"), default=None, metavar="SECONDS",
        help="stop after this many seconds in all (default: no limit); as for --max-calls")


def report_incomplete(command: str, parts) -> None:
    """One line on stderr for an exact result stopped by a limit. ``parts``: ``(name,
    FrontResult)`` pairs (the incomplete ones are named)."""
    bits = [f"{n}: stopped at {f.stop_reason}, gap ≤ {f.gap_bound:.3g}" for n, f in parts
            if f is not None and f.status == "incomplete"]
    print(f"smorl tabular {command}: incomplete (not the exact front) — " + "; ".join(bits)
          + " (relative to each objective's range); raise --max-calls/--time-limit",
          file=sys.stderr)


def add_objectives_argument(p) -> None:
    """``--objectives i,j,...`` of the front commands."""
    p.add_argument("--objectives", metavar="i,j,...",
                   help="reward dimensions of the fronts (default: every non-cost dimension)")


def resolve_objectives(text: str | None, cmdp, default=None) -> np.ndarray:
    """The objective dims from ``--objectives`` (default ``default``, else every non-cost
    dimension); ``InputError`` if there are none."""
    obj = parse_ints(text, "--objectives", cmdp.d)
    if obj is None:
        obj = cmdp.objective_dims if default is None else np.asarray(default, dtype=int)
    if obj.size == 0:
        raise InputError("no objectives: every dimension is a cost; pass --objectives",
                         "--objectives", "argument")
    return obj
