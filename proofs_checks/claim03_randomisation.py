"""Claim 3: with ``m`` constraints an optimal policy randomises in at most ``m`` states.

The occupancy LP (docs/math.md §2) has ``S`` flow rows and ``m`` cost rows, so a basic
optimal solution has at most ``S + m`` positive ``x[s,a]``; every visited state needs at
least one, hence at most ``m`` visited states carry a second action (Altman 1999,
Thm 3.8). The vertex solution of :func:`tabular.exact.lp.solve_cmdp` (HiGHS dual simplex) is
inspected on seeded Garnet CMDPs with ``m ∈ {1, 2, 3}`` binding constraints: count the
visited states whose policy puts mass ``> RANDOMISED_TOL`` on two or more actions, and
the number of active cost rows. The flow equations of the returned occupancy are checked
too (``x`` really is the occupancy of the returned policy).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from proofs_checks.base import CONVENTION, CheckResult
from tabular.exact.lp import solve_cmdp
from tabular.exact.planning import occupancy
from tabular.gridworld import garnet, set_binding_thresholds

#: A state randomises if ≥ 2 actions have policy mass above this.
RANDOMISED_TOL = 1e-7
#: A state is visited if its occupancy exceeds this (relative to max occupancy).
VISITED_TOL = 1e-9
#: ‖x_LP − occupancy(π_LP)‖_∞ relative.
FLOW_TOL = 1e-7
#: A cost row is active if |C − b| ≤ this·max(1, b).
ACTIVE_TOL = 1e-7


def check(*, quick: bool = False, seed: int = 0, out_dir: Path | None = None) -> CheckResult:
    rng = np.random.default_rng(seed)
    per_m = 2 if quick else 5
    rows, worst_excess, worst_flow = [], -np.inf, 0.0
    for m in (1, 2, 3):
        for _ in range(per_m):
            fraction = 0.5
            cmdp = garnet(15 if quick else 30, 4, d=1 + m, n_costs=m, gamma=0.9, rng=rng)
            while True:
                c = set_binding_thresholds(cmdp, fraction)
                sol = solve_cmdp(c, method="highs-ds")
                if sol.status == "optimal" or fraction >= 1.0:
                    break
                fraction += 0.1  # jointly infeasible: loosen all thresholds a little
            if sol.status != "optimal":
                continue
            x = sol.occupancy
            visited = x.sum(axis=1) > VISITED_TOL * x.sum(axis=1).max()
            n_rand = int(np.sum(visited & (np.sum(sol.policy > RANDOMISED_TOL, axis=1) >= 2)))
            active = int(
                np.sum(
                    np.abs(sol.costs - c.thresholds) <= ACTIVE_TOL * np.maximum(1.0, c.thresholds)
                )
            )
            flow = float(np.max(np.abs(x - occupancy(c, sol.policy))) / max(1.0, x.max()))
            worst_excess = max(worst_excess, n_rand - m)
            worst_flow = max(worst_flow, flow)
            rows.append(
                {
                    "m": m,
                    "S": c.S,
                    "randomised_states": n_rand,
                    "active_constraints": active,
                    "visited_states": int(visited.sum()),
                    "flow_residual": flow,
                }
            )
    passed = len(rows) == 3 * per_m and worst_excess <= 0 and worst_flow <= FLOW_TOL
    hist = {f"m={m}": [r["randomised_states"] for r in rows if r["m"] == m] for m in (1, 2, 3)}
    return CheckResult(
        claim=3,
        title="m constraints: an optimal policy randomises in ≤ m states",
        description=(
            f"{len(rows)} Garnet CMDPs ({per_m} per m in 1..3, thresholds halfway between "
            "least and unconstrained cost); vertex solution of the occupancy LP (HiGHS dual "
            "simplex); randomised = visited state with ≥ 2 actions of mass > "
            f"{RANDOMISED_TOL:g}."
        ),
        measured={
            "randomised_states_per_m": hist,
            "max_randomised_minus_m": int(worst_excess),
            "max_flow_residual": worst_flow,
            "instances": rows,
        },
        tolerance={
            "randomised": RANDOMISED_TOL,
            "visited": VISITED_TOL,
            "flow": FLOW_TOL,
            "active": ACTIVE_TOL,
        },
        passed=bool(passed),
        kind=CONVENTION,
        notes=f"randomised-state counts {hist}"
        if passed
        else "a vertex optimum randomised in more than m states (or an LP failed)",
    )
