"""The false "no difference" rate of the backends' equivalence tests as they were looked at.

    python benchmarks/sequential_looks.py

docs/results/backends.md's equivalence test (JAX - SB3 within +/-1 on the 500 final seeds) was
looked at as runs were added: PPO six times, DQNRB four, DQN three (LOOKS, from the tables the
page showed at each commit). This simulates each learner's plan under the null at the margin
(JAX - SB3 exactly -1 and exactly +1) with the run-to-run and seed spread of
results/paper-runs and results/paper-runs-jax, stopping at the first "no difference", and gives
the rate of a false "no difference" beside that of one look at the final counts
(workloads/evaluation/sequential_looks.py). It is a script here rather than a workload's main
because it reads the exported studies through orchestrator, which a workload never imports; it
writes results/looks/looks.json, not benchmarks/results/, since a page's table is made from it.
About 3 minutes on one core.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from orchestrator.benchmark_runs import FINAL, latest_results
from orchestrator.comparison import score_matrices
from orchestrator.run_dir import RunDir
from orchestrator.store import ResultsStore
from workloads.evaluation.sequential_looks import RunNoise, observed_noise, simulate_looks

ROOT = Path(__file__).resolve().parent.parent
STUDIES = {"sb3": "results/paper-runs", "jax": "results/paper-runs-jax"}
OUT = "results/looks/looks.json"
MARGIN = 1.0
CONFIDENCE = 0.95
BOUNDARIES = (-MARGIN, MARGIN)
SEED = 40

LOOKS = {
    "dqn": [(5, 5, "292f42f"), (5, 10, "3ff3af3"), (10, 10, "adcfd75")],
    "dqnrb": [(5, 10, "292f42f"), (10, 15, "3ff3af3"), (15, 15, "adcfd75"), (20, 20, "2e845a5")],
    "ppo": [
        (5, 10, "292f42f"),
        (10, 20, "3ff3af3"),
        (20, 20, "adcfd75"),
        (21, 21, "2e845a5"),
        (21, 35, "9c0a73e"),
        (29, 35, "16e8475"),
    ],
}
"""(SB3 runs, JAX runs, the commit whose backends page showed the look) of each look, in order."""

UNPUBLISHED_LOOKS = {
    "dqn": [],
    "dqnrb": [(5, 5, "292f42f"), (10, 10, "d5dbaca")],
    "ppo": [(5, 5, "3683a53"), (10, 10, "d5dbaca")],
}
"""Looks that no page showed but a commit message or config comment reports ("five a side",
"with ten a side ... still cross -1"): the plan of LOOKS with these added is the upper reading."""


def score_matrices_of(folder: str) -> dict[str, np.ndarray]:
    """agent -> runs x final seeds matrix of an exported study, as `evodemo compare --final` reads it."""
    place = RunDir.named(ROOT / folder)
    table = latest_results(ResultsStore(place.results_location()), FINAL)
    return score_matrices(table)[0]


def learner_noise(sb3: np.ndarray, jax: np.ndarray) -> dict:
    noise = observed_noise(sb3, jax)
    return {
        "run_sd_sb3": float(sb3.mean(axis=1).std(ddof=1)),
        "run_sd_jax": float(jax.mean(axis=1).std(ddof=1)),
        "run_sd": noise.run_sd,
        "seed_sd": noise.seed_sd,
        "backend_seed_sd": noise.backend_seed_sd,
    }


def plan_rates(looks, noise: RunNoise, simulations: int, seed: list[int], n_seeds: int) -> dict:
    """One plan simulated at both boundaries, with the rates pooled over them."""
    counts = [(a, b) for a, b, _ in looks]
    by_boundary = {
        f"{boundary:+.1f}": {
            "true_difference": boundary,
            "seed": [*seed, i],
            **simulate_looks(
                counts,
                noise,
                true_difference=boundary,
                simulations=simulations,
                seed=[*seed, i],
                margin=MARGIN,
                confidence=CONFIDENCE,
                n_seeds=n_seeds,
            ),
        }
        for i, boundary in enumerate(BOUNDARIES)
    }

    def pooled(rate: str, se: str) -> dict:
        rows = by_boundary.values()
        return {
            "rate": float(np.mean([r[rate] for r in rows])),
            "mc_se": float(np.sqrt(sum(r[se] ** 2 for r in rows)) / len(rows)),
        }

    return {
        "looks": [{"runs_sb3": a, "runs_jax": b, "commit": commit} for a, b, commit in looks],
        "false_no_difference": pooled("rate", "mc_se"),
        "single_look": {
            "runs_sb3": counts[-1][0],
            "runs_jax": counts[-1][1],
            **pooled("single_look_rate", "single_look_mc_se"),
        },
        "excess": pooled("excess_rate", "excess_mc_se"),
        "by_boundary": by_boundary,
    }


def measure(simulations: int, n_seeds: int | None = None) -> dict:
    """Every learner's plans simulated; n_seeds defaults to the studies' number of final seeds."""
    sb3, jax = (score_matrices_of(STUDIES[side]) for side in ("sb3", "jax"))
    learners = {}
    for index, (learner, looks) in enumerate(LOOKS.items()):
        started = time.perf_counter()
        seeds = n_seeds or sb3[learner].shape[1]
        noise_row = learner_noise(sb3[learner], jax[learner])
        noise = RunNoise(noise_row["run_sd"], noise_row["seed_sd"], noise_row["backend_seed_sd"])
        every_look = sorted(looks + UNPUBLISHED_LOOKS[learner], key=lambda look: (look[0] + look[1], look[0]))
        plans = {"published": plan_rates(looks, noise, simulations, [SEED, index], seeds)}
        if UNPUBLISHED_LOOKS[learner]:
            plans["with_unpublished_looks"] = plan_rates(every_look, noise, simulations, [SEED, index], seeds)
        learners[learner] = {"noise": noise_row, "n_seeds": seeds, "plans": plans}
        shown = plans["published"]
        print(
            f"{learner}: run SD {noise.run_sd:.2f}, seed SD {noise.seed_sd:.2f}; {len(looks)} looks "
            f"{shown['false_no_difference']['rate']:.3f} +/- {shown['false_no_difference']['mc_se']:.3f}, "
            f"one look at the final counts {shown['single_look']['rate']:.3f} "
            f"({time.perf_counter() - started:.0f} s)",
            flush=True,
        )
    return {
        "command": "python benchmarks/sequential_looks.py",
        "studies": STUDIES,
        "margin": MARGIN,
        "alpha": round(1 - CONFIDENCE, 10),
        "boundaries": list(BOUNDARIES),
        "simulations_per_boundary": simulations,
        "seed": SEED,
        "learners": learners,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--simulations", type=int, default=8000, help="simulated studies per boundary (8,000)")
    parser.add_argument("--out", default=str(ROOT / OUT), help=f"where the JSON goes ({OUT})")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    payload = measure(args.simulations)
    payload["wall_s"] = round(time.perf_counter() - started, 1)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"done in {payload['wall_s']:.0f} s; written to {out}")


if __name__ == "__main__":
    main()
