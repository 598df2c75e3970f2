"""Fixed vs switching scalarizations: ``F_fixed(Z) ⊑ F_switch(Z, K) ⊑ F_LP`` (docs/math.md §3).

* ``F_LP`` — :func:`tabular.exact.fronts.lp_front` on the CMDP (all stationary policies, ``C ≤ b``).
* ``F_fixed(Z)`` — :func:`tabular.exact.fronts.fixed_front`: the feasible canonical options.
* ``F_switch(Z, K)`` — ``lp_front`` on the option SMDP
  (:func:`tabular.exact.options.option_smdp_cmdp`: actions = options, ``P^K``, ``R^K``, ``γ^K``).

The three hypervolumes are measured against **one** reference point,
:func:`smorl.pareto.default_reference_point` of the union of the three fronts (10% of the
range below the worst point in each objective), so they are comparable.

``hypervolume`` is the standard hypervolume indicator of the reported points
(:func:`smorl.pareto.hypervolume`), the same quantity ``smorl tabular front`` reports and
what an independent tool computes from ``points``. Because ``F_LP`` and ``F_switch`` are
polytopes (mixtures of policies are policies), the volume dominated by their achievable
set is that of the convex hull of the extreme points, ``hypervolume_hull``
(:func:`hull_hypervolume`); only the hull volumes are guaranteed to be ordered,
``HV_hull(F_fixed) ≤ HV_hull(F_switch) ≤ HV_hull(F_LP)``, by ``⊑``. The points-only
indicator is *not* monotone: a vertex of ``F_switch`` may lie inside a face of ``F_LP``,
so ``F_switch`` can score higher than ``F_LP`` on it. Compare fronts by
``hypervolume_hull``.

"Rescued" scalarizations: grid points ``z`` whose fixed policy ``π_z`` violates the
constraint, yet which the task-optimal feasible switching meta-policy (the LP optimum
on the SMDP for ``w_task``) uses with positive probability — its discounted occupancy of
``z``'s option exceeds :data:`USE_TOL` of the total. Grid points that share an option are
indistinguishable to the meta-policy and are listed together.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from smorl.pareto import default_reference_point, hypervolume
from tabular.exact.options import option_models, option_smdp_cmdp
from tabular.exact.planning import policy_return
from tabular.model import TabularCMDP

#: An option counts as "used" if its share of the discounted occupancy exceeds this.
USE_TOL = 1e-9


def hull_hypervolume(points: np.ndarray, reference_point: np.ndarray) -> float:
    """Volume of ``{y ≥ ref : y ≤ q for some q ∈ conv(points)}`` (maximisation).

    That set is the convex hull of the points with every subset of their coordinates
    replaced by the reference's (each box ``[ref, q]`` is the hull of its corners, and
    corners are linear in ``q``), so its volume is one Qhull call. Points not strictly
    above the reference in every objective are dropped (exact when the reference lies
    below all points, as the default one does).
    """
    pts = np.asarray(points, float)
    ref = np.asarray(reference_point, float)
    if pts.size == 0:
        return 0.0
    pts = pts.reshape(-1, ref.size)
    pts = pts[np.all(pts > ref, axis=1)]
    if len(pts) == 0:
        return 0.0
    k = ref.size
    if k == 1:
        return float(pts[:, 0].max() - ref[0])
    import moocore

    # Corners with the coordinates in a mask M set to the reference. A corner whose free
    # coordinates are weakly dominated by another point's is inside that point's box, so
    # not a vertex of the hull: per mask only the non-dominated projections are kept
    # (moocore, O(n log n)), which cuts the Qhull input several-fold in 3-4 objectives.
    parts = []
    for mask in itertools.product([False, True], repeat=k):
        mask = np.array(mask)
        free = ~mask
        if not free.any():
            parts.append(ref[None, :])
            continue
        proj = pts[:, free]
        keep = moocore.is_nondominated(proj, maximise=True, keep_weakly=False)
        c = np.repeat(ref[None, :], int(keep.sum()), axis=0)
        c[:, free] = proj[keep]
        parts.append(c)
    corners = np.unique(np.vstack(parts), axis=0)
    try:
        return float(ConvexHull(corners).volume)
    except QhullError:  # lower-dimensional: zero volume
        return 0.0


@dataclass(frozen=True)
class FrontSummary:
    """One front: ``points`` ``(n, k)`` (extreme points) and its hypervolumes.

    Attributes:
        hypervolume: the hypervolume indicator of the extreme points (module docstring).
        hypervolume_points: the same (kept for backward compatibility).
        hypervolume_hull: of their convex hull (for ``F_fixed``: mixtures of fixed ``z``
            drawn once per episode).
        status: the front's status (:class:`tabular.exact.fronts.FrontResult`):
            ``"incomplete"`` when a limit stopped it, with ``gap_bound`` and ``stop_reason``.
    """

    points: np.ndarray
    hypervolume: float
    hypervolume_points: float
    hypervolume_hull: float
    status: str
    gap_bound: float = 0.0
    stop_reason: str | None = None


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

    @property
    def status(self) -> str:
        """``"infeasible"`` (no feasible policy), ``"incomplete"`` (an LP front stopped at a
        limit) or ``"optimal"``."""
        if self.lp.status == "infeasible":
            return "infeasible"
        if "incomplete" in (self.lp.status, self.switch.status):
            return "incomplete"
        return "optimal"

    def to_json(self, z: np.ndarray, thresholds: np.ndarray) -> dict:
        """The docs/formats.md keys (``lp, fixed, switch, reference_point``) and extras."""

        def front(f: FrontSummary) -> dict:
            return {"points": f.points, "hypervolume": f.hypervolume,
                    "hypervolume_points": f.hypervolume_points,
                    "hypervolume_hull": f.hypervolume_hull, "status": f.status,
                    "gap_bound": f.gap_bound, "stop_reason": f.stop_reason}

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
    cmdp: TabularCMDP,
    Z: np.ndarray,
    K: int,
    objectives: np.ndarray | None = None,
    tol: float | None = None,
    max_calls: int | None = None,
    time_limit: float | None = None,
) -> Comparison:
    """``F_LP``, ``F_fixed(Z)``, ``F_switch(Z, K)``, hypervolumes and rescued ``z`` (docstring).

    ``tol``: the accuracy of the two LP fronts (:func:`tabular.exact.fronts.lp_front`; default
    exact). ``max_calls``: oracle calls per LP front (default
    :data:`tabular.exact.fronts.MAX_CALLS`); ``time_limit``: seconds for both together.
    A front stopped by either is ``status="incomplete"`` in its summary
    (:attr:`Comparison.status`), with its gap bound.
    """
    from tabular.exact.fronts import FRONT_TOL, MAX_CALLS, Deadline, fixed_front, lp_front

    tol = FRONT_TOL if tol is None else tol
    from tabular.exact.lp import solve_cmdp

    obj = cmdp.objective_dims if objectives is None else np.asarray(objectives, dtype=int)
    models = option_models(cmdp, Z, K)
    smdp = option_smdp_cmdp(cmdp, models)
    clock = Deadline(time_limit)
    limits = dict(max_calls=MAX_CALLS if max_calls is None else max_calls)
    f_lp = lp_front(cmdp, objectives=obj, return_policies=False, tol=tol, **limits,
                    time_limit=clock.left())
    f_fixed = fixed_front(cmdp, Z, objectives=obj, return_policies=False)
    f_switch = lp_front(smdp, objectives=obj, return_policies=False, tol=tol, **limits,
                        time_limit=clock.left())
    sets = [np.asarray(f.points, float).reshape(-1, obj.size) for f in (f_lp, f_fixed, f_switch)]
    nonempty = [s for s in sets if s.size]
    ref = default_reference_point(*nonempty) if nonempty else np.zeros(obj.size)
    summaries = []
    for pts, f in zip(sets, (f_lp, f_fixed, f_switch)):
        hv_pts = hypervolume(pts, ref) if pts.size else 0.0
        hv_hull = hull_hypervolume(pts, ref)
        summaries.append(FrontSummary(
            points=pts, hypervolume=hv_pts,
            hypervolume_points=hv_pts, hypervolume_hull=hv_hull, status=f.status,
            gap_bound=f.gap_bound, stop_reason=f.stop_reason))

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
