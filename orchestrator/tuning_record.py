"""What a finished learner tuning study holds, read from its folder (a study's --out of `evodemo
tune`, or its results folder from `evodemo export`): its trials, the re-training of its best, its
choice and what the trials cost. The question pages' tables and figures read studies through it."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orchestrator.errors import UserError
from workloads.run_layout import BEST_SETTINGS_FILE, SELECTION_FILE, SUMMARY_FILE, TRIALS_FILE

PARAM_PREFIX = "param_"
"""trials.parquet names a trial's setting X as the column param_X."""


@dataclass(frozen=True)
class TuningRecord:
    """One tuning study's records: summary.json, trials.parquet and (when its best trials were
    trained again) selection.parquet."""

    folder: Path
    summary: dict
    trials: list[dict]
    selection: list[dict]

    @classmethod
    def read(cls, folder: str | Path) -> TuningRecord:
        """The records of the study in `folder`; UserError naming the file that is missing."""
        import pyarrow.parquet as pq

        folder = Path(folder)
        for name in (SUMMARY_FILE, TRIALS_FILE, BEST_SETTINGS_FILE):
            if not (folder / name).is_file():
                raise UserError(f"{folder}: no {name}; is it a finished tuning study (evodemo tune, evodemo export)?")
        selection = folder / SELECTION_FILE
        return cls(
            folder,
            json.loads((folder / SUMMARY_FILE).read_text()),
            pq.read_table(folder / TRIALS_FILE).to_pylist(),
            pq.read_table(selection).to_pylist() if selection.is_file() else [],
        )

    @property
    def target(self) -> str:
        return self.summary["target"]

    def settings(self) -> list[str]:
        """The settings the study searched, in the order of its space."""
        return [key.removeprefix(PARAM_PREFIX) for key in self.trials[0] if key.startswith(PARAM_PREFIX)]

    def scores(self, status: str) -> np.ndarray:
        """The scores of the trials with this status ('finished': the whole budget; 'stopped
        early': where ASHA stopped them, at a smaller budget)."""
        return np.array([t["score"] for t in self.trials if t["status"] == status], dtype=float)

    def chosen(self) -> dict:
        """The trial whose settings the study chose: its row of trials.parquet, with `mean`
        and `runs` of its new runs when the best trials were trained again."""
        choice = self.summary.get("selection")
        trial_id = choice["trial_id"] if choice else max(self._scored(), key=lambda t: t["score"])["trial_id"]
        row = next(t for t in self.trials if t["trial_id"] == trial_id)
        if not choice:
            return {**row, "mean": row["score"], "runs": row["runs_scored"]}
        return {**row, "mean": choice["mean"], "runs": choice["runs"]}

    def flattering(self) -> tuple[float, float, float] | None:
        """(the best single trial's score, the mean of its new runs, the difference) when the
        best trials were trained again; None otherwise."""
        choice = self.summary.get("selection")
        if not choice:
            return None
        return choice["best_single_score"], choice["best_single_retrained_mean"], choice["flattering"]

    def costs(self) -> dict:
        """Seconds the trials took (Ray's clock); the training seconds of the trials that report
        their trainers' time, less compilation (every trial since trials report timings at each
        evaluation; in a study recorded before, those that trained the whole budget), and the
        median share of such a trial that was not training; the study's wall seconds and the
        share of its worker seconds not training, where known; the seconds of re-training the
        best trials (`selection_s`), where they were timed."""
        timed, shares = timed_trials(self.trials)
        retraining = [r.get("wall_s") for r in self.selection if r["run"] > 0]
        return {
            "trials_wall_s": float(sum(_or_zero(t.get("wall_s")) for t in self.trials)),
            # None when the selection's runs are not timed (recorded before they were) or none ran.
            "selection_s": float(sum(retraining)) if retraining and all(map(_known, retraining)) else None,
            "training_s": float(sum(learning_seconds(t) for t in timed)),
            "overhead_share_median": float(np.median(shares)) if shares else math.nan,
            # A study resumed knows only its last leg's wall (and no share): not the whole study's.
            "fit_wall_s": None if self.summary.get("fit_overhead_share") is None else self.summary.get("fit_wall_s"),
            "fit_overhead_share": self.summary.get("fit_overhead_share"),
        }

    def same_trials(self, other: TuningRecord) -> int:
        """How many of the first trials `other` ran as this study did, trial for trial: the same
        settings sampled, the same budget, status and score, bit for bit (a study run again from
        the same config and seeds repeats its trials until a scheduler's decision differs)."""
        keys = [*(PARAM_PREFIX + name for name in self.settings()), "timesteps", "status", "score"]
        same = 0
        for mine, theirs in zip(self.trials, other.trials, strict=False):
            if any(mine.get(key) != theirs.get(key) for key in keys):
                break
            same += 1
        return same

    def same_choice(self, other: TuningRecord) -> bool:
        """Whether `other` chose the settings this study chose."""
        mine, theirs = self.chosen(), other.chosen()
        return all(mine[PARAM_PREFIX + name] == theirs.get(PARAM_PREFIX + name) for name in self.settings())

    def _scored(self) -> list[dict]:
        return [t for t in self.trials if _known(t["score"]) and t["status"] != "error"]


def _known(value) -> bool:
    return value is not None and not (isinstance(value, float) and math.isnan(value))


def learning_seconds(trial: dict) -> float:
    """A trial's trainer seconds less its programs' compilation (NaN where it reports no
    trainer's time)."""
    return trial["train_s"] - _or_zero(trial.get("compile_s")) if _known(trial.get("train_s")) else math.nan


def timed_trials(trials: list[dict]) -> tuple[list[dict], list[float]]:
    """The trials that report their trainer's time (not failed, Ray's clock above 0), and the
    share of each that was not training: none below 0, since Ray's clock starts inside the
    trial and its training can be timed a little longer than it."""
    timed = [t for t in trials if t["status"] != "error" and _or_zero(t.get("wall_s")) > 0 and _known(t.get("train_s"))]
    return timed, [max(0.0, 1 - learning_seconds(t) / t["wall_s"]) for t in timed]


def _or_zero(value) -> float:
    return float(value) if _known(value) else 0.0
