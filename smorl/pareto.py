"""Pareto dominance and exact hypervolume (maximisation convention).

All objectives are "higher is better" (docs/math.md §1). A point ``p`` dominates ``q`` if
``p ≥ q`` componentwise and ``p ≠ q``.

Hypervolume ``HV(P; r) = vol(∪_{p∈P, p>r} [r, p])``.

* :func:`hypervolume` — the one every command reports: **moocore** (the C library of
  the authors of the standard exact algorithms: ``O(n log n)`` in 2-D and 3-D (HV3D+),
  ``O(n²)`` in 4-D (HV4D+), recursive slicing above). 1 000 points in 3-D or 4-D take
  about a millisecond (``benchmarks/bench_hv.py``).
* :func:`hypervolume_slicing` — an independent exact implementation kept as the test
  oracle on small sets: recursive slicing along the last objective (HSO, While et al.
  2006): sort by the last coordinate and sum slab thickness × the ``(k−1)``-dimensional
  hypervolume of the points above the slab. Exponential in ``k``; seconds at a few
  hundred points in 4-D. The tests check both against inclusion–exclusion and cell
  counting on integer sets, and against each other on random fronts.
"""

from __future__ import annotations

import numpy as np

#: Two points closer than this (max-norm, relative to scale) are treated as the same point.
DUPLICATE_TOL = 1e-9


def dominates(p: np.ndarray, q: np.ndarray, tol: float = 0.0) -> bool:
    """``True`` if ``p`` weakly exceeds ``q`` everywhere (within ``tol``) and strictly somewhere."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    return bool(np.all(p >= q - tol) and np.any(p > q + tol))


def pareto_mask(points: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """Boolean mask of the non-dominated rows of ``points`` (duplicates: the first kept)."""
    pts = np.asarray(points, dtype=float)
    n = len(pts)
    keep = np.ones(n, dtype=bool)
    for i in range(n):
        if not keep[i]:
            continue
        ge = np.all(pts >= pts[i] - tol, axis=1)
        gt = np.any(pts > pts[i] + tol, axis=1)
        dominated_by = ge & gt
        if np.any(dominated_by):
            keep[i] = False
            continue
        # i dominates or duplicates later ones: drop those
        le = np.all(pts <= pts[i] + tol, axis=1)
        le[: i + 1] = False
        keep[le] = False
    return keep


def pareto_filter(points: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """The non-dominated rows of ``points``, in their original order."""
    pts = (
        np.asarray(points, dtype=float).reshape(len(points), -1)
        if len(points)
        else np.asarray(points, float)
    )
    if len(pts) == 0:
        return pts
    return pts[pareto_mask(pts, tol)]


def _hv2d(pts: np.ndarray, ref: np.ndarray) -> float:
    order = np.argsort(-pts[:, 0], kind="stable")
    best_y = ref[1]
    area = 0.0
    for x, y in pts[order]:
        if y > best_y:
            area += (x - ref[0]) * (y - best_y)
            best_y = y
    return float(area)


def _hv(pts: np.ndarray, ref: np.ndarray) -> float:
    k = pts.shape[1]
    if len(pts) == 0:
        return 0.0
    if k == 1:
        return float(pts[:, 0].max() - ref[0])
    if k == 2:
        return _hv2d(pts, ref)
    order = np.argsort(-pts[:, -1], kind="stable")
    pts = pts[order]
    total = 0.0
    for i in range(len(pts)):
        upper = pts[i, -1]
        lower = pts[i + 1, -1] if i + 1 < len(pts) else ref[-1]
        thick = upper - lower
        if thick <= 0:
            continue
        sub = pts[: i + 1, :-1]
        sub = sub[pareto_mask(sub)]
        total += thick * _hv(sub, ref[:-1])
    return float(total)


def _above_reference(points: np.ndarray, reference_point: np.ndarray):
    ref = np.asarray(reference_point, dtype=float).ravel()
    pts = np.asarray(points, dtype=float)
    if pts.size == 0:
        return np.zeros((0, ref.size)), ref
    pts = pts.reshape(-1, ref.size)
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(ref))):
        raise ValueError("hypervolume needs finite points and a finite reference point")
    return pts[np.all(pts > ref, axis=1)], ref


def hypervolume(points: np.ndarray, reference_point: np.ndarray) -> float:
    """Exact hypervolume dominated by ``points`` above ``reference_point`` (maximisation).

    Points that do not strictly exceed the reference in every objective contribute
    nothing (they are clipped away). Computed by ``moocore.hypervolume``.
    """
    pts, ref = _above_reference(points, reference_point)
    if len(pts) == 0:
        return 0.0
    if ref.size == 1:
        return float(pts[:, 0].max() - ref[0])
    import moocore

    return float(moocore.hypervolume(pts, ref=ref, maximise=True))


def hypervolume_slicing(points: np.ndarray, reference_point: np.ndarray) -> float:
    """The same quantity as :func:`hypervolume` by the slicing code of this module.

    Independent of moocore; used by the tests as an oracle (small sets only).
    """
    pts, ref = _above_reference(points, reference_point)
    if len(pts) == 0:
        return 0.0
    pts = pts[pareto_mask(pts)]
    return _hv(pts, ref)


def default_reference_point(*point_sets: np.ndarray, margin: float = 0.1) -> np.ndarray:
    """The documented default reference point for comparing fronts.

    ``ref = min − margin·max(range, |min|, 1e-6)`` per objective, over the union of the
    given point sets (nadir-style, shifted below the worst point so every extreme point
    contributes a slab of positive volume). Pass every front that will be compared so
    they share one reference.
    """
    sets = [np.asarray(s, float) for s in point_sets if np.asarray(s).size]
    if not sets:
        raise ValueError("default_reference_point needs at least one non-empty point set")
    allp = np.vstack(sets)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    scale = np.maximum.reduce([hi - lo, np.abs(lo), np.full_like(lo, 1e-6)])
    return lo - margin * scale
