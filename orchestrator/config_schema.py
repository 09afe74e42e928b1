"""A JSON Schema of the experiment config, derived from the settings dataclasses the loader builds.

Types come from the fields' annotations (read as `config._convert` reads them), defaults from
the dataclasses, descriptions from the docstring under each field, and bounds from the checks
every `__post_init__` makes unconditionally with the helpers of `envs.settings` (`at_least`,
`at_most`, `within`, ...). A check that depends on other fields or sits under a condition is
left to the loader. Nothing is required and no unknown key is allowed, so the schema accepts
the partial files that are merged onto each other and catches a misspelt key in any of them.
"""

from __future__ import annotations

import ast
import copy
import dataclasses
import functools
import inspect
import math
import textwrap
import types
import typing

from envs import settings
from orchestrator.config import ExperimentConfig, Seeds, to_plain
from orchestrator.seeds import MAX_SEED
from orchestrator.tuning import DISTRIBUTIONS
from workloads.learners import registry
from workloads.learners.shared.train_settings import MAX_RUNS, TrainSettings

SCHEMA_DIALECT = "http://json-schema.org/draft-07/schema#"
"""Draft 7: the dialect YAML editors (yaml-language-server) and the jsonschema package all read."""
_SEED_PART = r"\s*[0-9]+\s*(-\s*[0-9]+\s*)?"


def config_schema() -> dict:
    """The JSON Schema (draft 7) of one config file: ExperimentConfig's fields, the train
    section's learner sections as the registry declares them, `learners` keyed by learner
    name, and `tune.space` as `evodemo tune` reads it."""
    schema = {
        "$schema": SCHEMA_DIALECT,
        "title": "evodemo experiment config",
        **dataclass_schema(ExperimentConfig),
    }
    schema["description"] += (
        " A file may set any part of it: files given together are merged, later ones winning key by key."
    )
    fields = schema["properties"]
    fields["learners"]["propertyNames"] = {"enum": registry.names()}
    fields["learners"]["additionalProperties"] = {"type": "integer", "minimum": 1, "maximum": MAX_RUNS}
    fields["tune"]["properties"]["space"]["additionalProperties"] = copy.deepcopy(_SEARCHED_PARAMETER)
    return schema


def dataclass_schema(cls: type) -> dict:
    """An object schema of settings dataclass `cls`: one property per field (a TrainSettings
    gets one per registered learner section instead of `sections`), no unknown keys."""
    docs = field_docs(cls)
    bounds = field_bounds(cls)
    hints = typing.get_type_hints(cls)
    properties = {}
    for spec in dataclasses.fields(cls):
        if cls is TrainSettings and spec.name == "sections":
            continue
        schema = type_schema(hints[spec.name])
        schema.update(copy.deepcopy(bounds.get(spec.name, {})))
        if spec.name in docs:
            schema["description"] = docs[spec.name]
        default = _default(spec)
        if default is not dataclasses.MISSING:
            schema["default"] = default
        properties[spec.name] = schema
    if cls is TrainSettings:
        for name, section in registry.settings_sections().items():
            properties[name] = dataclass_schema(section)
    schema = {"type": "object", "properties": properties, "additionalProperties": False}
    summary = _summary(cls)
    return {"description": summary, **schema} if summary else schema


def type_schema(hint) -> dict:
    """The schema of a value the loader converts to `hint`; TypeError for a type it has no loader for."""
    origin = typing.get_origin(hint)
    if hint is Seeds:
        return copy.deepcopy(SEEDS_SCHEMA)
    if dataclasses.is_dataclass(hint):
        return dataclass_schema(hint)
    if origin in (typing.Union, types.UnionType):
        options = [h for h in typing.get_args(hint) if h is not type(None)]
        # The loader converts to the first type that is not None.
        first = type_schema(options[0])
        if len(options) == len(typing.get_args(hint)):
            return first
        return {"anyOf": [first, {"type": "null"}]}
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": type_schema(args[0])}
        if len(set(args)) == 1:
            return {"type": "array", "items": type_schema(args[0]), "minItems": len(args), "maxItems": len(args)}
        return {
            "type": "array",
            "items": [type_schema(a) for a in args],
            "additionalItems": False,
            "minItems": len(args),
        }
    if origin is dict:
        _, value_type = typing.get_args(hint)
        return {"type": "object", "additionalProperties": type_schema(value_type)}
    simple = {bool: "boolean", int: "integer", float: "number", str: "string"}
    if hint in simple:
        return {"type": simple[hint]}
    if hint is typing.Any:
        return {}
    raise TypeError(f"no schema for type {getattr(hint, '__name__', hint)}")


SEEDS_SCHEMA = {
    "anyOf": [
        {"type": "string", "pattern": f"^{_SEED_PART}(,{_SEED_PART})*$"},
        {"type": "integer", "minimum": 0, "maximum": MAX_SEED},
        {
            "type": "array",
            "minItems": 1,
            "items": {
                "anyOf": [
                    {"type": "string", "pattern": f"^{_SEED_PART}$"},
                    {"type": "integer", "minimum": 0, "maximum": MAX_SEED},
                ]
            },
        },
    ],
    "examples": ["10108-10347", "1,5,9-12"],
}
"""A seed set: text of seeds and inclusive ranges ('1,5,9-12'), one seed, or a list of seeds and ranges."""

_SEARCHED_PARAMETER = {
    "type": "object",
    "description": "A searched parameter: a distribution with low and high, or categorical with choices.",
    "properties": {
        "distribution": {"enum": list(DISTRIBUTIONS)},
        "low": {"type": "number"},
        "high": {"type": "number"},
        "choices": {"type": "array", "minItems": 1},
    },
    "required": ["distribution"],
    "additionalProperties": False,
    "if": {"properties": {"distribution": {"const": "categorical"}}},
    "then": {"required": ["choices"]},
    "else": {"required": ["low", "high"]},
}
"""One entry of tune.space, as `tuning.parse_space` reads it (the loader keeps the space as given)."""


def _default(spec: dataclasses.Field):
    if spec.default is not dataclasses.MISSING:
        value = spec.default
    elif spec.default_factory is not dataclasses.MISSING:
        value = spec.default_factory()
    else:
        return dataclasses.MISSING
    if dataclasses.is_dataclass(value) or isinstance(value, TrainSettings):
        return dataclasses.MISSING  # a section's defaults are its fields' defaults
    return to_plain(value)


def _summary(cls: type) -> str:
    """The first paragraph of a class's own docstring, on one line ('' when it has none)."""
    doc = cls.__dict__.get("__doc__") or ""
    if doc.startswith(f"{cls.__name__}("):  # the signature @dataclass writes when there is no docstring
        return ""
    return " ".join(inspect.cleandoc(doc).split("\n\n")[0].split())


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """Field name -> the docstring written under it in the class body, on one line."""
    docs = {}
    body = _class_node(cls).body
    for statement, following in zip(body, body[1:], strict=False):
        if (
            isinstance(statement, ast.AnnAssign)
            and isinstance(statement.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[statement.target.id] = " ".join(following.value.value.split())
    return docs


@functools.cache
def field_bounds(cls: type) -> dict[str, dict]:
    """Field name -> {minimum, maximum, exclusiveMinimum, enum, maxItems, items} from the checks
    of `__post_init__` that always run: calls of the `envs.settings` helpers that are statements
    of its body, with bounds written as numbers or module constants. A call under an `if` or
    after a `return`, or with a bound computed from the settings, is not taken."""
    method = cls.__dict__.get("__post_init__")
    if method is None:
        return {}
    tree = ast.parse(_source(method))
    function = tree.body[0]
    namespace = vars(inspect.getmodule(cls))
    bounds: dict[str, dict] = {}
    for statement in function.body:
        if any(isinstance(node, ast.Return) for node in ast.walk(statement)):
            break
        call = statement.value if isinstance(statement, ast.Expr) else None
        if not isinstance(call, ast.Call) or not isinstance(call.func, ast.Name):
            continue
        helper = call.func.id
        # Only the checks of envs.settings, on the settings themselves, say what a bound means.
        if namespace.get(helper) is not getattr(settings, helper, _UNKNOWN) or not _is_self(call.args[:1]):
            continue
        args = [_constant(arg, namespace) for arg in call.args]
        if len(args) < 2 or any(arg is _UNKNOWN for arg in args):
            continue
        if helper in ("at_least", "at_most"):
            limit, names = args[1], args[2:]
            key, pick = ("minimum", max) if helper == "at_least" else ("maximum", min)
            for name in names:
                _tighten(bounds.setdefault(name, {}), key, limit, pick)
        elif helper == "positive":
            for name in args[1:]:
                _tighten(bounds.setdefault(name, {}), "minimum", 1, max)
        elif helper == "above_zero":
            for name in args[1:]:
                _tighten(bounds.setdefault(name, {}), "exclusiveMinimum", 0, max)
        elif helper == "probability":
            for name in args[1:]:
                _tighten(bounds.setdefault(name, {}), "minimum", 0, max)
                _tighten(bounds.setdefault(name, {}), "maximum", 1, min)
        elif helper == "within" and len(args) == 4:
            _tighten(bounds.setdefault(args[1], {}), "minimum", args[2], max)
            _tighten(bounds.setdefault(args[1], {}), "maximum", args[3], min)
        elif helper == "one_of" and len(args) == 3 and isinstance(args[2], tuple):
            bounds.setdefault(args[1], {})["enum"] = list(args[2])
        elif helper == "layer_sizes" and len(args) == 4:
            bounds.setdefault(args[1], {}).update(
                maxItems=args[2], items={"type": "integer", "minimum": 1, "maximum": args[3]}
            )
    return {name: found for name, found in bounds.items() if isinstance(name, str)}


_UNKNOWN = object()


def _is_self(nodes: list) -> bool:
    return len(nodes) == 1 and isinstance(nodes[0], ast.Name) and nodes[0].id == "self"


def _constant(node: ast.expr, namespace: dict):
    """The value of `self`, a literal, a negated literal or a module constant; _UNKNOWN otherwise."""
    if isinstance(node, ast.Name):
        if node.id == "self":
            return None
        value = namespace.get(node.id, _UNKNOWN)
        return value if isinstance(value, (int, float, str, tuple)) else _UNKNOWN
    try:
        value = ast.literal_eval(node)
    except (ValueError, TypeError, SyntaxError):
        return _UNKNOWN
    return value if isinstance(value, (int, float, str, tuple)) else _UNKNOWN


def _tighten(bounds: dict, key: str, limit, pick) -> None:
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not math.isfinite(limit):
        return
    bounds[key] = pick(bounds[key], limit) if key in bounds else limit


def _class_node(cls: type) -> ast.ClassDef:
    tree = ast.parse(_source(cls))
    return next(node for node in tree.body if isinstance(node, ast.ClassDef))


def _source(obj) -> str:
    """The dedented source of a class or function; TypeError when Python has none (a class made
    in an interactive session): its docstrings and checks are read from it."""
    try:
        return textwrap.dedent(inspect.getsource(obj))
    except (OSError, TypeError):
        raise TypeError(f"no source code of {obj.__qualname__} to read its field docstrings and checks from") from None
