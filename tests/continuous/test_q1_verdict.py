"""Q1 target (4): the meta-policy against the best tested fixed ``z`` (hand-made cases)."""

from __future__ import annotations

from statistics import NormalDist

import pytest

from continuous.figures import Z95, fixed_z_verdict

B = 2.0


def test_z95_is_the_two_sided_95_percent_normal_quantile():
    assert abs(Z95 - NormalDist().inv_cdf(0.975)) < 1e-12


def test_clearly_above_the_interval():
    # α = 2 seed 0: 1 537 against 1 218 ± 1.96 · 33 = 1 153–1 283
    assert fixed_z_verdict(1537, 1.93, 1218, 33, 1.54, B) == {"level": True, "above": True}


def test_inside_the_interval_is_level_not_above():
    # α = 2 seed 2: 924 against 874 ± 1.96 · 40 = 796–952
    assert fixed_z_verdict(924, 1.84, 874, 40, 1.58, B) == {"level": True, "above": False}
    # below the fixed z's mean but inside its interval still counts as level
    assert fixed_z_verdict(800, 1.84, 874, 40, 1.58, B) == {"level": True, "above": False}


def test_interval_edges():
    lo, hi = 874 - Z95 * 40, 874 + Z95 * 40
    assert fixed_z_verdict(lo, 1.0, 874, 40, 1.0, B)["level"]
    assert not fixed_z_verdict(hi, 1.0, 874, 40, 1.0, B)["above"]  # strictly above
    assert fixed_z_verdict(hi + 1e-9, 1.0, 874, 40, 1.0, B)["above"]


def test_below_the_interval_is_not_level():
    # α = 0.2 seed 0: 1 066 against 1 270 ± 1.96 · 42 = 1 188–1 352
    assert fixed_z_verdict(1066, 1.51, 1270, 42, 1.92, B) == {"level": False, "above": False}


def test_fixed_z_over_b_leaves_nothing_to_be_level_with():
    # a fixed z over b does not count, however high its return
    assert fixed_z_verdict(500, 1.9, 1672, 30, 2.52, B) == {"level": True, "above": True}
    assert fixed_z_verdict(500, 2.1, 1672, 30, 2.52, B) == {"level": False, "above": False}


def test_no_fixed_z():
    assert fixed_z_verdict(900, 1.5, None, None, None, B) == {"level": True, "above": True}
    assert fixed_z_verdict(900, 2.5, None, None, None, B) == {"level": False, "above": False}


def test_meta_policy_over_b_is_neither_level_nor_above():
    assert fixed_z_verdict(2000, 2.01, 874, 40, 1.58, B) == {"level": False, "above": False}
    # cost exactly b holds it
    assert fixed_z_verdict(2000, B, 874, 40, 1.58, B) == {"level": True, "above": True}


def test_a_fixed_z_without_its_standard_error_or_cost_is_refused():
    with pytest.raises(ValueError):
        fixed_z_verdict(900, 1.5, 874, None, 1.58, B)
    with pytest.raises(ValueError):
        fixed_z_verdict(900, 1.5, 874, 40, None, B)
