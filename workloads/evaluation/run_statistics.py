"""Statistics over replicated training runs, after rliable (Agarwal et al. 2021), written with numpy.

Each agent's scores form a matrix runs x scenario seeds, shape (R, S): row r is one trained policy
(one training run) evaluated on every benchmark seed. Agents without a training run (baselines,
the GA) have R = 1. Seeds are the same for every agent, so columns are paired across agents; runs
are independent between agents.

Definitions follow rliable's: the IQM is the 25% trimmed mean of all R x S scores pooled; the
probability of improvement is, per seed, P(X > Y) + 0.5 P(X = Y) over the runs of X and Y,
averaged over seeds; the performance profile is the fraction of all R x S scores above tau.

One deliberate difference: rliable's StratifiedBootstrap redraws runs independently within each
task, which is right when every task is trained separately. Here one run is one policy evaluated
on every seed, so its luck is shared by all its seeds; redrawing runs per seed would average that
luck away over 500 seeds and make one lucky run look like evidence. Every bootstrap here therefore
redraws whole runs (rows) and, independently, seeds (columns). With R = 1 only the seeds are
redrawn: a plain seed bootstrap.

Intervals are percentile intervals of the bootstrap estimates; resamples are drawn in chunks so
memory stays bounded (`_CHUNK_CELLS` floats per array) whatever `samples` is. Their products run
with BLAS on one thread (`_one_blas_thread`).
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats
from threadpoolctl import ThreadpoolController

# The public API (docs/reference/api-*.md renders it from the docstrings).
__all__ = [
    "VERDICTS",
    "Contrast",
    "PairedRunComparison",
    "TestedClaim",
    "aggregate_ci",
    "apply_holm",
    "area_under_curve",
    "as_score_matrix",
    "bootstrap_distribution",
    "compare_runs_paired",
    "contrast",
    "curve_band",
    "holm",
    "iqm",
    "performance_profile",
    "probability_of_improvement",
    "steps_to_reach",
    "summarise_runs",
    "value_at",
]


VERDICTS = ("holds", "reversed", "inconclusive", "no difference")
"""What a tested claim can conclude: it holds, the opposite holds, undecided, or equivalence within the margin."""
TRIM = 0.25
"""Fraction cut from each end for the interquartile mean."""
_CHUNK_CELLS = 250_000
"""Resampled cells held at once: 2 MB per float64 array, small enough to stay in cache, whatever
the number of resamples."""
_one_blas_thread = ThreadpoolController().wrap(limits=1, user_api="blas")
"""Decorates a bootstrap: its products are of a few hundred rows, which BLAS threads do not speed
up, and beside other work (a report next to a training, the tests' two processes) OpenBLAS's
threads waiting for a core made them slower: a page-table build took 57 s of wall time with
OpenBLAS's threads and 26 s with one, on two cores busy with training."""
_SUMMARIES: OrderedDict[tuple, dict] = OrderedDict()
"""summarise_runs' rows by (matrix digest, shape, samples, confidence, seed, chunk size), the
newest last: a report and the comparisons beside it summarise the same agents' matrices again (a
study compared with itself, a report of a study the pages also compare), and each is a bootstrap."""
_SUMMARIES_KEPT = 256
_SUMMARIES_LOCK = threading.Lock()


def as_score_matrix(values: ArrayLike, name: str = "scores") -> np.ndarray:
    """Scores as a float runs x seeds matrix (R, S): a 1-D array is one run, shape (1, S).

    Raises ValueError, naming `name`, when the values are ragged (runs with different numbers of
    seeds), not 1-D or 2-D, empty, or hold a NaN or infinite score."""
    try:
        matrix = np.array(values, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"{name}: scores must be numbers, one row per run with the same seeds in every row ({error})"
        ) from None
    if matrix.ndim == 1:
        matrix = matrix[None, :]
    if matrix.ndim != 2:
        raise ValueError(f"{name}: expected one run (1-D) or a runs x seeds matrix (2-D), got shape {matrix.shape}")
    if matrix.size == 0:
        raise ValueError(f"{name}: no scores (shape {matrix.shape}); every run needs at least one seed")
    finite = np.isfinite(matrix)
    if not finite.all():
        run, column = np.argwhere(~finite)[0]
        raise ValueError(
            f"{name}: {int((~finite).sum())} score(s) are NaN or infinite, the first at run {run}, seed column "
            f"{column}; re-evaluate or drop that seed for every agent"
        )
    return matrix


def iqm(matrix: ArrayLike) -> float:
    """Interquartile mean of all R x S scores pooled (rliable's aggregate_iqm): the mean of the
    middle half once the lowest and highest int(0.25 * R * S) scores are cut."""
    return float(stats.trim_mean(as_score_matrix(matrix), TRIM, axis=None))


def aggregate_ci(
    matrix: ArrayLike, statistic: str = "iqm", samples: int = 10_000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(point, low, high): the IQM or the mean ('iqm' | 'mean') of a runs x seeds matrix and its
    percentile bootstrap interval.

    Two levels are resampled, independently: whole runs (rows, R of them with replacement), because
    a training run's luck is shared by every seed it is evaluated on, and seeds (columns, S with
    replacement), because the scenarios are a sample of the plant's scenarios. With R = 1 only the
    seeds are redrawn, and the interval is the plain seed bootstrap of the single run. Seeded:
    the same `seed` gives the same interval. Raises ValueError for an unknown statistic, a bad
    matrix (see as_score_matrix), samples < 1 or confidence outside (0, 1)."""
    _check_statistic(statistic)
    _check_bootstrap(samples, confidence)
    matrix = as_score_matrix(matrix)
    point = iqm(matrix) if statistic == "iqm" else float(matrix.mean())
    return (point, *_percentile_interval(bootstrap_distribution(matrix, statistic, samples, seed), confidence))


def bootstrap_distribution(
    matrix: ArrayLike, statistic: str = "iqm", samples: int = 10_000, seed: int = 0
) -> np.ndarray:
    """(samples,): the IQM or the mean ('iqm' | 'mean') of each bootstrap resample of a runs x seeds
    matrix, resampling whole runs and seeds as aggregate_ci does (whose percentiles these are, for
    the same seed). Raises ValueError for an unknown statistic, a bad matrix or samples < 1."""
    _check_statistic(statistic)
    _check_bootstrap(samples)
    matrix = as_score_matrix(matrix)
    return _bootstrap_aggregates(matrix, samples, np.random.default_rng(seed), with_iqm=statistic == "iqm")[statistic]


def summarise_runs(matrix: ArrayLike, samples: int = 10_000, confidence: float = 0.95, seed: int = 0) -> dict:
    """One report-table row of an agent's runs x seeds matrix, with plain Python values (JSON-ready).

    n_runs, n_seeds; mean and iqm of all scores with their bootstrap intervals (mean_ci_low,
    mean_ci_high, iqm_ci_low, iqm_ci_high; both from the same resamples as aggregate_ci with this
    seed); run_means, each run's mean over the seeds; std, the standard deviation over seeds of the
    run-averaged scores (0 for one seed); median of all scores. Raises as aggregate_ci. A matrix
    summarised again in the same process is not resampled again (_SUMMARIES)."""
    matrix = as_score_matrix(matrix)
    _check_bootstrap(samples, confidence)
    digest = hashlib.blake2b(matrix.tobytes(), digest_size=16).digest()
    key = (digest, matrix.shape, samples, confidence, seed, _CHUNK_CELLS)  # the chunks decide the resamples
    with _SUMMARIES_LOCK:
        row = _SUMMARIES.get(key)
        if row is not None:
            _SUMMARIES.move_to_end(key)
    if row is None:
        row = _summary(matrix, samples, confidence, seed)
        with _SUMMARIES_LOCK:
            _SUMMARIES[key] = row
            while len(_SUMMARIES) > _SUMMARIES_KEPT:
                _SUMMARIES.popitem(last=False)
    return {**row, "run_means": list(row["run_means"])}


def _summary(matrix: np.ndarray, samples: int, confidence: float, seed: int) -> dict:
    estimates = _bootstrap_aggregates(matrix, samples, np.random.default_rng(seed), with_iqm=True)
    mean_low, mean_high = _percentile_interval(estimates["mean"], confidence)
    iqm_low, iqm_high = _percentile_interval(estimates["iqm"], confidence)
    per_seed = matrix.mean(axis=0)
    return {
        "n_runs": int(matrix.shape[0]),
        "n_seeds": int(matrix.shape[1]),
        "mean": float(matrix.mean()),
        "mean_ci_low": mean_low,
        "mean_ci_high": mean_high,
        "iqm": iqm(matrix),
        "iqm_ci_low": iqm_low,
        "iqm_ci_high": iqm_high,
        "run_means": [float(m) for m in matrix.mean(axis=1)],
        "std": float(per_seed.std(ddof=1)) if per_seed.size > 1 else 0.0,
        "median": float(np.median(matrix)),
    }


@_one_blas_thread
def probability_of_improvement(
    x: ArrayLike, y: ArrayLike, samples: int = 10_000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(point, low, high): the probability that agent X scores above agent Y, with its bootstrap interval.

    Per seed, P(X > Y) + 0.5 P(X = Y) over every pair of a run of X and a run of Y (the
    Mann-Whitney U over R_x * R_y), then the mean over seeds, as rliable's. x (R_x, S) and y
    (R_y, S) share their seed columns. The bootstrap redraws the runs of X and the runs of Y
    independently (whole runs) and the seeds jointly for both, since seeds are paired. Raises
    ValueError when the matrices are bad or have different numbers of seeds."""
    x, y = as_score_matrix(x, "x"), as_score_matrix(y, "y")
    _check_paired(x, y, "x", "y")
    pairs = (x[:, None, :] > y[None, :, :]) + 0.5 * (x[:, None, :] == y[None, :, :])
    pairs = pairs.reshape(-1, x.shape[1])  # (R_x * R_y, S): run pair by seed
    _check_bootstrap(samples, confidence)
    rng = np.random.default_rng(seed)
    estimates = []
    # a chunk holds (size, R_x * R_y) pair weights and (size, S) seed counts, never a resampled copy of pairs
    for size in _chunk_sizes(samples, max(pairs.shape)):
        seed_counts = _counts(rng, x.shape[1], size)
        x_runs, y_runs = _counts(rng, x.shape[0], size), _counts(rng, y.shape[0], size)
        pair_weights = (x_runs[:, :, None] * y_runs[:, None, :]).reshape(size, -1)
        estimates.append(((pair_weights @ pairs) * seed_counts).sum(axis=1) / pairs.size)
    return (float(pairs.mean()), *_percentile_interval(np.concatenate(estimates), confidence))


@_one_blas_thread
def performance_profile(
    matrices: Mapping[str, ArrayLike],
    taus: ArrayLike,
    samples: int = 10_000,
    confidence: float = 0.95,
    seed: int = 0,
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Agent -> (profile, low, high), each of shape (len(taus),): the fraction of the agent's R x S
    scores strictly above each tau (rliable's score distribution) and its pointwise bootstrap band.

    Each agent is resampled on its own (whole runs and seeds), the k-th agent with the k-th child
    stream of `seed`. Raises ValueError for no agents, taus that are empty or not finite, or a bad
    matrix."""
    if not matrices:
        raise ValueError("performance_profile needs at least one agent's scores")
    taus = np.asarray(taus, dtype=float)
    if taus.ndim != 1 or taus.size == 0 or not np.isfinite(taus).all():
        raise ValueError(f"taus must be a non-empty 1-D array of finite thresholds, got shape {taus.shape}")
    _check_bootstrap(samples, confidence)
    streams = np.random.SeedSequence(seed).spawn(len(matrices))
    profiles = {}
    for (name, values), stream in zip(matrices.items(), streams, strict=True):
        matrix = as_score_matrix(values, name)
        n_runs, n_seeds = matrix.shape
        above = matrix[:, :, None] > taus  # (R, S, T)
        # (S, R * T): per seed, whether each run's score is above each tau
        above_by_seed = above.transpose(1, 0, 2).reshape(n_seeds, -1).astype(float)
        rng = np.random.default_rng(stream)
        estimates = []
        for size in _chunk_sizes(samples, max(n_seeds, above_by_seed.shape[1])):
            run_counts, seed_counts = _resample_counts(rng, matrix.shape, size)
            per_run = (seed_counts @ above_by_seed).reshape(size, n_runs, taus.size)
            estimates.append(np.einsum("ir,irt->it", run_counts, per_run) / matrix.size)
        low, high = _percentile_interval(np.concatenate(estimates), confidence)
        profiles[name] = (above.mean(axis=(0, 1)), low, high)
    return profiles


@dataclass(frozen=True)
class TestedClaim:
    """What every tested claim carries: its bootstrap interval at `confidence`, the two-sided
    p-value of 'no difference from 0', the equivalence test (TOST) within +/-equivalence_margin,
    both p-values Holm-adjusted over a family (apply_holm; alone, equal to the raw ones) and the
    verdict that follows, one of VERDICTS."""

    claim: str
    ci_low: float
    ci_high: float
    confidence: float
    p_value: float
    equivalence_margin: float
    equivalence_p: float
    adjusted_p: float
    adjusted_equivalence_p: float
    verdict: str

    def __post_init__(self):
        if self.verdict not in VERDICTS:
            raise ValueError(f"{self.claim}: verdict must be one of {VERDICTS}, got {self.verdict!r}")
        if not self.ci_low <= self.ci_high:
            raise ValueError(f"{self.claim}: ci_low {self.ci_low} is above ci_high {self.ci_high}")
        for field in ("p_value", "equivalence_p", "adjusted_p", "adjusted_equivalence_p"):
            value = getattr(self, field)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{self.claim}: {field} must be a probability, got {value}")
        if not 0.0 < self.confidence < 1.0:
            raise ValueError(f"{self.claim}: confidence must be in (0, 1), got {self.confidence}")
        if not self.equivalence_margin > 0:
            raise ValueError(f"{self.claim}: equivalence_margin must be positive, got {self.equivalence_margin}")


@dataclass(frozen=True)
class PairedRunComparison(TestedClaim):
    """The claim "a > b" on paired seeds, over the training runs of both agents.

    mean_difference is the mean over a's runs minus the mean over b's runs, averaged over the
    seeds; ci_low/ci_high its two-level bootstrap interval; p_value the two-sided bootstrap test
    of mean_difference = 0; equivalence_p the TOST of |mean_difference| < equivalence_margin
    (returns); the rest as in TestedClaim."""

    a: str
    b: str
    n_runs_a: int
    n_runs_b: int
    n_seeds: int
    mean_difference: float


def compare_runs_paired(
    claim: str,
    a: str,
    b: str,
    a_matrix: ArrayLike,
    b_matrix: ArrayLike,
    *,
    samples: int = 10_000,
    confidence: float = 0.95,
    seed: int = 0,
    equivalence_margin: float = 1.0,
) -> PairedRunComparison:
    """Test the claim "a > b" on runs x seeds matrices a (R_a, S) and b (R_b, S) over the same seeds.

    The interval is a two-level bootstrap of mean_difference: each resample redraws a's runs and
    b's runs independently (whole runs; the agents were trained independently) and the seeds once
    for both (the seeds are paired, so their shared difficulty cancels).

    The p-value tests the same quantity with the same resamples: the bootstrap distribution
    centred on the observed difference stands for the difference's distribution under
    mean_difference = 0, and p = (1 + #|resample - observed| >= |observed|) / (samples + 1). It
    stays valid when an agent has R = 1 (its level is simply not redrawn) and, unlike a sign-flip
    test over seeds, it carries the run-to-run spread, so one lucky run gives no small p-value.
    The TOST uses the same centred distribution shifted to -margin and +margin; equivalence_p is
    the larger of the two one-sided p-values. A TOST at alpha amounts to the (1 - 2 alpha)
    interval lying inside the margin, so 'no difference' can stand beside a (1 - alpha) interval
    that just crosses it.

    The verdict is for a family of one; pass a report's comparisons through apply_holm. Raises
    ValueError for bad matrices, different numbers of seeds, samples < 1, confidence outside
    (0, 1) or a margin that is not positive."""
    a_matrix, b_matrix = as_score_matrix(a_matrix, a), as_score_matrix(b_matrix, b)
    _check_paired(a_matrix, b_matrix, a, b)
    c = contrast(
        claim,
        [(1.0, a, a_matrix), (-1.0, b, b_matrix)],
        samples=samples,
        confidence=confidence,
        seed=seed,
        equivalence_margin=equivalence_margin,
    )
    return PairedRunComparison(
        claim=claim,
        a=a,
        b=b,
        n_runs_a=a_matrix.shape[0],
        n_runs_b=b_matrix.shape[0],
        n_seeds=c.n_seeds,
        mean_difference=c.estimate,
        ci_low=c.ci_low,
        ci_high=c.ci_high,
        confidence=confidence,
        p_value=c.p_value,
        equivalence_margin=c.equivalence_margin,
        equivalence_p=c.equivalence_p,
        adjusted_p=c.p_value,
        adjusted_equivalence_p=c.equivalence_p,
        verdict=c.verdict,
    )


@dataclass(frozen=True)
class Contrast(TestedClaim):
    """The claim "sum of weight x mean > 0" over several agents' runs x seeds matrices on the
    same seeds: e.g. (dqnrb - dqn) under one condition minus (dqnrb - dqn) under another, the
    part of a difference that a condition changes. terms holds (weight, name, runs) of each
    matrix; estimate the weighted sum of the matrices' means; the interval, the p-values and the
    verdict are those of compare_runs_paired (which is the contrast a - b), with every matrix's
    runs redrawn independently and the seeds once for all."""

    terms: tuple[tuple[float, str, int], ...]
    n_seeds: int
    estimate: float


@_one_blas_thread
def contrast(
    claim: str,
    terms: Sequence[tuple[float, str, ArrayLike]],
    *,
    samples: int = 10_000,
    confidence: float = 0.95,
    seed: int = 0,
    equivalence_margin: float = 1.0,
) -> Contrast:
    """Test `claim`, "sum of weight x mean(matrix) > 0", for terms (weight, name, runs x seeds
    matrix) over the same seeds. Each bootstrap resample redraws the seeds once for every
    matrix (the seeds are paired) and each matrix's runs on their own (independent trainings);
    the p-value and the equivalence test are as in compare_runs_paired. Raises ValueError for bad
    matrices, different numbers of seeds, no terms, weights that are not finite, bad bootstrap
    settings or a margin that is not positive."""
    if not terms:
        raise ValueError(f"{claim}: a contrast needs at least one term")
    matrices = [as_score_matrix(matrix, name) for _, name, matrix in terms]
    weights = [float(weight) for weight, _, _ in terms]
    if not all(np.isfinite(weights)):
        raise ValueError(f"{claim}: weights must be finite, got {weights}")
    for (_, name, _), matrix in zip(terms[1:], matrices[1:], strict=True):
        _check_paired(matrices[0], matrix, terms[0][1], name)
    _check_bootstrap(samples, confidence)
    if not equivalence_margin > 0:
        raise ValueError(f"{claim}: equivalence_margin must be a positive return, got {equivalence_margin}")
    n_seeds = matrices[0].shape[1]
    rng = np.random.default_rng(seed)
    estimates = []
    for size in _chunk_sizes(samples, n_seeds):
        seed_counts = _counts(rng, n_seeds, size)
        estimate = np.zeros(size)
        for weight, matrix in zip(weights, matrices, strict=True):
            # (resamples, runs): each run's total over the resampled seeds, weighted by the resampled runs
            totals = seed_counts @ matrix.T
            runs = matrix.shape[0]
            estimate = estimate + weight * (np.einsum("ij,ij->i", _counts(rng, runs, size), totals) / (runs * n_seeds))
        estimates.append(estimate)
    estimates = np.concatenate(estimates)
    observed = 0.0
    for weight, matrix in zip(weights, matrices, strict=True):
        observed = observed + weight * float(matrix.mean())
    low, high = _percentile_interval(estimates, confidence)
    centred = estimates - observed
    p_value = _tail_p(np.abs(centred) >= abs(observed))
    above_minus_margin = _tail_p(centred >= observed + equivalence_margin)  # H0: estimate <= -margin
    below_plus_margin = _tail_p(centred <= observed - equivalence_margin)  # H0: estimate >= +margin
    equivalence_p = max(above_minus_margin, below_plus_margin)
    return Contrast(
        claim=claim,
        terms=tuple((w, name, m.shape[0]) for w, (_, name, _), m in zip(weights, terms, matrices, strict=True)),
        n_seeds=n_seeds,
        estimate=observed,
        ci_low=low,
        ci_high=high,
        confidence=confidence,
        p_value=p_value,
        equivalence_margin=float(equivalence_margin),
        equivalence_p=equivalence_p,
        adjusted_p=p_value,
        adjusted_equivalence_p=equivalence_p,
        verdict=verdict_of(low, high, p_value, equivalence_p, 1 - confidence),
    )


def holm(p_values: ArrayLike) -> np.ndarray:
    """Holm's step-down adjusted p-values, in the input order: the k-th smallest p times (m - k + 1),
    made non-decreasing along the sorted order and capped at 1. Raises ValueError for values that
    are not probabilities."""
    p_values = np.asarray(p_values, dtype=float)
    if p_values.ndim != 1 or not ((p_values >= 0) & (p_values <= 1)).all():
        raise ValueError(f"Holm needs a 1-D list of p-values in [0, 1], got {p_values}")
    order = np.argsort(p_values, kind="stable")
    m = p_values.size
    stepped = np.maximum.accumulate(p_values[order] * (m - np.arange(m)))
    adjusted = np.empty(m)
    adjusted[order] = np.minimum(stepped, 1.0)
    return adjusted


def apply_holm(comparisons: Sequence[PairedRunComparison], confidence: float) -> list[PairedRunComparison]:
    """The comparisons with Holm-adjusted p-values and the verdicts that follow from them, in order.

    The family is every verdict the report can write: the m difference tests and the m
    equivalence tests together, 2m p-values in one Holm correction, so the chance of any false
    'holds', 'reversed' or 'no difference' in the report is at most 1 - confidence. Verdicts:
    'holds' when the interval is above 0 and adjusted_p < alpha; 'reversed' when it is below 0 and
    adjusted_p < alpha; 'no difference' when adjusted_equivalence_p < alpha (both one-sided
    tests pass after adjustment); otherwise 'inconclusive'. The intervals are not widened.
    Raises ValueError when a comparison's interval was made at another confidence."""
    for comparison in comparisons:
        if not np.isclose(comparison.confidence, confidence):
            raise ValueError(
                f"{comparison.claim}: its interval is at confidence {comparison.confidence}, not {confidence}; "
                "compare every claim of the family at the same confidence"
            )
    m = len(comparisons)
    adjusted = holm([c.p_value for c in comparisons] + [c.equivalence_p for c in comparisons])
    alpha = 1 - confidence
    return [
        replace(
            comparison,
            adjusted_p=float(adjusted[i]),
            adjusted_equivalence_p=float(adjusted[m + i]),
            verdict=verdict_of(comparison.ci_low, comparison.ci_high, adjusted[i], adjusted[m + i], alpha),
        )
        for i, comparison in enumerate(comparisons)
    ]


def curve_band(
    curves: Sequence[tuple[ArrayLike, ArrayLike]], confidence: float = 0.95
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(grid, mean, low, high) of one learner's learning curves over its training runs.

    curves holds one (timesteps, values) pair per run. The grid is every evaluation step of any
    run inside the range all runs cover (no extrapolation); each run is interpolated linearly onto
    it. low/high is the Student-t interval of the mean over runs (with 3 to 10 runs a bootstrap
    across runs is too narrow); NaN with a single run. Raises ValueError for no curves, a curve
    with mismatched lengths, steps that do not increase, non-finite values, or runs whose step
    ranges do not overlap."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if len(curves) == 0:
        raise ValueError("curve_band needs at least one run's learning curve")
    checked = [_checked_curve(timesteps, values, f"run {i}") for i, (timesteps, values) in enumerate(curves)]
    start, end = max(t[0] for t, _ in checked), min(t[-1] for t, _ in checked)
    if start > end:
        raise ValueError(f"the runs' learning curves share no step range (latest start {start}, earliest end {end})")
    grid = np.unique(np.concatenate([t[(t >= start) & (t <= end)] for t, _ in checked]))
    runs = np.array([np.interp(grid, t, v) for t, v in checked])
    mean = runs.mean(axis=0)
    if len(runs) == 1:
        return grid, mean, np.full_like(mean, np.nan), np.full_like(mean, np.nan)
    half = stats.t.ppf((1 + confidence) / 2, len(runs) - 1) * runs.std(axis=0, ddof=1) / np.sqrt(len(runs))
    return grid, mean, mean - half, mean + half


def area_under_curve(timesteps: ArrayLike, values: ArrayLike) -> float:
    """Trapezoidal area under a learning curve divided by its step range: the curve's average value
    in return units. Compare learners over the same step range. Raises ValueError for fewer than
    two evaluations, steps that do not increase, or non-finite values."""
    timesteps, values = _checked_curve(timesteps, values, "curve")
    if timesteps.size < 2:
        raise ValueError("area_under_curve needs at least two evaluations")
    return float(np.trapezoid(values, timesteps) / (timesteps[-1] - timesteps[0]))


def steps_to_reach(timesteps: ArrayLike, values: ArrayLike, threshold: float) -> float | None:
    """The first evaluation step whose value is at least `threshold`, or None when the curve never
    reaches it. Raises ValueError as area_under_curve for a bad curve."""
    timesteps, values = _checked_curve(timesteps, values, "curve")
    reached = np.flatnonzero(values >= threshold)
    return float(timesteps[reached[0]]) if reached.size else None


def value_at(timesteps: ArrayLike, values: ArrayLike, at: float) -> float | None:
    """The value of the last evaluation at or before `at` (what a run stopped there would have
    shown), or None when its first evaluation comes later. Raises ValueError as area_under_curve
    for a bad curve."""
    timesteps, values = _checked_curve(timesteps, values, "curve")
    index = int(np.searchsorted(timesteps, at, side="right")) - 1
    return float(values[index]) if index >= 0 else None


@_one_blas_thread
def _bootstrap_aggregates(matrix: np.ndarray, samples: int, rng: np.random.Generator, with_iqm: bool) -> dict:
    """Bootstrap estimates {'mean': (samples,), 'iqm': (samples,) when with_iqm} of a matrix.

    A resample is described by how often each run and each seed is drawn; cell (r, s) then appears
    runs[r] * seeds[s] times, so the resampled mean and trimmed mean follow from those weights
    without materialising the resampled matrix."""
    run_of, seed_of = np.unravel_index(np.argsort(matrix, axis=None), matrix.shape)
    ascending = matrix[run_of, seed_of]
    lower = int(TRIM * matrix.size)
    upper = matrix.size - lower
    # sorted score k fills the positions [cumulative[k-1], cumulative[k]) of the resample; summing
    # ascending[k] * (kept positions) by parts needs only the clipped cumulative counts
    steps = np.append(ascending[:-1] - ascending[1:], 0.0)
    ends = upper * ascending[-1] - lower * ascending[0]
    means, iqms = [], []
    for size in _chunk_sizes(samples, matrix.size):  # the same chunks with or without the IQM: the same resamples
        run_counts, seed_counts = _resample_counts(rng, matrix.shape, size)
        means.append(((run_counts @ matrix) * seed_counts).sum(axis=1) / matrix.size)
        if with_iqm:
            cumulative = np.multiply(run_counts[:, run_of], seed_counts[:, seed_of])
            np.cumsum(cumulative, axis=1, out=cumulative)
            np.clip(cumulative, lower, upper, out=cumulative)
            iqms.append((cumulative @ steps + ends) / (upper - lower))
    estimates = {"mean": np.concatenate(means)}
    if with_iqm:
        estimates["iqm"] = np.concatenate(iqms)
    return estimates


def _resample_counts(rng: np.random.Generator, shape: tuple[int, int], size: int) -> tuple[np.ndarray, np.ndarray]:
    """(run_counts (size, R), seed_counts (size, S)) of `size` resamples of whole runs and seeds;
    seeds are drawn first, so with R = 1 the stream is that of a plain seed bootstrap."""
    seed_counts = _counts(rng, shape[1], size)
    return _counts(rng, shape[0], size), seed_counts


def _counts(rng: np.random.Generator, n_items: int, n_resamples: int) -> np.ndarray:
    """(n_resamples, n_items): how often each item is drawn in n_resamples draws of n_items with
    replacement. A single item is always drawn once, without touching the generator."""
    if n_items == 1:
        return np.ones((n_resamples, 1))
    picks = rng.integers(0, n_items, size=(n_resamples, n_items))
    flat = (picks + n_items * np.arange(n_resamples)[:, None]).ravel()
    return np.bincount(flat, minlength=n_resamples * n_items).reshape(n_resamples, n_items).astype(float)


def _chunk_sizes(samples: int, cells_per_resample: int) -> Iterator[int]:
    step = max(1, _CHUNK_CELLS // cells_per_resample)
    for start in range(0, samples, step):
        yield min(step, samples - start)


def _percentile_interval(estimates: np.ndarray, confidence: float) -> tuple:
    """Percentile interval (low, high) along the first axis: floats for 1-D estimates, arrays otherwise."""
    tail = (1 - confidence) / 2
    low, high = np.quantile(estimates, [tail, 1 - tail], axis=0)
    return (float(low), float(high)) if np.ndim(low) == 0 else (low, high)


def _tail_p(extreme: np.ndarray) -> float:
    """Bootstrap p-value from the resamples at least as extreme as observed, never exactly 0."""
    return float((1 + np.count_nonzero(extreme)) / (extreme.size + 1))


def verdict_of(ci_low: float, ci_high: float, p_value: float, equivalence_p: float, alpha: float) -> str:
    """The verdict of one tested claim, one of VERDICTS: 'holds' when the interval is above 0 and
    p_value < alpha, 'reversed' when it is below 0 and p_value < alpha, else 'no difference' when
    equivalence_p < alpha, else 'inconclusive' (p-values as given: raw, or Holm-adjusted)."""
    if ci_low > 0 and p_value < alpha:
        return "holds"
    if ci_high < 0 and p_value < alpha:
        return "reversed"
    if equivalence_p < alpha:
        return "no difference"
    return "inconclusive"


def _check_paired(x: np.ndarray, y: np.ndarray, x_name: str, y_name: str) -> None:
    if x.shape[1] != y.shape[1]:
        raise ValueError(
            f"{x_name} has {x.shape[1]} seeds and {y_name} {y.shape[1]}; paired statistics need both agents "
            "scored on the same seeds, in the same column order"
        )


def _check_statistic(statistic: str) -> None:
    if statistic not in ("iqm", "mean"):
        raise ValueError(f"statistic must be 'iqm' or 'mean', got {statistic!r}")


def _check_bootstrap(samples: int, confidence: float | None = None) -> None:
    if isinstance(samples, bool) or not isinstance(samples, int | np.integer) or samples < 1:
        raise ValueError(f"bootstrap samples must be a positive integer, got {samples!r}")
    if confidence is not None and not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")


def _checked_curve(timesteps: ArrayLike, values: ArrayLike, name: str) -> tuple[np.ndarray, np.ndarray]:
    timesteps, values = np.asarray(timesteps, dtype=float), np.asarray(values, dtype=float)
    if timesteps.ndim != 1 or timesteps.shape != values.shape or timesteps.size == 0:
        raise ValueError(
            f"{name}: timesteps and values must be 1-D of the same non-zero length, got {timesteps.shape} "
            f"and {values.shape}"
        )
    if not (np.isfinite(timesteps).all() and np.isfinite(values).all()):
        raise ValueError(f"{name}: timesteps and values must be finite")
    if (np.diff(timesteps) <= 0).any():
        raise ValueError(f"{name}: timesteps must increase strictly")
    return timesteps, values


def difference_of_means_ci(
    x: ArrayLike, y: ArrayLike, samples: int = 10_000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """mean(x) - mean(y) of two independent samples (one number per training run, e.g. the
    area under each run's learning curve) and its percentile bootstrap interval, each sample
    resampled on its own. NaN entries (a run that never reached a threshold) are refused."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.size == 0 or y.size == 0 or not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("difference_of_means_ci needs non-empty, finite values on both sides")
    _check_bootstrap(samples, confidence)
    rng = np.random.default_rng(seed)
    estimates = x[rng.integers(0, x.size, (samples, x.size))].mean(axis=1) - y[
        rng.integers(0, y.size, (samples, y.size))
    ].mean(axis=1)
    low, high = _percentile_interval(estimates, confidence)
    return float(x.mean() - y.mean()), low, high
