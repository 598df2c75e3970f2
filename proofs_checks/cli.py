"""``smorl checks [--json OUT] [--only N,M] [--out-dir DIR] [--quick] [--seed S]``.

Runs the claim checks of :mod:`proofs_checks.registry`, prints one table row per claim
on stdout (claim, kind, verdict, seconds, the key numbers) and, with ``--json``, writes
every result (measured numbers, tolerances, verdicts, saved instances) atomically.
Exit 0 if every check passes, 1 if any fails (a check that raises counts as failed and
its error is reported in its row), 2 on bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import traceback
from collections.abc import Iterator
from pathlib import Path

from proofs_checks.base import CheckResult
from proofs_checks.registry import CLAIMS, run_check
from smorl.errors import EXIT_FAILED_CHECK, EXIT_OK, InputError
from smorl.io import write_json

#: Where counterexample instances go unless ``--out-dir`` says otherwise.
DEFAULT_OUT_DIR = Path("runs") / "checks"


def add_commands(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    """Add the ``checks`` options to ``parser`` (the ``smorl checks`` group)."""
    parser.add_argument(
        "--json",
        metavar="OUT",
        default=None,
        help="write all results (measured numbers, tolerances, verdicts) here",
    )
    parser.add_argument(
        "--only",
        metavar="N,M",
        default=None,
        help=f"comma-separated claim numbers to run (default: all of {min(CLAIMS)}..{max(CLAIMS)})",
    )
    parser.add_argument(
        "--out-dir",
        metavar="DIR",
        default=str(DEFAULT_OUT_DIR),
        help="directory for saved counterexample/witness instances (.npz) "
        f"(default: {DEFAULT_OUT_DIR})",
    )
    parser.add_argument(
        "--quick", action="store_true", help="smaller instances (what the tests run)"
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of every instance construction and search (default 0)",
    )
    parser.set_defaults(handler=run)


def parse_only(text: str | None) -> list[int]:
    """``"1,4"`` → ``[1, 4]``; raises :class:`InputError` on anything else."""
    if text is None:
        return sorted(CLAIMS)
    out = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            n = int(part)
        except ValueError:
            raise InputError(f"not a claim number: {part!r}", "--only", "argument") from None
        if n not in CLAIMS:
            raise InputError(
                f"no claim {n} (claims are {min(CLAIMS)}..{max(CLAIMS)})", "--only", "argument"
            )
        if n not in out:
            out.append(n)
    if not out:
        raise InputError("no claim numbers given", "--only", "argument")
    return out


def _errored(claim: int, exc: BaseException) -> CheckResult:
    _, title, kind = CLAIMS[claim]
    tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
    return CheckResult(
        claim=claim,
        title=title,
        description="the check raised an exception",
        measured={"error": tb},
        tolerance={},
        passed=False,
        kind=kind,
        notes=f"error: {tb}",
    )


def format_table(results: list[CheckResult]) -> str:
    """A plain-text table, one row per claim."""
    lines = [f"{'claim':>5}  {'kind':<11} {'verdict':<7} {'sec':>6}  summary"]
    for r in results:
        summary = r.notes.replace("\n", " ")
        if len(summary) > 400:
            summary = summary[:397] + "..."
        lines.append(
            f"{r.claim:>5}  {r.kind:<11} {r.verdict:<7} {r.seconds:>6.1f}  {r.title}: {summary}"
        )
        for p in r.instance_paths:
            lines.append(f"{'':>5}  {'':<11} {'':<7} {'':>6}  instance: {p}")
    n_fail = sum(not r.passed for r in results)
    lines.append(f"{len(results) - n_fail}/{len(results)} checks pass")
    return "\n".join(lines)


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """While the checks run, send file descriptor 1 to stderr, so that banners printed by
    compiled solvers (HiGHS prints one) do not end up in the table on stdout."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no real stdout (e.g. captured): nothing to protect
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def run(args: argparse.Namespace) -> int:
    claims = parse_only(args.only)
    if args.seed < 0:
        raise InputError(f"must be >= 0, got {args.seed}", "--seed", "argument")
    out_dir = Path(args.out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("exists and is not a directory", "--out-dir", str(out_dir))
    results = []
    with _stdout_to_stderr():
        for n in claims:
            print(f"smorl checks: claim {n} ...", file=sys.stderr, flush=True)
            try:
                res = run_check(n, quick=args.quick, seed=args.seed, out_dir=out_dir)
            except Exception as exc:  # a crash is a failed check, reported in its row
                res = _errored(n, exc)
            results.append(res)
            print(
                f"smorl checks: claim {n} {res.verdict} ({res.seconds:.1f} s)",
                file=sys.stderr,
                flush=True,
            )
    print(format_table(results))
    if args.json:
        write_json(
            args.json,
            {
                "all_passed": all(r.passed for r in results),
                "quick": bool(args.quick),
                "seed": args.seed,
                "results": [r.to_dict() for r in results],
            },
        )
    return EXIT_OK if all(r.passed for r in results) else EXIT_FAILED_CHECK
