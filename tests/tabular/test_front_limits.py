"""No silent caps: a limit stops an exact solver as ``"incomplete"`` with a certified bound.

The front's ``gap_bound`` must bound the true support-function gap (LP optimum minus the
best reported point) at every weight; the incremental corner set must equal the one
computed from scratch; the CLI commands exit 4 with the status in the JSON, and bad limit
flags exit 2 without writing anything.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from smorl.cli import main
from smorl.errors import EXIT_INCOMPLETE
from tabular.exact import fronts as F
from tabular.exact.fronts import FrontIncomplete, corner_weights, lp_front
from tabular.exact.lp import WeightedLP
from tabular.gridworld import corridor, garnet, set_binding_thresholds

#: Slack on "gap_bound ≥ the observed gap" (LP accuracy, rescaled units).
BOUND_SLACK = 1e-9
#: Two corner sets are equal when every corner of one is within this of the other's.
CORNER_TOL = 1e-8
N_WEIGHTS = 200


def _garnet(S=20, d=4, seed=0):
    return garnet(S, 4, d=d, n_costs=1, branching=3, gamma=0.9, rng=np.random.default_rng(seed))


def _observed_gap(cmdp, front, unconstrained, rng):
    """max over random and boundary weights of (LP optimum − best point), rescaled units."""
    O, sc = front.objectives, front.objective_range
    lp = WeightedLP(cmdp, unconstrained=unconstrained)
    k = O.size
    W = np.vstack([rng.dirichlet(np.ones(k), N_WEIGHTS),
                   rng.dirichlet(np.full(k, 0.2), N_WEIGHTS)])  # many near the boundary
    worst = 0.0
    for wk in W:
        w = np.zeros(cmdp.d)
        w[O] = wk / sc
        v = lp.solve(w).values[O]
        worst = max(worst, float(w[O] @ v - np.max(front.points @ w[O])))
    return worst


@pytest.mark.parametrize("max_calls", [10, 60, 300])
def test_stopped_front_is_incomplete_with_a_valid_bound(max_calls):
    cmdp = _garnet()
    f = lp_front(cmdp, unconstrained=True, return_policies=False, max_calls=max_calls)
    assert f.status == "incomplete" and not f.exact
    assert f.n_oracle_calls <= max_calls
    assert "max_calls" in f.stop_reason
    assert np.isfinite(f.gap_bound) and f.gap_bound > F.FRONT_TOL
    gap = _observed_gap(cmdp, f, True, np.random.default_rng(1))
    assert gap <= f.gap_bound + BOUND_SLACK, (gap, f.gap_bound)
    with pytest.raises(FrontIncomplete, match="max_calls"):
        f.require_optimal()


def test_bound_shrinks_and_the_full_run_is_optimal():
    cmdp = _garnet()
    bounds = [lp_front(cmdp, unconstrained=True, return_policies=False, max_calls=n).gap_bound
              for n in (20, 200)]
    full = lp_front(cmdp, unconstrained=True, return_policies=False)
    assert bounds[1] < bounds[0]
    assert full.status == "optimal" and full.require_optimal() is full
    assert full.gap_bound <= F.FRONT_TOL and full.stop_reason is None
    assert _observed_gap(cmdp, full, True, np.random.default_rng(2)) <= 10 * F.FRONT_TOL


def test_time_limit_stops_a_front():
    cmdp = _garnet(S=30)
    f = lp_front(cmdp, unconstrained=True, return_policies=False, time_limit=1e-4)
    assert f.status == "incomplete" and "time_limit" in f.stop_reason
    assert _observed_gap(cmdp, f, True, np.random.default_rng(3)) <= f.gap_bound + BOUND_SLACK


def test_constrained_stopped_front_bound_is_valid():
    cmdp = set_binding_thresholds(garnet(15, 3, d=4, n_costs=1, rng=np.random.default_rng(4)))
    f = lp_front(cmdp, return_policies=False, max_calls=40)
    assert f.status == "incomplete"
    assert _observed_gap(cmdp, f, False, np.random.default_rng(5)) <= f.gap_bound + BOUND_SLACK


@pytest.mark.parametrize("bad", [dict(max_calls=0), dict(max_calls=2.5), dict(max_calls=True),
                                 dict(time_limit=0.0), dict(time_limit=-1.0),
                                 dict(time_limit=float("nan"))])
def test_bad_limits_are_refused(bad):
    with pytest.raises(ValueError):
        lp_front(_garnet(S=5), unconstrained=True, **bad)


def _close_sets(A, B, tol):
    d = np.max(np.abs(A[:, None, :] - B[None, :, :]), axis=2)
    return bool(np.all(d.min(axis=1) <= tol) and np.all(d.min(axis=0) <= tol))


@pytest.mark.parametrize("k", [2, 3, 4])
def test_incremental_corners_equal_corners_from_scratch(k):
    rng = np.random.default_rng(k)
    Y = rng.random((40, k))
    surf = F._Surface(Y[:5])
    for lo in range(5, 40, 7):
        surf.add(Y[lo:lo + 7])
        assert _close_sets(surf.C, corner_weights(Y[:lo + 7]), CORNER_TOL)
        u = np.max(surf.Y @ surf.C.T, axis=0)
        assert np.allclose(surf.u, u, atol=1e-12)


def test_extreme_points_by_witness_match_the_lp_test():
    rng = np.random.default_rng(7)
    Y = rng.random((60, 3))
    Y = np.vstack([Y, Y[:5] - 0.01])  # dominated copies are never extreme
    surf = F._Surface(Y)
    got = set(F._extreme_points(surf).tolist())
    want = set(np.nonzero(F._extreme_mask(Y, F.EXTREME_TOL))[0].tolist())
    assert got == want


def test_interpolated_upper_bound_is_the_lower_convex_envelope():
    from scipy.optimize import linprog

    rng = np.random.default_rng(8)
    k = 3
    M = rng.random((6, k))
    QW = np.vstack([np.eye(k), rng.dirichlet(np.ones(k), 80)])
    QV = np.max(QW @ M.T, axis=1)  # a convex function's values
    C = rng.dirichlet(np.ones(k), 40)
    up = F._interpolate_upper(QW, QV, C)
    lp = np.array([linprog(QV, A_eq=QW.T, b_eq=c, bounds=(0, None), method="highs").fun
                   for c in C])
    assert np.allclose(up, lp, atol=1e-10)
    assert np.all(up >= np.max(C @ M.T, axis=1) - 1e-12)


def test_looser_bounds_stay_valid():
    # the fallbacks (Delaunay interpolation) and the thinned data (nearest weights only)
    # bound the convex function from above, never below the exact envelope
    rng = np.random.default_rng(9)
    k = 3
    M = rng.random((8, k))
    QW = np.vstack([np.eye(k), rng.dirichlet(np.ones(k), 400)])
    QV = np.max(QW @ M.T, axis=1)
    C = rng.dirichlet(np.ones(k), 60)
    exact = F._interpolate_upper(QW, QV, C)
    loose = F._delaunay_upper(QW, QV, C)
    assert np.all(loose >= exact - 1e-12)
    assert np.all(loose >= np.max(C @ M.T, axis=1) - 1e-12)
    old = F.GAP_MAX_POINTS
    try:
        F.GAP_MAX_POINTS = 40
        thin = F._interpolate_upper(QW, QV, C)
    finally:
        F.GAP_MAX_POINTS = old
    assert np.all(thin >= exact - 1e-12)


def test_qhull_failure_is_retried_with_joggle(monkeypatch):
    import scipy.spatial

    real = scipy.spatial.HalfspaceIntersection
    calls = []

    def flaky(H, interior, qhull_options=None, **kw):
        calls.append(qhull_options)
        if qhull_options is None:
            raise scipy.spatial.QhullError("QH6271 qhull topology error (test)")
        return real(H, interior, qhull_options=qhull_options, **kw)

    monkeypatch.setattr(scipy.spatial, "HalfspaceIntersection", flaky)
    cmdp = _garnet(S=8, d=3)
    f = lp_front(cmdp, unconstrained=True, return_policies=False)
    monkeypatch.setattr(scipy.spatial, "HalfspaceIntersection", real)
    assert "QJ" in calls and f.status == "optimal"
    exact = lp_front(cmdp, unconstrained=True, return_policies=False)
    assert _close_sets(f.points / exact.objective_range, exact.points / exact.objective_range,
                       1e-7)


# ----------------------------------------------------------------------------- CLI
@pytest.fixture(scope="module")
def garnet_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("limits") / "g.npz"
    _garnet().save(path)
    return path


@pytest.fixture(scope="module")
def corridor_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("limits") / "c.npz"
    corridor(length=6, width=3, n_obstacles=2, slip=0.1, gamma=0.9, seed=1).save(path)
    return path


def test_front_cli_incomplete_exits_4(garnet_file, tmp_path, capsys):
    out = tmp_path / "f.json"
    rc = main(["tabular", "front", str(garnet_file), "--unconstrained", "--max-calls", "50",
               "--json", str(out)])
    assert rc == EXIT_INCOMPLETE == 4
    js = json.loads(out.read_text())
    assert js["status"] == "incomplete" and js["gap_bound"] > 0
    assert "max_calls" in js["stop_reason"] and len(js["objective_range"]) == 4
    assert "incomplete" in capsys.readouterr().err


def test_front_cli_optimal_reports_its_bound(garnet_file, tmp_path):
    out = tmp_path / "f.json"
    assert main(["tabular", "front", str(garnet_file), "--unconstrained", "--json",
                 str(out)]) == 0
    js = json.loads(out.read_text())
    assert js["status"] == "optimal" and js["gap_bound"] <= F.FRONT_TOL
    assert js["stop_reason"] is None


@pytest.mark.parametrize("flag", [["--max-calls", "0"], ["--max-calls", "1.5"],
                                  ["--max-calls", "x"], ["--time-limit", "0"],
                                  ["--time-limit", "-3"], ["--time-limit", "inf"],
                                  ["--time-limit", "abc"]])
def test_bad_limit_flags_exit_2_and_write_nothing(garnet_file, tmp_path, flag):
    out = tmp_path / "f.json"
    with pytest.raises(SystemExit) as e:
        main(["tabular", "front", str(garnet_file), *flag, "--json", str(out)])
    assert e.value.code == 2 and not out.exists()


def test_compare_cli_incomplete_exits_4(corridor_file, tmp_path):
    out = tmp_path / "c.json"
    rc = main(["tabular", "compare", str(corridor_file), "--K", "2", "--zgrid", "2",
               "--objectives", "0,1,2", "--max-calls", "8", "--json", str(out)])
    assert rc == 4
    js = json.loads(out.read_text())
    assert js["status"] == "incomplete"
    assert js["lp"]["status"] == "incomplete" and js["lp"]["gap_bound"] > 0


def test_interventions_cli_incomplete_exits_4(corridor_file, tmp_path):
    out = tmp_path / "i.json"
    rc = main(["tabular", "interventions", str(corridor_file), "--K", "2", "--zgrids", "2",
               "--objectives", "0,1,2", "--max-calls", "8", "--json", str(out)])
    assert rc == 4
    js = json.loads(out.read_text())
    assert js["status"] == "incomplete" and js["incomplete_fronts"]
    assert {f["front"] for f in js["incomplete_fronts"]} >= {"F_LP"}


def test_meta_cli_incomplete_exits_4(corridor_file, tmp_path):
    out = tmp_path / "m.json"
    rc = main(["tabular", "meta", str(corridor_file), "--K", "2", "--alpha", "0.5",
               "--zgrid", "2", "--max-iter", "1", "--json", str(out)])
    assert rc == 4
    js = json.loads(out.read_text())
    assert js["status"] == "incomplete" and "max_iter" in js["stop_reason"]
    assert js["value_error_bound"] > 0


def test_meta_time_limit_and_api_status(corridor_file):
    from smorl.zgrid import product_grid
    from tabular.exact.meta import solve_meta
    from tabular.model import load_cmdp

    cmdp = load_cmdp(corridor_file)
    Z = product_grid(2, cmdp.d)
    sol = solve_meta(cmdp, Z, 2, 0.5, time_limit=1e-6)
    assert sol.status == "incomplete" and "time_limit" in sol.stop_reason
    with pytest.raises(RuntimeError, match="incomplete"):
        sol.require_optimal()
    full = solve_meta(cmdp, Z, 2, 0.5)
    assert full.status == "optimal" and full.require_optimal() is full
    assert full.cost_gap <= 1e-6
    with pytest.raises(ValueError):
        solve_meta(cmdp, Z, 2, 0.5, max_iter=0)
