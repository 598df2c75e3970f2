"""Claims 4, 5, 7, 10, 11 (option models, meta-policy solvers): each check runs in quick
mode; conventions pass, and the paper's claims report numbers consistent with their
verdicts (whatever those are)."""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from proofs_checks._exact import exact_return
from proofs_checks.registry import run_check
from tabular.exact.planning import canonical_option, policy_return
from tabular.model import load_cmdp


def test_exact_return_matches_float_evaluation():
    # a 2-state chain with hand-derivable values: V = (I − γP)^{-1} R
    P = np.array([[[0.5, 0.5]], [[0.0, 1.0]]])  # (S=2, A=1, S=2)
    R = np.array([[[1.0]], [[2.0]]])
    mu = np.array([1.0, 0.0])
    # V1 = 2/(1−0.5) = 4; V0 = 1 + 0.5(0.5 V0 + 0.5 V1) → 0.75 V0 = 2 → V0 = 8/3
    (v,) = exact_return(P, R, mu, 0.5, np.ones((2, 1)), [0])
    assert v == Fraction(8, 3)


def test_claim04_switching_counterexamples(tmp_path):
    r = run_check(4, quick=True, out_dir=tmp_path)
    assert r.passed, r.notes
    a, b = r.measured["a_switch_violates"], r.measured["b_switch_beats_fixed"]
    assert a["exact_verified"] and b["exact_verified"]
    assert max(a["cost_z1"], a["cost_z2"]) <= a["threshold"] < a["switch_cost"]
    assert b["switch_cost"] <= b["threshold"]
    assert b["switch_task"] > b["best_feasible_fixed_task"]
    assert b["best_switching_lp_task"] >= b["switch_task"] - 1e-9  # LP can only do better
    assert len(r.instance_paths) == 4  # (a) and (b) for K = 1 and K = 5
    assert all(r.measured["sub_verdicts"].values())
    a5 = r.measured["a_switch_violates_K5"]
    assert a5["K"] == 5 and max(a5["cost_z1"], a5["cost_z2"]) <= a5["threshold"] < a5["switch_cost"]
    # the saved instance reloads and reproduces the violation with float evaluation
    c = load_cmdp(r.instance_paths[0])
    opts, pat = c.extras["option_policies"], c.extras["switch_pattern"].astype(int)
    for z, p in zip(c.extras["option_z"], opts):
        np.testing.assert_array_equal(canonical_option(c, z), p)
        assert -policy_return(c, p)[2] <= c.thresholds[0]
    assert -policy_return(c, opts[pat, np.arange(c.S)])[2] > c.thresholds[0]


def test_claim05_smdp_consistency():
    r = run_check(5, quick=True)
    assert r.passed, r.notes
    assert r.measured["max_rel_err_flat_vs_smdp"] < 1e-10
    for row in r.measured["per_K"]:
        assert abs(row["constant_shift_policy_op"] - row["gamma_K"]) < 1e-12
        assert row["modulus_policy_op"] <= row["gamma_K"] + 1e-12
        assert row["options_py_max_abs_diff"] is not None
        assert row["options_py_max_abs_diff"] < 1e-10
        assert row["paper_eq1_literal_rel_err"] > 0.1  # the literal Eq. 1 is not consistent


def test_claim07_soft_dual_and_entropy_limits():
    r = run_check(7, quick=True)
    sub = r.measured["sub_verdicts"]
    # conventions and the general limits must hold
    for k, v in sub.items():
        if "[as stated]" not in k:
            assert v, k
    d = r.measured["dual"]
    assert d["max_rel_derivative_err"] < 1e-5 and d["soft_duality_gap"] < 1e-7
    binding = r.measured["uniform_infeasible"]
    assert not binding["uniform_feasible"]
    assert binding["lambda_star_small_alpha"] > 0
    # with a binding constraint the α → 0 limit randomises: entropy stays > 0 ...
    assert binding["H_maxent_lp_optimal"] > 0.01
    # ... and the α → ∞ limit is the max-entropy feasible ω, below log|Z|
    assert binding["H_maxent_feasible"] < r.measured["log_nz"]
    assert r.passed == all(sub.values())


def test_claim10_paper_vs_soft():
    r = run_check(10, quick=True)
    assert r.passed, r.notes
    m = r.measured
    assert abs(m["soft"]["cost"] - m["threshold"]) < 1e-6
    assert abs(m["paper"]["cost"] - m["threshold"]) < 1e-6
    assert 0 <= m["tv_mean"] <= m["tv_max_visited"] <= 1


def test_claim11_reports_q2_consistently():
    r = run_check(11, quick=True)
    m = r.measured
    drops = m["marginal_drop_open_minus_near"]
    assert m["n_near"] > 0 and m["n_open"] > 0
    assert abs(m["cost"] - m["threshold"]) < 1e-6  # ω_λ* meets the constraint
    assert 0 < m["H_near"] <= m["log_nz"] + 1e-9 and 0 < m["H_open"] <= m["log_nz"] + 1e-9
    expected = (
        m["H_near"] < m["H_open"]
        and drops["collision"] > 0
        and (max(drops, key=drops.get) == "collision")
    )
    assert r.passed == expected
    # next to obstacles the options' costs differ more (the states are constraint-critical)
    assert m["cost_spread_near"] > m["cost_spread_open"] > 0
    assert -1 <= m["spearman_entropy_vs_cost_spread"] <= 1


def test_hull_hypervolume_2d_hand_case():
    from proofs_checks.claim09_front_order import hull_hypervolume_2d

    # segment (0,2)–(2,0), ref (−1,−1): the box [−1,2]² (area 9) minus the triangle
    # (0,2),(2,0),(2,2) above the segment (area 2) = 7
    assert (
        abs(hull_hypervolume_2d(np.array([[0.0, 2.0], [2.0, 0.0]]), np.array([-1, -1])) - 7.0)
        < 1e-12
    )


def test_claim09_front_order():
    r = run_check(9, quick=True)
    assert r.passed, r.notes
    for row in r.measured["instances"]:
        hv = row["hv_exact"]
        assert hv["fixed"] <= hv["switch"] + 1e-9 <= hv["lp"] + 2e-9
        assert row["min_t_fixed_in_switch"] >= -1e-7 and row["min_t_switch_in_lp"] >= -1e-7
        # every fixed option is itself a switching meta-policy: fixed HV is a lower bound
        assert row["hv_gap_switch_minus_fixed"] >= -1e-9


def test_exact_switching_return_equals_flat_augmented_chain():
    from proofs_checks._exact import exact_switching_return
    from proofs_checks.claim05_smdp import augmented_values
    from tabular.gridworld import garnet

    rng = np.random.default_rng(5)
    c = garnet(5, 3, d=3, n_costs=1, gamma=0.9, rng=rng)
    opts = np.stack([canonical_option(c, z) for z in rng.random((2, 3))])
    pattern = np.array([0, 1, 1, 0, 1])
    omega = np.eye(2)[pattern]  # deterministic meta-policy (S, nz)
    for K in (1, 3):
        exact = exact_switching_return(c.P_dense(), c.R, c.mu, c.gamma, opts, pattern, K, [0, 2])
        aug = augmented_values(c.R, c.P_dense(), c.gamma, opts, omega, K)  # (nz, K, S, d)
        flat = c.mu @ aug[pattern, 0, np.arange(c.S)]
        np.testing.assert_allclose([float(x) for x in exact], flat[[0, 2]], rtol=1e-12)
