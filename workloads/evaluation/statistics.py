"""Honest multi-seed statistics: interquartile mean, bootstrap confidence intervals, and
paired comparisons across seeds with a Wilcoxon signed-rank test."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats


def iqm(values) -> float:
    """Interquartile mean: the mean of the middle 50% of the values."""
    return float(stats.trim_mean(np.asarray(values, dtype=float), 0.25))


def bootstrap_ci(values, statistic: str = "mean", samples: int = 10_000, confidence: float = 0.95, seed: int = 0):
    """Percentile bootstrap interval of the mean or the IQM ('mean' | 'iqm') of the values (seeded)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        raise ValueError("no values to bootstrap")
    rng = np.random.default_rng(seed)
    resamples = values[rng.integers(0, values.size, size=(samples, values.size))]
    estimates = resamples.mean(axis=1) if statistic == "mean" else stats.trim_mean(resamples, 0.25, axis=1)
    tail = (1 - confidence) / 2
    low, high = np.quantile(estimates, [tail, 1 - tail])
    return float(low), float(high)


@dataclass(frozen=True)
class PairedComparison:
    """a - b over the same seeds: mean difference, its bootstrap CI, Wilcoxon p-value, verdict."""

    claim: str
    a: str
    b: str
    n: int
    mean_difference: float
    ci_low: float
    ci_high: float
    p_value: float
    verdict: str


def paired_comparison(
    claim: str, a: str, b: str, a_values, b_values, samples: int = 10_000, confidence: float = 0.95, seed: int = 0
) -> PairedComparison:
    """Test the claim "a > b" on paired per-seed returns.

    Verdict: 'holds' when the whole CI of the mean difference is above 0 and the Wilcoxon
    p-value is below 1 - confidence; 'does not hold' when the CI is entirely below 0 (b is
    better); 'inconclusive' otherwise.
    """
    a_values, b_values = np.asarray(a_values, dtype=float), np.asarray(b_values, dtype=float)
    if a_values.shape != b_values.shape or a_values.size == 0:
        raise ValueError(f"{claim}: paired values must be non-empty and of equal length")
    difference = a_values - b_values
    low, high = bootstrap_ci(difference, "mean", samples, confidence, seed)
    if np.allclose(difference, 0):
        p_value = 1.0
    else:
        p_value = float(stats.wilcoxon(a_values, b_values, zero_method="wilcox").pvalue)
    alpha = 1 - confidence
    if low > 0 and p_value < alpha:
        verdict = "holds"
    elif high < 0:
        verdict = "does not hold"
    else:
        verdict = "inconclusive"
    return PairedComparison(claim, a, b, int(difference.size), float(difference.mean()), low, high, p_value, verdict)
