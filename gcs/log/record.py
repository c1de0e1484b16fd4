"""Typed log records: one frozen dataclass per message shape, its JSON schema made from it.

Every topic of every log (ground station, vehicle, link emulator) is written as an instance
of a :class:`LogRecord` subclass. The dataclass is the only place a shape is written down:
:func:`json_schema` turns its fields into the jsonschema stored in the MCAP file (so Foxglove
and ``gcs log check`` know every field), and :func:`encode` turns an instance into strict
JSON on the log's writer thread, off the control loop.

Field types map to JSON as: ``int`` -> integer, ``float`` -> number, ``bool`` -> boolean,
``str`` -> string, ``X | None`` -> X or null, ``tuple[X, ...]`` / ``list[X]`` -> array of
X, ``dict[str, X]`` -> object of X, ``Literal[...]`` -> enum, and a :class:`LogRecord` ->
its object schema. JSON has no NaN: non-finite numbers are written as null, so a field that
can carry one is declared ``float | None``. Any other field type is refused when the schema
is made, with the field named.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, ClassVar, Literal, TypeVar, get_args, get_origin, get_type_hints

import numpy as np
import orjson

JsonSchema = dict[str, Any]

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

R = TypeVar("R", bound="LogRecord")


class LogRecord:
    """Base of the record types (each a ``@dataclass(frozen=True, slots=True)``).

    ``SCHEMA`` names the schema in the log (``gcs.SensorPacket``); the first line of the
    class docstring is its title. A field can also be read by name, ``record["stamp"]``, as
    the decoded JSON of a logged message is: code that reads both reads them alike.
    """

    __slots__ = ()
    SCHEMA: ClassVar[str]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if not isinstance(cls.__dict__.get("SCHEMA"), str):
            raise TypeError(f"{cls.__name__}: a log record names its schema (SCHEMA = '...')")

    def __getitem__(self, name: str) -> Any:
        if name not in _field_names(type(self)):
            raise KeyError(name)
        return getattr(self, name)


def fields_of(cls: type[LogRecord]) -> tuple[str, ...]:
    """The field names of a record type, in order."""
    return _field_names(cls)


# Per-type memos (functools.cache would do, but mypy does not see a class as Hashable);
# two threads filling one at once compute the same value twice, harmlessly.
_NAMES: dict[type, tuple[str, ...]] = {}
_HINTS: dict[type, dict[str, Any]] = {}
_SCHEMAS: dict[type, JsonSchema] = {}


def _field_names(cls: type[LogRecord]) -> tuple[str, ...]:
    names = _NAMES.get(cls)
    if names is None:
        fields = dataclasses.fields(cls)  # type: ignore[arg-type]
        names = _NAMES[cls] = tuple(f.name for f in fields)
    return names


def as_dict(record: LogRecord) -> dict[str, Any]:
    """The record as plain JSON-ready values (nested records as dicts, non-finite numbers
    as None)."""
    return {name: _plain(getattr(record, name)) for name in _field_names(type(record))}


def _plain(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, LogRecord):
        return as_dict(value)
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return _plain(value.item())
    raise TypeError(f"cannot log a value of type {type(value).__name__}")


def encode(record: LogRecord) -> bytes:
    """Strict JSON of a record (no NaN literals: non-finite numbers become null).

    orjson writes a record (a dataclass) directly, non-finite numbers as null, in about a
    fifth of the standard encoder's time: at 100 Hz the log encodes 7 records per vehicle
    and sample. What it refuses (a value of no JSON type, an integer beyond 64 bits) goes
    the standard way, which encodes it or says why not.
    """
    try:
        return orjson.dumps(record, option=orjson.OPT_SERIALIZE_NUMPY)
    except TypeError:  # orjson.JSONEncodeError is a TypeError
        pass
    try:  # the C encoder walks the fields; most records hold no non-finite number
        text = json.dumps(record, default=_json_value, allow_nan=False, separators=(",", ":"))
    except ValueError:
        text = json.dumps(as_dict(record), allow_nan=False, separators=(",", ":"))
    return text.encode()


def _json_value(value: Any) -> Any:
    """What the JSON encoder writes for a value it does not know."""
    if isinstance(value, LogRecord):
        return {name: getattr(value, name) for name in _field_names(type(value))}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return dict(value)
    raise TypeError(f"cannot log a value of type {type(value).__name__}")


def decode(cls: type[R], data: Mapping[str, Any]) -> R:
    """A record back from its JSON object (arrays as tuples or lists as declared, nested
    records rebuilt, integers in float fields as floats).

    Raises
    ------
    ValueError
        When ``data`` lacks a field of ``cls``.
    """
    hints = _hints(cls)
    values = {}
    for name in _field_names(cls):
        if name not in data:
            raise ValueError(f"{cls.__name__}: the data has no field {name!r}")
        values[name] = _typed(hints[name], data[name])
    return cls(**values)


def _typed(hint: Any, value: Any) -> Any:
    if value is None:
        return None
    origin = get_origin(hint)
    if origin in (types.UnionType, typing.Union):
        inner = [a for a in get_args(hint) if a is not type(None)]
        return _typed(inner[0], value)  # json_schema allows 'X | None' only
    if isinstance(hint, type) and issubclass(hint, LogRecord):
        return decode(hint, value)
    if origin in (tuple, list):
        item = get_args(hint)[0]
        seq = [_typed(item, v) for v in value]
        return tuple(seq) if origin is tuple else seq
    if origin is dict:
        item = get_args(hint)[1]
        return {k: _typed(item, v) for k, v in value.items()}
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _hints(cls: type[LogRecord]) -> dict[str, Any]:
    hints = _HINTS.get(cls)
    if hints is None:
        hints = _HINTS[cls] = get_type_hints(cls)
    return hints


def json_schema(cls: type[LogRecord]) -> JsonSchema:
    """The jsonschema (draft 2020-12) of a record type, from its field types.

    Raises
    ------
    TypeError
        When a field's type has no JSON form (the message names the field).
    """
    return copy.deepcopy(_schema(cls))  # a caller may change its copy, never the cached one


def _schema(cls: type[LogRecord]) -> JsonSchema:
    schema = _SCHEMAS.get(cls)
    if schema is None:
        schema = _SCHEMAS[cls] = {"$schema": SCHEMA_DIALECT, **_object_schema(cls)}
    return schema


def _object_schema(cls: type[LogRecord]) -> JsonSchema:
    hints = _hints(cls)
    names = _field_names(cls)
    title = (cls.__doc__ or cls.__name__).strip().splitlines()[0].strip()
    return {
        "title": title,
        "type": "object",
        "properties": {name: _type_schema(hints[name], f"{cls.__name__}.{name}") for name in names},
        "required": list(names),
    }


def _type_schema(hint: Any, where: str) -> JsonSchema:
    origin = get_origin(hint)
    if hint is bool:
        return {"type": "boolean"}
    if hint is int:
        return {"type": "integer"}
    if hint is float:
        return {"type": "number"}
    if hint is str:
        return {"type": "string"}
    if hint is Any:
        return {}
    if isinstance(hint, type) and issubclass(hint, LogRecord):
        return _object_schema(hint)
    if origin is Literal:
        return {"enum": list(get_args(hint))}
    if origin in (types.UnionType, typing.Union):
        args = get_args(hint)
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1 or len(args) != 2:
            raise TypeError(f"{where}: only 'X | None' unions can be logged, not {hint!r}")
        schema = _type_schema(inner[0], where)
        if isinstance(schema.get("type"), str):
            return {**schema, "type": [schema["type"], "null"]}
        if "enum" in schema:
            return {**schema, "enum": [*schema["enum"], None]}
        return {"anyOf": [schema, {"type": "null"}]}
    if origin in (tuple, list):
        args = get_args(hint)
        if not args or (origin is tuple and not (len(args) == 2 and args[1] is Ellipsis)):
            raise TypeError(f"{where}: arrays are logged as tuple[X, ...] or list[X], not {hint!r}")
        return {"type": "array", "items": _type_schema(args[0], where)}
    if origin is dict:
        args = get_args(hint)
        if not args or args[0] is not str:
            raise TypeError(f"{where}: objects are logged as dict[str, X], not {hint!r}")
        return {"type": "object", "additionalProperties": _type_schema(args[1], where)}
    raise TypeError(f"{where}: no JSON type for {hint!r}")
