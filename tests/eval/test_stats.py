import math

import pytest

from rrlfd.eval.stats import mean_ci95, paired_sign_test, wilson_interval


def test_wilson_matches_known_values():
    # Reference values of the Wilson score interval (z = 1.96): 50/100 -> [0.4038, 0.5962].
    low, high = wilson_interval(50, 100)
    assert low == pytest.approx(0.40383, abs=1e-4)
    assert high == pytest.approx(0.59617, abs=1e-4)
    # At 0 % and 100 % the interval stays inside [0, 1] and is not degenerate.
    low, high = wilson_interval(0, 100)
    assert low == 0.0 and high == pytest.approx(0.03699, abs=1e-4)
    low, high = wilson_interval(100, 100)
    assert high == 1.0 and low == pytest.approx(0.96301, abs=1e-4)


def test_wilson_rejects_bad_counts():
    with pytest.raises(ValueError, match="trials"):
        wilson_interval(0, 0)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(5, 4)


def test_mean_ci95_uses_student_t():
    mean, low, high = mean_ci95([0.2, 0.4, 0.6])
    assert mean == pytest.approx(0.4)
    half = 4.303 * 0.2 / math.sqrt(3)
    assert low == pytest.approx(0.4 - half) and high == pytest.approx(0.4 + half)
    assert mean_ci95([0.7]) == (0.7, 0.7, 0.7)
    with pytest.raises(ValueError, match="empty"):
        mean_ci95([])


def test_paired_sign_test_counts_discordant_seeds_and_matches_binomial():
    # 23 states gained, 9 lost, the rest tied: the exact two-sided binomial p of 9 of 32 is 0.0201.
    seeds = range(100)
    base = {s: s < 40 for s in seeds}  # solves 0..39
    other = {s: (9 <= s < 40) or (40 <= s < 63) for s in seeds}  # loses 0..8, gains 40..62
    result = paired_sign_test(base, other)
    assert (result.gained, result.lost) == (23, 9)
    assert result.p_value == pytest.approx(0.02006, abs=1e-4)
    # Symmetric, and identical evaluations give p = 1.
    assert paired_sign_test(other, base).p_value == pytest.approx(result.p_value)
    assert paired_sign_test(base, base).as_dict() == {"gained": 0, "lost": 0, "p_value": 1.0}


def test_paired_sign_test_uses_only_shared_seeds():
    result = paired_sign_test({1: False, 2: True}, {1: True, 3: True})
    assert (result.gained, result.lost) == (1, 0)
    with pytest.raises(ValueError, match="same held-out states"):
        paired_sign_test({1: True}, {2: True})
