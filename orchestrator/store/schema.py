"""The Arrow schemas of the demonstration store's two tables and the marker naming its format."""

from __future__ import annotations

import pyarrow as pa

from envs.params import OBS_SIZE

FORMAT = "evodemo-demo-store"
"""The `format` of a store's `_store.json`: what says a directory is a demonstration store."""
SCHEMA_VERSION = 1
"""The version of the tables' schemas, in `_store.json`; a store of another version is refused."""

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
"""The Arrow schema of the `episodes` table: one row per scenario seed and demonstration settings."""
# obs and next_obs hold OBS_SIZE floats per row (a list column, so plain readers need no extension type).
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
"""The Arrow schema of the `transitions` table: one row per step of an accepted demonstration."""
TABLE_SCHEMAS = {"episodes": EPISODES_SCHEMA, "transitions": TRANSITIONS_SCHEMA}

__all__ = ["EPISODES_SCHEMA", "FORMAT", "OBS_SIZE", "SCHEMA_VERSION", "TABLE_SCHEMAS", "TRANSITIONS_SCHEMA"]


def schema_mismatch(found: pa.Schema, expected: pa.Schema) -> str | None:
    """How the columns of a file differ from those of its table, in words; None when they match."""
    if found.equals(expected, check_metadata=False):
        return None
    types = {}
    for field in found:
        types.setdefault(field.name, field.type)
    details = []
    missing = [name for name in expected.names if name not in types]
    if missing:
        details.append("missing " + ", ".join(missing))
    unexpected = [name for name in types if name not in expected.names]
    if unexpected:
        details.append("unexpected " + ", ".join(unexpected))
    details += [
        f"{field.name} is {types[field.name]}, not {field.type}"
        for field in expected
        if field.name in types and not types[field.name].equals(field.type)
    ]
    if not details:
        details.append("the same columns in another order, repeated or with other nullability")
    return f"its columns do not match the store schema ({'; '.join(details)})"
