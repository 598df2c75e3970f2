"""Errors that the CLI turns into exit codes (docs/formats.md "Exit codes")."""

from __future__ import annotations

EXIT_OK = 0
EXIT_FAILED_CHECK = 1
EXIT_BAD_INPUT = 2
EXIT_INFEASIBLE = 3
#: An exact solver stopped at a limit (``--max-calls``, ``--time-limit``, ``--max-iter``):
#: the JSON is written with ``"status": "incomplete"`` and a certified bound on the gap.
EXIT_INCOMPLETE = 4


class InputError(ValueError):
    """Bad user input: reported as one line ``file: field: problem`` and exit code 2.

    Args:
        problem: what is wrong, in words.
        field: the offending field, key or option (optional).
        source: the file (or "argument") the field comes from (optional).
    """

    def __init__(self, problem: str, field: str | None = None, source: str | None = None):
        self.problem = problem
        self.field = field
        self.source = source
        super().__init__(self.line())

    def line(self) -> str:
        parts = [p for p in (self.source, self.field) if p]
        return ": ".join([*parts, self.problem])

    def with_source(self, source: str) -> InputError:
        """Return a copy that names ``source`` (e.g. the npz path) if none was set."""
        return InputError(self.problem, self.field, self.source or source)
