"""How often repeated looks at an equivalence test end in a false "no difference", by simulation.

A study that adds training runs after looking at a comparison, and stops once the equivalence
test (TOST within +/-margin) decides, gets more than one chance at "no difference". This module
simulates that plan under the null at its boundary: the true difference is exactly -margin or
+margin, where "no difference" is false and most likely. Each simulated study draws runs x seeds
score matrices for both sides with the spread observed in the real ones (`observed_noise`), takes
the looks in order (each look sees the first n_a and n_b runs, as the real study did), applies
the project's decision at each (`run_statistics.verdict_of` on the two-level bootstrap's
statistics) and stops at the first "no difference". The verdict is the project's whole rule: a
look whose equivalence test passes but whose interval excludes 0 is "reversed", not "no
difference", as on the pages.

The two-level bootstrap of `run_statistics.compare_runs_paired` (10,000 resamples a look) is too
slow for tens of thousands of simulated studies, so `equivalence_tests` computes its statistics
in closed form: the exact variance of the bootstrap's resampled mean difference (runs of each
side and seeds redrawn, as compare_runs_paired does) and a normal shape for its distribution.
tests/test_sequential_looks.py shows it agrees with compare_runs_paired.

Holm is left out: a simulation is of one learner's row alone, at alpha. Holm over a family only
raises a row's p-value, so each rate here is an upper bound of that row's rate inside a family.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from workloads.evaluation.run_statistics import as_score_matrix, verdict_of

_CELLS_PER_CHUNK = 2_000_000
"""Simulated scores held at once per side (16 MB of float64), whatever the number of studies."""


@dataclass(frozen=True)
class RunNoise:
    """The spread of one learner's scores, as the simulation draws them.

    run_sd: standard deviation between training runs of a run's mean over the seeds (returns);
    seed_sd: standard deviation of one seed's return within a run, after the run's and the
    seed's own effects (the run x seed residual); backend_seed_sd: standard deviation over
    seeds of a per-seed difference between the two sides beyond that residual (0 when the
    sides find the same seeds hard)."""

    run_sd: float
    seed_sd: float
    backend_seed_sd: float

    def __post_init__(self):
        for field in ("run_sd", "seed_sd", "backend_seed_sd"):
            value = getattr(self, field)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"RunNoise.{field} must be a finite standard deviation >= 0, got {value}")


def observed_noise(a_matrix: ArrayLike, b_matrix: ArrayLike) -> RunNoise:
    """The RunNoise of two runs x seeds matrices (R_a, S) and (R_b, S) of one learner on the same
    seeds: run_sd pools both sides' variances of the run means (ddof 1), seed_sd both sides'
    mean squares of the double-centred residual, and backend_seed_sd is what the variance of
    the per-seed difference of column means has beyond that residual's share (0 if nothing).
    Raises ValueError when the seeds differ or a side has fewer than two runs."""
    a, b = as_score_matrix(a_matrix, "a"), as_score_matrix(b_matrix, "b")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"a has {a.shape[1]} seeds and b {b.shape[1]}; the noise needs the same seeds")
    if min(a.shape[0], b.shape[0]) < 2:
        raise ValueError(f"the noise needs at least two runs a side, got {a.shape[0]} and {b.shape[0]}")
    run_df = [m.shape[0] - 1 for m in (a, b)]
    run_var = sum(m.mean(axis=1).var(ddof=1) * df for m, df in zip((a, b), run_df, strict=True)) / sum(run_df)
    residual_df = [(m.shape[0] - 1) * (m.shape[1] - 1) for m in (a, b)]
    residual_ss = sum(float((_residual(m) ** 2).sum()) for m in (a, b))
    seed_var = residual_ss / sum(residual_df)
    difference_var = (a.mean(axis=0) - b.mean(axis=0)).var(ddof=1)
    backend_var = difference_var - seed_var * (1 / a.shape[0] + 1 / b.shape[0])
    return RunNoise(float(np.sqrt(run_var)), float(np.sqrt(seed_var)), float(np.sqrt(max(backend_var, 0.0))))


def equivalence_tests(
    a: np.ndarray, b: np.ndarray, *, margin: float = 1.0, confidence: float = 0.95
) -> dict[str, np.ndarray]:
    """compare_runs_paired's statistics of "a > b", in closed form, for a batch of studies.

    a (batch, R_a, S) and b (batch, R_b, S) are score matrices on the same seeds. The bootstrap
    that redraws each side's runs and the seeds once for both has, for the mean difference, the
    exact variance var(run means of a)/R_a + var(run means of b)/R_b + var(per-seed difference
    of column means)/S + (mean squared double-centred residual of a)/(R_a S) + (the same of
    b)/(R_b S), every variance over the items themselves (ddof 0), as a resample's are. The
    distribution is taken as normal with it. Returns arrays (batch,): mean_difference, se,
    ci_low, ci_high (at confidence), p_value (two-sided, 'no difference from 0') and
    equivalence_p (the TOST within +/-margin, the larger one-sided p)."""
    sides = [_Side.of(m) for m in (a, b)]
    return _look_tests(sides[0], sides[1], a.shape[1], b.shape[1], margin, confidence)


def verdicts(tests: dict[str, np.ndarray], confidence: float = 0.95) -> np.ndarray:
    """The project's verdict (run_statistics.verdict_of) of each test of `equivalence_tests`."""
    alpha = 1 - confidence
    return np.array(
        [
            verdict_of(low, high, p, equivalence_p, alpha)
            for low, high, p, equivalence_p in zip(
                tests["ci_low"], tests["ci_high"], tests["p_value"], tests["equivalence_p"], strict=True
            )
        ]
    )


def simulate_looks(
    looks: Sequence[tuple[int, int]],
    noise: RunNoise,
    *,
    true_difference: float,
    simulations: int,
    seed: int | Sequence[int],
    margin: float = 1.0,
    confidence: float = 0.95,
    n_seeds: int = 500,
) -> dict:
    """The false "no difference" rate of a plan of looks, and of its last look taken alone.

    looks are (runs of a, runs of b) in the order they were taken, each side's count never
    falling and at least 2. Each of `simulations` studies draws a's and b's runs x seeds scores
    as run effect N(0, run_sd^2 - seed_sd^2 / n_seeds) + residual N(0, seed_sd^2) per cell, a's
    seeds shifted by N(0, backend_seed_sd^2) each and a's scores by true_difference; look k sees
    the first runs of each side. A study ends in "no difference" at the first look whose verdict
    is "no difference". Deterministic for a given seed; with the same seed, a plan's studies are
    the same whichever looks it takes, so a plan's rate is never below that of its last look.

    Returns {"rate", "mc_se", "single_look_rate", "single_look_mc_se", "excess_rate",
    "excess_mc_se" (the plan's rate minus its last look's, on the same studies: each study adds 0
    or 1 to it),
    "decided_at_look" (how many studies stopped at each look), "simulations"}. A rate is only
    "false" when |true_difference| >= margin. Raises ValueError for a bad plan or simulations < 1."""
    _check_plan(looks, simulations, n_seeds)
    rng = np.random.default_rng(seed)
    run_sd = np.sqrt(max(noise.run_sd**2 - noise.seed_sd**2 / n_seeds, 0.0))
    most_a, most_b = max(a for a, _ in looks), max(b for _, b in looks)
    decided_at = np.zeros(len(looks), dtype=int)
    last_alone = 0
    done = 0
    while done < simulations:
        batch = min(max(1, _CELLS_PER_CHUNK // (max(most_a, most_b) * n_seeds)), simulations - done)
        a = _scores(rng, batch, most_a, n_seeds, run_sd, noise.seed_sd) + true_difference
        a += rng.normal(0.0, noise.backend_seed_sd, (batch, 1, n_seeds))
        b = _scores(rng, batch, most_b, n_seeds, run_sd, noise.seed_sd)
        sides = _Side.of(a), _Side.of(b)
        undecided = np.ones(batch, dtype=bool)
        for k, (runs_a, runs_b) in enumerate(looks):
            tests = _look_tests(*sides, runs_a, runs_b, margin, confidence)
            no_difference = verdicts(tests, confidence) == "no difference"
            decided_at[k] += int((no_difference & undecided).sum())
            undecided &= ~no_difference
        last_alone += int(no_difference.sum())
        done += batch
    rate, single = decided_at.sum() / simulations, last_alone / simulations
    return {
        "rate": float(rate),
        "mc_se": _binomial_se(rate, simulations),
        "single_look_rate": float(single),
        "single_look_mc_se": _binomial_se(single, simulations),
        "excess_rate": float(rate - single),
        "excess_mc_se": _binomial_se(rate - single, simulations),
        "decided_at_look": decided_at.tolist(),
        "simulations": simulations,
    }


@dataclass(frozen=True)
class _Side:
    """What the tests need of one side's (batch, runs, seeds) scores: each run's mean and mean
    square over the seeds (batch, runs), and the column sums over the first n runs (batch, runs,
    seeds), entry n - 1."""

    row_mean: np.ndarray
    row_square: np.ndarray
    column_sums: np.ndarray

    @classmethod
    def of(cls, scores: np.ndarray) -> _Side:
        return cls(scores.mean(axis=2), (scores**2).mean(axis=2), np.cumsum(scores, axis=1))


def _look_tests(a: _Side, b: _Side, runs_a: int, runs_b: int, margin: float, confidence: float) -> dict:
    """equivalence_tests of the first runs_a runs of a against the first runs_b of b. A side's
    mean squared residual comes from the two-way identity: mean(X^2) - mean(row means^2) -
    mean(column means^2) + grand mean^2."""
    n_seeds = a.column_sums.shape[2]
    variance = np.zeros(a.row_mean.shape[0])
    columns, means = [], []
    for side, runs in ((a, runs_a), (b, runs_b)):
        rows = side.row_mean[:, :runs]
        column_mean = side.column_sums[:, runs - 1] / runs
        grand = rows.mean(axis=1)
        residual = side.row_square[:, :runs].mean(axis=1) - (rows**2).mean(axis=1) - (column_mean**2).mean(axis=1)
        variance += rows.var(axis=1) / runs + np.maximum(residual + grand**2, 0.0) / (runs * n_seeds)
        columns.append(column_mean)
        means.append(grand)
    variance += (columns[0] - columns[1]).var(axis=1) / n_seeds
    return _normal_tests(means[0] - means[1], np.sqrt(variance), margin, confidence)


def _scores(rng: np.random.Generator, batch: int, runs: int, n_seeds: int, run_sd: float, seed_sd: float):
    """(batch, runs, n_seeds) scores around 0: a run effect per run and a residual per cell."""
    scores = rng.normal(0.0, seed_sd, (batch, runs, n_seeds))
    scores += rng.normal(0.0, run_sd, (batch, runs, 1))
    return scores


def _normal_tests(difference: np.ndarray, se: np.ndarray, margin: float, confidence: float) -> dict:
    z = stats.norm.ppf(1 - (1 - confidence) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        p_value = 2 * stats.norm.sf(np.abs(difference) / se)
        above_minus_margin = stats.norm.sf((difference + margin) / se)  # H0: difference <= -margin
        below_plus_margin = stats.norm.cdf((difference - margin) / se)  # H0: difference >= +margin
    return {
        "mean_difference": difference,
        "se": se,
        "ci_low": difference - z * se,
        "ci_high": difference + z * se,
        "p_value": p_value,
        "equivalence_p": np.maximum(above_minus_margin, below_plus_margin),
    }


def _residual(matrix: np.ndarray) -> np.ndarray:
    """A runs x seeds matrix (or a batch of them, on the last two axes) less its run and seed effects."""
    return (
        matrix
        - matrix.mean(axis=-1, keepdims=True)
        - matrix.mean(axis=-2, keepdims=True)
        + matrix.mean(axis=(-2, -1), keepdims=True)
    )


def _binomial_se(rate: float, simulations: int) -> float:
    return float(np.sqrt(max(rate * (1 - rate), 0.0) / simulations))


def _check_plan(looks: Sequence[tuple[int, int]], simulations: int, n_seeds: int) -> None:
    if not looks:
        raise ValueError("a plan needs at least one look")
    for (a, b), (next_a, next_b) in zip(looks, list(looks)[1:], strict=False):
        if next_a < a or next_b < b:
            raise ValueError(f"looks must never drop runs: ({a}, {b}) is followed by ({next_a}, {next_b})")
    if min(min(look) for look in looks) < 2:
        raise ValueError(f"every look needs at least two runs a side, got {list(looks)}")
    if isinstance(simulations, bool) or not isinstance(simulations, int | np.integer) or simulations < 1:
        raise ValueError(f"simulations must be a positive integer, got {simulations!r}")
    if n_seeds < 2:
        raise ValueError(f"n_seeds must be at least 2, got {n_seeds}")
