"""Upkeep of a demonstration store: verify its files, move bad ones aside, compact its parts.

Nothing here deletes a part: damaged or foreign files go to STORE/_quarantine/<table>/ and the
parts a compaction replaced to STORE/_compacted/<compaction id>/<table>/.

Compaction on a local disk builds the new parts in a hidden directory STORE/.compact-<id>/ and
swaps each table directory with its new version in one step (transitions, then episodes), so
that pandas, DuckDB or Ray Data reading a table directory get the old parts or the new ones,
never both; a read that overlaps the swap may fail instead (a file it listed is gone) and is
read again. The replaced directories move to _compacted whole, so that a reader that opened one
still lists the old names, and the new parts take some of those names. Where the swap is not
available (object stores, other systems than Linux) the new parts are published next to the
old ones and the old ones moved away after: plain readers may then see a seed twice for that
moment, while this package's readers, which read a (seed, settings) from its earliest part and
start again when a file they listed moves, do not.
"""

from __future__ import annotations

import time
import uuid
from typing import TYPE_CHECKING

import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.fs as pafs

from orchestrator.store.files import TEMPORARY_PREFIX, StoreError, exchange_directories
from orchestrator.store.schema import TABLE_SCHEMAS

if TYPE_CHECKING:
    from orchestrator.store.demo_store import DemoStore

COMPACT_ROW_GROUP_ROWS = 10_000
"""Rows per row group of a compacted part: about 100 episodes of 100 steps."""
MOVE_ASIDE = "move aside"
FINISH_COMPACTION = "finish the compaction"
STAGING_PREFIX = ".compact-"
# In a table directory built by compaction <id>: tells whether that directory is live yet.
MARKER_PREFIX = ".compaction-"


def _problem(store: DemoStore, path: str, problem: str, repair: str) -> dict:
    return {"file": store.place.shown(path), "path": path, "problem": problem, "repair": repair}


def _exists(store: DemoStore, path: str) -> bool:
    return store.fs.get_file_info(path).type != pafs.FileType.NotFound


def _entries(store: DemoStore, directory: str) -> list[pafs.FileInfo]:
    return store.fs.get_file_info(pafs.FileSelector(directory, allow_not_found=True))


def _unfinished_compactions(store: DemoStore) -> list[str]:
    if not store.local:
        return []
    return sorted(
        info.path
        for info in _entries(store, store.root)
        if info.type == pafs.FileType.Directory and info.base_name.startswith(STAGING_PREFIX)
    )


def verify(store: DemoStore, min_temp_age_s: float = 600.0) -> list[dict]:
    """Problems of the store's files: unreadable Parquet or Parquet of another schema, files that
    are not parts, transitions without their episodes file, accepted episodes without their
    transitions file, seeds stored twice, temporary files left by a crashed writer, a compaction
    that did not finish. Each problem names the file ('file', as the user would write it; 'path'
    inside the filesystem), what is wrong, and what repair() does about it."""
    unfinished = _unfinished_compactions(store)
    if unfinished:  # until it is finished, the other checks would misread the store
        return [
            _problem(store, path, "a compaction that did not finish (stopped between its steps)", FINISH_COMPACTION)
            for path in unfinished
        ]
    problems = []
    for table, schema in TABLE_SCHEMAS.items():
        parts = set(store.part_files(table).values())
        for path in sorted(parts):
            issue = store.check_file(path, schema)
            if issue:
                problems.append(_problem(store, path, issue, MOVE_ASIDE))
        for info in sorted(_entries(store, f"{store.root}/{table}"), key=lambda i: i.path):
            if info.base_name.startswith(TEMPORARY_PREFIX):
                age = time.time() - info.mtime.timestamp() if info.mtime else float("inf")
                repair = MOVE_ASIDE if age >= min_temp_age_s else "none: a writer may still be running"
                problems.append(
                    _problem(store, info.path, f"temporary file of an unfinished write, {age:.0f} s old", repair)
                )
            elif info.path not in parts and not info.base_name.startswith((".", "_")):
                problems.append(
                    _problem(
                        store,
                        info.path,
                        "not a part of the store: evodemo ignores it, pandas, DuckDB and Ray Data reading the "
                        "directory do not",
                        MOVE_ASIDE,
                    )
                )
    damaged = {p["path"] for p in problems}
    episodes = store.part_files("episodes")
    transitions = store.part_files("transitions")
    committed = {part for part, path in episodes.items() if path not in damaged}
    for part, path in sorted(transitions.items()):
        if part not in committed and path not in damaged:
            problems.append(_problem(store, path, "transitions without their episodes file", MOVE_ASIDE))
        elif part in committed and path in damaged:
            problems.append(
                _problem(
                    store,
                    episodes[part],
                    "its transitions file is damaged (moved aside with it, so that the next sweep makes its seeds "
                    "again)",
                    MOVE_ASIDE,
                )
            )
    if not damaged:
        snapshot = store.snapshot()
        for part in sorted(snapshot.accepted_parts - set(transitions)):
            problems.append(
                _problem(
                    store,
                    episodes[part],
                    "accepted demonstrations without their transitions file (readers refuse the store; moved "
                    "aside, its seeds are made again by the next sweep)",
                    MOVE_ASIDE,
                )
            )
        for seed, settings_id in snapshot.shared_keys():
            problems.append(
                _problem(
                    store,
                    f"{store.root}/episodes",
                    f"seed {seed} (settings {settings_id}) is in {len(snapshot.keys[(seed, settings_id)])} parts; "
                    "readers use one",
                    "none: run evodemo demos compact",
                )
            )
    return problems


def _move_aside(store: DemoStore, path: str, area: str) -> str | None:
    """Move a file under STORE/<area>/<table>/ (never deleted); where it went, None if it is gone."""
    if not _exists(store, path):  # another repair or compaction moved it already
        return None
    table = path.rsplit("/", 2)[-2]
    target_dir = f"{store.root}/{area}/{table}"
    if not store.place.object_store:
        store.fs.create_dir(target_dir, recursive=True)
    target = f"{target_dir}/{path.rsplit('/', 1)[-1]}"
    store.fs.move(path, target)
    return target


def repair(store: DemoStore, problems: list[dict] | None = None) -> list[tuple[str, str]]:
    """Move the files verify() marks 'move aside' into STORE/_quarantine/ and finish compactions
    that stopped; returns (from, to) of what moved, as the user would write them."""
    problems = verify(store) if problems is None else problems
    moved = []
    with store.commit_lock():
        for problem in problems:
            path = problem.get("path", problem["file"])
            if problem["repair"] == MOVE_ASIDE:
                target = _move_aside(store, path, "_quarantine")
                if target is not None:
                    moved.append((store.place.shown(path), store.place.shown(target)))
            elif problem["repair"] == FINISH_COMPACTION and _exists(store, path):
                moved += _finish_compaction(store, path)
    store.forget()
    return moved


def compact(store: DemoStore, rows_per_file: int = 250_000) -> dict:
    """Rewrite all parts as few large ones (seeds stored twice kept once), rows in (seed, step)
    order in row groups of COMPACT_ROW_GROUP_ROWS rows; each old file is read once and moved to
    STORE/_compacted/<compaction id>/<table>/. Safe to interrupt: readers use the old parts until
    the new ones replace them. Returns files_before, files_after and moved_to (where the old files
    went, as the user would write it, credentials masked)."""
    with store.commit_lock():
        if _unfinished_compactions(store):
            raise StoreError(
                f"store {store.location!r}: an earlier compaction did not finish; "
                f"run 'evodemo demos verify --store {store.place.quoted()} --repair' first{store.place.command_hint()}"
            )
        snapshot = store.snapshot(with_transitions=True)
        episodes_files = snapshot.episodes
        transitions_files = store.part_files("transitions")  # the orphans too: they are moved away
        old_files = sorted(episodes_files.values()) + sorted(transitions_files.values())
        compaction = f"{store.new_part_id()}-{uuid.uuid4().hex[:6]}"
        moved_to = store.place.child("_compacted", compaction)
        if not old_files:
            return {"files_before": 0, "files_after": 0, "moved_to": moved_to.printable}
        staging = f"{store.root}/{STAGING_PREFIX}{compaction}"
        swap = store.local and _can_exchange(store, staging)
        try:
            _write_compacted(store, snapshot, staging if swap else store.root, rows_per_file, old_names=swap)
            if swap:
                for table in TABLE_SCHEMAS:
                    with store.fs.open_output_stream(f"{staging}/{table}/{MARKER_PREFIX}{compaction}"):
                        pass
        except BaseException:
            if swap:  # nothing is live yet: the staged files are copies
                store.fs.delete_dir(staging)
            raise
        if swap:
            _publish_by_exchange(store, staging, compaction, set(old_files))
        else:
            for path in old_files:  # episodes first: a part stops counting before its transitions go
                _move_aside(store, path, f"_compacted/{compaction}")
        store.forget()
    after = len(store.part_files("episodes")) + len(store.part_files("transitions"))
    return {"files_before": len(old_files), "files_after": after, "moved_to": moved_to.printable}


def _batches(store: DemoStore, snapshot, rows_per_file: int) -> list[list[str]]:
    """Committed part ids in order, grouped so that each group holds about rows_per_file transitions."""
    batches, current, size = [], [], 0
    for part in sorted(snapshot.episodes):
        current.append(part)
        path = snapshot.transitions.get(part)
        if path is not None:
            size += store.open_part("transitions", path, snapshot.versions[path]).metadata.num_rows
        if size >= rows_per_file:
            batches.append(current)
            current, size = [], 0
    if current:
        batches.append(current)
    return batches


def _write_compacted(store: DemoStore, snapshot, directory: str, rows_per_file: int, old_names: bool) -> None:
    """The committed rows of `snapshot` as new parts under directory/<table>/, transitions first.

    With `old_names`, each new part takes the id of an old part it replaces (one with a
    transitions file when there is one): a plain reader that listed the old directory and looks
    the names up after the swap then finds the new parts under those names, not an empty table."""
    for batch in _batches(store, snapshot, rows_per_file):
        if old_names:
            part_id = next((p for p in batch if p in snapshot.transitions), batch[0])
        else:
            part_id = store.new_part_id()
        for table in ("transitions", "episodes"):
            files = snapshot.files(table)
            paths = [files[p] for p in batch if p in files]
            fragments = [store.open_part(table, path, snapshot.versions[path]) for path in paths]
            if not fragments:
                continue
            dataset = ds.FileSystemDataset(fragments, TABLE_SCHEMAS[table], ds.ParquetFileFormat(), store.fs)
            rows = dataset.to_table(filter=None if snapshot.hidden is None else ~snapshot.hidden)
            if rows.num_rows == 0:
                continue
            rows = rows.set_column(
                rows.schema.get_field_index("part_id"), "part_id", pa.array([part_id] * rows.num_rows)
            )
            # Rows in seed order, in row groups of about 100 episodes: a query for some
            # seeds then reads only the row groups whose seed range can hold them.
            order = [("seed", "ascending"), ("step", "ascending")] if table == "transitions" else "seed"
            store.write_table_atomic(
                rows.sort_by(order),
                f"{directory}/{table}/part-{part_id}.parquet",
                row_group_size=COMPACT_ROW_GROUP_ROWS,
            )


def _can_exchange(store: DemoStore, staging: str) -> bool:
    """Whether this filesystem swaps directories in one step; leaves `staging` with empty tables if so."""
    for table in TABLE_SCHEMAS:
        store.fs.create_dir(f"{staging}/{table}", recursive=True)
    if exchange_directories(f"{staging}/episodes", f"{staging}/transitions"):
        return True
    store.fs.delete_dir(staging)
    return False


def _publish_by_exchange(store: DemoStore, staging: str, compaction: str, old_files: set[str]) -> None:
    """Make the staged tables live, transitions first, then move the old ones to _compacted."""
    for table in ("transitions", "episodes"):
        live = f"{store.root}/{table}"
        for info in _entries(store, live):  # what is not a part being replaced stays in the table
            if info.path not in old_files:
                store.fs.move(info.path, f"{staging}/{table}/{info.base_name}")
        if not exchange_directories(live, f"{staging}/{table}"):
            raise StoreError(f"{store.place.child(table)}: the directory swap failed; run evodemo demos verify")
    _finish_compaction(store, staging)


def _finish_compaction(store: DemoStore, staging: str) -> list[tuple[str, str]]:
    """Complete compaction `staging` from where it stopped; (from, to) of what moved."""
    compaction = staging.rsplit("/", 1)[-1][len(STAGING_PREFIX) :]
    marker = f"{MARKER_PREFIX}{compaction}"
    live = {table: _exists(store, f"{store.root}/{table}/{marker}") for table in TABLE_SCHEMAS}
    if not any(live.values()):  # stopped before its swaps: the store never saw its files
        target = f"{store.root}/_quarantine/{staging.rsplit('/', 1)[-1].lstrip('.')}"
        store.fs.create_dir(f"{store.root}/_quarantine", recursive=True)
        store.fs.move(staging, target)
        return [(store.place.shown(staging), store.place.shown(target))]
    for table in ("transitions", "episodes"):
        if not live[table] and not exchange_directories(f"{store.root}/{table}", f"{staging}/{table}"):
            raise StoreError(f"{store.place.child(table)}: the directory swap failed; run evodemo demos verify")
    for table in TABLE_SCHEMAS:
        store.fs.delete_file(f"{store.root}/{table}/{marker}")
    # The old table directories move as they are: a reader that opened one before its swap
    # still lists the old names, and finds the new parts published under some of them.
    target = f"{store.root}/_compacted/{compaction}"
    store.fs.create_dir(f"{store.root}/_compacted", recursive=True)
    store.fs.move(staging, target)
    return [(store.place.shown(staging), store.place.shown(target))]
