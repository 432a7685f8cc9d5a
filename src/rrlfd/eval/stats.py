"""Statistics for success rates: Wilson intervals per run, t intervals across seeds, paired sign tests."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

# Two-sided 95 % normal quantile.
_Z95 = 1.959963984540054
# Two-sided 95 % Student-t quantiles for small numbers of seeds (degrees of freedom 1..30).
_T95 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip


def wilson_interval(successes: int, trials: int, z: float = _Z95) -> tuple[float, float]:
    """Return the Wilson score interval of a binomial proportion (95 % by default).

    Unlike the normal approximation it stays inside [0, 1] and is sensible at 0 % and 100 %.

    Args:
        successes: number of successful episodes.
        trials: number of episodes.
        z: the normal quantile of the interval.

    Returns:
        (low, high).
    """
    if trials <= 0:
        raise ValueError(f"`trials` must be positive; got {trials}.")
    if not 0 <= successes <= trials:
        raise ValueError(f"`successes` must be in [0, {trials}]; got {successes}.")
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    low = 0.0 if successes == 0 else max(0.0, centre - half)  # exact ends: no rounding residue at 0 % / 100 %
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


def mean_ci95(values: Sequence[float]) -> tuple[float, float, float]:
    """Return the mean of ``values`` (e.g. one success rate per seed) with its 95 % Student-t interval.

    Returns:
        (mean, low, high); with a single value the interval is the value itself.
    """
    n = len(values)
    if n == 0:
        raise ValueError("`values` is empty; pass at least one value.")
    mean = sum(values) / n
    if n == 1:
        return mean, mean, mean
    var = sum((v - mean) ** 2 for v in values) / (n - 1)
    t = _T95[n - 2] if n - 1 <= len(_T95) else _Z95
    half = t * math.sqrt(var / n)
    return mean, mean - half, mean + half


@dataclass(frozen=True)
class PairedComparison:
    """Two policies evaluated on the same initial states, compared episode by episode."""

    gained: int
    """States the second policy solves and the first does not."""
    lost: int
    """States the first policy solves and the second does not."""
    p_value: float
    """Exact two-sided sign test of gained against lost (ties, solved by both or neither, are dropped)."""

    def as_dict(self) -> dict[str, float | int]:
        """The three numbers, for JSON summaries."""
        return {"gained": self.gained, "lost": self.lost, "p_value": self.p_value}


def paired_sign_test(first: Mapping[int, bool], second: Mapping[int, bool]) -> PairedComparison:
    """Compare per-seed successes of two policies on the seeds both were evaluated on.

    On the same held-out states the paired test is far more sensitive than comparing two Wilson intervals:
    most states are solved by both or by neither, and only the discordant ones carry information.

    Args:
        first: seed -> success of the reference policy (e.g. the BC base).
        second: seed -> success of the other policy (e.g. base + residual).

    Returns:
        The counts of gained and lost states and the exact two-sided binomial p-value (each discordant
        state is a fair coin under the null hypothesis).
    """
    seeds = sorted(set(first) & set(second))
    if not seeds:
        raise ValueError("the two evaluations share no seed; evaluate both on the same held-out states.")
    gained = sum(1 for s in seeds if second[s] and not first[s])
    lost = sum(1 for s in seeds if first[s] and not second[s])
    n = gained + lost
    tail = sum(math.comb(n, k) for k in range(min(gained, lost) + 1)) / 2**n
    return PairedComparison(gained, lost, min(1.0, 2 * tail))
