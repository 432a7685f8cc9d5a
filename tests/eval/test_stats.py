import math

import pytest

from rrlfd.eval.stats import mean_ci95, wilson_interval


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
