"""The registry of claim checks, in claim order (numbered as in docs/claims.md).

Each entry imports its module lazily, so ``smorl checks --only 1`` never imports the
meta-policy solvers.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from proofs_checks.base import CONVENTION, MEASUREMENT, PAPER, Check, CheckResult

#: claim → (module, title, kind)
CLAIMS: dict[int, tuple[str, str, str]] = {
    1: ("claim01_boltzmann", "Eq. 5: Boltzmann maximises E[J] + αH", CONVENTION),
    2: ("claim02_duality", "CMDP strong duality (VI inner, 1-D convex outer)", CONVENTION),
    3: ("claim03_randomisation", "optimal policy randomises in ≤ m states", CONVENTION),
    4: ("claim04_switching", "switching breaks stationary feasibility (and the converse)", PAPER),
    5: ("claim05_smdp", "option-SMDP = flat on augmented state; contraction γ^K", CONVENTION),
    6: ("claim06_relabeling", "relabeling: z·(vector TD fixed point) = scalar TD", CONVENTION),
    7: ("claim07_soft_dual", "soft dual convex, g' = b − C; entropy vs α", CONVENTION),
    8: ("claim08_pid", "PID: PGA, converges to λ*, K_P>0 smaller overshoot", PAPER),
    9: ("claim09_front_order", "F_fixed ⊑ F_switch ⊑ F_LP, hypervolume gaps", CONVENTION),
    10: ("claim10_paper_vs_soft", "paper backup vs soft backup on the corridor", MEASUREMENT),
    11: (
        "claim11_entropy_near_obstacles",
        "Q2: entropy lower next to obstacles, along collision",
        PAPER,
    ),
}


def get_check(claim: int) -> Check:
    """The :class:`Check` for ``claim`` (imports its module)."""
    module, title, kind = CLAIMS[claim]
    mod = importlib.import_module(f"proofs_checks.{module}")
    return Check(claim=claim, title=title, fn=mod.check, kind=kind)


def run_check(
    claim: int, *, quick: bool = False, seed: int = 0, out_dir: Path | None = None
) -> CheckResult:
    """Run one claim's check and return its result."""
    return get_check(claim).run(quick=quick, seed=seed, out_dir=out_dir)
