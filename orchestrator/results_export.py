"""Results folders: what a study's statistics need, exported from its run directory (local or
on object storage) into a folder small enough for the repository (`evodemo export`), and read
back by the report and by compare in place of the run directory, offline and without weights.

A results folder keeps the run directory's layout (workloads.run_layout) for what it holds, so
that the report reads both alike: config.yaml; benchmark/, the results store with the current
row of every agent, run and seed of each study (benchmark, short horizon, final), its per-step
rewards left out (null: four fifths of the bytes, and a replay of the row's actions on its seed
gives them back), and the training reference; models/<learner>/run-<k>/ with each run's
records (EXPORTED_RUN_FILES).
What it holds instead of what it leaves out: export.json (the name of the run directory it came
from, never its path, and the
benchmarked agents' fingerprints, which are hashes of the weights it does not keep), demos.json
(the demonstration store's summary and the fingerprint of what the learners read) and
demo_episodes.parquet (the store's episodes table, without its transitions).

A results folder names locations relative to itself (a run's demonstration store is `demos`,
the BC run it started from `models/bc/run-0`), never by a path or URI of the machine that made
it (publishable).

A study goes on from its results folder on another machine (`evodemo run --from`): its runs
and rows are restored into a run directory, so that only the runs the folder does not have
train, and an export of that directory holds the old runs and the new.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
import time
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from orchestrator.benchmark_runs import (
    BENCHMARK,
    FINAL,
    REFERENCE_SCHEMA,
    RESULTS_SCHEMA,
    SHORT_HORIZON,
    TRAINING_REFERENCE,
    current_fingerprints,
    latest_results,
    read_results,
    stored_keys,
)
from orchestrator.config import ExperimentConfig
from orchestrator.errors import UserError, output_directory
from orchestrator.folder_judgement import (
    JudgedModels,
    check_fingerprints,
    check_records,
    damaged,
    judge_models,
    read_parquet,
    read_record,
    require_config,
)
from orchestrator.run_dir import RunDir, refuse_overlap
from orchestrator.run_storage import LocalDir
from orchestrator.store import DemoStore, ResultsStore, StoreError
from workloads.artifacts import write_json
from workloads.folder_files import write_whole
from workloads.run_layout import (
    BENCHMARK_DIR,
    BEST_SETTINGS_FILE,
    CONFIG_FILE,
    DEMO_EPISODES_FILE,
    DEMO_SUMMARY_FILE,
    DEMONSTRATIONS_FILE,
    EXPORT_FILE,
    EXPORTED_RUN_FILES,
    HELD_OUT_FILE,
    METRICS_FILE,
    MODELS_DIR,
    RESTORED_FILE,
    SELECTION_DIR,
    SELECTION_FILE,
    SUMMARY_FILE,
    TRIALS_FILE,
    run_key,
    run_number,
)

# The public API (docs/reference/api-*.md renders it from the docstrings).
__all__ = [
    "FORMAT",
    "STUDIES",
    "ExportOutcome",
    "Exported",
    "RestoreOutcome",
    "check_restorable",
    "demonstration_fingerprints",
    "export_results",
    "exported",
    "restore_runs",
]


FORMAT = 2
"""The version of the results folder's layout, in its export.json (2: results rows without
per-step rewards)."""
STUDIES = (BENCHMARK, SHORT_HORIZON, FINAL)
"""The benchmark studies whose result rows a results folder keeps."""
TUNING_RECORDS = (BEST_SETTINGS_FILE, HELD_OUT_FILE, SUMMARY_FILE, TRIALS_FILE, SELECTION_FILE)
"""What a tuning study's results folder keeps: the best settings, the held-out comparison, the
summary (best score, parameter importance, costs) and every trial, and the runs that trained its
best trials again."""
RESULTS_TABLE = "results"


@dataclass
class ExportOutcome:
    """What `export_results` wrote: the folder, its files and sizes, the rows per study, the time."""

    out: Path
    files: dict[str, int] = field(default_factory=dict)
    """Path relative to the folder -> bytes."""
    rows: dict[str, int] = field(default_factory=dict)
    """Study -> result rows exported."""
    wall_s: float = 0.0

    @property
    def total_bytes(self) -> int:
        return sum(self.files.values())


@dataclass(frozen=True)
class Exported:
    """What a results folder's export.json and demos.json say."""

    fingerprints: dict[tuple, str]
    """{(agent, run): fingerprint} of the agents its rows are of."""
    demonstrations: dict | None
    """{"summary": ..., "fingerprint": ...} of its demonstration store, None when it had none."""
    source: str


def exported(place: RunDir | str | Path) -> Exported | None:
    """The record of a results folder, None for a run directory (no export.json)."""
    place = RunDir.named(place)
    record = read_record(place, EXPORT_FILE)
    if record is None:
        return None
    # A tuning study's folder benchmarks no agents.
    try:
        fingerprints = {(row["agent"], row["run"]): row["fingerprint"] for row in record.get("fingerprints", [])}
    except (KeyError, TypeError, AttributeError):
        raise damaged(place, EXPORT_FILE, "its fingerprints are not a list of {agent, run, fingerprint}") from None
    return Exported(fingerprints, read_record(place, DEMO_SUMMARY_FILE), str(record.get("source", place.name)))


def judge_folder(
    location: RunDir | str | Path, config: ExperimentConfig | None = None, *, force: bool = False
) -> Judgement:
    """The one judgement of a results folder or run directory that report, compare, export and
    `run --from` read (orchestrator.folder_judgement): UserError naming the file when a record
    is damaged, a file is a link or a special file, it has no config.yaml (unless `config` is
    given) though it is a results folder, its export.json names a fingerprint no row carries,
    or two of its run folders claim one (learner, run); else its config and the fingerprints of
    the agents whose rows it stands for (both None for a run directory without a config, of
    `evodemo benchmark --out` alone). With `force`, the last three are accepted and what was
    assumed instead is in the judgement's `assumptions`, one line each."""
    place = RunDir.named(location)
    if not place.exists():
        return Judgement(place, config, None, None)  # nothing to judge: each reader says what it misses
    refuse_tuning_folder(place)
    check_records(place)
    record = exported(place)
    local = place.models.pull(exact=True) if place.exists(MODELS_DIR) else place.here / MODELS_DIR
    models = judge_models(place.models, local, force=force)
    assumed = [*models.assumptions] if force else None  # what force makes it assume, one line each
    config = config or (require_config(place, assumed) if record is not None else place.config())
    if record is not None:
        results = place.results_location()
        rows = read_results(ResultsStore(results)) if results else None
        fingerprints = check_fingerprints(place, record.fingerprints, rows, assumed)
        record = replace(record, fingerprints=fingerprints)
        return Judgement(place, config, fingerprints, record, models, tuple(assumed or ()))
    if config is None:
        # A run directory of `evodemo benchmark --out` alone: its rows are all it holds.
        return Judgement(place, None, None, None, models, tuple(assumed or ()))
    fingerprints = current_fingerprints(config, models.learners)
    return Judgement(place, config, fingerprints, None, models, tuple(assumed or ()))


@dataclass(frozen=True)
class Judgement:
    """What judge_folder found a folder holds."""

    place: RunDir
    config: ExperimentConfig | None
    fingerprints: dict[tuple, str] | None
    """{(agent, run): fingerprint} of the agents whose rows the folder's readers use (None: every row)."""
    exported: Exported | None
    """Its export.json and demos.json (the fingerprints those used), None for a run directory."""
    models: JudgedModels = JudgedModels([])
    """Its training runs, one per (learner, run), and the run folders left out."""
    assumptions: tuple[str, ...] = ()
    """What `force` made it assume, one line each."""

    def say_assumptions(self) -> None:
        """Print each assumption as one line on stderr, so that a forced read is never silent."""
        for line in self.assumptions:
            print(f"warning: --force: {line}", file=sys.stderr, flush=True)


def refuse_tuning_folder(place: RunDir | str | Path) -> None:
    """UserError when `place` is a tuning study's results folder, which holds no study to
    report or compare (its records: TUNING_RECORDS)."""
    place = RunDir.named(place)
    record = read_record(place, EXPORT_FILE) if place.exists() else None
    if record is not None and record.get("kind") == "tuning":
        raise UserError(
            f"{place}: the results folder of a tuning study ({', '.join(TUNING_RECORDS)}); report and compare "
            "read a study's run directory or results folder"
        )


def demonstration_episodes(place: RunDir, settings_id: str) -> tuple[dict, pa.Table] | None:
    """(summary, episodes of `settings_id` by seed) of a study's demonstrations: from a results
    folder's copy, else from its run directory's store; None when there are none."""
    record = exported(place)
    if record is not None:
        if record.demonstrations is None or not place.is_file(DEMO_EPISODES_FILE):
            return None
        episodes = read_parquet(place, DEMO_EPISODES_FILE)
        return record.demonstrations["summary"], episodes.filter(pc.field("settings_id") == settings_id)
    try:
        store = DemoStore(place.demos.text)
    except StoreError:
        return None
    episodes = store.episodes(pc.field("settings_id") == settings_id).sort_by("seed")
    if episodes.num_rows == 0:
        return None
    return store.summary(settings_id), episodes


def export_results(run_dir: str | Path, out: str | Path, *, force: bool = False) -> ExportOutcome:
    """Write the results folder of the run directory `run_dir` (a path or a URI) into the local
    directory `out`, replacing an earlier export there; UserError when `run_dir` is no run
    directory with a benchmark, or `out` is a URI or a directory that is not a results folder.
    `force`: a folder judge_folder doubts is exported as it assumes, each assumption said on
    stderr (the export then records what was assumed: the rows' fingerprints, the runs kept)."""
    started = time.perf_counter()
    place = RunDir.named(run_dir)
    if place.exists() and place.is_file(TRIALS_FILE) and not place.is_file(CONFIG_FILE):
        return _export_tuning(place, out, started)
    _study_config(place)
    refuse_overlap(out, "--out", run_dir, "RUN_DIR")
    # A results folder exported again keeps its own record: it holds no weights to hash.
    judged = judge_folder(place, force=force)
    config, earlier, fingerprints = judged.config, judged.exported, judged.fingerprints
    target = _export_target(out)
    judged.say_assumptions()
    staging = _staging(target)
    outcome = ExportOutcome(target)
    (staging / CONFIG_FILE).write_text(place.read_text(CONFIG_FILE))
    outcome.rows = _export_results_store(place, staging / BENCHMARK_DIR, fingerprints)
    roots = machine_roots(place, earlier)
    _export_runs(place, staging, roots, judged.models.left_out)
    demos = _export_demonstrations(place, config, staging, earlier, roots)
    write_json(
        staging / EXPORT_FILE,
        {
            "format": FORMAT,
            "source": place.name,  # the study's folder by name: no path of the machine that made it
            "config": config.name,
            "exported_at": datetime.now(UTC).isoformat(timespec="seconds"),
            "rows": outcome.rows,
            "demonstrations": DEMO_SUMMARY_FILE if demos is not None else None,
            "fingerprints": [
                {"agent": agent, "run": run, "fingerprint": fingerprint}
                for (agent, run), fingerprint in sorted(fingerprints.items(), key=lambda kv: (kv[0][0], kv[0][1] or -1))
            ],
        },
    )
    return _published(staging, outcome, started)


def _staging(target: Path) -> Path:
    """An empty directory beside `target` to write its export into."""
    staging = target.with_name(f".{target.name}.exporting")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    return staging


def _published(staging: Path, outcome: ExportOutcome, started: float) -> ExportOutcome:
    """The export written in `staging` put in place of outcome.out (an earlier export there
    replaced), and its files listed."""
    target = outcome.out
    # The earlier export is set aside until the new one is in place: a failure between the two
    # renames leaves it whole beside the new one, never neither.
    previous = target.with_name(f".{target.name}.previous")
    shutil.rmtree(previous, ignore_errors=True)
    if target.exists():
        target.rename(previous)
    staging.rename(target)
    shutil.rmtree(previous, ignore_errors=True)
    outcome.files = {
        path.relative_to(target).as_posix(): path.stat().st_size for path in sorted(target.rglob("*")) if path.is_file()
    }
    outcome.wall_s = time.perf_counter() - started
    return outcome


def _export_tuning(place: RunDir, out: str | Path, started: float) -> ExportOutcome:
    """The results folder of a tuning study (evodemo tune): its records (TUNING_RECORDS), not
    Ray Tune's own state nor the figures, which the records redraw."""
    if not place.is_file(BEST_SETTINGS_FILE):
        raise UserError(f"{place}: no {BEST_SETTINGS_FILE}; the tuning study has not finished (evodemo tune --resume)")
    refuse_overlap(out, "--out", place.text, "RUN_DIR")
    target = _export_target(out)
    staging = _staging(target)
    roots = machine_roots(place)
    for name in TUNING_RECORDS:
        data = place.read_bytes(name)
        if data is not None and name == SELECTION_FILE:
            data = _selection_with_seconds(place, data)
        if data is not None:
            write_whole(staging / name, publishable_text(name, publishable_bytes(name, data, roots), roots, place.name))
    record = {
        "format": FORMAT,
        "kind": "tuning",
        "source": place.name,  # the study's folder by name: no path of the machine that made it
        "exported_at": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    write_json(staging / EXPORT_FILE, record)
    return _published(staging, ExportOutcome(target), started)


def _selection_with_seconds(place: RunDir, data: bytes) -> bytes:
    """selection.parquet as the study wrote it, with each re-training run's seconds where it
    has none (a study recorded before selection.parquet held them): read from the run's
    metrics.json in the study's selection/ folder."""
    from orchestrator.tuning import selection_seconds

    table = pq.read_table(pa.BufferReader(data))
    if "wall_s" in table.column_names:
        return data
    target = json.loads(place.read_bytes(SUMMARY_FILE) or b"{}").get("target")
    rows = table.to_pylist()
    for row in rows:
        run = place.child(SELECTION_DIR, row["trial_id"]).run(target, row["run"]) if row["run"] > 0 else None
        row["wall_s"] = selection_seconds(run.metrics() if run is not None else None)
    sink = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_pylist(rows), sink)
    return sink.getvalue().to_pybytes()


def _study_config(place: RunDir) -> None:
    """UserError when `place` is no run directory with a config and a benchmark."""
    if not place.exists():
        raise UserError(f"run directory {place.shown!r} does not exist")
    if not place.is_file(CONFIG_FILE):
        raise UserError(f"{place}: no {CONFIG_FILE}; give a run directory made by evodemo run")
    if place.results_location() is None:
        raise UserError(f"{place}: no {BENCHMARK_DIR}/ results; run evodemo run or evodemo benchmark there first")


def _export_target(out: str | Path) -> Path:
    """The local directory to export into: new, empty, or an earlier results folder."""
    if "://" in str(out):
        raise UserError(f"--out {out!r}: a results folder is written on this machine (for the repository); give a path")
    target = output_directory(out, "--out")
    if target.is_dir() and any(target.iterdir()) and not (target / EXPORT_FILE).is_file():
        raise UserError(f"--out {str(out)!r} holds files and no {EXPORT_FILE}; give a new or empty directory")
    target.parent.mkdir(parents=True, exist_ok=True)
    return target


def _export_results_store(place: RunDir, out: Path, fingerprints: dict[tuple, str]) -> dict[str, int]:
    """The current row of every agent, run and seed of each study, sorted (which Parquet
    compresses best), its rewards null, as one part; and the training reference as it is."""
    source = ResultsStore(place.results_location())
    store = ResultsStore(str(out))
    tables = [t for t in (latest_results(source, study, fingerprints) for study in STUDIES) if t is not None]
    rows = {}
    if tables:
        table = pa.concat_tables(tables).select(RESULTS_SCHEMA.names).cast(RESULTS_SCHEMA)
        order = [("study", "ascending"), ("agent", "ascending"), ("run", "ascending"), ("seed", "ascending")]
        table = table.sort_by(order)
        rewards = table.schema.get_field_index("rewards")
        table = table.set_column(rewards, table.field(rewards), pa.nulls(table.num_rows, table.field(rewards).type))
        store.append(RESULTS_TABLE, table)
        rows = {study: int(pc.sum(pc.equal(table["study"], study)).as_py() or 0) for study in STUDIES}
    reference = source.read(TRAINING_REFERENCE, schema=REFERENCE_SCHEMA)
    if reference is not None and reference.num_rows:
        store.append(TRAINING_REFERENCE, reference.sort_by([("seed", "ascending"), ("created_at", "ascending")]))
    return rows


def _export_runs(place: RunDir, out: Path, roots: tuple[str, ...], left_out: tuple[str, ...] = ()) -> None:
    """Each training run's records (EXPORTED_RUN_FILES), nothing else: no weights, no
    checkpoints, no run folder `left_out` (a second claim of a run, with --force); the
    locations its JSON records name, relative to the folder (publishable)."""
    if not place.exists(MODELS_DIR):
        return
    for relative in place.files(MODELS_DIR):
        parts = relative.split("/")
        in_a_run = len(parts) == 2 or (len(parts) == 3 and run_number(parts[1]) is not None)
        if in_a_run and parts[-1] in EXPORTED_RUN_FILES and "/".join(parts[:-1]) not in left_out:
            target = out / MODELS_DIR / relative
            target.parent.mkdir(parents=True, exist_ok=True)
            write_whole(target, publishable_bytes(parts[-1], place.models.read_bytes(relative), roots))


def machine_roots(place: RunDir, earlier: Exported | None = None) -> tuple[str, ...]:
    """Where a folder's records may say it was on the machine that made it: the run directory
    itself (resolved, or its URI with credentials masked) and, for a results folder, the run
    directory it was exported from."""
    here = str(place.storage.path.resolve()) if isinstance(place.storage, LocalDir) else place.shown
    return tuple(root for root in (here, earlier.source if earlier else None) if root and _is_location(root))


def publishable(value, roots: tuple[str, ...]):
    """Plain JSON data with every location of the machine that made it taken out: a path or URI
    below one of `roots` becomes relative to the folder ('demos', 'models/bc/run-0'), a training
    run elsewhere its place in the layout ('models/bc/run-0'), any other absolute path or URI
    its last part (a store's name, never where it was)."""
    if isinstance(value, dict):
        return {key: publishable(item, roots) for key, item in value.items()}
    if isinstance(value, list):
        return [publishable(item, roots) for item in value]
    if not isinstance(value, str) or not _is_location(value):
        return value
    for root in roots:
        root = root.rstrip("/")
        if value.rstrip("/") == root:
            return "."
        if value.startswith(root + "/"):
            return value[len(root) + 1 :]
    parts = value.rstrip("/").split("/")
    if MODELS_DIR in parts[:-1]:
        # A run of the layout where it was trained before the folder moved (a run directory
        # copied to a bucket): named as the layout names it, from its models directory on.
        return "/".join(parts[len(parts) - 1 - parts[::-1].index(MODELS_DIR) :])
    return parts[-1]


def publishable_bytes(name: str, data: bytes, roots: tuple[str, ...]) -> bytes:
    """A record file's bytes with its locations made publishable: a JSON record's values
    (publishable), written again only when that changes them; other files as they are."""
    if not name.endswith(".json"):
        return data
    plain = json.loads(data)
    published = publishable(plain, roots)
    return data if published == plain else (json.dumps(published, indent=2) + "\n").encode()


def publishable_text(record: str, data: bytes, roots: tuple[str, ...], name: str) -> bytes:
    """A YAML record (best.yaml's header) with each of `roots` named by the folder's `name`;
    other files as they are."""
    if not record.endswith((".yaml", ".yml")):
        return data
    text = data.decode()
    for root in roots:
        text = text.replace(root.rstrip("/"), name)
    return text.encode()


def _is_location(text: str) -> bool:
    """Whether `text` names a place on a machine: an absolute path or a URI."""
    return text.startswith("/") or re.match(r"^[A-Za-z][A-Za-z0-9+.-]*://", text) is not None


def _export_demonstrations(
    place: RunDir, config: ExperimentConfig, out: Path, earlier: Exported | None, roots: tuple[str, ...]
) -> dict | None:
    """demos.json (the store's summary, and the fingerprint of the demonstrations this config's
    learners read) and demo_episodes.parquet; what went into demos.json (None: no store). From
    a results folder (`earlier`, its record), its own two files as they are."""
    if earlier is not None:
        if earlier.demonstrations is None or not place.is_file(DEMO_EPISODES_FILE):
            return None
        write_json(out / DEMO_SUMMARY_FILE, publishable(earlier.demonstrations, roots))
        write_whole(out / DEMO_EPISODES_FILE, place.read_bytes(DEMO_EPISODES_FILE))
        return earlier.demonstrations
    try:
        store = DemoStore(place.demos.text)
    except StoreError:
        return None
    settings_id = config.demo_settings_id()
    episodes = store.episodes(pc.field("settings_id") == settings_id).sort_by("seed")
    if episodes.num_rows == 0:
        return None
    # None without accepted demonstrations: nothing a learner read.
    record = {"summary": store.summary(settings_id), "fingerprint": _selected_fingerprint(place, config)}
    record = publishable(record, roots)
    write_json(out / DEMO_SUMMARY_FILE, record)
    pq.write_table(episodes, out / DEMO_EPISODES_FILE, compression="zstd")
    return record


def demonstration_fingerprints(place: RunDir | str | Path) -> dict[str, dict]:
    """{sha256: fingerprint} of the demonstrations a study's training runs read (their
    demonstrations.json) and of its own store's for its config (a results folder's demos.json),
    of a run directory or a results folder alike; empty when it has neither."""
    place = RunDir.named(place)
    found = {}
    for relative in place.files(MODELS_DIR) if place.exists(MODELS_DIR) else []:
        if relative.rsplit("/", 1)[-1] == DEMONSTRATIONS_FILE:
            record = json.loads(place.models.read_text(relative))
            if record and record.get("sha256"):
                found.setdefault(record["sha256"], record)
    own = _store_fingerprint(place)
    if own is not None:
        found.setdefault(own["sha256"], own)
    return found


def _store_fingerprint(place: RunDir) -> dict | None:
    """The fingerprint of the demonstrations a study's config selects from its own store."""
    record = exported(place)
    if record is not None:
        return (record.demonstrations or {}).get("fingerprint")
    config = place.config() if place.exists() else None
    return None if config is None else _selected_fingerprint(place, config)


def _selected_fingerprint(place: RunDir, config: ExperimentConfig) -> dict | None:
    """The fingerprint of the demonstrations `config` selects from a run directory's store."""
    try:
        store = DemoStore(place.demos.text)
        settings_id = config.demo_settings_id()
        selection = {"seeds": config.demo_seeds, "min_margin": config.demos.min_margin, "settings_id": settings_id}
        return store.fingerprint(**selection) | {"settings_id": settings_id}
    except StoreError:
        return None


PLAN = (
    ("learners",),
    ("train", "runs"),
    ("benchmark", "ga_runs"),
    ("demos", "store"),
    ("benchmark", "chunk_size"),
    ("tune",),
)
"""What a study may change and go on from its results folder: how many runs of what, where its
demonstration store is, how its benchmark is split into Ray tasks (a seed's row is the same in
any split; the default changed from 25 seeds a task after the published studies), its tuning.
Everything else decides its runs or its rows."""


@dataclass
class RestoreOutcome:
    """What `restore_runs` took over from a results folder into a run directory."""

    source: str
    runs: list[str] = field(default_factory=list)
    """'learner/run-k' of each training run restored (its records, no weights)."""
    rows: int = 0
    """Result rows restored."""
    not_restored: list[str] = field(default_factory=list)
    """Runs of the folder that no benchmark row is of: they train again."""


def check_restorable(results: str | Path, config: ExperimentConfig, *, force: bool = False) -> Judgement:
    """The judgement of the results folder `results` (judge_folder; `force` as there, a folder
    without its config.yaml taken for one of `config`'s study) when `config` is its study (up
    to PLAN); UserError otherwise, naming what differs."""
    place = RunDir.named(results)
    if not place.exists() or not place.is_file(EXPORT_FILE):
        raise UserError(
            f"--from {str(results)!r}: no results folder there (no {EXPORT_FILE}); give one that evodemo export wrote"
        )
    judged = judge_folder(place, force=force)
    theirs = judged.config or config  # None only with force: assumed (and said) to be this study
    differences = _differences(_study_of(theirs.to_dict()), _study_of(config.to_dict()))
    if differences:
        shown = "; ".join(differences[:4]) + (f"; and {len(differences) - 4} more" if len(differences) > 4 else "")
        raise UserError(
            f"--from {str(results)!r}: that study differs from this config in {shown}. Go on with the study's own "
            f"settings: only {', '.join('.'.join(path) for path in PLAN)} may change"
        )
    return judged


def restore_runs(
    results: str | Path, run_dir: RunDir, config: ExperimentConfig, *, force: bool = False
) -> RestoreOutcome:
    """Put the results folder's training runs (their records, with RESTORED_FILE naming the
    fingerprint of their weights) and its result rows into `run_dir`, whose demonstration
    store is made already: runs it has finished and rows it holds are left as they are.
    UserError when the folder's study is not `config`'s (check_restorable; `force` as there) or
    its demonstrations are not the ones made here."""
    judged = check_restorable(results, config, force=force)
    record = judged.exported
    place = RunDir.named(results)
    _check_same_demonstrations(record, run_dir, config, results)
    outcome = RestoreOutcome(place.shown)
    # Rows first: a row whose run is not restored yet is of no agent here, a run without its
    # rows could not be benchmarked.
    source = read_results(ResultsStore(place.results_location())) if place.results_location() else None
    if source is not None and source.num_rows:
        target = ResultsStore(run_dir.benchmark.text)
        have = stored_keys(target)
        columns = [source[c].to_pylist() for c in ("study", "agent", "run", "seed", "agent_fingerprint")]
        missing = pa.array([key not in have for key in zip(*columns, strict=True)], pa.bool_())
        table = source.filter(missing)
        if table.num_rows:
            target.append(RESULTS_TABLE, table)
        outcome.rows = table.num_rows
    models = place.here / MODELS_DIR
    for spec in judged.models.learners:
        key = run_key(spec.name, spec.run)
        relative = Path(spec.run_dir).relative_to(models).as_posix()
        if run_dir.models.is_file(f"{relative}/{METRICS_FILE}"):
            continue
        fingerprint = record.fingerprints.get((spec.name, spec.run))
        # Read as files of the folder: a link in it is refused, never copied as its target.
        records = {name: place.models.read_bytes(f"{relative}/{name}") for name in EXPORTED_RUN_FILES}
        if fingerprint is None or records[METRICS_FILE] is None:
            outcome.not_restored.append(key)
            continue
        for name, data in records.items():
            if name != METRICS_FILE and data is not None:
                run_dir.models.write_bytes(f"{relative}/{name}", data)
        restored = {"from": place.name, "fingerprint": fingerprint}
        run_dir.models.write_text(f"{relative}/{RESTORED_FILE}", json.dumps(restored, indent=2) + "\n")
        # metrics.json last: a run is finished when it is there.
        run_dir.models.write_bytes(f"{relative}/{METRICS_FILE}", records[METRICS_FILE])
        outcome.runs.append(key)
    return outcome


def _check_same_demonstrations(
    record: Exported, run_dir: RunDir, config: ExperimentConfig, results: str | Path
) -> None:
    """UserError when the demonstrations the config selects from `run_dir`'s store are not
    those the results folder's learners read."""
    published = (record.demonstrations or {}).get("fingerprint") or {}
    made = _selected_fingerprint(run_dir, config) or {}
    if (published.get("sha256"), published.get("settings_id")) != (made.get("sha256"), made.get("settings_id")):
        raise UserError(
            f"--from {str(results)!r}: the demonstrations made in {run_dir.shown} (sha256 "
            f"{str(made.get('sha256'))[:12]}) are not those of the results folder (sha256 "
            f"{str(published.get('sha256'))[:12]}); the study cannot go on from it on this machine"
        )


def _study_of(plain: dict) -> dict:
    """A config's plain data without what PLAN says a study may change."""
    plain = json.loads(json.dumps(plain))
    for path in PLAN:
        section = plain
        for name in path[:-1]:
            section = section.get(name, {})
        section.pop(path[-1], None)
    return plain


def _differences(theirs, ours, prefix: str = "") -> list[str]:
    """'field (x there, y here)' for every leaf of two plain configs that differs."""
    if isinstance(theirs, dict) and isinstance(ours, dict):
        found = []
        for name in sorted(set(theirs) | set(ours)):
            found += _differences(theirs.get(name), ours.get(name), f"{prefix}{name}.")
        return found
    if theirs == ours:
        return []
    return [f"{prefix.rstrip('.')} ({json.dumps(theirs)} there, {json.dumps(ours)} here)"]
