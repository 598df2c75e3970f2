"""Exact fronts of a tabular CMDP (docs/math.md §3): ``F_LP`` and ``F_fixed(Z)``.

``F_LP``
    The returns ``V_O(π)`` (objective dims ``O``) of all stationary policies with
    ``C(π) ≤ b`` form a polytope; its non-dominated part is reported by its extreme
    points, found exactly by **Optimistic Linear Support** (Roijers et al. 2015) with the
    occupancy LP as the oracle — the dual variant of Benson's outer approximation for
    multi-objective LPs (Ehrgott, Löhne & Shao 2012). Keep a set ``P`` of found points and
    the upper surface ``u(w) = max_{p∈P} w·p`` on the weight simplex, a convex
    piecewise-linear function. Its *corner weights* are the vertices of the polyhedron
    ``{(w, u): w ∈ Δ, u ≥ w·p ∀p ∈ P}`` (the outer approximation of the dual set). Query
    the LP at a corner ``w`` not yet settled: if ``w·p_LP(w) > u(w)`` (by more than
    ``FRONT_TOL``) the point is new and cuts the polyhedron, otherwise ``u`` is exact at
    ``w``. ``V* − u`` is convex on each cell of ``u`` (``V*`` convex, ``u`` linear there),
    so its supremum over the simplex is at a corner: when every corner is settled the
    front is exact to ``FRONT_TOL`` everywhere (random weights would miss vertices).
    The extreme points are the points with a full-dimensional cell.

    Only what changes is recomputed (:class:`_Surface`): a round of new points cuts some
    corners, and the new corners are the vertices of the polytope of the new points and
    the points tight at the cut corners, found by Qhull on that subset only; refined are
    only the corners not yet settled, i.e. whose gap may exceed the tolerance.

    **Limits never pass silently.** ``max_calls`` (default :data:`MAX_CALLS`) and
    ``time_limit`` stop a run as ``status="incomplete"`` with ``gap_bound``, a certified
    bound on ``sup_w V*(w) − u(w)``: at an unsettled corner ``c``, convexity of ``V*``
    bounds ``V*(c)`` by the lower convex envelope of the values known at the queried
    weights (:func:`_interpolate_upper`); the settled corners are within ``tol``.

    What makes it fast (``benchmarks/bench_front.py`` measures each piece): LP calls are
    warm-started, corners of a round are visited along a nearest-neighbour tour, and each
    round costs only its changed region:

    * *Certified corners.* After each solve the optimal basis gives its reduced costs as
      a linear function of the weights (:class:`tabular.exact.lp.BasisCertificate`): the basis
      stays optimal on a whole cone of weights. A corner inside the cone of a point that
      attains ``u`` there needs no LP: ``V*(c) = c·p = u(c)``. With certificates the
      4-objective front of a random 25-state CMDP takes one LP per vertex instead of
      2.5. A degenerate basis certifies less than the point's normal cone, so some
      corners are still solved; exactness never depends on it. Used for LPs of at least
      :data:`CERTIFY_MIN_COLUMNS` columns (below, a solve costs less than a certificate).
    * *Warm restarts.* Only the objective changes between queries, so the last optimal
      basis stays primal feasible and HiGHS restarts by primal simplex; a corner is
      restarted from the basis of the point on top there (optimal nearby).

    Objectives are rescaled to the range found at the simplex vertices before corners are
    computed (the corner set is invariant under this, and tolerances become relative).
    Defaults: ``O`` = every non-cost dimension when constrained, every dimension when
    ``unconstrained`` (docs/math.md §3: "also: unconstrained, all dims").

``F_fixed(Z)``
    ``V(π_z)`` of the canonical options (docs/math.md §4) that meet ``C ≤ b``, non-dominated
    ones kept (a finite set, reported as is).

Hypervolume: :func:`smorl.pareto.hypervolume` with :func:`smorl.pareto.default_reference_point`
(the worst point of the fronts compared, shifted down by 10% of the range).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, replace

import numpy as np

from smorl.pareto import pareto_mask
from tabular.exact.lp import WeightedLP
from tabular.exact.planning import canonical_option, policy_return
from tabular.model import TabularCMDP

#: A queried point improves the upper surface if it beats it by more than this
#: (objectives rescaled to unit range).
FRONT_TOL = 1e-9
#: Points closer than this (max-norm, rescaled) are the same point.
DEDUP_TOL = 1e-9
#: A point is extreme if some weight makes it the maximiser by more than this (rescaled).
EXTREME_TOL = 1e-10
#: ``F_fixed``: a policy is feasible if ``C ≤ b + FEAS_TOL·max(1, b)``.
FEAS_TOL = 1e-9
#: Corner weights equal when they agree to this many decimals (bookkeeping of queried ones).
WEIGHT_DECIMALS = 10
#: :func:`lp_front` certifies corners by basis optimality (instead of solving) for LPs with
#: at least this many columns ``S·A``. Below it an LP solve costs about as much as a
#: certificate (sparse LU of the basis and the reduced costs): on the corridor (760
#: columns) the plain loop is faster, on its option SMDP (6 384) certificates win.
CERTIFY_MIN_COLUMNS = 2000
#: Two-constraint fronts use the nested Lagrangian oracle from this many columns (the
#: budget SMDP of the default corridor, 31 920 columns, is out of HiGHS's reach; a 9 × 5
#: corridor's, 14 924, is faster with HiGHS).
NESTED_MIN_COLUMNS = 20_000
#: Default limit on oracle calls of :func:`lp_front` (``--max-calls``). Reaching it never
#: passes silently: the result is ``"incomplete"`` with a certified ``gap_bound``.
MAX_CALLS = 1_000_000
#: A corner is cut by a new point that reaches the surface there within this (rescaled);
#: ties are cut too, so that the local recomputation sees every point tight there.
CUT_TOL = 1e-12
#: New points per block when testing which corners they cut (bounds the memory).
CUT_CHUNK = 512
#: Memory for the reduced-cost matrices of :class:`_CornerCertifier` (most recent kept).
CERTIFY_CACHE_BYTES = 1 << 30
#: :class:`_CornerCertifier` uses dense algebra up to this many constraint-matrix entries.
DENSE_CERTIFY_MAX_ENTRIES = 4_000_000
#: A facet of the lifted data's hull is a lower one if its normal's value component is
#: below minus this (vertical facets over the simplex's boundary are not).
LOWER_FACET_NORMAL = 1e-9
#: The gap bound uses at most this many queried weights (those nearest the corners).
GAP_MAX_POINTS = 20_000
#: The gap bound locates a corner among this many lower facets (nearest centroids), and
#: a corner is inside a facet's projection within this barycentric tolerance.
LOCATE_CANDIDATES = 24
LOCATE_TOL = 1e-12
#: Above this many halfspaces a Qhull precision error is raised, not brute-forced.
BRUTE_FORCE_MAX_ROWS = 40


class Deadline:
    """The seconds left of a time limit shared by several fronts (``None``: no limit); a
    spent limit leaves a sliver, so the next front stops at its first check."""

    def __init__(self, seconds: float | None):
        self.end = None if seconds is None else time.perf_counter() + float(seconds)

    def left(self) -> float | None:
        if self.end is None:
            return None
        return max(self.end - time.perf_counter(), 1e-6)


class FrontIncomplete(RuntimeError):
    """A front was asked to be exact but a limit stopped it (see ``FrontResult.gap_bound``)."""


@dataclass(frozen=True)
class FrontResult:
    """A front as points in objective space.

    Attributes:
        objectives: ``(k,)`` reward-dimension indices of the objectives.
        points: ``(n, k)`` for ``lp_front`` the extreme points of the non-dominated set;
            for ``fixed_front`` the non-dominated feasible ``V(π_z)``.
        status: ``"optimal"`` (exact to ``tol``), ``"incomplete"`` (a limit stopped the
            run: the points are exact, achievable extreme points of an inner approximation
            and ``gap_bound`` bounds what is missing) or ``"infeasible"`` (no policy meets
            the constraints; no points). Read it: :meth:`require_optimal` raises unless
            it is ``"optimal"``.
        n_oracle_calls: LP solves (``lp_front``) or option evaluations (``fixed_front``).
        weights: ``lp_front``: ``(n_calls, k)`` the weights queried (on the simplex of the
            objectives); ``fixed_front``: ``(nz, d)`` the ``z`` evaluated.
        policies: the ``(S, A)`` policy of each point (or ``None``).
        n_certified: ``lp_front``: corner weights certified by a known point's optimal
            basis instead of an LP solve.
        oracle: ``lp_front``: the oracle that answered the queries (``"lp"`` or
            ``"lagrangian"``); ``fixed_front``: ``"options"``.
        gap_bound: ``lp_front``: a certified bound on ``sup_w (V*(w) − u(w))`` over the
            weight simplex, ``V*`` the LP optimum and ``u`` the support function of the
            points, objectives rescaled by ``objective_range``: every achievable return
            lies below the convex hull of the points shifted up by ``gap_bound ·
            objective_range`` in every objective. ``≤ tol`` when optimal.
        stop_reason: the limit that stopped an ``"incomplete"`` run, else ``None``.
        objective_range: ``(k,)`` the unit of ``gap_bound`` and ``tol`` per objective (the
            range of the points found at the simplex vertices).
        n_corners: corner weights of the final surface.
    """

    objectives: np.ndarray
    points: np.ndarray
    status: str
    n_oracle_calls: int
    weights: np.ndarray
    policies: list | None
    n_certified: int = 0
    oracle: str = "lp"
    gap_bound: float = 0.0
    stop_reason: str | None = None
    objective_range: np.ndarray | None = None
    n_corners: int = 0

    @property
    def exact(self) -> bool:
        """``True`` when the points are the exact front (``status == "optimal"``)."""
        return self.status == "optimal"

    def require_optimal(self) -> FrontResult:
        """This result if it is the exact front; :class:`FrontIncomplete` (naming the limit
        and the gap bound) if a limit stopped it; ``ValueError`` if infeasible."""
        if self.status == "incomplete":
            raise FrontIncomplete(
                f"front incomplete: stopped at {self.stop_reason}; "
                f"support-function gap ≤ {self.gap_bound:.3g} of the objective range")
        if self.status != "optimal":
            raise ValueError(f"no front: status {self.status}")
        return self


def _objectives(cmdp: TabularCMDP, objectives, unconstrained: bool) -> np.ndarray:
    if objectives is None:
        O = np.arange(cmdp.d) if (unconstrained or cmdp.m == 0) else cmdp.objective_dims
    else:
        O = np.atleast_1d(np.asarray(objectives)).astype(int)
    if O.size == 0:
        raise ValueError("no objective dimensions")
    if O.min() < 0 or O.max() >= cmdp.d or len(set(O.tolist())) != O.size:
        raise ValueError(f"objectives must be distinct indices in [0, {cmdp.d}), got {O.tolist()}")
    return O


# ---------------------------------------------------------------- corner weights
def corner_weights(Y: np.ndarray) -> np.ndarray:
    """Vertices ``w`` of the upper surface ``u(w) = max_p w·p`` over the simplex.

    Args:
        Y: ``(n, k)`` points, ``k ≥ 2``, distinct.

    Returns:
        ``(c, k)`` corner weights (rows on the simplex), the simplex vertices included.
    """
    n, k = Y.shape
    # y = (w_1..w_{k-1}, u), w_k = 1 − Σ w_j;  halfspaces  A y + b ≤ 0
    U = float(Y.max()) + 1.0
    rows = [np.concatenate([Y[:, :-1] - Y[:, -1:], -np.ones((n, 1)), Y[:, -1:]], axis=1)]
    eye = np.eye(k - 1)
    rows.append(np.concatenate([-eye, np.zeros((k - 1, 1)), np.zeros((k - 1, 1))], axis=1))
    rows.append(np.concatenate([np.ones((1, k - 1)), [[0.0, -1.0]]], axis=1))
    rows.append(np.concatenate([np.zeros((1, k - 1)), [[1.0, -U]]], axis=1))
    H = np.vstack(rows)
    w0 = np.full(k, 1.0 / k)
    interior = np.concatenate([w0[:-1], [(float(np.max(Y @ w0)) + U) / 2]])
    try:
        from scipy.spatial import HalfspaceIntersection

        V = HalfspaceIntersection(H, interior).intersections
    except Exception:  # qhull precision trouble: enumerate vertices directly
        V = _vertices_brute_force(H, interior)
    V = V[V[:, -1] < U - 0.5]
    W = np.concatenate([V[:, :-1], 1.0 - V[:, :-1].sum(axis=1, keepdims=True)], axis=1)
    W = np.clip(W, 0.0, None)
    W /= W.sum(axis=1, keepdims=True)
    _, first = np.unique(np.round(W, WEIGHT_DECIMALS), axis=0, return_index=True)
    return W[np.sort(first)]


def nearest_neighbour_order(W: np.ndarray, start: np.ndarray) -> np.ndarray:
    """A greedy nearest-neighbour tour through the rows of ``W`` from ``start``.

    The LP oracle restarts from the previous optimal basis, so weights queried one after
    another should be close. A k-d tree answers each step among the nearest few
    (``O(n log n)`` overall); only when all of those are taken is the rest scanned.
    """
    from scipy.spatial import cKDTree

    n = len(W)
    order = np.empty(n, dtype=int)
    if n == 0:
        return order
    left = np.ones(n, dtype=bool)
    tree = cKDTree(W)
    kq = min(n, 16)
    cur = np.asarray(start, float)
    for i in range(n):
        _, idx = tree.query(cur, k=kq)
        idx = np.atleast_1d(idx)
        free = idx[left[idx]]
        if free.size:
            j = int(free[0])
        else:
            rest = np.flatnonzero(left)
            j = int(rest[np.argmin(np.sum((W[rest] - cur) ** 2, axis=1))])
        order[i] = j
        left[j] = False
        cur = W[j]
    return order


def _key(w: np.ndarray) -> tuple:
    return tuple(np.round(w, WEIGHT_DECIMALS).tolist())


def _vertices_brute_force(H: np.ndarray, interior: np.ndarray, facets: bool = False):
    """All feasible intersections of ``dim`` halfspace boundaries (small cases only); with
    ``facets`` also the rows tight at each (within 1e-9)."""
    dim = H.shape[1] - 1
    A, b = H[:, :-1], H[:, -1]
    out: list[np.ndarray] = []
    for combo in itertools.combinations(range(len(H)), dim):
        M = A[list(combo)]
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        y = np.linalg.solve(M, -b[list(combo)])
        if np.all(A @ y + b <= 1e-9) and not any(np.max(np.abs(y - o)) < 1e-12 for o in out):
            out.append(y)
    V = np.array(out) if out else interior[None]
    if not facets:
        return V
    return V, [np.nonzero(np.abs(A @ y + b) <= 1e-9)[0] for y in V] if out else []


def _unique_index(X: np.ndarray, tol: float) -> np.ndarray:
    """Indices of the rows kept when later near-duplicates (max-norm ``≤ tol``) of a kept
    row are dropped (pairs from a k-d tree, not all ``n²`` distances)."""
    from scipy.spatial import cKDTree

    if len(X) == 0:
        return np.zeros(0, dtype=int)
    pairs = cKDTree(X).query_pairs(tol, p=np.inf, output_type="ndarray")
    keep = np.ones(len(X), dtype=bool)
    if len(pairs):
        pairs = np.sort(pairs, axis=1)
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
        for i, j in pairs:  # in order of the first index: i is decided before j
            if keep[i]:
                keep[j] = False
    return np.nonzero(keep)[0]


def _extreme_mask(Y: np.ndarray, tol: float, subset=None) -> np.ndarray:
    """Rows that are the unique maximiser (by more than ``tol``) of some ``w`` on the simplex.

    For each ``p``: ``max t`` s.t. ``w·(p − q) ≥ t`` for every other ``q``, ``w ∈ Δ``.
    ``subset``: only these rows are tested (the mask has one entry per tested row).
    """
    from scipy.optimize import linprog

    n, k = Y.shape
    rows = np.arange(n) if subset is None else np.asarray(subset)
    if n <= 1:
        return np.ones(len(rows), dtype=bool)
    keep = np.ones(len(rows), dtype=bool)
    for out, i in enumerate(rows):
        D = Y[i] - np.delete(Y, i, axis=0)  # (n−1, k)
        # variables (w, t): minimise −t;  −D w + t ≤ 0;  Σw = 1;  w ≥ 0
        c = np.concatenate([np.zeros(k), [-1.0]])
        A_ub = np.concatenate([-D, np.ones((n - 1, 1))], axis=1)
        res = linprog(
            c,
            A_ub=A_ub,
            b_ub=np.zeros(n - 1),
            A_eq=np.concatenate([np.ones((1, k)), [[0.0]]], axis=1),
            b_eq=[1.0],
            bounds=[(0, None)] * k + [(None, None)],
            method="highs",
        )
        keep[out] = bool(res.status == 0 and -res.fun > tol)
    return keep


# ---------------------------------------------------------------------- F_LP
def lp_front(
    cmdp: TabularCMDP,
    objectives=None,
    unconstrained: bool = False,
    progress: bool = False,
    return_policies: bool = True,
    certify: bool | None = None,
    tol: float = FRONT_TOL,
    oracle: str | None = None,
    max_calls: int = MAX_CALLS,
    time_limit: float | None = None,
) -> FrontResult:
    """``F_LP`` by Optimistic Linear Support with the occupancy LP as oracle (exact).

    Args:
        cmdp: the CMDP (any :class:`TabularCMDP`, e.g. an option SMDP).
        objectives: reward-dimension indices; default every non-cost dimension (every
            dimension when ``unconstrained`` or ``m = 0``).
        unconstrained: drop the constraints ``C ≤ b``.
        progress: show a tqdm bar (stderr) of oracle calls.
        return_policies: keep the policy of each point.
        certify: certify a corner weight without a solve when the optimal basis of a point
            attaining the upper surface there stays optimal at it
            (:class:`tabular.exact.lp.BasisCertificate`), and restart the LP at a corner from the
            basis of the point on top there; ``False`` queries every corner from the
            previous basis (the plain OLS, kept as a cross-check); ``None`` (default): on
            when the LP has at least :data:`CERTIFY_MIN_COLUMNS` columns.
        tol: a query improves the surface if it beats it by more than this (objectives
            rescaled to unit range at the simplex vertices). The default is exact to the
            LP's accuracy; a larger ``tol = ε`` gives an ε-front: on termination the
            support function of the reported points is within ε of the exact one at every
            weight (``V*`` is convex and ``≤ u + ε`` at every corner of ``u``), with far
            fewer points (most vertices of large fronts protrude by less than 1e-7).
        oracle: ``"lp"`` (:class:`tabular.exact.lp.WeightedLP`, HiGHS), ``"lagrangian"``
            (:class:`tabular.exact.lagrangian.LagrangianOracle` for at most one constraint:
            exact policy iteration on the Lagrangian, warm-started between queries;
            :class:`tabular.exact.lagrangian.NestedLagrangian` for two; no basis certificates)
            or ``None`` (default): ``"lagrangian"`` for one constraint on
            an LP of at least :data:`CERTIFY_MIN_COLUMNS` columns with at most
            :data:`tabular.exact.lagrangian.DENSE_MAX_STATES` states (an option SMDP: its dense
            ``P^K`` makes each simplex solve slow — 335 s vs 39 s for the corridor's
            3-objective ``F_switch`` at K = 5, docs in ``benchmarks/README.md``) and for
            two constraints from :data:`NESTED_MIN_COLUMNS` columns
            (:class:`tabular.exact.lagrangian.NestedLagrangian`: the switching-budget SMDPs of
            :mod:`tabular.exact.interventions`), else ``"lp"`` (on the sparse corridor itself
            the LP is as fast). An object with ``solve(w, basic=None)``,
            ``certificate()`` and ``n_calls`` (e.g. ``NestedLagrangian.at``) is used as
            it is, so that one solver's caches serve several fronts.
        max_calls: stop after this many oracle calls (:data:`MAX_CALLS` by default).
        time_limit: stop after this many seconds (``None``: no limit). A stopped run is
            ``status="incomplete"`` with a certified ``gap_bound``; the call is checked
            between oracle calls, so the run ends within one call (plus the bound's
            computation) of the limit.

    Returns:
        A :class:`FrontResult` whose ``status`` the caller must read: ``"optimal"`` (the
        exact front, to ``tol``), ``"incomplete"`` (a limit was hit: the points are exact
        extreme points of the inner approximation, ``gap_bound`` bounds the distance to
        the true front) or ``"infeasible"`` (no points: no policy meets the constraints).
        :meth:`FrontResult.require_optimal` raises :class:`FrontIncomplete` unless optimal.
    """
    O = _objectives(cmdp, objectives, unconstrained)
    if not (np.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a positive number, got {tol}")
    check_limits(max_calls, time_limit)
    oracle, oracle_name, certify = _make_oracle(cmdp, oracle, certify, unconstrained)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(desc="front LP calls", unit="LP", leave=False)
    try:
        run = _OLS(cmdp, O, oracle, certify, tol, max_calls, time_limit, return_policies, bar)
        return replace(run.solve(), oracle=oracle_name)
    finally:
        if bar is not None:
            bar.close()


def check_limits(max_calls, time_limit) -> None:
    """``ValueError`` unless ``max_calls`` is a positive integer and ``time_limit`` is
    ``None`` or a positive number (the CLI checks the same before it loads anything)."""
    if isinstance(max_calls, bool) or not isinstance(max_calls, (int, np.integer)) \
            or max_calls < 1:
        raise ValueError(f"max_calls must be a positive integer, got {max_calls!r}")
    if time_limit is not None and not (np.isfinite(time_limit) and time_limit > 0):
        raise ValueError(f"time_limit must be a positive number of seconds, got {time_limit!r}")


def _make_oracle(cmdp, oracle, certify, unconstrained):
    """The oracle object, its name and whether to certify corners (see :func:`lp_front`)."""
    if oracle is not None and not isinstance(oracle, str):  # a prepared oracle object
        return oracle, getattr(oracle, "name", type(oracle).__name__), False
    if oracle is None:
        from tabular.exact.lagrangian import DENSE_MAX_STATES

        one = cmdp.m == 1 and not unconstrained
        big = cmdp.S * cmdp.A >= CERTIFY_MIN_COLUMNS and cmdp.S <= DENSE_MAX_STATES
        two = cmdp.m == 2 and not unconstrained and cmdp.S * cmdp.A >= NESTED_MIN_COLUMNS
        oracle = "lagrangian" if (one and big) or two else "lp"
    if oracle not in ("lp", "lagrangian"):
        raise ValueError(f"oracle must be 'lp' or 'lagrangian', got {oracle!r}")
    if oracle == "lagrangian":
        from tabular.exact.lagrangian import LagrangianOracle, NestedLagrangian

        if cmdp.m == 2 and not unconstrained:
            return NestedLagrangian(cmdp), "lagrangian", False
        return LagrangianOracle(cmdp, unconstrained=unconstrained), "lagrangian", False
    if certify is None:
        certify = cmdp.S * cmdp.A >= CERTIFY_MIN_COLUMNS
    return WeightedLP(cmdp, unconstrained=unconstrained), "lp", bool(certify)


class _Surface:
    """The upper surface ``u(w) = max_i w·y_i`` over the weight simplex and its corners,
    kept incrementally (the dual outer approximation of Benson's algorithm).

    In ``x = (w_1, …, w_{k−1}, u)`` (``w_k = 1 − Σ w_j``) each point is the halfspace
    ``w·y ≤ u``; with ``w ≥ 0`` and a cap ``u ≤ TOP`` they bound a polytope whose vertices
    off the cap are the corner weights. Adding points changes only the corners they
    cut: a corner survives unless a new point reaches ``u`` there (within
    :data:`CUT_TOL`), and the new corners are the vertices of the polytope of the new
    points and the points tight at the cut corners alone, where a new point is tight.
    That local polytope is exact where the new points reach the old surface: there the
    old surface is attained only by points whose old cells they cut, and every such cell
    had a cut corner (a cell meeting a halfspace has a vertex in it), so every new corner
    is a vertex of the local polytope. A local vertex where the old points left out are
    above the new ones (a point of the round whose cell a later one swallowed) is no
    corner and is dropped. So each round runs Qhull on the changed region only, not on
    the whole surface (the drop test is one matrix product with the old points).
    """

    def __init__(self, Y: np.ndarray):
        n, k = Y.shape
        self.k = k
        self.top = float(max(2.0, Y.max() + 1.0))
        self.Y = np.array(Y, dtype=float)
        self.C = np.zeros((0, k))  # corner weights
        self.u = np.zeros(0)  # u at each corner
        self.act: list[np.ndarray] = []  # the points tight at each corner (Qhull's)
        C, u, act = self._vertices(np.arange(n), np.arange(n))
        self.C, self.u, self.act = C, u, act
        self.settled = np.zeros(len(C), dtype=bool)  # queried, certified or a duplicate

    @property
    def n(self) -> int:
        return len(self.Y)

    def _bounds(self) -> np.ndarray:
        k = self.k
        eye = np.eye(k - 1)
        return np.vstack([
            np.concatenate([-eye, np.zeros((k - 1, 2))], axis=1),  # w_j ≥ 0, j < k
            np.concatenate([np.ones((1, k - 1)), [[0.0, -1.0]]], axis=1),  # w_k ≥ 0
            np.concatenate([np.zeros((1, k - 1)), [[1.0, -self.top]]], axis=1),  # u ≤ top
        ])

    def _vertices(self, ids: np.ndarray, new: np.ndarray):
        """Corners of the surface of the points ``ids`` at which a point of ``new`` is tight
        (combinatorially, or numerically within :data:`CUT_TOL`)."""
        k = self.k
        Y = self.Y[ids]
        H = np.vstack([self._bounds(),
                       np.concatenate([Y[:, :-1] - Y[:, -1:], -np.ones((len(Y), 1)),
                                       Y[:, -1:]], axis=1)])
        nb = k + 1
        w0 = np.full(k, 1.0 / k)
        interior = np.concatenate([w0[:-1], [(float(np.max(Y @ w0)) + self.top) / 2]])
        V, facets = _halfspace_vertices(H, interior)
        keep_rows, acts = [], []
        is_new = np.zeros(self.n, dtype=bool)
        is_new[new] = True
        Ynew = self.Y[new]
        for r, f in enumerate(facets):
            f = np.asarray(f)
            if np.any(f == nb - 1):  # on the cap u = top: not a corner
                continue
            pts = ids[f[f >= nb] - nb]
            if not np.any(is_new[pts]):
                w = np.append(V[r, :-1], 1.0 - V[r, :-1].sum())
                if float(np.max(Ynew @ w)) < V[r, -1] - CUT_TOL:
                    continue
            keep_rows.append(r)
            acts.append(pts)
        V = V[keep_rows]
        W = np.concatenate([V[:, :-1], 1.0 - V[:, :-1].sum(axis=1, keepdims=True)], axis=1)
        W = np.clip(W, 0.0, None)
        W /= W.sum(axis=1, keepdims=True)
        u = np.array([float(np.max(self.Y[a] @ w)) for a, w in zip(acts, W)])
        return W, u, acts

    def add(self, Ynew: np.ndarray) -> np.ndarray:
        """Add points (rows, none a duplicate of a known one); returns the indices of the
        corners that are new (the survivors keep their order and come first)."""
        if len(Ynew) == 0:
            return np.zeros(0, dtype=int)
        start = self.n
        self.Y = np.vstack([self.Y, Ynew])
        new = np.arange(start, self.n)
        reach = np.full(len(self.C), -np.inf)
        for lo in range(0, len(new), CUT_CHUNK):  # max_y c·y over the new points
            reach = np.maximum(reach, (self.C @ self.Y[new[lo:lo + CUT_CHUNK]].T).max(axis=1))
        cut = reach >= self.u - CUT_TOL
        touched = [self.act[i] for i in np.nonzero(cut)[0]]
        old = np.unique(np.concatenate(touched)) if touched else np.zeros(0, dtype=int)
        C, u, act = self._vertices(np.concatenate([old, new]), new)
        # a vertex of the local polytope lies on the new surface only where the new points
        # reach the old surface; elsewhere (a new point whose cell a later one of the same
        # round swallowed) the old points left out of the local set are above it
        real = np.ones(len(C), dtype=bool)
        for lo in range(0, len(C), CUT_CHUNK):
            top_old = (self.Y[:start] @ C[lo:lo + CUT_CHUNK].T).max(axis=0)
            real[lo:lo + CUT_CHUNK] = top_old <= u[lo:lo + CUT_CHUNK] + CUT_TOL
        C, u = C[real], u[real]
        act = [a for a, r in zip(act, real) if r]
        keep = np.nonzero(~cut)[0]
        self.C = np.vstack([self.C[keep], C])
        self.u = np.concatenate([self.u[keep], u])
        self.act = [self.act[i] for i in keep] + act
        self.settled = np.concatenate([self.settled[keep], np.zeros(len(C), dtype=bool)])
        return np.arange(len(keep), len(self.C))


def _halfspace_vertices(H: np.ndarray, interior: np.ndarray):
    """Vertices of ``{x: H[:, :-1] x + H[:, -1] ≤ 0}`` and the rows tight at each (Qhull).

    Fronts with constraints are highly degenerate (many points tight at one corner), and
    Qhull's merging can then fail with a topology error. It is retried with joggled input
    (``QJ``: the halfspaces moved by about 1e-11 of their size). The corners found are
    then that far from the exact ones, which moves ``V*`` and ``u`` there by as little
    (both are 1-Lipschitz in the weights in rescaled units), far below ``FRONT_TOL``; the
    queries at them still settle the surface. Small systems fall back to brute force."""
    from scipy.spatial import HalfspaceIntersection

    try:
        h = HalfspaceIntersection(H, interior)
        return h.intersections, h.dual_facets
    except Exception:  # qhull precision or topology trouble
        try:
            h = HalfspaceIntersection(H, interior, qhull_options="QJ")
            return h.intersections, h.dual_facets
        except Exception:
            if len(H) > BRUTE_FORCE_MAX_ROWS:
                raise
    return _vertices_brute_force(H, interior, facets=True)


class _Rows:
    """A growing ``(n, k)`` array (amortised appends)."""

    def __init__(self, k: int):
        self._a = np.zeros((64, k))
        self.n = 0

    @property
    def rows(self) -> np.ndarray:
        return self._a[: self.n]

    def append(self, y: np.ndarray) -> None:
        if self.n == len(self._a):
            self._a = np.vstack([self._a, np.zeros_like(self._a)])
        self._a[self.n] = y
        self.n += 1


class _OLS:
    """One run of :func:`lp_front` (Optimistic Linear Support on a :class:`_Surface`)."""

    def __init__(self, cmdp, O, oracle, certify, tol, max_calls, time_limit, keep_pols, bar):
        self.cmdp, self.O, self.oracle, self.certify = cmdp, O, oracle, certify
        self.tol, self.max_calls, self.time_limit = tol, max_calls, time_limit
        self.keep_pols, self.bar = keep_pols, bar
        self.k = O.size
        self.t0 = time.perf_counter()
        self.queried: list[np.ndarray] = []  # weights in the original objective scale
        self.cert_last = None
        self.stop_reason: str | None = None

    def limit_hit(self) -> bool:
        if self.oracle.n_calls >= self.max_calls:
            self.stop_reason = f"max_calls = {self.max_calls} oracle calls"
        elif self.time_limit is not None and time.perf_counter() - self.t0 >= self.time_limit:
            self.stop_reason = f"time_limit = {self.time_limit:g} s"
        return self.stop_reason is not None

    def query(self, w_obj: np.ndarray, basic=None):
        w_obj = np.clip(w_obj, 0.0, None)
        w_obj = w_obj / w_obj.sum()
        w = np.zeros(self.cmdp.d)
        w[self.O] = w_obj
        sol = self.oracle.solve(w, basic=basic)
        self.queried.append(w_obj)
        ok = self.certify and sol.status == "optimal"
        self.cert_last = self.oracle.certificate() if ok else None
        if self.bar is not None:
            self.bar.update(1)
        return sol

    def solve(self) -> FrontResult:
        k, O = self.k, self.O
        first = self.query(np.eye(k)[0])
        if first.status != "optimal":
            return FrontResult(O, np.zeros((0, k)), "infeasible", self.oracle.n_calls,
                               np.array(self.queried), [] if self.keep_pols else None)
        sols, certs0 = [first], [self.cert_last]
        for j in range(1, k):
            sols.append(self.query(np.eye(k)[j]))
            certs0.append(self.cert_last)
        P0 = np.array([s.values[O] for s in sols])
        if k == 1:
            return _finish(O, P0[:1], [sols[0].policy] if self.keep_pols else None,
                           self.oracle.n_calls, self.queried, None, 0, "optimal", 0.0, None,
                           np.ones(1))
        lo = P0.min(axis=0)
        scale = P0.max(axis=0) - lo
        self.lo, self.scale = lo, np.where(scale > 1e-12 * np.maximum(1.0, np.abs(lo)), scale, 1.0)
        Y0 = (P0 - lo) / self.scale
        idx = _unique_index(Y0, DEDUP_TOL)
        self.P = [P0[i] for i in idx]
        self.pols = [sols[i].policy for i in idx] if self.keep_pols else None
        self.certs: list[list] = [[] for _ in idx]
        for j, y in enumerate(Y0):  # attach each vertex query's basis to its point
            d = np.max(np.abs(Y0[idx] - y), axis=1)
            if certs0[j] is not None:
                self.certs[int(np.argmin(d))].append(certs0[j])
        self.QW = list(np.eye(k))  # rescaled weights with V* known there, and V* (rescaled)
        self.QV = [float(Y0[j, j]) for j in range(k)]
        surface = _Surface(Y0[idx])
        n_certified = self._rounds(surface)
        status, gap = "optimal", self.tol
        if self.stop_reason is not None:
            gap = self._gap_bound(surface)
            if not np.isfinite(gap) or gap > self.tol:
                status = "incomplete"
            else:
                self.stop_reason = None  # every pending corner is already within tol
        return _finish(O, np.array(self.P), self.pols, self.oracle.n_calls, self.queried,
                       surface, n_certified, status, gap, self.stop_reason, self.scale)

    def _rounds(self, surface: _Surface) -> int:
        """Query the unsettled corners round by round until none is left (or a limit)."""
        k, tol = self.k, self.tol
        checker = _CornerCertifier(self.O, self.scale, self.cmdp.d,
                                   tol * (1.0 - float(self.cmdp.gamma)))
        self.done = {_key(e) for e in np.eye(k)}
        n_certified = 0
        last = np.eye(k)[-1]
        while True:
            pending = self._pending(surface)
            if not len(pending):
                return n_certified
            batch = _Rows(k)  # the points found this round
            order = nearest_neighbour_order(surface.C[pending], last)
            for v in pending[order]:
                if self.limit_hit():
                    break
                c, top, act = surface.C[v], float(surface.u[v]), surface.act[v]
                if batch.n and float(np.max(batch.rows @ c)) > top + tol:
                    continue  # cut by a point of this round: not a corner any more
                self.done.add(_key(c))
                surface.settled[v] = True
                if self.certify and checker.certified(c, act, self.certs):
                    n_certified += 1  # a known point's optimal basis is optimal at c
                    self.QW.append(c)
                    self.QV.append(top)
                    continue
                last = c
                on_top = [cert for i in act for cert in self.certs[i]] if self.certify else []
                sol = self.query(c / self.scale, on_top[0].basic if on_top else None)
                y = (sol.values[self.O] - self.lo) / self.scale
                self.QW.append(c)
                self.QV.append(float(c @ y))
                if float(c @ y) > top + tol:
                    if not batch.n or np.min(np.max(np.abs(batch.rows - y), axis=1)) > DEDUP_TOL:
                        batch.append(y)
                        self.P.append(sol.values[self.O])
                        if self.pols is not None:
                            self.pols.append(sol.policy)
                        self.certs.append([self.cert_last] if self.cert_last else [])
                elif self.cert_last is not None:
                    d = np.max(np.abs(surface.Y[act] - y), axis=1)
                    if d.size and d.min() <= DEDUP_TOL:
                        self.certs[int(act[np.argmin(d)])].append(self.cert_last)
            surface.add(batch.rows)
            if self.stop_reason is not None:
                return n_certified

    def _pending(self, surface: _Surface) -> np.ndarray:
        """Unsettled corners, one per distinct weight (a corner whose weight was queried
        before, or that repeats another in the list, is settled by it)."""
        out, seen = [], set()
        for v in np.nonzero(~surface.settled)[0]:
            key = _key(surface.C[v])
            if key in self.done:
                surface.settled[v] = True
            elif key not in seen:
                seen.add(key)
                out.append(v)
        return np.array(out, dtype=int)

    def _gap_bound(self, surface: _Surface) -> float:
        """A certified bound on ``sup_w V*(w) − u(w)`` (rescaled units) when stopped early.

        ``V* − u`` is convex on each cell of ``u`` (``V*`` convex, ``u`` linear there), so
        its supremum is at a corner of ``u``. At a settled corner it is ``≤ tol``. At an
        unsettled corner ``c``, convexity of ``V*`` bounds it by interpolation: if
        ``c = Σ λ_i w_i`` with ``λ`` the barycentric coordinates of ``c`` in a simplex of
        weights where ``V*`` is known (the queried ones; the simplex vertices are among
        them, so every ``c`` is covered), ``V*(c) ≤ Σ λ_i V*(w_i)``.
        """
        todo = self._pending(surface)
        if not len(todo):
            return self.tol
        C = surface.C[todo]
        QW, QV = np.array(self.QW), np.array(self.QV)
        upper = _interpolate_upper(QW, QV, C)
        return float(max(self.tol, np.max(upper - surface.u[todo])))


class _CornerCertifier:
    """Is a corner ``c`` (rescaled weights) certified by the optimal basis of a point on top
    there? Reduced costs ``≥ −cert_tol`` at ``c`` mean the point is suboptimal there by at
    most ``tol`` (``Σx = 1/(1−γ)``), as good as the LP answer it replaces.

    A basis's reduced costs are linear in the weights, ``d(w) = D w``; ``D`` restricted to
    the objectives (one sparse LU and ``k`` triangular solves, once per basis) makes each
    test one small matrix-vector product. The ``D`` of the most recently used bases are
    kept up to :data:`CERTIFY_CACHE_BYTES`; an evicted one is recomputed when needed."""

    def __init__(self, O, scale, d, cert_tol):
        from collections import OrderedDict

        self.O, self.scale, self.d, self.cert_tol = O, scale, d, cert_tol
        self.cache: OrderedDict = OrderedDict()
        self.bytes = 0
        E = np.zeros((d, len(O)))
        E[O, np.arange(len(O))] = 1.0 / scale  # rescaled weights → the LP's weights
        self.E = E

    def _D(self, cert) -> np.ndarray:
        key = id(cert)
        if key in self.cache:
            self.cache.move_to_end(key)
            return self.cache[key][1]
        D = self._dense_D(cert) if self._small(cert) else cert.reduced_costs(self.E)
        self.cache[key] = (cert, D)  # the cert is held so that its id stays unique
        self.bytes += D.nbytes
        while self.bytes > CERTIFY_CACHE_BYTES and len(self.cache) > 1:
            _, (_, old) = self.cache.popitem(last=False)
            self.bytes -= old.nbytes
        return D

    def _small(self, cert) -> bool:
        lp = cert.lp
        return lp.flow_cost.shape[0] * (lp.S + lp.m) <= DENSE_CERTIFY_MAX_ENTRIES

    def _dense_D(self, cert) -> np.ndarray:
        """``cert.reduced_costs(self.E)`` with dense algebra (small LPs: no sparse
        bookkeeping per basis, which costs more than the solve there)."""
        import scipy.linalg as sla

        lp = cert.lp
        if getattr(self, "_lp", None) is not lp:
            self._lp = lp
            self._A = lp.flow_cost.toarray()  # (columns, rows): column j of the LP is row j
            self._C = -(np.asarray(cert.R, float) @ self.E)  # (columns, k)
        A, C = self._A, self._C
        n_row = lp.S + lp.m
        basic = np.asarray(cert.basic, dtype=np.int64)
        cols = basic[basic >= 0]
        rows = -1 - basic[basic < 0]
        B = np.zeros((n_row, n_row))
        B[:, : len(cols)] = A[cols].T
        B[rows, len(cols) + np.arange(len(rows))] = 1.0
        CB = np.vstack([C[cols], np.zeros((len(rows), C.shape[1]))])
        Y = sla.solve(B.T, CB, check_finite=False)
        nonbasic = np.ones(A.shape[0], dtype=bool)
        nonbasic[cols] = False
        slack_rows = np.setdiff1d(np.arange(lp.S, n_row), rows)
        return np.vstack([C[nonbasic] - A[nonbasic] @ Y, -Y[slack_rows]])

    def certified(self, c, on_top, certs) -> bool:
        """``on_top``: the points tight at the corner ``c``; ``certs``: bases per point."""
        for i in on_top:
            for cert in certs[i]:
                D = self._D(cert)
                if D.size == 0 or float((D @ c).min()) >= -self.cert_tol:
                    return True
        return False


def _interpolate_upper(QW: np.ndarray, QV: np.ndarray, C: np.ndarray) -> np.ndarray:
    """The largest convex function equal to ``QV`` at the weights ``QW`` (rows on the
    simplex, its vertices among them), at each row of ``C``: an upper bound there on
    every convex function that takes those values, ``V*`` among them.

    It is the lower convex envelope of the lifted points ``(w, QV)`` (equal to
    ``min Σ λ_i QV_i`` s.t. ``Σ λ_i QW_i = c``, ``λ ≥ 0`` over all the data at once):
    on the projection of each lower facet of their convex hull it is that facet's plane.
    Each row is located in a facet among the :data:`LOCATE_CANDIDATES` whose projected
    centroids are nearest (a barycentric test); a row found in none takes the maximum of
    all the lower facets' planes, which is the envelope too (a convex function is the
    maximum of its pieces), only slower. Beyond :data:`GAP_MAX_POINTS` data only the
    weights nearest the rows are used (:func:`_gap_data`); if Qhull fails,
    :func:`_delaunay_upper` gives a looser, still valid bound."""
    from scipy.spatial import ConvexHull, cKDTree

    QW, QV = _gap_data(QW, QV, C)
    X = np.concatenate([QW[:, :-1], QV[:, None]], axis=1)
    try:
        hull = ConvexHull(X, qhull_options="Qc Qx Qt")  # n·x + off ≤ 0 inside
    except Exception:  # Qhull precision trouble on degenerate data: a looser valid bound
        return _delaunay_upper(QW, QV, C)
    eq = hull.equations
    low = np.nonzero(eq[:, -2] < -LOWER_FACET_NORMAL)[0]  # facets facing down
    a = -eq[low, :-2] / eq[low, -2:-1]  # v = a·w' + b on each lower facet
    b = -eq[low, -1] / eq[low, -2]
    V = QW[hull.simplices[low], :-1]  # (m, k, k−1): the facets' projected vertices
    D = np.transpose(V[:, 1:] - V[:, :1], (0, 2, 1))  # (m, k−1, k−1)
    det = np.linalg.det(D)
    ok = np.abs(det) > 1e-14
    T = np.zeros_like(D)
    T[ok] = np.linalg.inv(D[ok])
    tree = cKDTree(V.mean(axis=1)[ok])
    cand_ids = np.nonzero(ok)[0]
    x = C[:, :-1]
    out = np.full(len(C), -np.inf)
    todo = np.arange(len(C))
    for nq in (LOCATE_CANDIDATES, 16 * LOCATE_CANDIDATES):  # the few not found: look wider
        nq = min(nq, len(cand_ids))
        if not todo.size or nq == 0:
            break
        _, near = tree.query(x[todo], k=nq)
        near = cand_ids[np.asarray(near).reshape(len(todo), nq)]
        for lo in range(0, len(todo), CUT_CHUNK):
            rows, nr = todo[lo:lo + CUT_CHUNK], near[lo:lo + CUT_CHUNK]
            bary = np.einsum("cnij,cnj->cni", T[nr], x[rows, None, :] - V[nr, 0])
            inside = np.all(bary >= -LOCATE_TOL, axis=2) & \
                (bary.sum(axis=2) <= 1 + LOCATE_TOL)
            vals = np.einsum("cnj,cnj->cn", a[nr], x[rows, None, :]) + b[nr]
            out[rows] = np.where(inside, vals, -np.inf).max(axis=1)
        todo = todo[~np.isfinite(out[todo])]
    for lo in range(0, len(todo), CUT_CHUNK):
        rows = todo[lo:lo + CUT_CHUNK]
        out[rows] = (x[rows] @ a.T + b).max(axis=1)
    return out


def _gap_data(QW: np.ndarray, QV: np.ndarray, C: np.ndarray):
    """At most :data:`GAP_MAX_POINTS` of the data: the simplex vertices and the weights
    nearest to the corners ``C`` (any subset of the data still gives a valid bound, only
    a looser one; the lifted data are very degenerate, since ``V*`` is linear on each
    cell, and Qhull's time grows fast with them)."""
    if len(QW) <= GAP_MAX_POINTS:
        return QW, QV
    from scipy.spatial import cKDTree

    k = QW.shape[1]
    keep = {int(np.nonzero(np.all(np.abs(QW - e) < 1e-15, axis=1))[0][0]) for e in np.eye(k)}
    per = max(1, GAP_MAX_POINTS // max(len(C), 1))
    _, near = cKDTree(QW).query(C, k=min(max(per, 2), len(QW)))
    cand = np.unique(np.asarray(near).ravel())
    if len(cand) > GAP_MAX_POINTS - k:
        cand = np.random.default_rng(0).choice(cand, GAP_MAX_POINTS - k, replace=False)
    idx = np.array(sorted(keep | set(cand.tolist())))
    return QW[idx], QV[idx]


def _delaunay_upper(QW, QV, C) -> np.ndarray:
    """``Σ λ_i QV_i`` with ``λ`` the barycentric coordinates of each row of ``C`` in the
    Delaunay triangulation of ``QW`` (valid by convexity, looser than the envelope); the
    rows it does not place get ``Σ_j c_j QV(e_j)`` (the simplex vertices' combination)."""
    from scipy.spatial import Delaunay

    k = QW.shape[1]
    vertex = [int(np.nonzero(np.all(np.abs(QW - e) < 1e-15, axis=1))[0][0]) for e in np.eye(k)]
    out = C @ QV[vertex]
    try:
        tri = Delaunay(QW[:, :-1], qhull_options="Qbb Qc Qz Q12")
    except Exception:
        return out
    s = tri.find_simplex(C[:, :-1], tol=1e-12)
    ok = np.nonzero(s >= 0)[0]
    T = tri.transform[s[ok]]
    bc = np.einsum("mij,mj->mi", T[:, :k - 1], C[ok, :-1] - T[:, k - 1])
    lam = np.concatenate([bc, 1.0 - bc.sum(axis=1, keepdims=True)], axis=1)
    good = np.all(lam >= -1e-12, axis=1)
    vals = np.einsum("mi,mi->m", np.clip(lam, 0.0, None), QV[tri.simplices[s[ok]]])
    out[ok[good]] = np.minimum(out[ok[good]], vals[good])
    return out


def _extreme_points(surface: _Surface) -> np.ndarray:
    """Indices of the surface's points that are the unique maximiser (by more than
    :data:`EXTREME_TOL`) of some weight on the simplex.

    A point tight at no corner has no cell. Otherwise the centroid of its corners lies in
    its cell; if the point beats every neighbour (a point sharing a corner) there by more
    than the tolerance, that centroid is the witness (no other point can tie it inside
    the cell). The rest (tiny or lower-dimensional cells) are decided by the LP of
    :func:`_extreme_mask` over the point and its neighbours, which bound its cell.
    """
    n = surface.n
    corners_of: list[list[int]] = [[] for _ in range(n)]
    for v, act in enumerate(surface.act):
        for i in act:
            corners_of[i].append(v)
    keep = np.zeros(n, dtype=bool)
    Y, C = surface.Y, surface.C
    for i in range(n):
        vs = corners_of[i]
        if not vs:
            continue
        nbrs = np.setdiff1d(np.concatenate([surface.act[v] for v in vs]), [i])
        if nbrs.size == 0:
            keep[i] = True
            continue
        g = C[vs].mean(axis=0)
        if float(g @ Y[i] - np.max(Y[nbrs] @ g)) > EXTREME_TOL:
            keep[i] = True
        else:
            keep[i] = bool(_extreme_mask(Y[np.concatenate([[i], nbrs])], EXTREME_TOL,
                                         subset=[0])[0])
    return np.nonzero(keep)[0]


def _finish(O, P, pols, n_calls, queried, surface, n_certified, status, gap, stop_reason,
            scale) -> FrontResult:
    """The extreme points (sorted lexicographically) and the result record."""
    idx = _extreme_points(surface) if surface is not None else np.arange(len(P))
    order = idx[np.lexsort(P[idx].T[::-1])]
    return FrontResult(
        objectives=O,
        points=P[order],
        status=status,
        n_oracle_calls=int(n_calls),
        weights=np.array(queried),
        policies=[pols[i] for i in order] if pols is not None else None,
        n_certified=int(n_certified),
        gap_bound=float(gap),
        stop_reason=stop_reason,
        objective_range=np.asarray(scale, dtype=float),
        n_corners=0 if surface is None else len(surface.C),
    )


# ------------------------------------------------------------------- F_fixed
def fixed_front(
    cmdp: TabularCMDP,
    Z,
    objectives=None,
    unconstrained: bool = False,
    return_policies: bool = True,
) -> FrontResult:
    """``F_fixed(Z)``: non-dominated ``V_O(π_z)`` of the feasible canonical options.

    Args:
        cmdp: the CMDP.
        Z: ``(nz, d)`` scalarizations (docs/math.md §4).
        objectives: as in :func:`lp_front`.
        unconstrained: keep every option (no feasibility filter).
        return_policies: keep each point's ``π_z``.
    """
    O = _objectives(cmdp, objectives, unconstrained)
    Z = np.asarray(Z, dtype=float)
    if Z.ndim != 2 or Z.shape[1] != cmdp.d:
        raise ValueError(f"Z must have shape (nz, {cmdp.d}), got {Z.shape}")
    constrained = cmdp.m > 0 and not unconstrained
    pts, pols = [], []
    for z in Z:
        pi = canonical_option(cmdp, z)
        V = policy_return(cmdp, pi)
        if constrained:
            C = -V[cmdp.cost_dims]
            if np.any(cmdp.thresholds + FEAS_TOL * np.maximum(1.0, cmdp.thresholds) < C):
                continue
        pts.append(V[O])
        pols.append(pi)
    if not pts:
        return FrontResult(
            O, np.zeros((0, O.size)), "infeasible", len(Z), Z, [] if return_policies else None,
            oracle="options",
        )
    P = np.array(pts)
    keep = np.nonzero(pareto_mask(P))[0]
    order = keep[np.lexsort(P[keep].T[::-1])]
    return FrontResult(
        objectives=O,
        points=P[order],
        status="optimal",
        n_oracle_calls=len(Z),
        weights=Z,
        policies=[pols[i] for i in order] if return_policies else None,
        oracle="options",
    )
