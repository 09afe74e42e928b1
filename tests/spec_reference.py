"""The spec's input stream written literally, call by call: the oracle for envs.scenario."""

import numpy as np


def literal_sample(g: np.random.Generator) -> list[str]:
    pattern = g.choice([1, 2, 3, 4], p=[0.2, 0.2, 0.2, 0.4])
    if pattern == 1:
        a = g.uniform(0.30, 0.35)
        c = g.uniform(0.30, 0.35)
        o = g.normal(1.0, 0.1, size=2)
        o /= o.sum()
        b, d = o * (1 - a - c)
    elif pattern == 2:
        b = g.uniform(0.30, 0.35)
        d = g.uniform(0.30, 0.35)
        o = g.normal(1.0, 0.1, size=2)
        o /= o.sum()
        a, c = o * (1 - b - d)
    elif pattern == 3:
        c = g.uniform(0.30, 0.35)
        d = g.uniform(0.30, 0.35)
        o = g.normal(1.0, 0.1, size=2)
        o /= o.sum()
        a, b = o * (1 - c - d)
    else:
        r = g.uniform(0.15, 0.20, size=4)
        r /= r.sum()
        a, b, c, d = r
    units = np.floor(np.array([a, b, c, d]) * 100).astype(int)
    for _ in range(100 - units.sum()):
        units[g.choice(4)] += 1
    labels = ["A"] * units[0] + ["B"] * units[1] + ["C"] * units[2] + ["D"] * units[3]
    g.shuffle(labels)
    return labels


def literal_batches(scenario_seed: int, steps: int) -> np.ndarray:
    """The input batches of the first `steps` steps, drawn exactly as the spec words it."""
    g = np.random.default_rng(scenario_seed)
    sample = literal_sample(g)
    position = 0
    batches = []
    for _ in range(steps):
        size = g.integers(20, 101)
        counts = {"A": 0, "B": 0, "C": 0, "D": 0}
        for _ in range(size):
            if position == len(sample):
                sample = literal_sample(g)
                position = 0
            counts[sample[position]] += 1
            position += 1
        batches.append([counts[m] for m in "ABCD"])
    return np.array(batches)
