"""``F_fixed ⊑ F_switch ⊑ F_LP`` (docs/math.md §3) on random CMDPs, by LP dominance checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

pytest.importorskip("tabular.exact.fronts")

from tabular.exact.compare import compare_fronts
from tabular.exact.options import option_models
from tabular.exact.planning import policy_return
from tabular.gridworld import garnet, set_binding_thresholds


def dominated_by_hull(p: np.ndarray, Q: np.ndarray, tol: float = 1e-6) -> bool:
    """Is there a convex combination ``q = θ·Q`` with ``q ≥ p − tol``? (an LP feasibility)."""
    n = len(Q)
    if n == 0:
        return False
    res = linprog(np.zeros(n), A_ub=-Q.T, b_ub=-(p - tol * np.maximum(1.0, np.abs(p))),
                  A_eq=np.ones((1, n)), b_eq=[1.0], bounds=[(0, None)] * n, method="highs")
    return res.status == 0


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), K=st.integers(1, 3), nz=st.integers(2, 6),
       frac=st.floats(0.2, 0.8))
def test_fronts_nested(seed, K, nz, frac):
    rng = np.random.default_rng(seed)
    c = set_binding_thresholds(garnet(5, 2, d=3, n_costs=1, gamma=0.8, rng=rng), frac)
    Z = rng.random((nz, 3))
    res = compare_fronts(c, Z, K)
    fixed, switch, lp = res.fixed.points, res.switch.points, res.lp.points
    for p in fixed:
        assert dominated_by_hull(p, switch)
    for p in switch:
        assert dominated_by_hull(p, lp)
    tol = 1e-9 * max(1.0, res.lp.hypervolume)
    assert res.fixed.hypervolume <= res.fixed.hypervolume_hull + tol
    assert res.fixed.hypervolume_hull <= res.switch.hypervolume_hull + tol
    assert res.switch.hypervolume_hull <= res.lp.hypervolume_hull + tol
    assert res.lp.hypervolume <= res.lp.hypervolume_hull + tol


def test_hull_hypervolume_hand_derived():
    from smorl.pareto import hypervolume
    from tabular.exact.compare import hull_hypervolume

    ref = np.zeros(2)
    P = np.array([[2.0, 0.5], [0.5, 2.0]])
    # hull region: polygon (0,0), (2,0), (2,.5), (.5,2), (0,2) = the 2×2 box minus the
    # corner triangle with legs 1.5: 4 − 1.125 = 2.875
    assert abs(hull_hypervolume(P, ref) - 2.875) < 1e-12
    assert abs(hypervolume(P, ref) - (2 * 0.5 + 0.5 * 1.5)) < 1e-12  # staircase: 1.75
    # 3-D: one point → its box
    assert abs(hull_hypervolume(np.array([[1.0, 2.0, 3.0]]), np.zeros(3)) - 6.0) < 1e-12


def test_rescued_are_infeasible_fixed_and_used():
    rng = np.random.default_rng(5)
    c = set_binding_thresholds(garnet(8, 3, d=3, n_costs=1, gamma=0.8, rng=rng), 0.4)
    Z = rng.random((8, 3))
    res = compare_fronts(c, Z, 2)
    models = option_models(c, Z, 2)
    for i in res.rescued:
        C = -policy_return(c, models.policy_of_z(i))[c.cost_dims]
        assert np.any(c.thresholds + 1e-9 < C)
        assert res.switch_share[i] > 0
    feasible = np.all(res.fixed_costs <= c.thresholds + 1e-9, axis=1)
    assert not np.any(feasible[res.rescued])
    assert res.switch_share.sum() >= 0


def test_hull_hypervolume_pruned_corners_equal_all_corners():
    """The fast path (non-dominated projections per mask) against the hull of every
    ``2^k`` corner of every point, and against the exact 2-D polygon of claim 9."""
    import itertools

    from scipy.spatial import ConvexHull

    from proofs_checks.claim09_front_order import hull_hypervolume_2d
    from tabular.exact.compare import hull_hypervolume

    rng = np.random.default_rng(0)
    for k, n in ((2, 30), (3, 40), (3, 200), (4, 60)):
        x = np.abs(rng.normal(size=(n, k)))
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        x = np.vstack([x, 0.7 * x[:5]])  # dominated points too
        ref = np.full(k, -0.2)
        masks = np.array(list(itertools.product([False, True], repeat=k)))
        corners = np.where(masks[None], ref[None, None], x[:, None]).reshape(-1, k)
        full = ConvexHull(np.unique(corners, axis=0)).volume
        assert abs(hull_hypervolume(x, ref) - full) <= 1e-12 * full
        if k == 2:
            assert abs(hull_hypervolume(x, ref) - hull_hypervolume_2d(x, ref)) <= 1e-12
