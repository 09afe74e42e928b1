"""One judgement of a folder: whether a results folder or a run directory is whole, and which
config and fingerprints it stands for, for every command that reads one (report, compare,
export, `run --from`, and the benchmark of a models directory: judge_models), so that they
cannot disagree.

A folder may come from another machine: its records are read as data and checked before
anything is written (a damaged record is one line naming the file and what to do, exit 2,
never a traceback after the figures are drawn), no file of it is a link or a special file
(orchestrator.run_storage refuses them), a results folder holds its config.yaml, every
fingerprint its export.json names is of rows it holds, and no two run folders claim one
(learner, run) (workloads.evaluation.benchmark.find_learners). Of these, a missing config.yaml,
a fingerprint no row carries and two folders claiming one run may be accepted knowingly
(--force): the reader then says, one line each, what it assumed about which file.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from envs.settings import InputError
from orchestrator.errors import UserError
from orchestrator.run_dir import RunDir
from workloads.artifacts import learner_of
from workloads.evaluation.benchmark import AgentSpec, find_learners
from workloads.folder_files import ForeignFileError
from workloads.run_layout import (
    AGENT_FILE,
    CONFIG_FILE,
    DEMO_EPISODES_FILE,
    DEMO_SUMMARY_FILE,
    DEMONSTRATIONS_FILE,
    EXPORT_FILE,
    LEARNING_CURVE_FILE,
    METRICS_FILE,
    MODELS_DIR,
    RESTORED_FILE,
    run_folders,
)

JSON_RECORDS = (AGENT_FILE, METRICS_FILE, DEMONSTRATIONS_FILE, RESTORED_FILE)
"""The JSON records of a training run, each a JSON object when it is there."""


def damaged(place: RunDir, relative: str, why: str) -> UserError:
    """The one line for a damaged record of a folder: which file, what is wrong, what to do."""
    return UserError(
        f"{place.located(relative)}: {why}; the folder is damaged: restore the file (export the study again, "
        "or remove that run's folder so that it trains again)"
    )


def read_record(place: RunDir, relative: str) -> dict | None:
    """The JSON object of the file `relative` of a folder, None when there is none; UserError
    naming the file when it is no JSON object."""
    data = place.read_bytes(relative)
    if data is None:
        return None
    try:
        record = json.loads(data)
    except (ValueError, UnicodeDecodeError) as error:
        raise damaged(place, relative, f"not JSON ({type(error).__name__})") from None
    if not isinstance(record, dict):
        raise damaged(place, relative, f"expected a JSON object, found {type(record).__name__}")
    return record


def read_parquet(place: RunDir, relative: str) -> pa.Table | None:
    """The Parquet table of the file `relative`, None when there is none; UserError naming the
    file when it is no Parquet file (a truncated copy)."""
    data = place.read_bytes(relative)
    if data is None:
        return None
    try:
        return pq.read_table(io.BytesIO(data))
    except (pa.ArrowException, OSError) as error:
        raise damaged(place, relative, f"not a whole Parquet file ({type(error).__name__})") from None


SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
"""yaml.safe_load's loader in libyaml's C when PyYAML has it: the same plain YAML, parsed ten times
faster (a results page's check reads every run's config.yaml of the folders it judges, thousands)."""


def _read_run_config(place: RunDir, relative: str) -> None:
    """A training run's config.yaml: plain YAML holding a mapping (no tags, which would say
    nothing evodemo writes)."""
    data = place.read_bytes(relative)
    if data is None:
        return
    try:
        plain = yaml.load(data, Loader=SAFE_LOADER)
    except yaml.YAMLError as error:
        raise damaged(place, relative, f"not plain YAML ({type(error).__name__})") from None
    if not isinstance(plain, dict):
        raise damaged(place, relative, "expected a mapping of settings")


def check_records(place: RunDir) -> None:
    """UserError naming the first damaged record of a results folder or run directory (its
    export.json, demos.json, demo_episodes.parquet, and its runs' records: check_run_records),
    or its first file that is a link or a special file; nothing when all are whole."""
    try:
        record = read_record(place, EXPORT_FILE)
        if record is not None and not isinstance(record.get("fingerprints", []), list):
            raise damaged(place, EXPORT_FILE, "its fingerprints are not a list")
        read_record(place, DEMO_SUMMARY_FILE)
        if record is not None:
            read_parquet(place, DEMO_EPISODES_FILE)
    except ForeignFileError as error:
        raise UserError(str(error)) from None
    if place.exists(MODELS_DIR):
        check_run_records(place.models)


def check_run_records(models: RunDir) -> None:
    """UserError naming the first damaged record of the training runs below a models directory
    (each run's agent.json, metrics.json, demonstrations.json, restored.json, config.yaml and
    learning curve), or its first file that is a link or a special file."""
    try:
        for relative in models.files():
            name = relative.rsplit("/", 1)[-1]
            if name in JSON_RECORDS:
                read_record(models, relative)
            elif name == CONFIG_FILE:
                _read_run_config(models, relative)
            elif name == LEARNING_CURVE_FILE:
                read_parquet(models, relative)
    except ForeignFileError as error:
        raise UserError(str(error)) from None


def judge_models(models: RunDir, local: Path, runs: int | None = None, *, force: bool = False) -> JudgedModels:
    """The training runs of a models directory (`local`, this node's copy of `models`) that its
    readers (the benchmark, the report, --from) use: its records whole (check_run_records) and
    no two folders claiming one (learner, run), which is refused unless `force`, when the folder
    the layout names for the run is read and the other left out (said in `assumptions`)."""
    check_run_records(models)
    assumed: list[str] | None = [] if force else None
    try:
        learners = find_learners(local, runs, assumed=assumed) if local.is_dir() else []
    except InputError as error:
        raise UserError(f"{error}, or pass --force to read the folder the layout names for that run") from None
    kept = {Path(spec.run_dir) for spec in learners}
    left_out = tuple(
        folder.path.relative_to(local).as_posix()
        for folder in (run_folders(local) if assumed else [])
        if folder.path not in kept and learner_of(folder.path) is not None and (runs is None or folder.run < runs)
    )
    return JudgedModels(learners, tuple(assumed or ()), left_out)


@dataclass(frozen=True)
class JudgedModels:
    """What judge_models found a models directory holds."""

    learners: list[AgentSpec]
    """Every training run to read, one per (learner, run)."""
    assumptions: tuple[str, ...] = ()
    """What --force made it assume, one line each (empty without --force)."""
    left_out: tuple[str, ...] = ()
    """The run folders --force left out (a second claim of a run), relative to the models directory."""


def check_fingerprints(
    place: RunDir, fingerprints: dict[tuple, str], rows: pa.Table | None, assumed: list[str] | None = None
) -> dict[tuple, str]:
    """The fingerprints of a results folder's runs that its readers use: those its export.json
    names. UserError when it names a fingerprint of a learner's run that none of its rows
    carries (the folder's record and its rows disagree, so the report would leave the run out
    where compare kept it), unless `assumed` is a list (--force): then the run's rows are taken
    for its own when they carry one fingerprint, else the run is left out, and a line saying so
    is appended to `assumed`."""
    carried: dict[tuple, set[str]] = {}
    if rows is not None:
        columns = (rows[c].to_pylist() for c in ("agent", "run", "agent_fingerprint"))
        for agent, run, fingerprint in zip(*columns, strict=True):
            carried.setdefault((agent, run), set()).add(fingerprint)
    used = dict(fingerprints)
    for (agent, run), fingerprint in sorted(fingerprints.items(), key=lambda kv: (kv[0][0], kv[0][1] or -1)):
        if run is None or fingerprint in carried.get((agent, run), ()):
            continue
        what = f"names fingerprint {fingerprint!r} for {agent} run {run}, which no benchmark row of the folder has"
        if assumed is None:
            raise UserError(
                f"{place.located(EXPORT_FILE)}: {what}; the folder is damaged: restore the file (export the study "
                "again), or pass --force to read the run's rows as its own"
            )
        theirs = sorted(carried.get((agent, run), ()))
        if len(theirs) == 1:
            used[(agent, run)] = theirs[0]
            assumed.append(
                f"{place.located(EXPORT_FILE)}: {what}; assumed its rows (fingerprint {theirs[0]!r}) are its own"
            )
        else:
            del used[(agent, run)]
            found = f"{len(theirs)} fingerprints" if theirs else "none"
            assumed.append(f"{place.located(EXPORT_FILE)}: {what} ({found}); left {agent} run {run} out")
    return used


def require_config(place: RunDir, assumed: list[str] | None = None):
    """The folder's config (its config.yaml); UserError when it has none, since what it was made
    with decides whether two folders compare and how its rows are read, unless `assumed` is a
    list (--force): then None, and a line saying what is assumed is appended to it."""
    config = place.config()
    if config is not None:
        return config
    if assumed is None:
        raise UserError(
            f"{place.located(CONFIG_FILE)}: missing; a results folder or run directory holds the config it was "
            "made with: export the study again, pass --config to evodemo report, or pass --force to read it without"
        )
    assumed.append(
        f"{place.located(CONFIG_FILE)}: missing; assumed the folder was made with the plant, horizon and seeds of "
        "the study it is read with, which are not checked"
    )
    return None
