"""A frozen scenario: everything random about one scenario seed, independent of the actions.

A scenario seed fixes the input stream (spec, "The input stream") and a second stream of
sorting noise and redistribution draws (spec, "A scenario is frozen"). Because the sorter
batch at step t never depends on the actions and its accuracy depends on a single earlier
sensor mode, each step has exactly two possible sorting outcomes. They are computed once per
scenario here, so that simulating a sequence is only container bookkeeping.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numba
import numpy as np

from envs import compile_cache  # noqa: F401  (in place before the njit(cache=True) functions below)
from envs.params import INITIAL_ACCURACY, INITIAL_BATCH_UNITS, N_MATERIALS
from envs.settings import InputError

SAMPLE_UNITS = 100
PATTERN_PROBABILITIES = np.array([0.2, 0.2, 0.2, 0.4])
# Uniform draws consumed per step by the second stream: 4 for the sorting noise, then
# MAX_BATCH for each of the four stations (the most units a sorter batch can hold).
MAX_BATCH = 100
DRAWS_PER_STEP = N_MATERIALS + N_MATERIALS * MAX_BATCH
# Spawn key of the noise stream: SeedSequence(seed, spawn_key=(1,)) is independent of the input stream.
NOISE_STREAM_KEY = (1,)


@numba.njit(cache=True)
def _draw_sample(g, sample):
    """Fill `sample` with a new shuffled 100-unit sample (spec, step 1), drawing from g;
    return its seasonal pattern (1-4).

    The calls are the spec's, with equivalents that consume the same bits where numba has
    no `choice`: `choice(..., p=...)` is one `random()` looked up in the cumulative
    probabilities (as NumPy does), `choice(4)` is `integers(0, 4)`. tests/test_input_stream.py
    checks the batches against the spec's calls made literally in NumPy.
    """
    u = g.random()
    pattern = 1
    cumulative = 0.0
    for i in range(3):
        cumulative += PATTERN_PROBABILITIES[i]
        if u >= cumulative:
            pattern += 1
    shares = np.empty(4)
    if pattern == 4:
        r = g.uniform(0.15, 0.20, 4)
        shares[:] = r / r.sum()
    else:
        if pattern == 1:
            first, second, other_first, other_second = 0, 2, 1, 3
        elif pattern == 2:
            first, second, other_first, other_second = 1, 3, 0, 2
        else:
            first, second, other_first, other_second = 2, 3, 0, 1
        shares[first] = g.uniform(0.30, 0.35)
        shares[second] = g.uniform(0.30, 0.35)
        o = g.normal(1.0, 0.1, 2)
        o /= o.sum()
        rest = 1 - shares[first] - shares[second]
        shares[other_first] = o[0] * rest
        shares[other_second] = o[1] * rest
    units = np.empty(4, dtype=np.int64)
    for k in range(4):
        units[k] = np.int64(np.floor(shares[k] * SAMPLE_UNITS))
    for _ in range(SAMPLE_UNITS - units.sum()):
        units[g.integers(0, 4)] += 1
    position = 0
    for k in range(4):
        for _ in range(units[k]):
            sample[position] = k
            position += 1
    g.shuffle(sample)
    return pattern


@numba.njit(cache=True)
def _next_batches(g, sample, cursor, out):
    """Fill out (steps, 4) with the next batches (spec, step 2); cursor[0] is the position
    in `sample`, and -1 means no sample has been drawn yet."""
    if cursor[0] < 0:
        _draw_sample(g, sample)
        cursor[0] = 0
    for t in range(out.shape[0]):
        size = g.integers(20, 101)
        for k in range(4):
            out[t, k] = 0
        for _ in range(size):
            if cursor[0] == SAMPLE_UNITS:
                _draw_sample(g, sample)
                cursor[0] = 0
            out[t, sample[cursor[0]]] += 1
            cursor[0] += 1


class InputStream:
    """The seasonal input generator of the spec, drawing from `numpy.random.default_rng(seed)`."""

    def __init__(self, scenario_seed: int) -> None:
        self._rng = np.random.default_rng(scenario_seed)
        self._sample = np.zeros(SAMPLE_UNITS, dtype=np.int64)
        self._cursor = np.array([-1], dtype=np.int64)
        # The first sample is drawn when the scenario starts.
        _next_batches(self._rng, self._sample, self._cursor, np.empty((0, 4), dtype=np.int64))

    def next_batches(self, steps: int) -> np.ndarray:
        """(steps, 4) counts of A, B, C, D in the next batches (20..100 units each)."""
        out = np.empty((steps, 4), dtype=np.int64)
        _next_batches(self._rng, self._sample, self._cursor, out)
        return out


@numba.njit(cache=True)
def _accuracies(batches, noise_draws, sorting_noise, out):
    """out[t, m, k]: belt accuracy computed at step t when the sensor mode becomes m."""
    for t in range(batches.shape[0]):
        load = 0.0
        for k in range(N_MATERIALS):
            load += batches[t, k]
        base = 0.8 - 0.2 * (load / 100.0) ** 2
        for m in range(2):
            for k in range(N_MATERIALS):
                acc = base + 0.5 if k % 2 == m else base
                acc = min(max(acc, 0.0), 1.0)
                out[t, m, k] = acc * (1.0 + sorting_noise * (noise_draws[t, k] - 1.0))


@numba.njit(cache=True)
def _sort_batch(batch, accuracy, draws, true_out, false_out):
    """Sort one sorter batch (spec, step 1) and return the units that go to container E.

    `draws[i, :]` are the station's uniforms; unit u of station i goes by inverse CDF.
    """
    left = batch.copy()
    for i in range(N_MATERIALS):
        target = left[i]
        true_i = np.int64(np.rint(target * accuracy[i]))
        false_i = target - true_i
        left[i] = false_i
        for u in range(false_i):
            total = left[0] + left[1] + left[2] + left[3]
            x = draws[i, u] * total
            j = 0
            cumulative = left[0]
            while j < N_MATERIALS - 1 and x >= cumulative:
                j += 1
                cumulative += left[j]
            left[j] -= 1
        true_out[i] = true_i
        false_out[i] = false_i
    return left[0] + left[1] + left[2] + left[3]


@numba.njit(cache=True)
def _sorting_outcomes(batches, acc, station_draws, t_start, sort_true, sort_false, sort_residue):
    """Both possible sorting outcomes of steps t_start.. (rows of sort_* from t_start on)."""
    initial_batch = np.full(N_MATERIALS, INITIAL_BATCH_UNITS, dtype=np.int64)
    initial_acc = np.full(N_MATERIALS, INITIAL_ACCURACY)
    for t in range(t_start, sort_true.shape[0]):
        batch = batches[t - 3] if t >= 3 else initial_batch
        draws = station_draws[t - t_start]
        for m in range(2):
            accuracy = acc[t - 2, m] if t >= 2 else initial_acc
            sort_residue[t, m] = _sort_batch(batch, accuracy, draws, sort_true[t, m], sort_false[t, m])


class Scenario:
    """Frozen world of one scenario seed, computed lazily step by step and shared by all views.

    Arrays, indexed by step t (0-based):
      batches (T, 4) int64: the input batch drawn at step t;
      acc (T, 2, 4) float64: belt accuracy computed at step t when the new sensor mode is m;
      sort_true / sort_false (T, 2, 4) int64 and sort_residue (T, 2) int64: what sorting at
      step t adds to containers A-D (true, false) and E, when the accuracy was set by mode m
      two steps before (both rows equal for t < 2, when the initial accuracy sorts).
    """

    def __init__(self, scenario_seed: int, sorting_noise: float) -> None:
        self.scenario_seed = scenario_seed
        self.sorting_noise = sorting_noise
        self._inputs = InputStream(scenario_seed)
        self._noise_rng = np.random.default_rng(np.random.SeedSequence(scenario_seed, spawn_key=NOISE_STREAM_KEY))
        self._lock = threading.Lock()
        self.batches = np.zeros((0, 4), dtype=np.int64)
        self.acc = np.zeros((0, 2, 4))
        self.sort_true = np.zeros((0, 2, 4), dtype=np.int64)
        self.sort_false = np.zeros((0, 2, 4), dtype=np.int64)
        self.sort_residue = np.zeros((0, 2), dtype=np.int64)

    @property
    def steps(self) -> int:
        return self.batches.shape[0]

    def ensure(self, steps: int) -> Scenario:
        """Make at least `steps` steps available; extending never changes earlier steps."""
        if steps <= self.steps:
            return self
        with self._lock:
            old = self.steps
            if steps <= old:
                return self
            new = steps - old
            fresh = self._inputs.next_batches(new)
            draws = self._noise_rng.random((new, DRAWS_PER_STEP))
            fresh_acc = np.empty((new, 2, 4))
            _accuracies(fresh, draws[:, :N_MATERIALS], self.sorting_noise, fresh_acc)
            batches = np.concatenate([self.batches, fresh])
            acc = np.concatenate([self.acc, fresh_acc])
            sort_true = np.concatenate([self.sort_true, np.zeros((new, 2, 4), dtype=np.int64)])
            sort_false = np.concatenate([self.sort_false, np.zeros((new, 2, 4), dtype=np.int64)])
            sort_residue = np.concatenate([self.sort_residue, np.zeros((new, 2), dtype=np.int64)])
            station_draws = draws[:, N_MATERIALS:].reshape(new, N_MATERIALS, MAX_BATCH)
            _sorting_outcomes(batches, acc, station_draws, old, sort_true, sort_false, sort_residue)
            # Publish the arrays only when complete, so a reader never sees a half-built step.
            self.sort_true, self.sort_false, self.sort_residue = sort_true, sort_false, sort_residue
            self.acc = acc
            self.batches = batches
        return self


_CACHE: OrderedDict[tuple[int, float], Scenario] = OrderedDict()
_CACHE_LOCK = threading.Lock()
CACHE_SIZE = 2048


def get_scenario(scenario_seed: int, sorting_noise: float, steps: int) -> Scenario:
    """The (cached) scenario for a seed and noise level, with at least `steps` steps computed."""
    if isinstance(scenario_seed, bool) or not isinstance(scenario_seed, (int, np.integer)):
        raise TypeError(f"scenario_seed must be a whole number, got {scenario_seed!r}")
    if scenario_seed < 0:
        raise InputError(f"scenario_seed must be non-negative, got {scenario_seed}")
    key = (int(scenario_seed), float(sorting_noise))
    with _CACHE_LOCK:
        scenario = _CACHE.get(key)
        if scenario is None:
            scenario = Scenario(*key)
            _CACHE[key] = scenario
            if len(_CACHE) > CACHE_SIZE:
                _CACHE.popitem(last=False)
        else:
            _CACHE.move_to_end(key)
    return scenario.ensure(steps)
