"""`evodemo teachers`: GA variants at one evaluation budget against the optimum (or a long GA
run), on the benchmark seeds, written as JSON and a figure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from orchestrator.config import ExperimentConfig, read_yaml
from orchestrator.errors import UserError, output_directory
from workloads.evaluation.figures import returns_boxplot_figure, save_figure
from workloads.search.teachers import compare_teachers, ga_variants, summarise_teachers


def tuned_ga_settings(path: str | Path) -> dict:
    """The 'ga' section of a best.yaml written by `evodemo tune ga`."""
    tuned = read_yaml(path).get("ga")
    if not isinstance(tuned, dict):
        raise UserError(f"{path}: expected a 'ga' section of settings (a best.yaml of evodemo tune ga)")
    return tuned


def run_teachers(
    config: ExperimentConfig, steps: int, seeds=None, tuned: str | Path | None = None, out: str | Path | None = None
) -> dict:
    """Compare the GA variants on `seeds` (default: the first 50 benchmark seeds) at `steps`;
    writes OUT/teachers-T<steps>.json and the figure of the gaps. Returns the summary rows,
    the reference kind, the seed count and the written paths."""
    out = output_directory(out or f"runs/{config.name}/teachers")
    tuned_settings = tuned_ga_settings(tuned) if tuned else None
    seeds = list(seeds or config.benchmark_seeds[:50])
    variants = ga_variants(config.tune.evaluations_per_seed, tuned_settings)
    rows = compare_teachers(seeds, steps, variants, ga_seed=config.demos.ga_seed, plant=config.plant)
    summary = summarise_teachers(rows)
    reference = rows[0]["reference_kind"]
    out.mkdir(parents=True, exist_ok=True)
    json_path = out / f"teachers-T{steps}.json"
    json_path.write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    gaps = {name: np.array([r["gap"] for r in rows if r["teacher"] == name]) for name in variants}
    figure = returns_boxplot_figure(gaps, f"gap to the {reference}, {steps} steps", "gap")
    save_figure(figure, out / f"teachers-T{steps}")
    return {"summary": summary, "reference": reference, "seeds": len(seeds), "json": json_path}
