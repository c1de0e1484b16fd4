"""Record types: the schema made from the fields, strict JSON, and the way back."""

from __future__ import annotations

import json
import math
import types
import typing
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, get_args, get_origin, get_type_hints

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.log.record import LogRecord, as_dict, decode, encode, fields_of, json_schema

# --------------------------------------------------------------------------- strategies


def values_of(hint: Any, nonfinite: bool = False) -> st.SearchStrategy[Any]:
    """Values of a field type. Floats are finite unless ``nonfinite`` and the field may be
    null (``float | None``): non-finite numbers are logged as null."""
    origin = get_origin(hint)
    if hint is bool:
        return st.booleans()
    if hint is int:
        return st.integers(min_value=-(2**63), max_value=2**63)
    if hint is float:
        return st.floats(allow_nan=False, allow_infinity=False)
    if hint is str:
        return st.text(max_size=12)
    if origin is Literal:
        return st.sampled_from(get_args(hint))
    if origin in (types.UnionType, typing.Union):
        (inner,) = (a for a in get_args(hint) if a is not type(None))
        if inner is float and nonfinite:
            return st.none() | st.floats()
        return st.none() | values_of(inner, nonfinite)
    if origin is tuple:
        return st.lists(values_of(get_args(hint)[0], nonfinite), max_size=4).map(tuple)
    if origin is list:
        return st.lists(values_of(get_args(hint)[0], nonfinite), max_size=4)
    if origin is dict:
        return st.dictionaries(
            st.text(max_size=6), values_of(get_args(hint)[1], nonfinite), max_size=3
        )
    if isinstance(hint, type) and issubclass(hint, LogRecord):
        return records_of(hint, nonfinite)
    raise AssertionError(f"no strategy for {hint!r}")


def records_of(cls: type[LogRecord], nonfinite: bool = False) -> st.SearchStrategy[LogRecord]:
    hints = get_type_hints(cls)
    return st.builds(cls, **{name: values_of(hints[name], nonfinite) for name in fields_of(cls)})


def without_nonfinite(value: Any) -> Any:
    """What a value reads as after the log: non-finite numbers are None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, tuple):
        return tuple(without_nonfinite(v) for v in value)
    if isinstance(value, list):
        return [without_nonfinite(v) for v in value]
    if isinstance(value, dict):
        return {k: without_nonfinite(v) for k, v in value.items()}
    if isinstance(value, LogRecord):
        return type(value)(
            **{n: without_nonfinite(getattr(value, n)) for n in fields_of(type(value))}
        )
    return value


def assert_round_trip(record: LogRecord) -> None:
    """Encodes to strict JSON that its type's schema accepts, and decodes back equal (after
    non-finite numbers became None)."""

    def no_literal(name: str) -> None:
        raise AssertionError(f"{name} is not JSON")

    loaded = json.loads(encode(record), parse_constant=no_literal)
    schema = json_schema(type(record))
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.Draft202012Validator(schema).validate(loaded)
    assert decode(type(record), loaded) == without_nonfinite(record)


# --------------------------------------------------------------------------- every field type


@dataclass(frozen=True, slots=True)
class Inner(LogRecord):
    """A nested record"""

    SCHEMA: ClassVar[str] = "test.Inner"
    count: int
    level: float | None


@dataclass(frozen=True, slots=True)
class Every(LogRecord):
    """Every kind of field
    (only the first line is the title)"""

    SCHEMA: ClassVar[str] = "test.Every"
    flag: bool
    count: int
    value: float
    maybe: float | None
    name: str
    label: str | None
    kind: Literal["new", "old"]
    kind_or_none: Literal["a", "b"] | None
    values: tuple[float | None, ...]
    rows: tuple[tuple[int, ...], ...]
    names: list[str]
    by_reason: dict[str, int]
    inner: Inner
    inner_or_none: Inner | None
    rows_or_none: tuple[int, ...] | None


def test_schema_of_every_field_type() -> None:
    schema = json_schema(Every)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["title"] == "Every kind of field"
    assert schema["required"] == list(fields_of(Every))
    p = schema["properties"]
    assert p["flag"] == {"type": "boolean"}
    assert p["maybe"] == {"type": ["number", "null"]}
    assert p["kind"] == {"enum": ["new", "old"]}
    assert p["kind_or_none"] == {"enum": ["a", "b", None]}
    assert p["values"] == {"type": "array", "items": {"type": ["number", "null"]}}
    assert p["by_reason"] == {"type": "object", "additionalProperties": {"type": "integer"}}
    assert p["inner"]["title"] == "A nested record" and "$schema" not in p["inner"]
    assert p["inner_or_none"]["type"] == ["object", "null"]
    assert p["rows_or_none"]["type"] == ["array", "null"]


@settings(max_examples=200, deadline=None)
@given(records_of(Every))
def test_every_field_type_round_trips(record: Every) -> None:
    assert_round_trip(record)


@settings(max_examples=200, deadline=None)
@given(records_of(Every, nonfinite=True))
def test_nonfinite_numbers_are_null_where_null_is_allowed(record: Every) -> None:
    assert_round_trip(record)


def test_nonfinite_in_a_plain_float_field_is_refused_by_the_schema() -> None:
    """A field that can be non-finite must be declared ``float | None``: a NaN in a plain
    ``float`` field is written as null, which the schema (and ``gcs log check``) refuses."""
    record = Inner(count=1, level=None)
    every = Every(
        flag=True, count=1, value=math.nan, maybe=math.inf, name="x", label=None, kind="new",
        kind_or_none=None, values=(1.0, -math.inf, None), rows=((1, 2), ()), names=["a"],
        by_reason={"loss": 3}, inner=record, inner_or_none=None, rows_or_none=None,
    )  # fmt: skip
    loaded = json.loads(encode(every))
    assert loaded["value"] is None and loaded["maybe"] is None
    assert loaded["values"] == [1.0, None, None]
    errors = list(jsonschema.Draft202012Validator(json_schema(Every)).iter_errors(loaded))
    assert [list(e.absolute_path) for e in errors] == [["value"]]


def test_numpy_values_are_written_as_plain_json() -> None:
    every = Every(
        flag=np.bool_(True), count=np.int64(3), value=np.float64(0.5), maybe=np.float64(np.nan),
        name="x", label=None, kind="old", kind_or_none="a", values=np.array([1.0, np.inf]),
        rows=((np.int32(1),),), names=[], by_reason={}, inner=Inner(np.int16(2), None),
        inner_or_none=Inner(0, 1.0), rows_or_none=(),
    )  # type: ignore[arg-type]  # fmt: skip
    loaded = json.loads(encode(every))
    jsonschema.Draft202012Validator(json_schema(Every)).validate(loaded)
    assert loaded["flag"] is True and loaded["count"] == 3 and loaded["maybe"] is None
    assert loaded["values"] == [1.0, None] and loaded["rows"] == [[1]]
    assert loaded["inner"] == {"count": 2, "level": None}


def test_decode_types_values_as_declared() -> None:
    data = {"count": 1, "level": 2}  # JSON writes 2.0 as 2 in some writers
    got = decode(Inner, data)
    assert got == Inner(1, 2.0) and isinstance(got.level, float)
    with pytest.raises(ValueError, match="Inner: the data has no field 'level'"):
        decode(Inner, {"count": 1})


def test_fields_read_by_name_like_the_logged_json() -> None:
    record = Inner(count=4, level=None)
    assert record["count"] == 4 and record["level"] is None
    assert record["count"] == json.loads(encode(record))["count"]
    assert as_dict(record) == {"count": 4, "level": None}
    with pytest.raises(KeyError):
        record["SCHEMA"]
    with pytest.raises(KeyError):
        record["missing"]


def test_the_schema_given_out_is_a_copy() -> None:
    json_schema(Inner)["properties"]["count"]["type"] = "string"
    assert json_schema(Inner)["properties"]["count"] == {"type": "integer"}


# --------------------------------------------------------------------------- refused types


@dataclass(frozen=True, slots=True)
class WithSet(LogRecord):
    SCHEMA: ClassVar[str] = "test.WithSet"
    tags: set[int]


@dataclass(frozen=True, slots=True)
class WithPair(LogRecord):
    SCHEMA: ClassVar[str] = "test.WithPair"
    pair: tuple[int, int]


@dataclass(frozen=True, slots=True)
class WithUnion(LogRecord):
    SCHEMA: ClassVar[str] = "test.WithUnion"
    value: int | str


@dataclass(frozen=True, slots=True)
class WithIntKeys(LogRecord):
    SCHEMA: ClassVar[str] = "test.WithIntKeys"
    table: dict[int, int]


@dataclass(frozen=True, slots=True)
class WithArray(LogRecord):
    SCHEMA: ClassVar[str] = "test.WithArray"
    ok: int
    samples: np.ndarray  # type: ignore[type-arg]


@dataclass(frozen=True, slots=True)
class WithBadNested(LogRecord):
    SCHEMA: ClassVar[str] = "test.WithBadNested"
    inner: WithSet | None


@pytest.mark.parametrize(
    ("cls", "where"),
    [
        (WithSet, "WithSet.tags"),
        (WithPair, "WithPair.pair"),
        (WithUnion, "WithUnion.value"),
        (WithIntKeys, "WithIntKeys.table"),
        (WithArray, "WithArray.samples"),
        (WithBadNested, "WithSet.tags"),
    ],
)
def test_unsupported_field_types_fail_at_schema_time_naming_the_field(
    cls: type[LogRecord], where: str
) -> None:
    with pytest.raises(TypeError, match=rf"^{where}: "):
        json_schema(cls)


def test_a_record_type_names_its_schema() -> None:
    with pytest.raises(TypeError, match="Nameless: a log record names its schema"):

        @dataclass(frozen=True, slots=True)
        class Nameless(LogRecord):
            value: int


def test_a_value_of_no_json_type_is_refused_when_encoded() -> None:
    with pytest.raises(TypeError, match="cannot log a value of type object"):
        encode(Inner(count=object(), level=None))  # type: ignore[arg-type]


# --------------------------------------------------------------------------- the product's records


def product_record_types() -> list[type[LogRecord]]:
    """Every record type the product defines (those nested in others too)."""
    import gcs.log.stats
    import gcs.station.records
    import sim_vehicle.records

    found = []
    for module in (gcs.log.stats, gcs.station.records, sim_vehicle.records):
        for value in vars(module).values():
            if (
                isinstance(value, type)
                and issubclass(value, LogRecord)
                and value.__module__ == module.__name__
            ):
                found.append(value)
    return found


PRODUCT_RECORDS = product_record_types()


def test_the_product_has_its_record_types() -> None:
    names = {cls.SCHEMA for cls in PRODUCT_RECORDS}
    assert len(names) == len(PRODUCT_RECORDS) == 27  # one schema name per type
    assert {"gcs.SensorPacket", "gcs.LinkStats", "gcs.LogStats", "truth.State"} <= names
    assert {"link.Decision", "link.Info", "link.RunStats", "link.DirectionStats"} <= names


@pytest.mark.parametrize("cls", PRODUCT_RECORDS, ids=lambda cls: cls.SCHEMA)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_every_product_record_round_trips(cls: type[LogRecord], data: st.DataObject) -> None:
    assert_round_trip(data.draw(records_of(cls)))


@pytest.mark.parametrize("cls", PRODUCT_RECORDS, ids=lambda cls: cls.SCHEMA)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_every_product_record_writes_nonfinite_as_null(
    cls: type[LogRecord], data: st.DataObject
) -> None:
    assert_round_trip(data.draw(records_of(cls, nonfinite=True)))


@pytest.mark.parametrize("cls", PRODUCT_RECORDS, ids=lambda cls: cls.SCHEMA)
def test_every_product_schema_is_a_valid_draft_2020_12_schema(cls: type[LogRecord]) -> None:
    schema = json_schema(cls)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["required"] == list(schema["properties"]) == list(fields_of(cls))
    assert schema["title"] and schema["title"] != cls.__name__  # a title of its own
