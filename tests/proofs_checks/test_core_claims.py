"""Claims 1, 2, 3, 6, 8 (need only the core and the LP): each check passes, quick mode,
and its key numbers are what the math says they should be."""

from __future__ import annotations

import numpy as np

from proofs_checks.registry import run_check


def test_claim01_boltzmann_matches_cvxpy():
    r = run_check(1, quick=True)
    assert r.passed, r.notes
    m = r.measured
    # the closed form α·logsumexp(J/α) is F(softmax) to rounding
    assert m["max_rel_err_closed_form"] < 1e-12
    # cvxpy (an interior-point solver) can never exceed the true maximiser
    assert m["max_rel_cvxpy_excess_over_boltzmann"] <= 1e-7
    assert 0 < m["max_rel_gap_cvxpy_vs_boltzmann"] < 1e-6


def test_claim02_strong_duality():
    r = run_check(2, quick=True)
    assert r.passed, r.notes
    rows = r.measured["instances"]
    assert all(row["rel_gap"] < 1e-7 for row in rows)
    # binding thresholds have λ* > 0 (and the LP's multiplier agrees), slack ones λ* = 0
    for row in rows:
        if "frac1.5" in row["instance"]:
            assert row["lambda_dual"] == 0.0 and row["lambda_lp"] == 0.0
        else:
            assert row["lambda_dual"] > 0
            assert abs(row["lambda_dual"] - row["lambda_lp"]) < 1e-6 * max(1, row["lambda_lp"])


def test_claim03_randomised_states_at_most_m():
    r = run_check(3, quick=True)
    assert r.passed, r.notes
    for row in r.measured["instances"]:
        assert row["randomised_states"] <= row["m"]
        # one randomised state per active constraint is the generic case
        assert row["randomised_states"] <= row["active_constraints"]


def test_claim06_relabeling():
    r = run_check(6, quick=True)
    assert r.passed, r.notes
    for k in (
        "max_abs_err_evaluation",
        "max_abs_err_relabelled_control",
        "max_abs_err_vs_planning",
    ):
        assert r.measured[k] < 1e-8


def test_claim08_pid():
    r = run_check(8, quick=True)
    assert r.passed, r.notes
    m = r.measured
    assert m["pga_max_abs_diff"] == 0.0
    assert m["cost_at_lambda0"] > m["threshold"]  # the run starts infeasible
    assert m["lambda_star"] > 0
    for k in ("kp0", "kp0.5", "kp1"):
        assert abs(m[k]["lambda_final"] - m["lambda_star"]) < 1e-6 * max(1, m["lambda_star"])
    assert m["meta_policy"]["status"] == "optimal"
    assert m["meta_policy"]["rel_err"] < 1e-6  # PID λ → solve_meta's λ* on the meta-policy
    assert m["kp0"]["overshoot"] > 0  # integral-only control oscillates past b
    assert m["kp0.5"]["overshoot"] < m["kp0"]["overshoot"]


def test_seeded_twice_is_deterministic():
    a, b = run_check(3, quick=True, seed=3), run_check(3, quick=True, seed=3)
    assert a.measured == b.measured
    c = run_check(1, quick=True, seed=4)
    assert np.isfinite(c.measured["max_tv_cvxpy_vs_boltzmann"])
