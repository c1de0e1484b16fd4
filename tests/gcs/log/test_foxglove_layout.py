"""docs/foxglove-layout.json plots fields that are logged: every message path names a topic
and a field of its record type."""

from __future__ import annotations

import json
import re
import types
import typing
from typing import Any, get_args, get_origin, get_type_hints

import pytest

from gcs.log.record import LogRecord, fields_of
from gcs.station.records import record_type_of as station_record_type
from sim_vehicle.records import record_type_of as simulation_record_type
from tests.helpers import PROJECT_ROOT

LAYOUT = PROJECT_ROOT / "docs" / "foxglove-layout.json"
#: topic.field.field[index] (Foxglove message paths without filters)
PATH = re.compile(r"^(/[\w/]+)((?:\.\w+(?:\[\d+\])?)*)$")


def layout_paths() -> list[str]:
    layout = json.loads(LAYOUT.read_text())
    paths = []
    for panel_id, config in layout["configById"].items():
        paths += [p["value"] for p in config.get("paths", [])]
        if "topicPath" in config:
            paths.append(config["topicPath"])
        assert panel_id in json.dumps(layout["layout"]), f"{panel_id} is not in the layout"
    return paths


def record_type(topic: str) -> type[LogRecord] | None:
    """Ground-station topics of any vehicle (``/vN/...``), the vehicle's and the emulator's."""
    if re.match(r"^/v\d+/", topic):
        return station_record_type(topic)
    return simulation_record_type(topic)


def unwrap(hint: Any) -> Any:
    """``X`` of ``X | None``."""
    if get_origin(hint) in (types.UnionType, typing.Union):
        (inner,) = (a for a in get_args(hint) if a is not type(None))
        return inner
    return hint


def check_field_path(cls: type[LogRecord], field_path: str) -> None:
    hint: Any = cls
    for part in filter(None, field_path.split(".")):
        name, indexed, _ = part.partition("[")
        assert isinstance(hint, type) and issubclass(hint, LogRecord), f"{part}: not a record"
        assert name in fields_of(hint), f"{hint.__name__} has no field {name!r}"
        hint = unwrap(get_type_hints(hint)[name])
        if indexed:
            assert get_origin(hint) in (tuple, list), f"{name} is not an array"
            hint = unwrap(get_args(hint)[0])


PATHS = layout_paths()


def test_the_layout_has_its_panels() -> None:
    assert len(PATHS) > 15
    assert "/truth/state.angle2_rad" in PATHS and "/v1/estimator.estimate[2]" in PATHS


@pytest.mark.parametrize("path", PATHS)
def test_every_path_names_a_logged_topic_and_field(path: str) -> None:
    match = PATH.match(path)
    assert match, f"{path}: not a topic and field path"
    topic, field_path = match.groups()
    cls = record_type(topic)
    assert cls is not None, f"{path}: no record type carries {topic}"
    check_field_path(cls, field_path)


@pytest.mark.parametrize(
    "path",
    [
        "/v1/reference.output",
        "/v1/estimator.finite[0]",
        "/truth/nothing.x",
        "/v1/gains.gain_modes.x",
    ],
)
def test_a_path_that_is_not_logged_is_found(path: str) -> None:
    with pytest.raises(AssertionError):
        test_every_path_names_a_logged_topic_and_field(path)


def topic_table_rows() -> list[tuple[list[str], list[str]]]:
    """(topics, fields) of each row of the topic table in docs/foxglove.md."""
    rows = []
    for line in (PROJECT_ROOT / "docs" / "foxglove.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0].startswith("`/"):
            topics = re.findall(r"`([^`]+)`", cells[0])
            rows.append(
                ([t.replace("/V/", "/v1/") for t in topics], re.findall(r"`(\w+)`", cells[2]))
            )
    return rows


def test_the_topic_table_of_the_docs_names_fields_of_the_records() -> None:
    rows = topic_table_rows()
    assert len(rows) == 18
    for topics, fields in rows:
        for topic in topics:
            cls = record_type(topic)
            assert cls is not None, topic
            assert set(fields) <= set(fields_of(cls)), (topic, set(fields) - set(fields_of(cls)))
