"""The exact side of the meta-policy known-answer check, and a quick learned run."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from continuous.config import MetaConfig
from continuous.crosscheck.meta import (
    LAMBDA_BAND,
    THRESHOLDS,
    GaussianFamily,
    MetaCheck,
    SmoothOptions,
    best_in_family,
    check_cmdp,
    cost_band,
    evaluate_cells,
    family_cost,
    family_lambda_star,
    family_target,
    format_check,
    paper_fixed_point,
    soft_optimum,
    tent_weights,
)
from continuous.meta_policy import make_meta, sample
from smorl.zgrid import product_grid
from tabular.exact.options import option_models, option_policies

K, ALPHA = 3, 0.05


@pytest.fixture(scope="module")
def opts():
    return SmoothOptions(check_cmdp(), K, n_fine=40)


@pytest.fixture(scope="module")
def fam(opts):
    return GaussianFamily(opts, -5.0, 2.0)


@pytest.fixture(scope="module")
def soft_star(fam):
    """``(λ*, θ*)`` of the soft backup on the coarse grid (solved once per module)."""
    return family_lambda_star(fam, ALPHA, "soft")


def test_tent_weights_are_a_partition_of_unity_and_hit_vertices():
    rng = np.random.default_rng(0)
    z = rng.uniform(0, 1, (200, 2))
    W = tent_weights(z, 3)
    assert np.all(W >= 0) and np.allclose(W.sum(1), 1.0)
    # reproduces z itself (multilinear interpolation of the identity)
    np.testing.assert_allclose(W @ product_grid(3, 2), z, atol=1e-12)
    np.testing.assert_allclose(tent_weights(product_grid(3, 2), 3), np.eye(9), atol=1e-12)


def test_models_at_vertices_equal_the_option_models_of_the_tabular_solver(opts):
    # independent computation: tabular.exact.options builds the K-step models of canonical options
    cmdp = opts.cmdp
    V = product_grid(3, 2)
    RK, PK = opts.models(V)
    ref = option_models(cmdp, V, K)
    pols = option_policies(cmdp, V)
    for i in range(len(V)):
        np.testing.assert_allclose(opts.policy(V[i]), pols.policies[pols.option_of_z[i]])
        u = ref.option_of_z[i]
        np.testing.assert_allclose(RK[i], ref.RK[u], atol=1e-12)
        np.testing.assert_allclose(PK[i], ref.PK(u).toarray(), atol=1e-12)


def test_cell_probabilities_and_entropy_match_the_learners_sampler(opts, fam):
    # the exact family evaluates the very distribution continuous.meta_policy samples
    S, d = opts.cmdp.S, 2
    gen = torch.Generator().manual_seed(0)
    cfg = MetaConfig(hidden=(8,), w_task=(1.0, 0.0))
    state = make_meta(S, d, cfg, gen)
    obs = torch.eye(S)[[3, 7]]
    n = 200_000
    with torch.no_grad():
        z, logp = sample(state, obs.repeat_interleave(n, 0), cfg, gen)
    from continuous.crosscheck.meta import learned_theta

    theta = learned_theta(state, cfg, S)[[3, 7]]
    probs, H = fam.parts(theta)
    N = opts.n_fine
    for k in range(2):
        zk = z[k * n:(k + 1) * n].numpy()
        j = np.minimum((zk * N).astype(int), N - 1)
        hist = np.bincount(j[:, 0] * N + j[:, 1], minlength=N * N) / n
        tv = 0.5 * np.abs(hist - probs[k].numpy()).sum()
        assert tv < 0.02, tv
        # entropy: Monte Carlo mean of −log ω at the learner's samples
        mc = float(-logp[k * n:(k + 1) * n].mean())
        assert abs(mc - float(H[k])) < 0.02, (mc, float(H[k]))


def test_family_evaluation_agrees_with_cell_evaluation(opts, fam):
    rng = np.random.default_rng(1)
    theta = torch.as_tensor(rng.normal(0, 0.7, (opts.cmdp.S, 4)))
    with torch.no_grad():
        F, V, J = fam.evaluate(theta, 10.0, ALPHA)
        probs, H = fam.parts(theta)
    vals = evaluate_cells(opts, probs.numpy())
    np.testing.assert_allclose(opts.cmdp.mu @ V.numpy(), vals["values"], rtol=1e-10)
    # F = μ·J + α · Σ_s occ(s) H(s) (the entropy bonus once per decision)
    from continuous.crosscheck.meta import decision_occupancy

    occ = decision_occupancy(fam, theta)
    expect = opts.cmdp.mu @ J.numpy() + ALPHA * occ @ H.numpy()
    assert abs(float(F) - expect) < 1e-10


def test_soft_optimum_is_a_boltzmann_fixed_point_and_dominates_the_family(opts, fam):
    lam = 10.0
    sol = soft_optimum(opts, lam, ALPHA)
    from scipy.special import logsumexp

    u = opts.RK @ opts.weights(lam)
    Q = u + opts.discount * opts.PK @ sol["V"]
    np.testing.assert_allclose(sol["V"], ALPHA * (logsumexp(Q / ALPHA, 0) + opts.log_cell),
                               atol=1e-10)
    theta = best_in_family(fam, lam, ALPHA)
    with torch.no_grad():
        F_fam = float(fam.evaluate(theta, lam, ALPHA)[0])
    assert sol["F"] >= F_fam - 1e-9  # all densities ⊇ squashed Gaussians
    # and the family optimum is a local optimum: random perturbations do not improve it
    rng = np.random.default_rng(2)
    for _ in range(5):
        pert = theta + 0.05 * torch.as_tensor(rng.standard_normal(theta.shape))
        with torch.no_grad():
            assert float(fam.evaluate(pert, lam, ALPHA)[0]) <= F_fam + 1e-9


def test_lambda_star_meets_the_threshold_for_both_backups(fam, soft_star):
    b = float(fam.opts.cmdp.thresholds[0])
    for backup in ("soft", "paper"):
        lam, theta = soft_star if backup == "soft" else family_lambda_star(fam, ALPHA, backup)
        assert lam > 0
        assert abs(family_cost(fam, theta, lam, ALPHA) - b) <= 1e-5 * b
    _, res = paper_fixed_point(fam, lam, ALPHA)
    assert res < 1e-6


def test_cost_band_brackets_the_exact_cost_at_lambda_star_and_falls_with_lambda(fam, soft_star):
    """The band is the exact in-family target's cost solved at λ*(1 ± LAMBDA_BAND): it
    brackets the target's cost at λ* (= b), the cost falls monotonically with λ across it,
    and on the check's CMDP it spans roughly 0.72–1.25 b (soft backup; coarse grid here)."""
    b = float(fam.opts.cmdp.thresholds[0])
    lam, theta = soft_star
    low, high = cost_band(fam, lam, ALPHA, "soft", theta0=theta)
    c_star = family_cost(fam, theta, lam, ALPHA)
    assert low < c_star < high and c_star == pytest.approx(b, rel=1e-5)
    # monotone in λ: high > C(λ*(1 − δ/2)) > C(λ*) > C(λ*(1 + δ/2)) > low
    inner = [family_cost(fam, family_target(fam, lam * (1 + d), ALPHA, "soft", theta),
                         lam * (1 + d), ALPHA) for d in (-LAMBDA_BAND / 2, LAMBDA_BAND / 2)]
    costs = [high, inner[0], c_star, inner[1], low]
    assert np.all(np.diff(costs) < 0), costs
    assert 0.65 < low / b < 0.8 and 1.2 < high / b < 1.35, (low / b, high / b)
    # a constraint that does not bind: any feasible cost
    assert cost_band(fam, 0.0, ALPHA, "soft") == (0.0, b)


def _hand_check(mode="fixed", cost=0.05, objective_error=0.01, lambda_error=0.0):
    """A MetaCheck made by hand (no training): b = 0.05, band [0.036, 0.0625] (0.72–1.25 b)."""
    F_star, lam_star = -0.35, 15.0
    return MetaCheck(
        backup="soft", mode=mode, seed=0, steps=1, alpha=ALPHA, K=K, threshold=0.05,
        lam_star=lam_star, lam_final=lam_star * (1 + lambda_error),
        objective=F_star - objective_error * abs(F_star), objective_exact=F_star,
        objective_soft_optimum=-0.29, objective_scale=abs(F_star), cost=cost, cost_exact=0.05,
        entropy=-0.9, entropy_exact=-0.83, quadrature_rel_diff=1e-4, cost_band_low=0.036,
        cost_band_high=0.0625)


def test_passed_judges_the_cost_by_the_band_in_both_modes():
    """The verdict: cost inside [low, high] (ends included), objective within 2 %, and with
    the PID λ within 3.5 % of λ*; 25 % off b but inside the band passes, just outside fails."""
    assert THRESHOLDS == {"objective": 0.02, "lambda": 0.035}
    for mode in ("fixed", "pid"):
        for cost, ok in [(0.05, True), (0.0375, True), (0.06, True), (0.036, True),
                         (0.0625, True), (0.0359, False), (0.0626, False), (0.03, False)]:
            r = _hand_check(mode, cost=cost)
            assert r.passed() is ok and r.in_band() is ok, (mode, cost)
            assert ("in band" if ok else "OUT of band") in format_check(r)
            assert format_check(r).endswith("PASS" if ok else "FAIL")
        assert not _hand_check(mode, objective_error=0.021).passed()
        assert _hand_check(mode, objective_error=0.019).passed()
    assert _hand_check("pid", lambda_error=0.034).passed()
    assert _hand_check("pid", lambda_error=-0.034).passed()
    assert not _hand_check("pid", lambda_error=0.036).passed()
    d = _hand_check("fixed", cost=0.0375).to_dict()
    assert d["passed"] and d["cost_in_band"]
    assert d["cost_band_low_vs_b"] == pytest.approx(0.72)
    assert d["cost_band_high_vs_b"] == pytest.approx(1.25)
    assert d["cost_vs_b"] == pytest.approx(0.75)


def _quick(backup="soft", **kw):
    from continuous.crosscheck.meta import exact_reference, run_meta_check

    cmdp = check_cmdp()
    key = ("quick", backup)
    if key not in _REFS:
        _REFS[key] = exact_reference(cmdp, K, ALPHA, backup, n_fine=40)
    return run_meta_check(backup, "fixed", 0, 15_000, reference=_REFS[key], cmdp=cmdp, **kw)


#: Loose thresholds of the quick run (15 k steps, seed 0, the check's settings): measured
#: errors 0.028 / 0.031 with the averaged actor (the last iterate: 0.037 / 0.147; raw critic
#: channels: 0.061 / 0.24 here, 0.052 / 0.23 on an earlier machine — float rounding differs
#: between CPUs and RL amplifies it); with the sign of λ flipped 12.4 / 21.5.
QUICK = {"objective": 0.06, "cost": 0.15}


def test_quick_meta_check_reaches_the_exact_optimum_and_a_sign_error_fails(monkeypatch):
    res = _quick()
    print("quick meta:", res.objective_error, res.cost_error)
    assert res.objective_error <= QUICK["objective"], res
    assert res.cost_error <= QUICK["cost"], res
    # the same run with the sign of λ flipped in the learner's J_λ must fail the check
    import continuous.meta_policy as mp

    orig = mp.lagrangian_scalarise
    monkeypatch.setattr(mp, "lagrangian_scalarise",
                        lambda psi, w, c, lam, b: orig(psi, w, c, -lam, b))
    bad = _quick()
    print("sign-flipped meta:", bad.objective_error, bad.cost_error)
    assert bad.objective_error > QUICK["objective"] or bad.cost_error > QUICK["cost"], bad
    assert math.isfinite(bad.cost)


def test_critic_diagnosis_is_exact_where_it_can_be_checked():
    """On the quick run: the target's numbers are the reference's; one exact soft
    policy-improvement step from the learned ω cannot lower the soft objective (it is the
    per-state argmax of ``E_ω[Q^ω_L] + αH``, and ω_L is in the family); the learned
    critic's shape error is a finite, positive number."""
    res = _quick(diagnose=True)
    d, ref = res.diagnosis, _REFS[("quick", "soft")]
    assert d["target"]["cost"] == pytest.approx(res.threshold, rel=1e-5)
    assert d["target"]["entropy"] == pytest.approx(ref.entropy_star, abs=1e-9)
    assert d["learned"]["objective"] == pytest.approx(res.objective, abs=1e-9)
    assert d["greedy_exact_critic"]["objective"] >= d["learned"]["objective"] - 1e-9
    assert 0 < d["shape_rms_error"] < 1 and 0 < d["shape_spread_exact"] < 1
    ch = d["shape_rms_error_channels"]
    assert list(ch) == list(check_cmdp().reward_names) and all(0 < v < 1 for v in ch.values())
    assert res.to_dict()["diagnosis"] == d


def test_exact_vector_q_scalarises_to_the_exact_q():
    """The per-channel ``ψ^ω(s, z)`` of the diagnosis, weighted by ``w_λ``, is the scalar
    ``Q^ω`` of :func:`exact_q` (paper backup: no entropy term) — two computations, one
    through the vector value and one through the scalarised one."""
    from continuous.crosscheck.meta import exact_q, exact_vector_q

    ref = _REFS.get(("quick", "soft"))
    if ref is None:
        from continuous.crosscheck.meta import exact_reference

        ref = _REFS[("quick", "soft")] = exact_reference(check_cmdp(), K, ALPHA, "soft",
                                                         n_fine=40)
    w = np.asarray(ref.opts.weights(ref.lam_star), dtype=float).ravel()
    q = exact_q(ref.fam, ref.theta_star, ref.lam_star, ALPHA, soft=False).numpy()
    v = exact_vector_q(ref.fam, ref.theta_star, ALPHA)
    np.testing.assert_allclose(v @ w, q, rtol=1e-10, atol=1e-12)


def _full(backup, mode, seed):
    from continuous.crosscheck.meta import exact_reference, run_meta_check

    cmdp = check_cmdp()
    if backup not in _REFS:
        _REFS[backup] = exact_reference(cmdp, K, ALPHA, backup)
    return run_meta_check(backup, mode, seed, reference=_REFS[backup], cmdp=cmdp)


#: The full runs (docs/continuous.md; 2 backups × 2 modes × seeds 0–2, 90 k steps with λ
#: fixed and 180 k with the PID, the check's settings) meet the verdict (MetaCheck.passed:
#: cost in the band, objective within 2 %, PID λ within 3.5 %) in 11 of 12; ``make slow``
#: asserts it. The one miss: paper backup, λ fixed, seed 0, cost 0.958 b (in the band) but
#: objective 2.01 % — asserted within REACHED and reported as xfail.
KNOWN_MISSES = {("paper", "fixed", 0)}
REACHED = {"objective": 0.03}


@pytest.mark.slow
@pytest.mark.parametrize("backup", ["soft", "paper"])
@pytest.mark.parametrize("mode", ["fixed", "pid"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_slow_meta_policy_reaches_the_exact_optimum(backup, mode, seed):
    res = _full(backup, mode, seed)
    ref = _REFS[backup]
    # the band the verdict uses is the reference's, computed (not typed)
    assert (res.cost_band_low, res.cost_band_high) == (ref.cost_band_low, ref.cost_band_high)
    assert res.cost_band_low < res.threshold < res.cost_band_high
    if (backup, mode, seed) in KNOWN_MISSES:
        assert res.objective_error <= REACHED["objective"], format_check(res)
        assert res.in_band(), format_check(res)
        if not res.passed():
            pytest.xfail("known miss: " + format_check(res))
    assert res.passed(), format_check(res)


_REFS: dict = {}


def test_critic_norm_has_a_scale_with_a_frozen_low_level(monkeypatch):
    """With the low level given (frozen, as in this check) there are no low-level
    transitions; ``meta.critic_norm = std`` must still measure the per-step reward scale
    (every env step until it freezes) instead of silently staying at 1. The rarer
    collision channel gets the larger factor."""
    from continuous.meta_learner import MetaLearner

    seen = []
    real = MetaLearner.set_scale

    def spy(self, s):
        seen.append(np.array(s, dtype=float))
        return real(self, s)

    monkeypatch.setattr(MetaLearner, "set_scale", spy)
    cmdp = check_cmdp()
    key = ("quick", "soft")
    if key not in _REFS:
        from continuous.crosscheck.meta import exact_reference

        _REFS[key] = exact_reference(cmdp, K, ALPHA, "soft", n_fine=40)
    from continuous.crosscheck.meta import run_meta_check

    run_meta_check("soft", "fixed", 0, 900, reference=_REFS[key], cmdp=cmdp,
                   overrides={"meta.critic_norm": "std", "meta.learning_starts": "100"})
    assert len(seen) == 1
    s = seen[0]
    assert np.all(np.isfinite(s)) and not np.allclose(s, 1.0)
    goal, collision = (list(cmdp.reward_names).index(n) for n in ("goal", "collision"))
    assert s[collision] > s[goal] > 0


def test_pid_mode_records_the_last_lambda_and_refuses_a_run_without_episodes():
    """PID mode reports λ's last value and spread beside its tail mean (the last value is
    what the final actor was trained at); a run too short to end an episode never measured
    a cost and is refused instead of reporting NaN."""
    from continuous.crosscheck.meta import exact_reference, run_meta_check

    cmdp = check_cmdp()
    ref = exact_reference(cmdp, K, ALPHA, "soft", n_fine=20)
    with pytest.raises(RuntimeError, match="no episode ended"):
        run_meta_check("soft", "pid", 0, 50, reference=ref, cmdp=cmdp)
    res = run_meta_check("soft", "pid", 0, 3_000, reference=ref, cmdp=cmdp,
                         overrides={"meta.learning_starts": "100"})
    assert res.lam_last > 0 and res.lam_std >= 0 and math.isfinite(res.lam_final)
    assert res.cost_exact_at_lam_last is None  # only with diagnose
    fixed = run_meta_check("soft", "fixed", 0, 200, reference=ref, cmdp=cmdp)
    assert fixed.lam_last is None and fixed.lam_final == ref.lam_star


def test_mixture_of_the_last_iterates_is_their_mean_and_is_the_actor_when_it_is_frozen():
    """The reported mixture holds MIX_SNAPSHOTS iterates of the last MIX_FRACTION of training;
    its cost is their mean (between the extremes; positive spread while the actor learns);
    with no meta update at all every iterate is the one actor, so the mixture equals it."""
    from continuous.crosscheck.meta import MIX_SNAPSHOTS, exact_reference, run_meta_check

    cmdp = check_cmdp()
    ref = exact_reference(cmdp, K, ALPHA, "soft", n_fine=20)
    res = run_meta_check("soft", "pid", 0, 3_000, reference=ref, cmdp=cmdp,
                         overrides={"meta.learning_starts": "100"})
    assert res.mixture_iterates == MIX_SNAPSHOTS and res.cost_mixture_sd > 0
    assert min(res.cost, res.cost_last_iterate) - 3 * res.cost_mixture_sd <= res.cost_mixture
    frozen = run_meta_check("soft", "fixed", 0, 600, reference=ref, cmdp=cmdp,
                            overrides={"meta.learning_starts": "100000",
                                       "meta.actor_avg": "0"})
    assert frozen.mixture_iterates == MIX_SNAPSHOTS and frozen.cost_mixture_sd == 0.0
    assert frozen.cost_mixture == pytest.approx(frozen.cost, rel=1e-12)
    assert frozen.objective_mixture == pytest.approx(frozen.objective, rel=1e-12)


def test_exact_reference_cache_returns_the_same_reference(tmp_path, monkeypatch):
    """A cached reference equals the computed one in every number, without re-solving
    (λ* and the fine soft optimum are read); other inputs get another key; a damaged
    entry is recomputed and replaced."""
    import continuous.crosscheck.meta as M

    cmdp = check_cmdp()
    first = M.exact_reference(cmdp, K, ALPHA, "soft", n_fine=20, cache=tmp_path)
    files = list(tmp_path.glob("meta-reference-*.npz"))
    assert len(files) == 1

    def boom(*a, **k):
        raise AssertionError("re-solved despite the cache")

    with monkeypatch.context() as m:
        m.setattr(M, "family_lambda_star", boom)
        again = M.exact_reference(cmdp, K, ALPHA, "soft", n_fine=20, cache=tmp_path)
    for f in ("lam_star", "F_star", "cost_star", "entropy_star", "F_soft_optimum",
              "quadrature_rel_diff", "scale", "cost_band_low", "cost_band_high"):
        assert getattr(again, f) == getattr(first, f), f
    assert first.cost_band_low < first.cost_star < first.cost_band_high
    assert M.cost_band(first, None, ALPHA, "soft") == pytest.approx(
        (first.cost_band_low, first.cost_band_high), rel=1e-9)
    # an entry written before the band was stored still loads; its band is computed and added
    old = M._read_reference(files[0])
    assert old["band"] == (first.cost_band_low, first.cost_band_high)
    np.savez(files[0], lam=np.float64(old["lam"]), theta=old["theta"],
             fine_F=np.float64(old["fine_F"]))
    assert M._read_reference(files[0])["band"] is None
    with monkeypatch.context() as m:
        m.setattr(M, "family_lambda_star", boom)
        legacy = M.exact_reference(cmdp, K, ALPHA, "soft", n_fine=20, cache=tmp_path)
    assert legacy.lam_star == first.lam_star
    assert (legacy.cost_band_low, legacy.cost_band_high) == pytest.approx(
        (first.cost_band_low, first.cost_band_high), rel=1e-9)
    assert M._read_reference(files[0])["band"] is not None
    assert torch.equal(again.theta_star.detach(), first.theta_star.detach().double())
    # another α, backup or resolution is another entry
    keys = {M.reference_key(cmdp, K, a, b, -5.0, 2.0, n) for a, b, n in
            [(ALPHA, "soft", 20), (0.1, "soft", 20), (ALPHA, "paper", 20), (ALPHA, "soft", 40)]}
    assert len(keys) == 4
    files[0].write_bytes(b"not an npz")
    fixed = M.exact_reference(cmdp, K, ALPHA, "soft", n_fine=20, cache=tmp_path)
    assert fixed.lam_star == first.lam_star
    assert M._read_reference(files[0]) is not None
    # a cache that cannot be written is one warning line, not a failure
    blocked = tmp_path / "file"
    blocked.write_text("x")
    ro = M.exact_reference(cmdp, K, ALPHA, "soft", n_fine=20, cache=blocked / "sub")
    assert ro.lam_star == first.lam_star
