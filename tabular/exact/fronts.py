"""Exact fronts of a tabular CMDP (docs/math.md §3): ``F_LP`` and ``F_fixed(Z)``.

``F_LP``
    The returns ``V_O(π)`` (objective dims ``O``) of all stationary policies with
    ``C(π) ≤ b`` form a polytope; its non-dominated part is reported by its extreme
    points, found exactly by **Optimistic Linear Support** (Roijers et al. 2015) with the
    occupancy LP as the oracle. Keep a set ``P`` of found points and the upper surface
    ``u(w) = max_{p∈P} w·p`` on the weight simplex, a convex piecewise-linear function.
    Its *corner weights* are the vertices of the polyhedron
    ``{(w, u): w ∈ Δ, u ≥ w·p ∀p ∈ P}``. Query the LP at a corner ``w`` not yet queried:
    if ``w·p_LP(w) > u(w)`` (by more than ``FRONT_TOL``) the point is new and is added,
    otherwise ``u`` is exact at ``w``. When every corner has been queried, ``u`` equals
    the LP optimum ``V*(w)`` at all corners and, both being convex and ``u`` linear on
    each cell whose vertices are corners, ``u ≥ V*`` everywhere — so ``u = V*`` on the
    whole simplex: the front is exact (random weights would miss vertices).
    Finally weakly dominated points (from boundary weights with ties) and points that
    are not extreme (no weight makes them the unique maximiser) are dropped.

    What makes it fast (``benchmarks/bench_front.py`` measures each piece): almost all the
    time goes into the oracle, not into the corner bookkeeping (one Qhull halfspace
    intersection per *round*, 15–25 rounds for thousands of vertices), so the work is
    in calling the LP less often and more cheaply:

    * *Certified corners.* After each solve the optimal basis gives its reduced costs as
      a linear function of the weights (:class:`tabular.exact.lp.BasisCertificate`): the basis
      stays optimal on a whole cone of weights. A corner inside the cone of a point that
      attains ``u`` there needs no LP: ``V*(c) = c·p = u(c)``. With certificates the
      4-objective front of a random 25-state CMDP takes one LP per vertex (2 865 for 2 861)
      instead of 2.5. A degenerate basis certifies less than the point's normal cone,
      so some corners are still solved; exactness never depends on it.
    * *Warm restarts.* Only the objective changes between queries, so the last optimal
      basis stays primal feasible and HiGHS restarts by primal simplex; a corner is
      restarted from the basis of the point on top there (optimal nearby), and the
      corners of a round are visited along a nearest-neighbour tour.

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
#: Safety cap on oracle calls of :func:`lp_front`.
MAX_CALLS = 20_000


@dataclass(frozen=True)
class FrontResult:
    """A front as points in objective space.

    Attributes:
        objectives: ``(k,)`` reward-dimension indices of the objectives.
        points: ``(n, k)`` for ``lp_front`` the extreme points of the non-dominated set;
            for ``fixed_front`` the non-dominated feasible ``V(π_z)``.
        status: ``"optimal"`` or ``"infeasible"`` (no policy meets the constraints; no
            points).
        n_oracle_calls: LP solves (``lp_front``) or option evaluations (``fixed_front``).
        weights: ``lp_front``: ``(n_calls, k)`` the weights queried (on the simplex of the
            objectives); ``fixed_front``: ``(nz, d)`` the ``z`` evaluated.
        policies: the ``(S, A)`` policy of each point (or ``None``).
        n_certified: ``lp_front``: corner weights certified by a known point's optimal
            basis instead of an LP solve.
        oracle: ``lp_front``: the oracle that answered the queries (``"lp"`` or
            ``"lagrangian"``); ``fixed_front``: ``"options"``.
    """

    objectives: np.ndarray
    points: np.ndarray
    status: str
    n_oracle_calls: int
    weights: np.ndarray
    policies: list | None
    n_certified: int = 0
    oracle: str = "lp"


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


def _vertices_brute_force(H: np.ndarray, interior: np.ndarray) -> np.ndarray:
    """All feasible intersections of ``dim`` halfspace boundaries (small cases only)."""
    dim = H.shape[1] - 1
    A, b = H[:, :-1], H[:, -1]
    out = []
    for combo in itertools.combinations(range(len(H)), dim):
        M = A[list(combo)]
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        y = np.linalg.solve(M, -b[list(combo)])
        if np.all(A @ y + b <= 1e-9):
            out.append(y)
    return np.array(out) if out else interior[None]


def _unique_rows(X: np.ndarray, tol: float) -> np.ndarray:
    """Rows of ``X`` with later near-duplicates (max-norm ``≤ tol``) removed."""
    return X[_unique_index(X, tol)]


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

    Returns:
        A :class:`FrontResult`; ``status="infeasible"`` with no points when no policy
        meets the constraints.
    """
    O = _objectives(cmdp, objectives, unconstrained)
    k = O.size
    if not (np.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a positive number, got {tol}")
    if oracle is not None and not isinstance(oracle, str):  # a prepared oracle object
        oracle_name, certify = getattr(oracle, "name", type(oracle).__name__), False
    else:
        if oracle is None:
            from tabular.exact.lagrangian import DENSE_MAX_STATES

            one = cmdp.m == 1 and not unconstrained
            big = cmdp.S * cmdp.A >= CERTIFY_MIN_COLUMNS and cmdp.S <= DENSE_MAX_STATES
            two = cmdp.m == 2 and not unconstrained and \
                cmdp.S * cmdp.A >= NESTED_MIN_COLUMNS
            oracle = "lagrangian" if (one and big) or two else "lp"
        if oracle not in ("lp", "lagrangian"):
            raise ValueError(f"oracle must be 'lp' or 'lagrangian', got {oracle!r}")
        oracle_name = oracle
        if oracle == "lagrangian":
            from tabular.exact.lagrangian import LagrangianOracle, NestedLagrangian

            certify = False
            if cmdp.m == 2 and not unconstrained:
                oracle = NestedLagrangian(cmdp)
            else:
                oracle = LagrangianOracle(cmdp, unconstrained=unconstrained)
        else:
            if certify is None:
                certify = cmdp.S * cmdp.A >= CERTIFY_MIN_COLUMNS
            oracle = WeightedLP(cmdp, unconstrained=unconstrained)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(desc="front LP calls", unit="LP", leave=False)

    queried: list[np.ndarray] = []  # weights in the original objective scale
    certs_raw: list = []  # the basis certificate of each query (None when not certifying)

    def query(w_obj: np.ndarray, basic=None):
        w_obj = np.clip(w_obj, 0.0, None)
        w_obj = w_obj / w_obj.sum()
        w = np.zeros(cmdp.d)
        w[O] = w_obj
        sol = oracle.solve(w, basic=basic)
        queried.append(w_obj)
        ok = certify and sol.status == "optimal"
        certs_raw.append(oracle.certificate() if ok else None)
        if bar is not None:
            bar.update(1)
        return sol

    try:
        first = query(np.eye(k)[0])
        if first.status != "optimal":
            return FrontResult(
                O,
                np.zeros((0, k)),
                "infeasible",
                oracle.n_calls,
                np.array(queried),
                [] if return_policies else None,
                0,
                oracle_name,
            )
        sols = [first] + [query(np.eye(k)[j]) for j in range(1, k)]
        pts = [s.values[O] for s in sols]
        pols = [s.policy for s in sols] if return_policies else None
        if k == 1:
            return replace(_finish(O, pts, pols, oracle.n_calls, queried, np.ones(1),
                                   np.zeros(1), None, 0), oracle=oracle_name)
        P0 = np.array(pts)
        lo = P0.min(axis=0)
        scale = P0.max(axis=0) - lo
        scale = np.where(scale > 1e-12 * np.maximum(1.0, np.abs(lo)), scale, 1.0)

        Ys = [(p - lo) / scale for p in pts]
        done = {_key(e) for e in np.eye(k)}  # queried weights (rescaled space)
        found_at = list(np.eye(k))  # the rescaled weight at which each point was found
        Yu = _unique_rows(np.array(Ys), DEDUP_TOL)
        certs: list[list] = [[] for _ in range(len(Yu))]  # optimal bases per row of Yu
        checker = _CornerCertifier(O, scale, cmdp.d, tol * (1.0 - float(cmdp.gamma)))

        def attach(y, cert):
            if cert is None:
                return
            dist = np.max(np.abs(Yu - y), axis=1)
            i = int(np.argmin(dist))
            if dist[i] <= DEDUP_TOL:
                certs[i].append(cert)

        for y, cert in zip(Ys, certs_raw):
            attach(y, cert)
        n_certified = 0
        last = np.eye(k)[-1]
        while oracle.n_calls < MAX_CALLS:
            corners = corner_weights(Yu) if len(Yu) > 1 else np.eye(k)
            keys = [tuple(r) for r in np.round(corners, WEIGHT_DECIMALS).tolist()]
            pending = [(c, key) for c, key in zip(corners, keys) if key not in done]
            if not pending:
                break
            # query the pending corners in one batch; a corner that a point found earlier
            # in the batch already beats is no corner any more (left for the next round)
            Y_old = Yu
            n_new = 0
            order = nearest_neighbour_order(np.array([c for c, _ in pending]), last)
            for c, key in (pending[i] for i in order):
                if oracle.n_calls >= MAX_CALLS:
                    break
                vals = Yu @ c
                top = float(vals.max())
                if n_new and float(vals[-n_new:].max()) > float(np.max(Y_old @ c)) + tol:
                    continue
                if certify and checker.certified(c, vals, top, certs, tol):
                    done.add(key)  # a known point's optimal basis is optimal at c
                    n_certified += 1
                    continue
                done.add(key)
                last = c
                # restart from the basis of the point on top at c: optimal nearby
                on_top = certs[int(np.argmax(vals))] if certify else []
                basic = on_top[0].basic if on_top else None
                sol = query(c / scale, basic)  # Σ_j c_j y_j = Σ_j (c_j/scale_j) p_j + const
                y = (sol.values[O] - lo) / scale
                if float(c @ y) > top + tol:
                    Ys.append(y)
                    found_at.append(c)
                    pts.append(sol.values[O])
                    if pols is not None:
                        pols.append(sol.policy)
                    if np.min(np.max(np.abs(Yu - y), axis=1)) > DEDUP_TOL:
                        Yu = np.vstack([Yu, y])
                        certs.append([])
                        n_new += 1
                attach(y, certs_raw[-1])
        if oracle.n_calls >= MAX_CALLS:
            import warnings

            warnings.warn(
                f"lp_front stopped at MAX_CALLS={MAX_CALLS} LP calls; the front may be incomplete",
                RuntimeWarning,
                stacklevel=2,
            )
        return replace(_finish(O, pts, pols, oracle.n_calls, queried, scale, lo,
                               np.array(found_at), n_certified), oracle=oracle_name)
    finally:
        if bar is not None:
            bar.close()


class _CornerCertifier:
    """Is a corner ``c`` (rescaled weights) certified by the optimal basis of a point on top
    there? Reduced costs ``≥ −cert_tol`` at ``c`` mean the point is suboptimal there by at
    most ``tol`` (``Σx = 1/(1−γ)``), as good as the LP answer it replaces. Only the bases
    (``S + m`` integers per point) are kept; the LU factors of the few most recently used
    ones are cached."""

    CACHE = 64

    def __init__(self, O, scale, d, cert_tol):
        from collections import OrderedDict

        self.O, self.scale, self.d, self.cert_tol = O, scale, d, cert_tol
        self.cache: OrderedDict = OrderedDict()

    def _factor(self, cert):
        key = id(cert)
        if key in self.cache:
            self.cache.move_to_end(key)
            return self.cache[key][1]
        f = cert.factor()
        self.cache[key] = (cert, f)  # the cert is held so that its id stays unique
        if len(self.cache) > self.CACHE:
            self.cache.popitem(last=False)
        return f

    def certified(self, c, vals, top, certs, tol) -> bool:
        w = np.zeros(self.d)
        w[self.O] = c / self.scale
        for i in np.nonzero(vals >= top - tol)[0]:
            for cert in certs[i]:
                rc = cert.reduced_costs(w, self._factor(cert))
                if rc.size == 0 or float(rc.min()) >= -self.cert_tol:
                    return True
        return False


def _finish(O, pts, pols, n_calls, queried, scale, lo, found_at, n_certified) -> FrontResult:
    P = np.array(pts, dtype=float)
    Y = (P - lo) / scale
    # de-duplicate, drop weakly dominated, drop non-extreme (all in rescaled units)
    idx = _unique_index(Y, DEDUP_TOL)
    idx = idx[pareto_mask(Y[idx], tol=DEDUP_TOL)]
    if len(idx) > 1:
        # a point still the strict maximiser at the weight where it was found is extreme;
        # the rest are decided by the LP of _extreme_mask
        vals = Y[idx] @ found_at[idx].T  # (point j, weight of point i)
        own = np.diag(vals).copy()
        np.fill_diagonal(vals, -np.inf)
        sure = own - vals.max(axis=0) > EXTREME_TOL
        keep = sure.copy()
        if not np.all(sure):
            keep[~sure] = _extreme_mask(Y[idx], EXTREME_TOL, subset=np.nonzero(~sure)[0])
        idx = idx[keep]
    order = idx[np.lexsort(P[idx].T[::-1])]
    return FrontResult(
        objectives=O,
        points=P[order],
        status="optimal",
        n_oracle_calls=int(n_calls),
        weights=np.array(queried),
        policies=[pols[i] for i in order] if pols is not None else None,
        n_certified=int(n_certified),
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
