"""Reads and commits of the demonstration store, and the results store of benchmark rows.

Readers work on a snapshot: the episodes files listed at one moment (the committed parts) and
the transitions files of those parts. A read that overlaps a compaction or a repair, which move
files away, notices it (a listed file is gone, or a committed part lost its transitions file)
and starts again from a new listing, so it returns one consistent state of the store: no
partial file, each (seed, settings id) once, and nothing that an earlier read returned missing.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from orchestrator.errors import UserError
from orchestrator.store.files import ParquetDirectory, StoreError, first_line, locked_file, store_identity
from orchestrator.store.schema import (
    EPISODES_SCHEMA,
    FORMAT,
    OBS_SIZE,
    SCHEMA_VERSION,
    TABLE_SCHEMAS,
    TRANSITIONS_SCHEMA,
    schema_mismatch,
)

# A read that keeps meeting a store in the middle of a change gives up after this many attempts
# (about 1.5 s of waiting in all); a compaction's step between two listings takes microseconds.
READ_ATTEMPTS = 20
# Files whose footers are fetched at once (the requests wait on the network, not the CPU).
PARALLEL_OPENS = 16
KEY_COLUMNS = ["seed", "settings_id", "part_id", "accepted"]
_PARQUET = ds.ParquetFileFormat()
Result = TypeVar("Result")
Version = tuple[int | None, int | None]


def _version(info: pafs.FileInfo) -> Version:
    return (info.size, info.mtime_ns)


class StoreChanged(Exception):
    """Files a read listed were moved or removed before it finished; the read starts again."""


@dataclass(frozen=True)
class Part:
    """Rows of one commit: an episodes table and the transitions of its accepted seeds."""

    episodes: pa.Table
    transitions: pa.Table


@dataclass
class Snapshot:
    """The committed parts of a store as listed at one moment."""

    episodes: dict[str, str]
    """{part id: episodes file} of the committed parts."""
    keys: dict[tuple[int, str], list[str]]
    """(seed, settings id) -> the part ids (of the rows) holding it, earliest first."""
    accepted_parts: set[str]
    """Committed parts with at least one accepted episode, which must have a transitions file."""
    versions: dict[str, Version]
    """(size, modification time) of each listed file: a compaction may publish a new file under an old name."""
    transitions: dict[str, str] = field(default_factory=dict)
    """{part id: transitions file} of the committed parts (when the read needs them)."""
    hidden: pc.Expression | None = None
    """Rows to leave out: a (seed, settings id) stored by several parts is read from its earliest."""

    def files(self, table: str) -> dict[str, str]:
        return self.episodes if table == "episodes" else self.transitions

    def shared_keys(self) -> list[tuple[int, str]]:
        return sorted(key for key, parts in self.keys.items() if len(parts) > 1)


def seed_filter(seeds) -> pc.Expression:
    """Rows of the given scenario seeds. The range bounds are redundant with the set, but they
    let Parquet readers skip row groups by their seed statistics, which a set alone does not."""
    chosen = sorted({int(s) for s in seeds})
    expression = pc.field("seed").isin(pa.array(chosen, pa.int64()))
    if not chosen:
        return expression
    return (pc.field("seed") >= chosen[0]) & (pc.field("seed") <= chosen[-1]) & expression


def episode_filter(
    seeds=None, min_margin: float | None = None, accepted: bool = False, settings_id: str | None = None
) -> pc.Expression | None:
    """Episode rows of the given scenario seeds, of margin at least `min_margin`, accepted (when
    `accepted` is true) and of one settings id: every condition given, None when none is. The
    seeds and settings id conditions select transitions rows as well."""
    conditions = []
    if seeds is not None:
        conditions.append(seed_filter(seeds))
    if min_margin is not None:
        conditions.append(pc.field("margin") >= min_margin)
    if accepted:
        conditions.append(pc.field("accepted"))
    if settings_id is not None:
        conditions.append(pc.field("settings_id") == settings_id)
    expression = None
    for condition in conditions:
        expression = condition if expression is None else expression & condition
    return expression


def _hidden_rows(keys: dict[tuple[int, str], list[str]]) -> pc.Expression | None:
    losers: dict[tuple[str, str], list[int]] = {}
    for (seed, settings_id), parts in keys.items():
        if len(parts) == 1:
            continue
        for part in set(parts) - {parts[0]}:
            losers.setdefault((part, settings_id), []).append(seed)
    hidden = None
    for (part, settings_id), seeds in sorted(losers.items()):
        condition = (
            (pc.field("part_id") == part)
            & (pc.field("settings_id") == settings_id)
            & pc.field("seed").isin(pa.array(sorted(seeds), pa.int64()))
        )
        hidden = condition if hidden is None else hidden | condition
    return hidden


class ResultsStore(ParquetDirectory):
    """Benchmark rows and tuning trials: tables of appended parts under one directory."""

    def __init__(self, location: str | os.PathLike) -> None:
        super().__init__(location)
        self.fs.create_dir(self.root, recursive=True)

    def append(self, table_name: str, table: pa.Table) -> str:
        """Write `table` as a new part of `table_name`; returns the part id."""
        part_id = self.new_part_id()
        self.write_table_atomic(table, f"{self.root}/{table_name}/part-{part_id}.parquet")
        return part_id

    def read(
        self, table_name: str, filter: pc.Expression | None = None, schema: pa.Schema | None = None
    ) -> pa.Table | None:
        """All parts of a table (None when it has none), read as `schema` when given (columns a
        part lacks are null); StoreError naming a damaged file."""
        files = sorted(self.part_files(table_name).values())
        if not files:
            return None
        try:
            return ds.dataset(files, format="parquet", filesystem=self.fs, schema=schema).to_table(filter=filter)
        except (pa.ArrowException, OSError) as error:
            raise StoreError(f"{self.place.child(table_name)}: a part cannot be read: {first_line(error)}") from None


class DemoStore(ParquetDirectory):
    """A demonstration store at `location` (a local path or a pyarrow filesystem URI).

    Opening a location that does not exist creates the store when `create` is true and
    raises StoreError otherwise; a location that is a file, or a store of another schema
    version, raises StoreError.
    """

    def __init__(self, location: str | os.PathLike, create: bool = False) -> None:
        super().__init__(location)
        # What was read of each part file, kept while the file is listed with the same size and time.
        self._fragments: dict[str, tuple[Version, ds.ParquetFileFragment]] = {}
        self._file_keys: dict[str, tuple[Version, pa.Table]] = {}
        self._last_snapshot: tuple[frozenset[tuple[str, Version]], Snapshot] | None = None
        marker = f"{self.root}/_store.json"
        try:
            self._open(marker, create)
        except OSError as error:
            raise StoreError(f"store {self.location!r}: cannot open or create it: {first_line(error)}") from None

    def _open(self, marker: str, create: bool) -> None:
        info = self.fs.get_file_info(self.root)
        if self.fs.get_file_info(marker).type == pafs.FileType.NotFound:
            if info.type == pafs.FileType.Directory and self._has_entries(self.root):
                names = {i.base_name for i in self.fs.get_file_info(pafs.FileSelector(self.root))}
                if not names <= {"episodes", "transitions"}:
                    raise StoreError(
                        f"store {self.location!r} is a directory with other content and no _store.json; "
                        "give an empty or new directory"
                    )
            if not create:
                raise StoreError(
                    f"no demonstration store at {self.location!r}; generate demonstrations first: "
                    "evodemo demos generate --config configs/quick.yaml --store "
                    + self.place.quoted()
                    + self.place.command_hint()
                )
            for sub in ("", "/episodes", "/transitions"):
                self.fs.create_dir(self.root + sub, recursive=True)
            self._write_atomic(marker, json.dumps({"format": FORMAT, "schema_version": SCHEMA_VERSION}).encode())
            return
        with self.fs.open_input_stream(marker) as stream:
            try:
                meta = json.loads(stream.read().decode())
            except ValueError:
                raise StoreError(
                    f"{self.place.shown(marker)}: not valid JSON; this is not a store this version can read"
                ) from None
        if meta.get("format") != FORMAT or meta.get("schema_version") != SCHEMA_VERSION:
            raise StoreError(
                f"store {self.location!r} has format {meta.get('format')!r} schema version "
                f"{meta.get('schema_version')!r}; this version reads {FORMAT!r} version {SCHEMA_VERSION}. "
                "Use a new store path, or the evodemo version that wrote it"
            )
        for sub in ("/episodes", "/transitions"):
            self.fs.create_dir(self.root + sub, recursive=True)

    def _has_entries(self, path: str) -> bool:
        return bool(self.fs.get_file_info(pafs.FileSelector(path)))

    # ---- snapshots
    def _verify_hint(self) -> str:
        return f"run 'evodemo demos verify --store {self.place.quoted()}'{self.place.command_hint()}"

    def open_part(self, table: str, path: str, version: Version) -> ds.ParquetFileFragment:
        """The part file at `path` as listed with `version` (size, modification time), its footer
        read (and kept while the file is listed as it was); StoreError if it is unreadable or not a
        part of `table`, StoreChanged if it was moved or replaced since it was listed."""
        cached = self._fragments.get(path)
        if cached is not None and cached[0] == version:
            return cached[1]
        try:
            fragment = _PARQUET.make_fragment(path, filesystem=self.fs)
            fragment.ensure_complete_metadata()
        except (pa.ArrowException, OSError) as error:
            if self._replaced(path, version):
                raise StoreChanged(f"{self.place.shown(path)} was moved or replaced while it was read") from None
            raise StoreError(
                f"{self.place.shown(path)}: unreadable Parquet ({first_line(error)}); {self._verify_hint()}"
            ) from None
        problem = schema_mismatch(fragment.physical_schema, TABLE_SCHEMAS[table])
        if problem:
            raise StoreError(f"{self.place.shown(path)}: {problem}; {self._verify_hint()}")
        self._fragments[path] = (version, fragment)
        return fragment

    def _keys_of(self, path: str, version: Version) -> pa.Table:
        cached = self._file_keys.get(path)
        if cached is not None and cached[0] == version:
            return cached[1]
        fragment = self.open_part("episodes", path, version)
        try:
            keys = fragment.to_table(schema=EPISODES_SCHEMA, columns=KEY_COLUMNS)
        except (pa.ArrowException, OSError) as error:
            if self._replaced(path, version):
                raise StoreChanged(f"{self.place.shown(path)} was moved or replaced while it was read") from None
            raise self._damage("episodes", {"": path}, error) from None
        self._file_keys[path] = (version, keys)
        return keys

    def _replaced(self, path: str, version: Version) -> bool:
        """Whether the file at `path` is gone or another one now (a compaction may reuse a name)."""
        info = self.fs.get_file_info(path)
        return info.type == pafs.FileType.NotFound or _version(info) != version

    def _in_parallel(self, work: Callable, items: list) -> list:
        if len(items) <= 1:
            return [work(item) for item in items]
        with ThreadPoolExecutor(max_workers=min(PARALLEL_OPENS, len(items))) as pool:
            return list(pool.map(work, items))

    def _listing_whole(self, table: str) -> dict[str, pafs.FileInfo]:
        """The part files of a table, listed from one directory: a local directory swapped by a
        compaction during the listing (which then reads entries of the old one) raises StoreChanged."""
        if not self.local:
            return self._listing(table)
        directory = f"{self.root}/{table}"
        before = os.stat(directory).st_ino
        listing = self._listing(table)
        if os.stat(directory).st_ino != before:
            raise StoreChanged(f"{directory} was replaced while it was listed")
        return listing

    def _snapshot(self, with_transitions: bool) -> Snapshot:
        """The committed parts now; StoreChanged if the listing caught a compaction between its steps."""
        listing = self._listing_whole("episodes")
        episodes = {part: info.path for part, info in listing.items()}
        versions = {info.path: _version(info) for info in listing.values()}
        listed = frozenset(versions.items())
        previous = self._last_snapshot
        if previous is not None and previous[0] == listed:
            base = previous[1]
            snapshot = Snapshot(episodes, base.keys, base.accepted_parts, dict(versions), hidden=base.hidden)
        else:
            if previous is not None and previous[0] <= listed:  # parts were added: read only those
                keys, accepted_parts, new = previous[1].keys, previous[1].accepted_parts, sorted(listed - previous[0])
            else:  # parts were moved away or replaced (compaction, repair): start over
                keys, accepted_parts, new = {}, set(), sorted(listed)
                self._forget_files_except(listed)
            tables = self._in_parallel(lambda item: self._keys_of(*item), new)
            part_of = {path: part for part, path in episodes.items()}
            for (path, _), table in zip(new, tables, strict=True):
                columns = [table[c].to_pylist() for c in ("seed", "settings_id", "part_id")]
                for seed, settings_id, part_id in zip(*columns, strict=True):
                    parts = keys.setdefault((seed, settings_id), [])
                    parts.append(part_id)
                    parts.sort()
                if pc.any(table["accepted"]).as_py():
                    accepted_parts.add(part_of[path])
            snapshot = Snapshot(episodes, keys, accepted_parts, dict(versions), hidden=_hidden_rows(keys))
            self._last_snapshot = (listed, snapshot)
        if with_transitions:
            listing = self._listing_whole("transitions")
            committed = {part: info for part, info in listing.items() if part in episodes}
            snapshot.transitions = {part: info.path for part, info in committed.items()}
            snapshot.versions.update({info.path: _version(info) for info in committed.values()})
            prefix = f"{self.root}/transitions/"
            kept = {info.path for info in listing.values()}
            self._fragments = {p: f for p, f in self._fragments.items() if not p.startswith(prefix) or p in kept}
            missing = sorted(snapshot.accepted_parts - set(snapshot.transitions))
            if missing:
                raise StoreChanged(
                    f"{self.place.shown(episodes[missing[0]])} holds accepted demonstrations but its transitions "
                    "file is missing (a compaction was between its steps or did not finish, or the file was moved "
                    f"aside); {self._verify_hint()}"
                )
        return snapshot

    def _unchanged(self, snapshot: Snapshot, tables: tuple[str, ...]) -> bool:
        """Whether every file of `tables` in the snapshot is still listed, as it was."""
        for table in tables:
            now = {info.path: _version(info) for info in self._listing(table).values()}
            if any(now.get(path) != snapshot.versions[path] for path in snapshot.files(table).values()):
                return False
        return True

    def _forget_files_except(self, listed: frozenset[tuple[str, Version]]) -> None:
        """Drop what was read of episodes files no longer listed as they were, so memory follows the store."""
        versions = dict(listed)
        self._file_keys = {p: k for p, k in self._file_keys.items() if versions.get(p) == k[0]}
        prefix = f"{self.root}/episodes/"
        self._fragments = {
            p: f for p, f in self._fragments.items() if not p.startswith(prefix) or versions.get(p) == f[0]
        }

    def forget(self) -> None:
        """Drop everything read of the files, so that the next read lists and opens them afresh
        (to call after this process moved or replaced part files)."""
        self._fragments, self._file_keys, self._last_snapshot = {}, {}, None

    def _read_consistently(self, read: Callable[[Snapshot], Result], with_transitions: bool) -> Result:
        """`read` applied to a snapshot, again on a new snapshot while the store changes under it."""
        tables = ("episodes", "transitions") if with_transitions else ("episodes",)
        reason = ""
        for attempt in range(READ_ATTEMPTS):
            try:
                snapshot = self._snapshot(with_transitions)
                result = read(snapshot)
                # Parts are moved away episodes first: while every file the snapshot listed is
                # still there as it was, what was read is the store as of the snapshot.
                if not self._unchanged(snapshot, tables):
                    raise StoreChanged("files were moved or replaced while they were read")
                return result
            except StoreChanged as change:
                reason = str(change)
                time.sleep(min(0.1, 0.002 * 2**attempt))
        raise StoreError(f"store {self.location!r} changed under each of {READ_ATTEMPTS} reads: {reason}")

    def snapshot(self, with_transitions: bool = False) -> Snapshot:
        """The committed parts as listed at one moment, with their transitions files when
        `with_transitions`: a listing that caught a compaction or repair between its steps is
        taken again, so each (seed, settings id) is in `keys` as the store holds it. The files may
        move once it returns; a caller that reads them and must not see them move holds
        commit_lock(), which commits, repairs and compactions take. StoreError if the store kept
        changing under READ_ATTEMPTS listings or a part is damaged."""
        return self._read_consistently(lambda s: s, with_transitions)

    def _select(self, snapshot: Snapshot, table: str, filter, columns) -> pa.Table:
        """Rows of a table in the snapshot matching `filter`, each (seed, settings id) from one part."""
        schema = TABLE_SCHEMAS[table]
        files = snapshot.files(table)
        if not files:
            return schema.empty_table() if columns is None else schema.empty_table().select(columns)
        paths = sorted(files.values())
        fragments = self._in_parallel(lambda path: self.open_part(table, path, snapshot.versions[path]), paths)
        if snapshot.hidden is not None:
            filter = ~snapshot.hidden if filter is None else filter & ~snapshot.hidden
        try:
            return ds.FileSystemDataset(fragments, schema, _PARQUET, self.fs).to_table(filter=filter, columns=columns)
        except (pa.ArrowException, OSError) as error:
            if not self._unchanged(snapshot, (table,)):
                raise StoreChanged(f"{table} files were moved or replaced while they were read") from None
            raise self._damage(table, files, error) from None

    def _damage(self, table: str, files: dict[str, str], error: Exception) -> StoreError:
        for path in sorted(files.values()):
            problem = self.check_file(path, TABLE_SCHEMAS[table])
            if problem:
                return StoreError(f"{self.place.shown(path)}: {problem}; {self._verify_hint()}")
        return StoreError(f"store {self.location!r}: reading {table} failed: {first_line(error)}")

    def check_file(self, path: str, schema: pa.Schema) -> str | None:
        """What is wrong with the part file at `path` (read whole: every page is decoded), said in
        a phrase (unreadable Parquet, or how its schema differs from `schema`); None if nothing is."""
        try:
            with self.fs.open_input_file(path) as handle:
                parquet = pq.ParquetFile(handle)
                problem = schema_mismatch(parquet.schema_arrow, schema)
                if problem:
                    return problem
                parquet.read()
        except (pa.ArrowException, OSError, ValueError) as error:
            return f"unreadable Parquet ({first_line(error)})"
        return None

    @staticmethod
    def _check_columns(table: str, columns: list[str] | None) -> None:
        names = TABLE_SCHEMAS[table].names
        unknown = [c for c in columns or [] if c not in names]
        if unknown:
            raise UserError(f"unknown {table} column(s) {unknown}; columns: {', '.join(names)}")

    # ---- reading
    def episodes(self, filter: pc.Expression | None = None, columns: list[str] | None = None) -> pa.Table:
        """Episode rows matching `filter` (a pyarrow expression, pushed down to the files)."""
        self._check_columns("episodes", columns)
        return self._read_consistently(lambda s: self._select(s, "episodes", filter, columns), with_transitions=False)

    def transitions(
        self,
        seeds=None,
        min_margin: float | None = None,
        settings_id: str | None = None,
        columns: list[str] | None = None,
    ) -> pa.Table:
        """Transitions of accepted demonstrations, optionally only of `seeds`, of episodes whose
        margin is at least `min_margin`, or of one settings id; rows in (seed, step) order."""
        self._check_columns("transitions", columns)
        read_columns = None if columns is None else list(dict.fromkeys([*columns, "seed", "step"]))

        def read(snapshot: Snapshot) -> pa.Table:
            selected = seeds
            if min_margin is not None:
                chosen_episodes = episode_filter(seeds, min_margin, accepted=True, settings_id=settings_id)
                selected = self._select(snapshot, "episodes", chosen_episodes, ["seed"])["seed"].to_pylist()
            expression = episode_filter(selected, settings_id=settings_id)
            return self._select(snapshot, "transitions", expression, read_columns)

        table = self._read_consistently(read, with_transitions=True)
        table = table.sort_by([("seed", "ascending"), ("step", "ascending")])
        return table if columns is None else table.select(columns)

    def demonstrations(self, seeds=None, min_margin: float | None = None, settings_id: str | None = None):
        """The selected transitions as `workloads.demos.Transitions` arrays."""
        from workloads.demos import Transitions

        table = self.transitions(seeds=seeds, min_margin=min_margin, settings_id=settings_id)
        if table.num_rows == 0:
            raise StoreError(f"store {self.location!r} has no accepted transitions for this selection")
        return Transitions(
            step=table["step"].to_numpy(),
            obs=_matrix(table["obs"]),
            action=table["action"].to_numpy(),
            reward=table["reward"].to_numpy(),
            next_obs=_matrix(table["next_obs"]),
            terminated=table["terminated"].to_numpy(),
            truncated=table["truncated"].to_numpy(),
            seed=table["seed"].to_numpy(),
        )

    def to_imitation(self, seeds=None, min_margin: float | None = None, settings_id: str | None = None):
        """The selected transitions as `imitation.data.types.Transitions` (dones = terminated or truncated)."""
        return self.demonstrations(seeds, min_margin, settings_id).to_imitation()

    def stored_seeds(self, settings_id: str) -> set[int]:
        """Scenario seeds already stored for a settings id."""
        snapshot = self.snapshot()
        return {seed for seed, sid in snapshot.keys if sid == settings_id}

    def summary(self, settings_id: str | None = None) -> dict:
        """Seeds tried and accepted, acceptance rate, mean returns and margin."""
        filter = None if settings_id is None else pc.field("settings_id") == settings_id
        columns = ["seed", "accepted", "ga_return", "rule_based_return", "random_return", "margin", "wall_s"]
        table, transitions = self._read_consistently(
            lambda s: (self._select(s, "episodes", filter, columns), self._select(s, "transitions", None, ["seed"])),
            with_transitions=True,
        )
        n = table.num_rows
        accepted = int(pc.sum(table["accepted"]).as_py() or 0) if n else 0

        def mean(column: str):
            # fsum rounds once, so the mean does not depend on the order the parts were committed
            # in (that follows which demonstration task finished first).
            return math.fsum(table[column].to_pylist()) / n if n else None

        return {
            "store": self.location,
            "seeds_tried": n,
            "seeds_accepted": accepted,
            "acceptance_rate": accepted / n if n else None,
            "mean_ga_return": mean("ga_return"),
            "mean_rule_based_return": mean("rule_based_return"),
            "mean_random_return": mean("random_return"),
            "mean_margin": mean("margin"),
            "transitions": transitions.num_rows,
        }

    def fingerprint(self, seeds=None, min_margin: float | None = None, settings_id: str | None = None) -> dict:
        """What a consumer read: the store (its identity, without credentials), seeds, row count
        and a content hash of the transitions."""
        table = self.transitions(seeds=seeds, min_margin=min_margin, settings_id=settings_id)
        digest = hashlib.sha256()
        for column in ("seed", "step", "action", "reward"):
            digest.update(np.ascontiguousarray(table[column].to_numpy()).tobytes())
        if table.num_rows:
            digest.update(_matrix(table["obs"]).tobytes())
        used = sorted(set(table["seed"].to_pylist()))
        store = store_identity(self.place.text)
        return {"store": store, "seeds": used, "rows": table.num_rows, "sha256": digest.hexdigest()}

    # ---- writing
    @contextlib.contextmanager
    def commit_lock(self):
        """A context held by one writer of a local store at a time, across processes (a file lock
        on STORE/_commit.lock): commits, repairs and compactions take it. Object stores have no
        lock, and it holds nothing there: two writers at once may both store a seed, and readers
        then use its earliest part."""
        if not self.local:
            yield
            return
        with locked_file(os.path.join(self.root, "_commit.lock")):
            yield

    def commit(self, part: Part) -> list[int]:
        """Store a part, leaving out seeds already stored under the same settings; return the
        seeds written. A crash at any point leaves every visible file complete."""
        with self.commit_lock():
            stored = self.snapshot().keys
            keys = zip(part.episodes["seed"].to_pylist(), part.episodes["settings_id"].to_pylist(), strict=True)
            fresh = [key not in stored for key in keys]
            if not any(fresh):
                return []
            part_id = self.new_part_id()
            episodes = part.episodes.filter(pa.array(fresh))
            seeds = set(episodes["seed"].to_pylist())
            episodes = episodes.set_column(
                episodes.schema.get_field_index("part_id"), "part_id", pa.array([part_id] * episodes.num_rows)
            )
            transitions = part.transitions.filter(pc.field("seed").isin(pa.array(sorted(seeds), pa.int64())))
            transitions = transitions.set_column(
                transitions.schema.get_field_index("part_id"), "part_id", pa.array([part_id] * transitions.num_rows)
            )
            self._write_part(part_id, episodes.cast(EPISODES_SCHEMA), transitions.cast(TRANSITIONS_SCHEMA))
            return sorted(seeds)

    def _write_part(self, part_id: str, episodes: pa.Table, transitions: pa.Table) -> None:
        """Publish a part: its transitions, then its episodes file, which commits it."""
        if transitions.num_rows:
            self.write_table_atomic(transitions, f"{self.root}/transitions/part-{part_id}.parquet")
        path = f"{self.root}/episodes/part-{part_id}.parquet"
        self.write_table_atomic(episodes, path)
        self._file_keys[path] = (_version(self.fs.get_file_info(path)), episodes.select(KEY_COLUMNS))


def _matrix(column: pa.ChunkedArray) -> np.ndarray:
    """A list<float32> column of OBS_SIZE floats per row as an (n, OBS_SIZE) float32 array."""
    flat = pc.list_flatten(column).to_numpy(zero_copy_only=False)
    return flat.reshape(-1, OBS_SIZE).astype(np.float32, copy=False)
