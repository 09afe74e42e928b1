"""Teachers measured against the best known sequence: GA variants at one evaluation budget.

On short horizons the reference is the exact optimum (exhaustive search); on the 100-step
horizon, where none is known, it is the best of a much longer GA run on the same seed.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from envs.params import PlantParams
from workloads.baselines import RuleBasedPolicy
from workloads.evaluation.episodes import play
from workloads.progress import tracked
from workloads.search.exhaustive import best_sequence
from workloads.search.ga import GAConfig, run_ga
from workloads.search.objectives import ga_config_within_budget

# The reference GA of long horizons: 40,200 evaluations per seed, elitist.
LONG_GA = GAConfig(population_size=200, generations=200, elitism=2, seed_with_rule_based=True)


def ga_variants(budget: int, tuned: dict | None = None) -> dict[str, GAConfig]:
    """The paper's GA and its variants, each spending `budget` evaluations per seed."""
    paper = GAConfig()
    candidates = {
        "paper": paper,
        "elitism": replace(paper, elitism=2),
        "rule_based_seeded": replace(paper, seed_with_rule_based=True),
    }
    variants = {name: ga_config_within_budget(config, {}, budget) for name, config in candidates.items()}
    if tuned:
        variants["tuned"] = ga_config_within_budget(paper, tuned, budget)
    return variants


def compare_teachers(
    seeds,
    horizon: int,
    variants: dict[str, GAConfig],
    *,
    ga_seed: int = 0,
    plant: PlantParams | None = None,
    progress: bool = True,
) -> list[dict]:
    """One row per (seed, teacher): its return, the reference, the gap (reference - return)
    and whether it reached the reference. The reference is the exhaustive optimum up to 22
    steps, else the long GA's best (which a variant may beat: a negative gap)."""
    exact = horizon <= 22
    rows = []
    for seed in tracked([int(s) for s in seeds], f"teachers T={horizon}", "seeds", enabled=progress):
        rule_based = play(RuleBasedPolicy(), seed, horizon, plant)
        if exact:
            reference = best_sequence(seed, horizon, plant, progress=False).best_return
        else:
            reference = run_ga(
                seed, LONG_GA, horizon=horizon, seed=ga_seed, params=plant, rule_based_actions=rule_based.actions
            ).best_return
        for name, config in variants.items():
            value = run_ga(
                seed, config, horizon=horizon, seed=ga_seed, params=plant, rule_based_actions=rule_based.actions
            ).best_return
            rows.append(
                {
                    "seed": seed,
                    "teacher": name,
                    "horizon": horizon,
                    "return": value,
                    "reference": reference,
                    "reference_kind": "optimum" if exact else "long_ga",
                    "gap": reference - value,
                    "solved": value >= reference,
                    "evaluations_per_seed": config.evaluations,
                }
            )
    return rows


def summarise_teachers(rows: list[dict]) -> list[dict]:
    """Per teacher: mean return, mean and median gap, share of seeds at the reference."""
    summary = []
    for name in dict.fromkeys(r["teacher"] for r in rows):
        mine = [r for r in rows if r["teacher"] == name]
        gaps = np.array([r["gap"] for r in mine])
        summary.append(
            {
                "teacher": name,
                "seeds": len(mine),
                "evaluations_per_seed": mine[0]["evaluations_per_seed"],
                "mean_return": float(np.mean([r["return"] for r in mine])),
                "mean_gap": float(gaps.mean()),
                "median_gap": float(np.median(gaps)),
                "share_at_reference": float(np.mean([r["solved"] for r in mine])),
            }
        )
    return summary
