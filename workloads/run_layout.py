"""Where everything of a run directory is: every file and folder name of the layout, once.

A study's run directory (`evodemo run --out RUN`, a local path or a URI):

    RUN/config.yaml                  the resolved config (credentials masked)
    RUN/demos/                       the demonstration store
    RUN/models/<learner>/run-<k>/    one training run of a learner (below)
    RUN/benchmark/                   the results store
    RUN/report.md, report.html, summary.json, figures/

One training run, MODELS/<learner>/run-<k>/ (the layout before runs, MODELS/<learner>/ itself,
is read as run 0):

    agent.json, model.zip or bc_policy.pt    the artifact and its description
    config.yaml                              what decided the training
    demonstrations.json                      the demonstrations' fingerprint (learners that read them)
    learning_curve.parquet, learning_curve.csv
    metrics.json                             written last: a run is finished when it is there
    restored.json                            a run taken from a results folder (evodemo run
                                             --from): its records and this, no weights
    checkpoint/ (checkpoint.json, state.pt)  while it trains; on a bucket, checkpoints/step-<N>/

A results folder (`evodemo export RUN --out results/<study>`): what a study's statistics need,
in the run directory's layout, and no model weights nor checkpoints:

    results/<study>/config.yaml, export.json       the resolved config; where it came from and
                                                   the benchmarked agents' fingerprints
    results/<study>/benchmark/                     the results store: current rows, every study
    results/<study>/demos.json, demo_episodes.parquet   the demonstration store's summary and
                                                   fingerprint, and its episodes table
    results/<study>/models/<learner>/run-<k>/      agent.json, config.yaml, demonstrations.json,
                                                   metrics.json, learning_curve.parquet and .csv

A tuning study's directory (`evodemo tune TARGET --out STUDY`): ray_tune/ (Ray Tune's own
state), bc/run-<k>/ (the BC runs its trials start from), trials.parquet, best.yaml,
summary.json, held_out.json and the figures.

This module holds names and the arithmetic of paths on this node's disk, nothing else, so that
the learners (which write a run's files) and the orchestrator's `RunDir` (which places a run
directory on any filesystem) share one layout.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

CONFIG_FILE = "config.yaml"
"""A study's resolved config at RUN/, and what decided a training run at its run directory."""
DEMOS_DIR = "demos"
MODELS_DIR = "models"
BENCHMARK_DIR = "benchmark"
REPORT_MARKDOWN = "report.md"
REPORT_HTML = "report.html"
SUMMARY_FILE = "summary.json"
FIGURES_DIR = "figures"
REPORT_FILES = (REPORT_MARKDOWN, REPORT_HTML, SUMMARY_FILE, FIGURES_DIR)
"""What a report writes into a run directory (and pushes to a bucket)."""

RUN_PREFIX = "run-"
AGENT_FILE = "agent.json"
METRICS_FILE = "metrics.json"
SB3_MODEL_FILE = "model.zip"
BC_POLICY_FILE = "bc_policy.pt"
JAX_PARAMS_FILE = "jax_params.npz"
"""The artifact of a run on the compiled backend: the kept policy's parameters as named arrays."""
ARTIFACT_FILES = (SB3_MODEL_FILE, BC_POLICY_FILE, JAX_PARAMS_FILE)
"""The artifacts whose bytes identify a learner's behaviour."""
DEMONSTRATIONS_FILE = "demonstrations.json"
LEARNING_CURVE_FILE = "learning_curve.parquet"
LEARNING_CURVE_CSV = "learning_curve.csv"
TENSORBOARD_DIR = "tb"
"""A run's TensorBoard logs: RUN_DIR/tb/<learner> (the lifecycle's), SB3's and imitation's beside it."""
CHECKPOINT_DIR = "checkpoint"
"""A run's checkpoint on this node's disk, RUN_DIR/checkpoint/, published whole."""
CHECKPOINT_MANIFEST = "checkpoint.json"
CHECKPOINT_STATE = "state.pt"
JAX_STATE_FILE = "jax_state.npz"
"""In a checkpoint of the compiled backend: the training state (networks, optimiser, plant, key)."""
BEST_PARAMS_FILE = "best_params.npz"
"""The compiled backend's best policy so far while it trains (removed when the run finishes)."""
SB3_BEST_MODEL_FILE = "best_model.zip"
"""A stable-baselines3 learner's best model so far, kept beside the final one while it trains."""
BUCKET_CHECKPOINTS = "checkpoints"
"""Where a run's checkpoints live on object storage: RUN_DIR/checkpoints/step-<N>/."""

EXPORT_FILE = "export.json"
"""At the top of a results folder: what it was exported from and the agents' fingerprints."""
DEMO_SUMMARY_FILE = "demos.json"
"""A results folder's record of the demonstration store: its summary and its fingerprint."""
DEMO_EPISODES_FILE = "demo_episodes.parquet"
"""A results folder's copy of the demonstration store's episodes table (no transitions)."""
EXPORTED_RUN_FILES = (
    AGENT_FILE,
    CONFIG_FILE,
    DEMONSTRATIONS_FILE,
    METRICS_FILE,
    LEARNING_CURVE_FILE,
    LEARNING_CURVE_CSV,
)
"""What a results folder keeps of a training run: its description and records, never weights."""
RESTORED_FILE = "restored.json"
"""In a training run that `evodemo run --from` took from a results folder, without its weights:
the folder it came from and the fingerprint of the weights its benchmark rows were played with."""

TUNING_STORAGE_DIR = "ray_tune"
TUNING_STUDY_NAME = "study"
TRIALS_FILE = "trials.parquet"
BEST_SETTINGS_FILE = "best.yaml"
HELD_OUT_FILE = "held_out.json"
SELECTION_DIR = "selection"
"""In a learner study: the re-trained runs of its best trials, selection/<trial id>/<learner>/run-<k>/."""
SELECTION_FILE = "selection.parquet"
"""In a learner study: one row a re-trained run of a best trial (trial id, run, seed, score)."""

FILE_NAMES = (
    CONFIG_FILE,
    REPORT_MARKDOWN,
    REPORT_HTML,
    SUMMARY_FILE,
    AGENT_FILE,
    METRICS_FILE,
    SB3_MODEL_FILE,
    BC_POLICY_FILE,
    JAX_PARAMS_FILE,
    DEMONSTRATIONS_FILE,
    LEARNING_CURVE_FILE,
    LEARNING_CURVE_CSV,
    CHECKPOINT_MANIFEST,
    CHECKPOINT_STATE,
    JAX_STATE_FILE,
    BEST_PARAMS_FILE,
    SB3_BEST_MODEL_FILE,
    TRIALS_FILE,
    BEST_SETTINGS_FILE,
    HELD_OUT_FILE,
    SELECTION_FILE,
    EXPORT_FILE,
    DEMO_SUMMARY_FILE,
    DEMO_EPISODES_FILE,
    RESTORED_FILE,
)
"""Every file name of the layout: no other module writes one of them as a literal."""


def run_name(run: int) -> str:
    """The folder of run `run` below its learner's: 'run-<run>'."""
    return f"{RUN_PREFIX}{run}"


def run_key(learner: str, run: int) -> str:
    """'learner/run-k': how a training run is named in messages and outcomes, and where it is
    below a models directory."""
    return f"{learner}/{run_name(run)}"


def run_path(models_dir: Path, learner: str, run: int) -> Path:
    """Where run `run` of `learner` is below a models directory on this node's disk."""
    return Path(models_dir) / learner / run_name(run)


def run_number(name: str) -> int | None:
    """The run a folder named `name` holds ('run-3': 3), None when it is no run's folder."""
    suffix = name.removeprefix(RUN_PREFIX)
    return int(suffix) if name.startswith(RUN_PREFIX) and suffix.isdigit() else None


class RunFolder(NamedTuple):
    """A training run found below a models directory."""

    learner_dir: str
    """The name of its learner's folder (agent.json names the learner that trained it)."""
    run: int
    path: Path


def run_folders(models_dir: Path) -> list[RunFolder]:
    """Every training run below a models directory on this node's disk, by learner folder, then
    run: MODELS/<learner>/run-<k>/, and MODELS/<learner>/ itself as run 0 when it holds a run's
    agent.json or learning curve (the layout before runs, listed before that learner's run-0)."""
    models_dir = Path(models_dir)
    found = []
    for learner_dir in sorted(models_dir.iterdir()) if models_dir.is_dir() else []:
        if not learner_dir.is_dir():
            continue
        if (learner_dir / AGENT_FILE).is_file() or (learner_dir / LEARNING_CURVE_FILE).is_file():
            found.append(RunFolder(learner_dir.name, 0, learner_dir))
        runs = [(run_number(d.name), d) for d in learner_dir.iterdir() if d.is_dir()]
        found += [RunFolder(learner_dir.name, run, d) for run, d in sorted(r for r in runs if r[0] is not None)]
    return found
