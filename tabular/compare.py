"""Fixed vs switching scalarizations: ``F_fixed(Z) ⊑ F_switch(Z, K) ⊑ F_LP`` (MATH.md §3).

* ``F_LP`` — :func:`tabular.fronts.lp_front` on the CMDP (all stationary policies, ``C ≤ b``).
* ``F_fixed(Z)`` — :func:`tabular.fronts.fixed_front`: the feasible canonical options.
* ``F_switch(Z, K)`` — ``lp_front`` on the option SMDP
  (:func:`tabular.options.option_smdp_cmdp`: actions = options, ``P^K``, ``R^K``, ``γ^K``).

The three hypervolumes are measured against **one** reference point,
:func:`smorl.pareto.default_reference_point` of the union of the three fronts (10% of the
range below the worst point in each objective), so they are comparable.

"Rescued" scalarizations: grid points ``z`` whose fixed policy ``π_z`` violates the
constraint, yet which the task-optimal feasible switching meta-policy (the LP optimum
on the SMDP for ``w_task``) uses with positive probability — its discounted occupancy of
``z``'s option exceeds :data:`USE_TOL` of the total. Grid points that share an option are
indistinguishable to the meta-policy and are listed together.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smorl.pareto import default_reference_point, hypervolume
from tabular.model import TabularCMDP
from tabular.options import option_models, option_smdp_cmdp
from tabular.planning import policy_return

#: An option counts as "used" if its share of the discounted occupancy exceeds this.
USE_TOL = 1e-9


@dataclass(frozen=True)
class FrontSummary:
    """One front: ``points`` ``(n, k)`` (extreme points) and its ``hypervolume``."""

    points: np.ndarray
    hypervolume: float
    status: str


@dataclass(frozen=True)
class Comparison:
    """The three fronts and the rescued scalarizations.

    Attributes:
        objectives: ``(k,)`` reward dimensions of the fronts.
        reference_point: ``(k,)`` shared hypervolume reference.
        lp, fixed, switch: the fronts.
        K: option length.
        fixed_costs: ``(nz, m)`` ``C(π_z)`` of every grid point.
        switch_status: status of the task-optimal switching LP (``"optimal"``/``"infeasible"``).
        switch_values: ``(d,)`` its values; switch_share: ``(nz,)`` occupancy share of each
            grid point's option (shared by the points of one option).
        rescued: indices of grid points infeasible as fixed choices yet used by it.
        n_options: distinct options of the grid.
    """

    objectives: np.ndarray
    reference_point: np.ndarray
    lp: FrontSummary
    fixed: FrontSummary
    switch: FrontSummary
    K: int
    fixed_costs: np.ndarray
    switch_status: str
    switch_values: np.ndarray
    switch_share: np.ndarray
    rescued: np.ndarray
    n_options: int

    def to_json(self, z: np.ndarray, thresholds: np.ndarray) -> dict:
        """The INTERFACE.md keys (``lp, fixed, switch, reference_point``) and extras."""

        def front(f: FrontSummary) -> dict:
            return {"points": f.points, "hypervolume": f.hypervolume, "status": f.status}

        return {
            "objectives": self.objectives,
            "reference_point": self.reference_point,
            "lp": front(self.lp),
            "fixed": front(self.fixed),
            "switch": front(self.switch),
            "K": self.K,
            "n_options": self.n_options,
            "rescued": [
                {"index": int(i), "z": z[i], "fixed_cost": self.fixed_costs[i],
                 "switch_share": float(self.switch_share[i])}
                for i in self.rescued
            ],
            "switch_optimum": {"status": self.switch_status, "values": self.switch_values,
                               "share": self.switch_share},
            "thresholds": thresholds,
        }


def compare_fronts(
    cmdp: TabularCMDP, Z: np.ndarray, K: int, objectives: np.ndarray | None = None
) -> Comparison:
    """``F_LP``, ``F_fixed(Z)``, ``F_switch(Z, K)``, hypervolumes and rescued ``z`` (docstring)."""
    from tabular.fronts import fixed_front, lp_front
    from tabular.lp import solve_cmdp

    obj = cmdp.objective_dims if objectives is None else np.asarray(objectives, dtype=int)
    models = option_models(cmdp, Z, K)
    smdp = option_smdp_cmdp(cmdp, models)
    f_lp = lp_front(cmdp, objectives=obj)
    f_fixed = fixed_front(cmdp, Z, objectives=obj)
    f_switch = lp_front(smdp, objectives=obj)
    sets = [np.asarray(f.points, float).reshape(-1, obj.size) for f in (f_lp, f_fixed, f_switch)]
    nonempty = [s for s in sets if s.size]
    ref = default_reference_point(*nonempty) if nonempty else np.zeros(obj.size)
    summaries = [FrontSummary(points=s, hypervolume=hypervolume(s, ref) if s.size else 0.0,
                              status=f.status) for s, f in zip(sets, (f_lp, f_fixed, f_switch))]

    cost_u = np.array([-policy_return(cmdp, pi)[cmdp.cost_dims] for pi in models.policies])
    fixed_costs = cost_u[models.option_of_z].reshape(models.nz, cmdp.m)
    sol = solve_cmdp(smdp)
    share_u = np.zeros(models.n_options)
    if sol.status == "optimal":
        occ = np.maximum(np.asarray(sol.occupancy, float), 0.0)  # (S, U)
        share_u = occ.sum(axis=0) / occ.sum()
    share = share_u[models.option_of_z]
    infeasible_fixed = np.any(fixed_costs > cmdp.thresholds[None, :] + 1e-9, axis=1)
    rescued = np.flatnonzero(infeasible_fixed & (share > USE_TOL))
    return Comparison(
        objectives=obj, reference_point=ref, lp=summaries[0], fixed=summaries[1],
        switch=summaries[2], K=models.K, fixed_costs=fixed_costs, switch_status=sol.status,
        switch_values=np.asarray(sol.values, float), switch_share=share, rescued=rescued,
        n_options=models.n_options,
    )
