"""Pareto filtering and hypervolume against independent computations."""

import itertools

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from smorl.pareto import (
    default_reference_point,
    dominates,
    hypervolume,
    hypervolume_slicing,
    pareto_filter,
    pareto_mask,
)


def hv_inclusion_exclusion(points: np.ndarray, ref: np.ndarray) -> float:
    """Independent exact HV: Σ over non-empty subsets (−1)^{|T|+1} vol(∩ boxes)."""
    pts = [p for p in points if np.all(p > ref)]
    total = 0.0
    for r in range(1, len(pts) + 1):
        for sub in itertools.combinations(pts, r):
            corner = np.min(np.array(sub), axis=0)
            total += (-1) ** (r + 1) * float(np.prod(corner - ref))
    return total


def hv_cell_count(points: np.ndarray, ref: np.ndarray) -> int:
    """Independent exact HV for integer points: count the unit cells that are dominated."""
    hi = points.max(axis=0)
    axes = [np.arange(ref[i], hi[i]) + 0.5 for i in range(len(ref))]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(ref))
    covered = np.zeros(len(grid), dtype=bool)
    for p in points:
        covered |= np.all(grid < p, axis=1)
    return int(covered.sum())


int_points = st.integers(2, 4).flatmap(
    lambda k: st.lists(st.lists(st.integers(0, 6), min_size=k, max_size=k), min_size=1, max_size=7)
)


@given(int_points)
def test_hypervolume_matches_independent_computations(pts):
    pts = np.array(pts, dtype=float)
    ref = np.full(pts.shape[1], -1.0)
    for hv in (hypervolume(pts, ref), hypervolume_slicing(pts, ref)):
        assert abs(hv - hv_inclusion_exclusion(pts, ref)) < 1e-9
        assert abs(hv - hv_cell_count(pts, ref)) < 1e-9


@given(st.integers(2, 5), st.integers(1, 60), st.integers(0, 10_000))
def test_moocore_hypervolume_matches_the_slicing_oracle(k, n, seed):
    """moocore against this package's own exact implementation on random fronts (points
    on a sphere: mutually non-dominated) with some dominated points mixed in."""
    rng = np.random.default_rng(seed)
    x = np.abs(rng.normal(size=(n, k)))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    x = np.vstack([x, 0.5 * x[: n // 3]])
    ref = np.full(k, -0.1) + 0.05 * rng.random(k)
    a, b = hypervolume(x, ref), hypervolume_slicing(x, ref)
    assert abs(a - b) <= 1e-12 * max(1.0, b)


def test_hypervolume_hand_derived_2d_and_3d():
    # 2-D staircase (1,3),(2,2),(3,1) above (0,0): 3 + 2 + 1 = 6 unit squares.
    assert hypervolume(np.array([[1, 3], [2, 2], [3, 1]]), np.zeros(2)) == 6.0
    # 3-D: a unit cube and a 2x1x1 box overlapping in the unit cube: 2.
    assert hypervolume(np.array([[1, 1, 1], [2, 1, 1]]), np.zeros(3)) == 2.0
    # points not above the reference contribute nothing
    assert hypervolume(np.array([[1.0, -1.0]]), np.zeros(2)) == 0.0
    assert hypervolume(np.zeros((0, 3)), np.zeros(3)) == 0.0
    assert hypervolume(np.array([[2.0]]), np.zeros(1)) == 2.0
    import pytest

    with pytest.raises(ValueError, match="finite"):
        hypervolume(np.array([[np.nan, 1.0]]), np.zeros(2))


@given(st.lists(st.lists(st.integers(0, 4), min_size=3, max_size=3), min_size=1, max_size=12))
def test_pareto_mask_brute_force(pts):
    pts = np.array(pts, dtype=float)
    mask = pareto_mask(pts)
    for i, p in enumerate(pts):
        dominated = any(dominates(q, p) for q in pts)
        duplicate_earlier = any(np.array_equal(pts[j], p) for j in range(i))
        assert mask[i] == (not dominated and not duplicate_earlier)
    kept = pareto_filter(pts)
    assert len(kept) == mask.sum()


def test_default_reference_point_is_below_all_points():
    a = np.array([[0.0, 5.0], [2.0, 1.0]])
    b = np.array([[1.0, 6.0]])
    ref = default_reference_point(a, b)
    # range 2 and 5, |min| 0 and 1 → margin 0.1·max(range, |min|)
    np.testing.assert_allclose(ref, [0.0 - 0.2, 1.0 - 0.5])
    assert np.all(ref < np.vstack([a, b]).min(axis=0))
