"""PID Lagrangian (docs/math.md §7) against a hand-derived sequence."""

import numpy as np
import pytest

from smorl.errors import InputError
from smorl.pid import PIDConfig, PIDLagrangian, PIDLagrangianVector


def test_pid_hand_derived_sequence():
    # K_P=1, K_I=0.5, K_D=2, a_p=a_d=0.5, d_delay=2, b=1; costs 3, 0, 2.
    # 1: Δ=2  I=1    P=1    C=1.5    D=max(0,1.5−0)=1.5     λ=1+1+3=5
    # 2: Δ=−1 I=0.5  P=0    C=0.75   D=max(0,0.75−0)=0.75   λ=0+0.5+1.5=2
    # 3: Δ=1  I=1    P=0.5  C=1.375  D=max(0,1.375−1.5)=0   λ=0.5+1+0=1.5
    pid = PIDLagrangian(
        PIDConfig(k_p=1, k_i=0.5, k_d=2, a_p=0.5, a_d=0.5, d_delay=2), threshold=1.0
    )
    assert [pid.update(j) for j in (3.0, 0.0, 2.0)] == pytest.approx([5.0, 2.0, 1.5])


def test_pid_with_only_integral_is_projected_gradient_ascent():
    pid = PIDLagrangian(PIDConfig(k_i=0.1), threshold=2.0)
    lam, seq = 0.0, [5.0, 1.0, 0.0, 0.0, 4.0]
    for j in seq:
        lam = max(0.0, lam + 0.1 * (j - 2.0))
        assert pid.update(j) == pytest.approx(lam)


def test_pid_cap_and_state_round_trip():
    cfg = PIDConfig(k_p=0.5, k_i=1.0, k_d=0.3, a_p=0.9, a_d=0.8, d_delay=3, lambda_max=4.0)
    a = PIDLagrangian(cfg, threshold=0.5)
    for j in (10.0, 10.0):
        a.update(j)
    assert a.lam == 4.0  # capped
    b = PIDLagrangian.from_state_dict(a.state_dict())
    rng = np.random.default_rng(0)
    for j in rng.random(20) * 3:
        assert a.update(j) == b.update(j)


def test_pid_vector_and_bad_config():
    v = PIDLagrangianVector(PIDConfig(k_i=1.0), np.array([1.0, 2.0]))
    np.testing.assert_allclose(v.update([3.0, 1.0]), [2.0, 0.0])
    with pytest.raises(ValueError, match="a_p"):
        PIDConfig(a_p=1.0)
    with pytest.raises(ValueError, match="k_i"):
        PIDConfig(k_i=-1.0)
    with pytest.raises(ValueError):
        v.update([1.0])


def test_pid_decaying_integral_gain_is_a_robbins_monro_step():
    # n₀ = 2: the n-th update (n = 0, 1, 2) steps by K_I/(1 + n/2) = 1, 2/3, 1/2
    pid = PIDLagrangian(PIDConfig(k_i=1.0, k_i_decay=2.0), threshold=0.0)
    assert [pid.update(j) for j in (3.0, 3.0, 2.0)] == pytest.approx([3.0, 5.0, 6.0])
    # resumes with the schedule where it was
    b = PIDLagrangian.from_state_dict(pid.state_dict())
    assert b.update(6.0) == pytest.approx(pid.update(6.0)) == pytest.approx(6.0 + 6.0 / 2.5)
    with pytest.raises(ValueError, match="k_i_decay"):
        PIDConfig(k_i_decay=0.0)


def test_pid_decaying_gain_settles_where_a_constant_one_jitters():
    """A noisy cost ``J = b + s(λ* − λ) + ε``: the constant gain's last iterates keep the
    measurement noise's spread, the decaying gain's shrink towards λ* (over seeds)."""
    lam_star, b, slope = 15.0, 0.05, 0.02

    def last(decay, seed):
        pid = PIDLagrangian(PIDConfig(k_i=20.0, k_i_decay=decay), threshold=b)
        rng = np.random.default_rng(seed)
        for _ in range(400):
            pid.update(b + slope * (lam_star - pid.lam) + 0.01 * rng.standard_normal())
        return pid.lam

    const = np.array([last(None, s) for s in range(40)])
    decay = np.array([last(30.0, s) for s in range(40)])
    assert np.abs(decay - lam_star).mean() < 0.5 * np.abs(const - lam_star).mean()


def test_integral_cap_stops_wind_up_at_the_cap():
    # b = 1, K_I = 1, cap 5: ten updates at cost 3 integrate to 20 (λ at the cap 5); then
    # cost 0 (Δ = −1). Without integral_cap I falls 20 → 19 and λ stays 5 for 15 updates;
    # with it I was held at 5, so λ = 4 on the first update under b
    def run(cap_integral):
        pid = PIDLagrangian(PIDConfig(k_i=1.0, lambda_max=5.0, integral_cap=cap_integral), 1.0)
        for _ in range(10):
            pid.update(3.0)
        return pid.lam, [pid.update(0.0) for _ in range(3)]

    assert run(False) == (5.0, [5.0, 5.0, 5.0])
    assert run(True) == (5.0, [4.0, 3.0, 2.0])
    # without a cap the option changes nothing
    a = PIDLagrangian(PIDConfig(k_i=1.0, integral_cap=True), 1.0)
    b = PIDLagrangian(PIDConfig(k_i=1.0), 1.0)
    assert [a.update(j) for j in (3.0, 9.0, 0.0)] == [b.update(j) for j in (3.0, 9.0, 0.0)]


def test_target_margin_moves_the_target_not_the_threshold():
    # b = 2, margin 0.5, K_I = 1: the controller aims at 1.5, so a measured cost of 1.5 is
    # its fixed point (λ unchanged) and 2.0 (on b) still raises λ by 0.5
    pid = PIDLagrangian(PIDConfig(k_i=1.0, target_margin=0.5), 2.0)
    assert pid.threshold == 2.0 and pid.target == 1.5
    assert [pid.update(j) for j in (2.0, 1.5, 2.5, 0.0)] == [0.5, 0.5, 1.5, 0.0]
    # margin 0 is the authors' form
    a = PIDLagrangian(PIDConfig(k_i=1.0, target_margin=0.0), 2.0)
    b = PIDLagrangian(PIDConfig(k_i=1.0), 2.0)
    assert [a.update(j) for j in (3.0, 1.0, 2.5)] == [b.update(j) for j in (3.0, 1.0, 2.5)]


def test_target_margin_above_the_threshold_is_bad_input():
    with pytest.raises(InputError, match="target_margin"):
        PIDConfig(target_margin=3.0, thresholds=(2.0,))
    with pytest.raises(InputError, match="target_margin"):
        PIDLagrangian(PIDConfig(target_margin=3.0), 2.0)
    with pytest.raises(InputError, match="target_margin"):
        PIDConfig(target_margin=-0.1)
