"""The demonstration store: two Parquet tables in a directory any pyarrow filesystem opens.

    STORE/_store.json                     format and schema version
    STORE/episodes/part-<id>.parquet      one row per (scenario seed, demonstration settings)
    STORE/transitions/part-<id>.parquet   one row per step of the accepted demonstrations

A part is written as a transitions file, then an episodes file with the same <id>: the
episodes file is the commit, and a transitions file without its episodes file (a crash between
the two) is ignored by readers. Every file appears whole or not at all: on a local disk it is
written under a temporary name starting with '.' (which pyarrow, pandas, DuckDB and Ray Data
skip) and renamed; on an object store (S3, GCS) the complete file is uploaded under its final
key, and an object only appears when its upload completes.

Commits on a local store take a file lock and skip seeds another writer stored meanwhile, so two
sweeps never store a seed twice. Object stores have no lock: two sweeps at once may both store a
seed; readers then read it from its earliest part, `maintenance.verify(store)` reports it and
`maintenance.compact(store)` keeps one copy.

    schema.py       the Arrow schemas of the two tables
    files.py        locations (path or URI), publishing files whole
    demo_store.py   DemoStore (snapshot reads, commits) and ResultsStore
    maintenance.py  verify, repair, compact: functions of a DemoStore, built on its public
                    snapshot(), commit_lock(), open_part(), check_file() and forget()
"""

from orchestrator.store.demo_store import DemoStore, Part, ResultsStore, episode_filter, seed_filter
from orchestrator.store.files import Location, ParquetDirectory, StoreError
from orchestrator.store.maintenance import COMPACT_ROW_GROUP_ROWS
from orchestrator.store.schema import EPISODES_SCHEMA, FORMAT, OBS_SIZE, SCHEMA_VERSION, TRANSITIONS_SCHEMA

__all__ = [
    "COMPACT_ROW_GROUP_ROWS",
    "EPISODES_SCHEMA",
    "FORMAT",
    "OBS_SIZE",
    "SCHEMA_VERSION",
    "TRANSITIONS_SCHEMA",
    "DemoStore",
    "Location",
    "ParquetDirectory",
    "Part",
    "ResultsStore",
    "StoreError",
    "episode_filter",
    "seed_filter",
]
