"""The typed result every check returns, and the small helpers the checks share.

A check is a function ``check(*, quick=False, seed=0, out_dir=None) -> CheckResult``:
it builds its instances from ``seed`` (explicit ``np.random.Generator``, no global RNG),
measures, compares the measured numbers with *named* tolerances and returns a verdict.
Checks that find counterexamples save them as CMDP ``.npz`` files (loadable by
:func:`tabular.model.load_cmdp`) under ``out_dir`` and list the paths.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

#: ``kind`` of a check: a statement the paper makes (may honestly fail), or one of the
#: project's own conventions/derivations (must pass; a failure is a bug somewhere).
PAPER = "paper"
CONVENTION = "convention"
MEASUREMENT = "measurement"


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one claim check.

    Attributes:
        claim: claim number, 1–11, as numbered in docs/claims.md.
        title: a few words naming the claim.
        description: what was built, measured and compared (one paragraph).
        measured: the measured numbers (JSON-able: floats, ints, lists, short strings).
        tolerance: named tolerances the verdict used, e.g. ``{"objective_gap": 1e-7}``.
        passed: the verdict.
        kind: :data:`PAPER` (the paper's claim, may honestly fail), :data:`CONVENTION`
            (must pass: a failure is a bug) or :data:`MEASUREMENT` (numbers;
            passes when they were computed to tolerance).
        instance_paths: saved ``.npz`` instances (counterexamples, witnesses).
        notes: why it passed or failed, in words.
        seconds: wall time of the check.
    """

    claim: int
    title: str
    description: str
    measured: dict[str, Any]
    tolerance: dict[str, float]
    passed: bool
    kind: str = CONVENTION
    instance_paths: tuple[str, ...] = ()
    notes: str = ""
    seconds: float = 0.0

    @property
    def instance_path(self) -> str | None:
        """The first saved instance, or ``None``."""
        return self.instance_paths[0] if self.instance_paths else None

    @property
    def verdict(self) -> str:
        return "pass" if self.passed else "FAIL"

    def to_dict(self) -> dict[str, Any]:
        return {
            "claim": self.claim,
            "title": self.title,
            "kind": self.kind,
            "passed": bool(self.passed),
            "verdict": self.verdict,
            "description": self.description,
            "measured": self.measured,
            "tolerance": self.tolerance,
            "instance_paths": list(self.instance_paths),
            "instance_path": self.instance_path,
            "notes": self.notes,
            "seconds": self.seconds,
        }


class CheckFn(Protocol):
    def __call__(
        self, *, quick: bool = False, seed: int = 0, out_dir: Path | None = None
    ) -> CheckResult: ...


@dataclass(frozen=True)
class Check:
    """A registered check: its claim number, title and function."""

    claim: int
    title: str
    fn: CheckFn
    kind: str = CONVENTION

    def run(
        self, *, quick: bool = False, seed: int = 0, out_dir: Path | None = None
    ) -> CheckResult:
        from proofs_checks._threads import single_threaded_blas

        t0 = time.perf_counter()
        with single_threaded_blas():
            res = self.fn(quick=quick, seed=seed, out_dir=out_dir)
        return replace(res, seconds=round(time.perf_counter() - t0, 3))


def rel_err(a: float, b: float) -> float:
    """``|a − b| / max(1, |b|)``."""
    return abs(float(a) - float(b)) / max(1.0, abs(float(b)))


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0
