"""Numerical checks of the paper's claims and of the project's conventions
(the claims and their numbering: docs/claims.md).

One module per claim (``claim01_boltzmann`` … ``claim11_entropy_near_obstacles``), each
with ``check(*, quick=False, seed=0, out_dir=None) -> CheckResult``; the registry runs
them by number, and ``smorl checks`` prints the table (:mod:`proofs_checks.cli`).
"""

from proofs_checks.base import CheckResult
from proofs_checks.registry import CLAIMS, run_check

__all__ = ["CLAIMS", "CheckResult", "run_check"]
