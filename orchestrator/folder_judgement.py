"""One judgement of a folder: whether a results folder or a run directory is whole, and which
config and fingerprints it stands for, for every command that reads one (report, compare,
export, `run --from`), so that they cannot disagree.

A folder may come from another machine: its records are read as data and checked before
anything is written (a damaged record is one line naming the file and what to do, exit 2,
never a traceback after the figures are drawn), no file of it is a link or a special file
(orchestrator.run_storage refuses them), a results folder holds its config.yaml, every
fingerprint its export.json names is of rows it holds, and no two run folders claim one
(learner, run) (workloads.evaluation.benchmark.find_learners).
"""

from __future__ import annotations

import io
import json

import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from orchestrator.errors import UserError
from orchestrator.run_dir import RunDir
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


def _read_run_config(place: RunDir, relative: str) -> None:
    """A training run's config.yaml: plain YAML holding a mapping (no tags, which would say
    nothing evodemo writes)."""
    data = place.read_bytes(relative)
    if data is None:
        return
    try:
        plain = yaml.safe_load(data)
    except yaml.YAMLError as error:
        raise damaged(place, relative, f"not plain YAML ({type(error).__name__})") from None
    if not isinstance(plain, dict):
        raise damaged(place, relative, "expected a mapping of settings")


def check_records(place: RunDir) -> None:
    """UserError naming the first damaged record of a results folder or run directory (its
    export.json, demos.json, demo_episodes.parquet, each run's agent.json, metrics.json,
    demonstrations.json, restored.json, config.yaml and learning curve), or its first file that
    is a link or a special file; nothing when all are whole."""
    try:
        record = read_record(place, EXPORT_FILE)
        if record is not None and not isinstance(record.get("fingerprints", []), list):
            raise damaged(place, EXPORT_FILE, "its fingerprints are not a list")
        read_record(place, DEMO_SUMMARY_FILE)
        if record is not None:
            read_parquet(place, DEMO_EPISODES_FILE)
        for relative in place.files(MODELS_DIR) if place.exists(MODELS_DIR) else []:
            name = relative.rsplit("/", 1)[-1]
            within = f"{MODELS_DIR}/{relative}"
            if name in JSON_RECORDS:
                read_record(place, within)
            elif name == CONFIG_FILE:
                _read_run_config(place, within)
            elif name == LEARNING_CURVE_FILE:
                read_parquet(place, within)
    except ForeignFileError as error:
        raise UserError(str(error)) from None


def check_fingerprints(place: RunDir, fingerprints: dict[tuple, str], rows: pa.Table | None) -> None:
    """UserError when a results folder's export.json names a fingerprint of a learner's run that
    none of its rows carries: the folder's record and its rows disagree, so the report would
    leave the run out where compare kept it."""
    carried = set()
    if rows is not None:
        columns = (rows[c].to_pylist() for c in ("agent", "run", "agent_fingerprint"))
        carried = {(agent, run, fingerprint) for agent, run, fingerprint in zip(*columns, strict=True)}
    for (agent, run), fingerprint in sorted(fingerprints.items(), key=lambda kv: (kv[0][0], kv[0][1] or -1)):
        if run is not None and (agent, run, fingerprint) not in carried:
            raise damaged(
                place,
                EXPORT_FILE,
                f"names fingerprint {fingerprint!r} for {agent} run {run}, which no benchmark row of the folder has",
            )


def require_config(place: RunDir):
    """The folder's config (its config.yaml); UserError when it has none: what it was made
    with decides whether two folders compare and how its rows are read."""
    config = place.config()
    if config is None:
        raise UserError(
            f"{place.located(CONFIG_FILE)}: missing; a results folder or run directory holds the config it was "
            "made with: export the study again, or pass --config to evodemo report"
        )
    return config
