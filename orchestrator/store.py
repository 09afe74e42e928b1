"""The demonstration store: two Parquet tables in a directory any pyarrow filesystem opens.

    STORE/_store.json                     format and schema version
    STORE/episodes/part-<id>.parquet      one row per (scenario seed, demonstration settings)
    STORE/transitions/part-<id>.parquet   one row per step of the accepted demonstrations

A part is written as a transitions file, then an episodes file with the same <id>: the
episodes file is the commit. Each file is written under a temporary name starting with '.'
(which pyarrow, pandas, DuckDB and Ray Data skip) and renamed when complete, so readers never
see half a file; a transitions file without its episodes file (a crash between the two) is
ignored by readers. On a local store, commits take a file lock and skip seeds that another
writer stored meanwhile, so two sweeps on one store never store a seed twice.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from orchestrator.errors import UserError

SCHEMA_VERSION = 1
FORMAT = "evodemo-demo-store"
OBS_SIZE = 33
# Rows per row group of a compacted part: about 100 episodes of 100 steps.
COMPACT_ROW_GROUP_ROWS = 10_000

EPISODES_SCHEMA = pa.schema(
    [
        ("seed", pa.int64()),
        ("settings_id", pa.string()),
        ("part_id", pa.string()),
        ("ga_return", pa.float64()),
        ("rule_based_return", pa.float64()),
        ("random_return", pa.float64()),
        ("margin", pa.float64()),
        ("accepted", pa.bool_()),
        ("actions", pa.list_(pa.int8())),
        ("history_max", pa.list_(pa.float64())),
        ("history_mean", pa.list_(pa.float64())),
        ("history_min", pa.list_(pa.float64())),
        ("ga_evaluations", pa.int64()),
        ("horizon", pa.int32()),
        ("ga_settings", pa.string()),
        ("plant_params", pa.string()),
        ("package_version", pa.string()),
        ("git_revision", pa.string()),
        ("node_id", pa.string()),
        ("created_at", pa.timestamp("ms", tz="UTC")),
        ("wall_s", pa.float64()),
        ("ga_wall_s", pa.float64()),
    ]
)
TRANSITIONS_SCHEMA = pa.schema(
    [
        ("seed", pa.int64()),
        ("settings_id", pa.string()),
        ("part_id", pa.string()),
        ("step", pa.int32()),
        ("obs", pa.list_(pa.float32())),
        ("action", pa.int8()),
        ("reward", pa.float64()),
        ("next_obs", pa.list_(pa.float32())),
        ("terminated", pa.bool_()),
        ("truncated", pa.bool_()),
    ]
)


class StoreError(UserError):
    """A store that cannot be opened or read: names the path or file and what is wrong."""


@dataclass(frozen=True)
class Part:
    """Rows of one commit: an episodes table and the transitions of its accepted seeds."""

    episodes: pa.Table
    transitions: pa.Table


def _filesystem(location: str) -> tuple[pafs.FileSystem, str, bool]:
    """(filesystem, path inside it, is local) of a store location (path or URI)."""
    if "://" in location:
        try:
            fs, path = pafs.FileSystem.from_uri(location)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError, OSError) as error:
            raise StoreError(f"store {location!r}: cannot open this location: {error}") from None
        return fs, path.rstrip("/"), isinstance(fs, pafs.LocalFileSystem)
    return pafs.LocalFileSystem(), str(Path(location).expanduser().resolve()), True


class ParquetDirectory:
    """Tables as directories of Parquet part files, each published whole by a rename."""

    def __init__(self, location: str | os.PathLike) -> None:
        self.location = str(location)
        self.fs, self.root, self.local = _filesystem(self.location)
        if self.fs.get_file_info(self.root).type == pafs.FileType.File:
            raise StoreError(f"store {self.location!r} is a file; a store is a directory, give another path")

    def _write_atomic(self, path: str, payload: bytes) -> None:
        directory, name = path.rsplit("/", 1)
        temporary = f"{directory}/.tmp-{uuid.uuid4().hex}-{name}"
        with self.fs.open_output_stream(temporary) as stream:
            stream.write(payload)
        self._rename(temporary, path)

    def _write_table_atomic(self, table: pa.Table, path: str, row_group_size: int | None = None) -> None:
        directory, name = path.rsplit("/", 1)
        self.fs.create_dir(directory, recursive=True)
        temporary = f"{directory}/.tmp-{uuid.uuid4().hex}-{name}"
        pq.write_table(table, temporary, filesystem=self.fs, compression="zstd", row_group_size=row_group_size)
        self._rename(temporary, path)

    def _rename(self, source: str, target: str) -> None:
        """Publish a complete file (atomic on local and POSIX filesystems)."""
        self.fs.move(source, target)

    def part_files(self, table: str) -> dict[str, str]:
        """{part id: file path} of the visible files of a table."""
        selector = pafs.FileSelector(f"{self.root}/{table}", allow_not_found=True)
        files = {}
        for info in self.fs.get_file_info(selector):
            name = Path(info.path).name
            if info.type == pafs.FileType.File and name.startswith("part-") and name.endswith(".parquet"):
                files[name[len("part-") : -len(".parquet")]] = info.path
        return files

    @staticmethod
    def new_part_id() -> str:
        return f"{np.datetime64('now', 's').astype(int):010d}-{uuid.uuid4().hex[:12]}"


class ResultsStore(ParquetDirectory):
    """Benchmark rows and tuning trials: tables of appended parts under one directory."""

    def __init__(self, location: str | os.PathLike) -> None:
        super().__init__(location)
        self.fs.create_dir(self.root, recursive=True)

    def append(self, table_name: str, table: pa.Table) -> str:
        """Write `table` as a new part of `table_name`; returns the part id."""
        part_id = self.new_part_id()
        self._write_table_atomic(table, f"{self.root}/{table_name}/part-{part_id}.parquet")
        return part_id

    def read(self, table_name: str, filter: pc.Expression | None = None) -> pa.Table | None:
        """All parts of a table (None when it has none); StoreError naming a damaged file."""
        files = sorted(self.part_files(table_name).values())
        if not files:
            return None
        try:
            return ds.dataset(files, format="parquet", filesystem=self.fs).to_table(filter=filter)
        except (pa.ArrowInvalid, OSError) as error:
            raise StoreError(
                f"{self.location}/{table_name}: a part cannot be read: {str(error).splitlines()[0]}"
            ) from None


class DemoStore(ParquetDirectory):
    """A demonstration store at `location` (a local path or a pyarrow filesystem URI).

    Opening a location that does not exist creates the store when `create` is true and
    raises StoreError otherwise; a location that is a file, or a store of another schema
    version, raises StoreError.
    """

    def __init__(self, location: str | os.PathLike, create: bool = False) -> None:
        super().__init__(location)
        info = self.fs.get_file_info(self.root)
        marker = f"{self.root}/_store.json"
        if self.fs.get_file_info(marker).type == pafs.FileType.NotFound:
            if info.type == pafs.FileType.Directory and self._has_entries(self.root):
                names = {Path(i.path).name for i in self.fs.get_file_info(pafs.FileSelector(self.root))}
                if not names <= {"episodes", "transitions"}:
                    raise StoreError(
                        f"store {self.location!r} is a directory with other content and no _store.json; "
                        "give an empty or new directory"
                    )
            if not create:
                raise StoreError(
                    f"no demonstration store at {self.location!r}; generate demonstrations first: "
                    "evodemo demos generate --config configs/quick.yaml --store " + self.location
                )
            for sub in ("", "/episodes", "/transitions"):
                self.fs.create_dir(self.root + sub, recursive=True)
            self._write_atomic(marker, json.dumps({"format": FORMAT, "schema_version": SCHEMA_VERSION}).encode())
        else:
            with self.fs.open_input_stream(marker) as stream:
                try:
                    meta = json.loads(stream.read().decode())
                except ValueError:
                    raise StoreError(f"{marker}: not valid JSON; this is not a store this version can read") from None
            if meta.get("format") != FORMAT or meta.get("schema_version") != SCHEMA_VERSION:
                raise StoreError(
                    f"store {self.location!r} has format {meta.get('format')!r} schema version "
                    f"{meta.get('schema_version')!r}; this version reads {FORMAT!r} version {SCHEMA_VERSION}. "
                    "Use a new store path, or the evodemo version that wrote it"
                )
            for sub in ("/episodes", "/transitions"):
                self.fs.create_dir(self.root + sub, recursive=True)
        # (seed, settings id) -> part ids holding it, for the parts seen so far.
        self._forget_keys()

    def _has_entries(self, path: str) -> bool:
        return bool(self.fs.get_file_info(pafs.FileSelector(path)))

    def _dataset(self, table: str, parts: set[str] | None = None) -> ds.Dataset | None:
        files = self.part_files(table)
        if parts is not None:
            files = {p: f for p, f in files.items() if p in parts}
        if not files:
            return None
        schema = EPISODES_SCHEMA if table == "episodes" else TRANSITIONS_SCHEMA
        return ds.dataset(sorted(files.values()), schema=schema, format="parquet", filesystem=self.fs)

    def _read(self, table: str, filter, columns, parts: set[str] | None = None) -> pa.Table:
        schema = EPISODES_SCHEMA if table == "episodes" else TRANSITIONS_SCHEMA
        if columns is not None:
            unknown = [c for c in columns if c not in schema.names]
            if unknown:
                raise UserError(f"unknown {table} column(s) {unknown}; columns: {', '.join(schema.names)}")
        dataset = self._dataset(table, parts)
        if dataset is None:
            return schema.empty_table() if columns is None else schema.empty_table().select(columns)
        hidden = self._losers()
        if hidden is not None:
            filter = ~hidden if filter is None else filter & ~hidden
        try:
            return dataset.to_table(filter=filter, columns=columns)
        except (pa.ArrowInvalid, OSError) as error:
            raise self._locate_damage(table, error) from None

    def _locate_damage(self, table: str, error: Exception) -> StoreError:
        for path in sorted(self.part_files(table).values()):
            problem = self._check_file(path, EPISODES_SCHEMA if table == "episodes" else TRANSITIONS_SCHEMA)
            if problem:
                return StoreError(f"{path}: {problem}; run 'evodemo demos verify --store {self.location}'")
        return StoreError(f"store {self.location!r}: reading {table} failed: {error}")

    def _check_file(self, path: str, schema: pa.Schema) -> str | None:
        try:
            with self.fs.open_input_file(path) as handle:
                parquet = pq.ParquetFile(handle)
                if not parquet.schema_arrow.equals(schema, check_metadata=False):
                    return "its columns do not match the store schema"
                parquet.read()
        except (pa.ArrowInvalid, OSError, ValueError) as error:
            return f"unreadable Parquet ({str(error).splitlines()[0]})"
        return None

    # ---- reading
    def episodes(self, filter: pc.Expression | None = None, columns: list[str] | None = None) -> pa.Table:
        """Episode rows matching `filter` (a pyarrow expression, pushed down to the files)."""
        return self._read("episodes", filter, columns)

    def _committed_parts(self) -> set[str]:
        return set(self.part_files("episodes"))

    def transitions(
        self,
        seeds=None,
        min_margin: float | None = None,
        settings_id: str | None = None,
        columns: list[str] | None = None,
    ) -> pa.Table:
        """Transitions of accepted demonstrations, optionally only of `seeds`, of episodes whose
        margin is at least `min_margin`, or of one settings id; rows in (seed, step) order."""
        selected = None
        if min_margin is not None:
            episode_filter = (pc.field("margin") >= min_margin) & pc.field("accepted")
            if settings_id is not None:
                episode_filter &= pc.field("settings_id") == settings_id
            chosen = self.episodes(episode_filter, columns=["seed"])["seed"].to_pylist()
            selected = set(chosen) if seeds is None else set(chosen) & {int(s) for s in seeds}
        elif seeds is not None:
            selected = {int(s) for s in seeds}
        expression = None
        if selected is not None:
            expression = seed_filter(selected)
        if settings_id is not None:
            by_settings = pc.field("settings_id") == settings_id
            expression = by_settings if expression is None else expression & by_settings
        table = self._read("transitions", expression, None, parts=self._committed_parts())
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
        self._refresh_keys()
        return {seed for seed, sid in self._keys if sid == settings_id}

    def _forget_keys(self) -> None:
        """Drop the key bookkeeping (after parts were moved aside); it is rebuilt on the next read."""
        # (seed, settings id) -> part ids holding it, for the parts seen so far; keys in several parts.
        self._keys: dict[tuple[int, str], list[str]] = {}
        self._shared: set[tuple[int, str]] = set()
        self._known_parts: set[str] = set()

    def _record_key(self, key: tuple[int, str], part: str) -> None:
        parts = self._keys.setdefault(key, [])
        parts.append(part)
        if len(parts) > 1:
            self._shared.add(key)

    def _refresh_keys(self) -> None:
        files = self.part_files("episodes")
        gone = self._known_parts - set(files)
        if gone:  # parts moved aside (compaction, repair): start over
            self._forget_keys()
        new = sorted(set(files) - self._known_parts)
        if not new:
            return
        dataset = ds.dataset([files[p] for p in new], schema=EPISODES_SCHEMA, filesystem=self.fs)
        try:
            keys = dataset.to_table(columns=["seed", "settings_id", "part_id"])
        except (pa.ArrowInvalid, OSError) as error:
            raise self._locate_damage("episodes", error) from None
        for seed, sid, part in zip(*(keys[c].to_pylist() for c in ("seed", "settings_id", "part_id")), strict=True):
            self._record_key((seed, sid), part)
        self._known_parts |= set(new)

    def _losers(self) -> pc.Expression | None:
        """Rows to hide: a (seed, settings) stored by several parts is read from its earliest part."""
        self._refresh_keys()
        hidden = None
        for seed, sid in sorted(self._shared):
            winner = min(self._keys[(seed, sid)])
            condition = (pc.field("seed") == seed) & (pc.field("settings_id") == sid) & (pc.field("part_id") != winner)
            hidden = condition if hidden is None else hidden | condition
        return hidden

    def summary(self, settings_id: str | None = None) -> dict:
        """Seeds tried and accepted, acceptance rate, mean returns and margin."""
        filter = None if settings_id is None else pc.field("settings_id") == settings_id
        table = self.episodes(
            filter,
            columns=["seed", "accepted", "ga_return", "rule_based_return", "random_return", "margin", "wall_s"],
        )
        n = table.num_rows
        accepted = int(pc.sum(table["accepted"]).as_py() or 0) if n else 0
        transitions = self._read("transitions", None, ["seed"], parts=self._committed_parts()).num_rows

        def mean(column: str):
            return float(np.mean(table[column].to_numpy())) if n else None

        return {
            "store": self.location,
            "seeds_tried": n,
            "seeds_accepted": accepted,
            "acceptance_rate": accepted / n if n else None,
            "mean_ga_return": mean("ga_return"),
            "mean_rule_based_return": mean("rule_based_return"),
            "mean_random_return": mean("random_return"),
            "mean_margin": mean("margin"),
            "transitions": transitions,
        }

    def fingerprint(self, seeds=None, min_margin: float | None = None, settings_id: str | None = None) -> dict:
        """What a consumer read: location, seeds, row count and a content hash of the transitions."""
        table = self.transitions(seeds=seeds, min_margin=min_margin, settings_id=settings_id)
        digest = hashlib.sha256()
        for column in ("seed", "step", "action", "reward"):
            digest.update(np.ascontiguousarray(table[column].to_numpy()).tobytes())
        if table.num_rows:
            digest.update(_matrix(table["obs"]).tobytes())
        used = sorted(set(table["seed"].to_pylist()))
        return {"store": self.location, "seeds": used, "rows": table.num_rows, "sha256": digest.hexdigest()}

    # ---- writing
    @contextlib.contextmanager
    def _commit_lock(self):
        if not self.local:
            yield
            return
        import fcntl

        with open(os.path.join(self.root, "_commit.lock"), "a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    def commit(self, part: Part) -> list[int]:
        """Store a part, leaving out seeds already stored under the same settings; return the
        seeds written. A crash at any point leaves every visible file complete."""
        with self._commit_lock():
            self._refresh_keys()
            keys = list(zip(part.episodes["seed"].to_pylist(), part.episodes["settings_id"].to_pylist(), strict=True))
            fresh = [k not in self._keys for k in keys]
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
            if transitions.num_rows:
                self._write_table_atomic(
                    transitions.cast(TRANSITIONS_SCHEMA), f"{self.root}/transitions/part-{part_id}.parquet"
                )
            self._write_table_atomic(episodes.cast(EPISODES_SCHEMA), f"{self.root}/episodes/part-{part_id}.parquet")
            self._known_parts.add(part_id)
            for key in zip(episodes["seed"].to_pylist(), episodes["settings_id"].to_pylist(), strict=True):
                self._record_key(key, part_id)
            return sorted(seeds)

    # ---- upkeep
    def _move_aside(self, path: str, area: str) -> str:
        """Move a file under STORE/<area>/<table>/ (never deleted); returns where it went."""
        table = path.rsplit("/", 2)[-2]
        target_dir = f"{self.root}/{area}/{table}"
        self.fs.create_dir(target_dir, recursive=True)
        target = f"{target_dir}/{path.rsplit('/', 1)[-1]}"
        self.fs.move(path, target)
        return target

    def verify(self, min_temp_age_s: float = 600.0) -> list[dict]:
        """Problems of the store's files: unreadable or foreign Parquet, transitions without
        their episodes file, seeds stored twice, temporary files left by a crashed writer.
        Each problem names the file, what is wrong, and what repair() does about it."""
        problems = []
        for table, schema in (("episodes", EPISODES_SCHEMA), ("transitions", TRANSITIONS_SCHEMA)):
            for path in sorted(self.part_files(table).values()):
                issue = self._check_file(path, schema)
                if issue:
                    problems.append({"file": path, "problem": issue, "repair": "move aside"})
            selector = pafs.FileSelector(f"{self.root}/{table}", allow_not_found=True)
            for info in self.fs.get_file_info(selector):
                if Path(info.path).name.startswith(".tmp-"):
                    age = time.time() - info.mtime.timestamp() if info.mtime else float("inf")
                    problems.append(
                        {
                            "file": info.path,
                            "problem": f"temporary file of an unfinished write, {age:.0f} s old",
                            "repair": "move aside" if age >= min_temp_age_s else "none: a writer may still be running",
                        }
                    )
        damaged = {p["file"] for p in problems}
        committed = {part for part, path in self.part_files("episodes").items() if path not in damaged}
        for part, path in sorted(self.part_files("transitions").items()):
            if part not in committed and path not in damaged:
                problems.append(
                    {"file": path, "problem": "transitions without their episodes file", "repair": "move aside"}
                )
        if not damaged:
            self._refresh_keys()
            for seed, sid in sorted(self._shared):
                problems.append(
                    {
                        "file": f"{self.root}/episodes",
                        "problem": f"seed {seed} (settings {sid}) is in {len(self._keys[(seed, sid)])} parts; "
                        "readers use one",
                        "repair": "none: run evodemo demos compact",
                    }
                )
        return problems

    def repair(self, problems: list[dict] | None = None) -> list[tuple[str, str]]:
        """Move the files verify() marks 'move aside' into STORE/_quarantine/; returns (from, to)."""
        problems = self.verify() if problems is None else problems
        moved = []
        with self._commit_lock():
            for problem in problems:
                if problem["repair"] == "move aside":
                    moved.append((problem["file"], self._move_aside(problem["file"], "_quarantine")))
        self._forget_keys()
        return moved

    def compact(self, rows_per_file: int = 250_000) -> dict:
        """Rewrite all parts as few large ones (seeds stored twice kept once); the old files go
        to STORE/_compacted/. Each old file is read once. Safe to interrupt: readers use the old
        parts until they are moved."""
        with self._commit_lock():
            episodes_files = self.part_files("episodes")
            transitions_files = self.part_files("transitions")
            old_files = sorted(episodes_files.values()) + sorted(transitions_files.values())
            hidden = self._losers()
            batches, current, size = [], [], 0
            for part in sorted(episodes_files):
                current.append(part)
                path = transitions_files.get(part)
                if path is not None:
                    with self.fs.open_input_file(path) as handle:
                        size += pq.ParquetFile(handle).metadata.num_rows
                if size >= rows_per_file:
                    batches.append(current)
                    current, size = [], 0
            if current:
                batches.append(current)
            for batch in batches:
                part_id = self.new_part_id()
                for table_name, schema, files in (
                    ("transitions", TRANSITIONS_SCHEMA, transitions_files),
                    ("episodes", EPISODES_SCHEMA, episodes_files),
                ):
                    paths = [files[p] for p in batch if p in files]
                    if not paths:
                        continue
                    dataset = ds.dataset(paths, schema=schema, format="parquet", filesystem=self.fs)
                    rows = dataset.to_table(filter=None if hidden is None else ~hidden)
                    if rows.num_rows == 0:
                        continue
                    rows = rows.set_column(
                        rows.schema.get_field_index("part_id"), "part_id", pa.array([part_id] * rows.num_rows)
                    )
                    # Rows in seed order, in row groups of about 100 episodes: a query for some
                    # seeds then reads only the row groups whose seed range can hold them.
                    order = [("seed", "ascending"), ("step", "ascending")] if table_name == "transitions" else "seed"
                    self._write_table_atomic(
                        rows.sort_by(order),
                        f"{self.root}/{table_name}/part-{part_id}.parquet",
                        row_group_size=COMPACT_ROW_GROUP_ROWS,
                    )
            for path in old_files:
                self._move_aside(path, "_compacted")
            self._forget_keys()
        after = len(self.part_files("episodes")) + len(self.part_files("transitions"))
        return {"files_before": len(old_files), "files_after": after}


def seed_filter(seeds) -> pc.Expression:
    """Rows of the given scenario seeds. The range bounds are redundant with the set, but they
    let Parquet readers skip row groups by their seed statistics, which a set alone does not."""
    chosen = sorted({int(s) for s in seeds})
    expression = pc.field("seed").isin(pa.array(chosen, pa.int64()))
    if not chosen:
        return expression
    return (pc.field("seed") >= chosen[0]) & (pc.field("seed") <= chosen[-1]) & expression


def _matrix(column: pa.ChunkedArray) -> np.ndarray:
    """A list<float32> column of fixed length 33 as an (n, 33) float32 array."""
    flat = pc.list_flatten(column).to_numpy(zero_copy_only=False)
    return flat.reshape(-1, OBS_SIZE).astype(np.float32, copy=False)
