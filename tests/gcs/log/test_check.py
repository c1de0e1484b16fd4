"""``gcs log check``: every message against the schema in its file, order and counts, and a
note for a topic written by another version."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from mcap.writer import Writer

from gcs.cli.main import main
from gcs.log.check import check_log, schema_difference
from gcs.log.record import json_schema
from gcs.log.stats import LOG_STATS_TOPIC, LogStatsRecord
from gcs.log.writer import McapLog
from gcs.station.records import (
    EchoRecord,
    LoopTimingRecord,
    SupervisorEventRecord,
    record_type_of,
)


def timing(i: int, **changes: Any) -> LoopTimingRecord:
    values: dict[str, Any] = dict(
        tick_sample=i, due_s=0.01 * i, lateness_ms=0.1, processing_ms=0.2, tick_ms=0.15,
        receive_ms=0.05, sensor_packets=1, echoes=1, skipped=0,
    )  # fmt: skip
    return LoopTimingRecord(**{**values, **changes})


def good_log(path: Path, n: int = 200) -> None:
    with McapLog(path) as log:
        for i in range(n):
            log.write("/v1/timing", 10_000 + i, timing(i))
        transition = SupervisorEventRecord(1.0, "transition", "WAITING", "SYNCING", "telemetry")
        log.write("/v1/supervisor/events", 20_000, transition)


def raw_log(
    path: Path,
    topic: str,
    schema_name: str,
    schema: dict[str, Any] | None,
    messages: list[dict[str, Any]],
    written: int | None = None,
) -> None:
    """A finished file written without the product's writer (another version, or damage):
    ``messages`` on ``topic`` (no schema when ``schema`` is None), then ``/log/stats``
    saying ``written`` (by default the true count)."""
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        schema_id = (
            0
            if schema is None
            else w.register_schema(schema_name, "jsonschema", json.dumps(schema).encode())
        )
        channel = w.register_channel(topic, "json", schema_id)
        for i, m in enumerate(messages):
            w.add_message(channel, i, json.dumps(m).encode(), i, sequence=i)
        stats_schema = w.register_schema(
            LogStatsRecord.SCHEMA, "jsonschema", json.dumps(json_schema(LogStatsRecord)).encode()
        )
        stats_channel = w.register_channel(LOG_STATS_TOPIC, "json", stats_schema)
        count = len(messages) + 1 if written is None else written
        stats = {"written": count, "dropped": 0, "queue_capacity": 10}
        w.add_message(stats_channel, 99, json.dumps(stats).encode(), 99, sequence=0)
        w.finish()  # type: ignore[no-untyped-call]


def echo(sample: int) -> dict[str, Any]:
    return {"sample": sample, "age": 0, "stamp": sample, "mode": "fresh", "u_nm": [0.1, 0.2],
            "tick_sample": sample + 1, "history": [0, 1, None, 2], "receive_s": 1.5}  # fmt: skip


def test_a_good_log_passes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "ok.mcap"
    good_log(path)
    result = check_log(path, record_type_of)
    assert result.ok and result.contents.finished and result.other_version == []
    assert result.counts["/v1/timing"] == 200 and result.writer_stats is not None
    assert [t["target"] for t in result.transitions] == ["SYNCING"]
    assert len(result.decoded["/v1/timing"]) == 200
    assert main(["log", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "gcs log check: OK" in out and "/v1/timing" in out
    assert "WAITING -> SYNCING" in out and "note:" not in out


def test_bad_records_and_order_fail(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.mcap"
    with McapLog(path) as log:
        log.write("/v1/timing", 2_000, timing(0))
        log.write("/v1/timing", 1_000, timing(1))  # time goes back
        log.write("/v1/timing", 3_000, timing(2, skipped="many"))  # not what the type says
    result = check_log(path, record_type_of)
    assert result.problems == [
        "topic /v1/timing: log time goes back at message 2 (1000 < 2000)",
        "topic /v1/timing: message 3: skipped: 'many' is not of type 'integer'",
    ]
    assert main(["log", "check", str(path)]) == 1
    out = capsys.readouterr().out
    assert "log time goes back" in out and "skipped" in out and "FAILED (2 problems)" in out


def test_an_unfinished_file_passes_unless_required(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "full.mcap"
    good_log(path, n=5000)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])  # a killed run: footer and summary gone
    assert main(["log", "check", str(cut)]) == 0
    out = capsys.readouterr().out
    assert "UNFINISHED" in out and "gcs log check: OK" in out
    assert main(["log", "check", "--require-finished", str(cut)]) == 1
    assert "file is not finished" in capsys.readouterr().out


def test_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["log", "check", str(tmp_path / "missing.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing.mcap" in err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert main(["log", "check", str(junk)]) == 1
    assert "not a readable MCAP file" in capsys.readouterr().out


def test_messages_are_checked_against_the_schema_in_their_file(tmp_path: Path) -> None:
    """Not against this version's: a message valid for its own schema passes, one that is
    not fails, whatever this version's record says."""
    schema = {"type": "object", "properties": {"x": {"type": "integer"}}, "required": ["x"]}
    path = tmp_path / "own.mcap"
    raw_log(path, "/other/thing", "other.Thing", schema, [{"x": 1}, {"x": "a"}])
    result = check_log(path, record_type_of)
    assert result.problems == ["topic /other/thing: message 2: x: 'a' is not of type 'integer'"]
    assert result.other_version == []  # a topic this version does not know


def test_a_topic_of_another_version_is_noted_not_failed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    old = json_schema(EchoRecord)
    old["required"] = [k for k in old["required"] if k not in ("history", "receive_s")]
    old["properties"]["u"] = old["properties"].pop("u_nm")
    old["required"] = [("u" if k == "u_nm" else k) for k in old["required"]]
    old["properties"]["age"] = {"type": "integer"}
    path = tmp_path / "old.mcap"
    messages = [echo(1), echo(2)]
    for m in messages:
        m["u"] = m.pop("u_nm")
    raw_log(path, "/v1/echo", "gcs.Echo", old, messages)
    result = check_log(path, record_type_of)
    assert result.ok, result.problems
    assert result.other_version == [
        "topic /v1/echo: written by another version: fields only in the file: u; fields only "
        "in this version: u_nm; of another type: age; required only in this version: history, "
        "receive_s"
    ]
    assert check_log(path).other_version == []  # nothing known: nothing compared
    assert main(["log", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "note: topic /v1/echo: written by another version" in out and "OK" in out
    assert main(["log", "check", "--quiet", str(path)]) == 0
    assert "note:" not in capsys.readouterr().out


def test_another_schema_name_on_a_known_topic_is_noted(tmp_path: Path) -> None:
    path = tmp_path / "renamed.mcap"
    raw_log(path, "/v1/echo", "gcs.EchoV0", json_schema(EchoRecord), [echo(1)])
    result = check_log(path, record_type_of)
    assert result.ok
    assert result.other_version == [
        "topic /v1/echo: written by another version (schema 'gcs.EchoV0', this version's is "
        "'gcs.Echo')"
    ]


def test_schema_difference_names_the_fields() -> None:
    a = {"title": "A", "properties": {"x": {"type": "integer"}}, "required": ["x"]}
    b = {"title": "B", "properties": {"x": {"type": "integer"}}, "required": ["x"]}
    assert schema_difference(a, a) == ""
    assert schema_difference(a, b) == "title 'A', this version's 'B'"
    c = {"properties": {"x": {"type": "number"}, "y": {}}, "required": []}
    assert schema_difference(a, c) == (
        "fields only in this version: y; of another type: x; required only in the file: x"
    )


def test_the_writers_count_must_match_the_file(tmp_path: Path) -> None:
    path = tmp_path / "count.mcap"
    raw_log(path, "/v1/echo", "gcs.Echo", json_schema(EchoRecord), [echo(1), echo(2)], written=5)
    assert check_log(path).problems == ["/log/stats: writer wrote 5 messages, the file holds 3"]


def test_a_channel_without_schema_is_a_problem(tmp_path: Path) -> None:
    path = tmp_path / "none.mcap"
    raw_log(path, "/v1/echo", "", None, [echo(1)])
    assert check_log(path).problems == ["topic /v1/echo: no schema"]
