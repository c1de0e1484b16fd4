"""The log writer: records queued without blocking, JSON and chunks on its thread, a file
readable after a kill, every record type's schema once."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.records import Channel, Chunk, Schema
from mcap.stream_reader import StreamReader

import gcs.log.writer as writer_module
from gcs.log.reader import read_log
from gcs.log.record import json_schema
from gcs.log.stats import LOG_STATS_TOPIC, LogStatsRecord
from gcs.log.writer import McapLog
from gcs.station.records import EstimatorRecord, LinkStatsRecord, LoopTimingRecord
from tests.helpers import PROJECT_ROOT


@pytest.fixture(autouse=True, params=["foxglove", "mcap"])
def writer_kind(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Every test with each MCAP writer under the thread."""
    kind = str(request.param)
    monkeypatch.setattr(writer_module, "default_writer", lambda: kind)
    return kind


def timing(i: int, **changes: Any) -> LoopTimingRecord:
    values: dict[str, Any] = {
        "tick_sample": i,
        "due_s": 0.01 * i,
        "lateness_ms": 0.1,
        "processing_ms": 0.2,
        "tick_ms": 0.15,
        "receive_ms": 0.05,
        "sensor_packets": 1,
        "echoes": 1,
        "skipped": 0,
    }
    return LoopTimingRecord(**{**values, **changes})


def link_stats(name: str) -> LinkStatsRecord:
    return LinkStatsRecord(
        tau_max=3, delay_now_samples=None, delay_now_ms=None, delay_histogram=(0, 0, 0, 0, 0),
        received=0, duplicates=0, reordered=0, stale=0, unobserved=0, expected=0, lost=0,
        loss_rate=None, window_loss_rate=None, window_samples=0, transition_counts=(),
        inside_certified_set=None, violations=(), designed_arrival=0.7,
        certified="delays 0..3 samples in any Markov pattern, arrival 0.7..1", link=name,
        tick_sample=0, loss_ci_low=None, loss_ci_high=None,
    )  # fmt: skip


def mcap_records(path: Path, kind: type) -> list[Any]:
    with open(path, "rb") as fh:
        return [
            r for r in StreamReader(fh, emit_chunks=kind is Chunk).records if isinstance(r, kind)
        ]


def test_round_trip_finished_file(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    log = McapLog(path, metadata={"scenario": "paper"})
    for i in range(500):
        assert log.write("/v1/timing", 1_000 + i, timing(i))
        estimate = (math.nan, 1.0)
        log.write("/v1/estimator", 1_000 + i, EstimatorRecord(i, estimate, None, i, False))
    log.close()
    log.close()  # idempotent
    assert log.error is None and log.dropped == 0 and log.written == 1001
    contents = read_log(path)
    assert contents.finished and contents.error is None
    assert contents.metadata["run"] == {"scenario": "paper"}
    timings = [m for m in contents.messages if m.topic == "/v1/timing"]
    assert [json.loads(m.data)["tick_sample"] for m in timings] == list(range(500))
    assert [m.sequence for m in timings] == list(range(1, 501))
    est = json.loads(next(m for m in contents.messages if m.topic == "/v1/estimator").data)
    assert est["estimate"] == [None, 1.0]  # strict JSON: no NaN literal
    assert json.loads(contents.schemas["gcs.Estimator"]) == json_schema(EstimatorRecord)
    jsonschema.validate(est, json.loads(contents.schemas["gcs.Estimator"]))
    assert contents.channel_schema == {
        "/v1/timing": "gcs.LoopTiming",
        "/v1/estimator": "gcs.Estimator",
        LOG_STATS_TOPIC: "gcs.LogStats",
    }
    (stats,) = (json.loads(m.data) for m in contents.messages if m.topic == LOG_STATS_TOPIC)
    assert stats == {"written": 1001, "dropped": 0, "queue_capacity": 20_000}
    assert log.write("/v1/timing", 0, timing(0)) is False  # after close: dropped, not raised
    assert log.dropped == 1


def test_one_schema_per_record_type_one_channel_per_topic(tmp_path: Path) -> None:
    path = tmp_path / "links.mcap"
    with McapLog(path) as log:
        for i in range(3):
            log.write("/v1/link/sc", i, link_stats("sc"))
            log.write("/v1/link/ca", i, link_stats("ca"))
            log.write("/v2/link/sc", i, link_stats("sc"))
    # (the summary section repeats the schema and channel records: count distinct ids)
    schemas = {s.id: s for s in mcap_records(path, Schema)}.values()
    assert sorted(s.name for s in schemas) == ["gcs.LinkStats", "gcs.LogStats"]
    channels = {c.id: c for c in mcap_records(path, Channel)}.values()
    assert sorted(c.topic for c in channels) == ["/log/stats", "/v1/link/ca", "/v1/link/sc",
                                                 "/v2/link/sc"]  # fmt: skip
    link_id = next(s.id for s in schemas if s.name == "gcs.LinkStats")
    assert {c.schema_id for c in channels if c.topic != "/log/stats"} == {link_id}
    assert all(s.encoding == "jsonschema" for s in schemas)
    assert all(c.message_encoding == "json" for c in channels)


def test_a_topic_carries_one_record_type_and_records_only(tmp_path: Path) -> None:
    with McapLog(tmp_path / "t.mcap") as log:
        log.write("/v1/timing", 1, timing(1))
        with pytest.raises(TypeError, match="/v1/timing: carries LoopTimingRecord records, not"):
            log.write("/v1/timing", 2, link_stats("sc"))
        with pytest.raises(TypeError, match="/v1/timing: a log record, not a dict"):
            log.write("/v1/timing", 3, {"tick_sample": 3})  # type: ignore[arg-type]
    assert log.written == 2 and log.dropped == 0  # the timing record and the statistics


def test_json_is_encoded_on_the_writer_thread(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    threads: list[str] = []
    encode = writer_module.encode

    def spy(record: Any) -> bytes:
        threads.append(threading.current_thread().name)
        return encode(record)

    monkeypatch.setattr(writer_module, "encode", spy)
    with McapLog(tmp_path / "e.mcap") as log:
        for i in range(20):
            log.write("/v1/timing", i, timing(i))
    assert len(threads) == 21 and set(threads) == {"mcap-writer"}


def test_write_returns_at_once_while_the_writer_is_stalled(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A full queue drops and counts: the caller never waits for the writer thread (were
    it to wait, this test would never finish)."""
    gate = threading.Event()
    log = McapLog(tmp_path / "x.mcap", queue_size=5)
    original = log._add

    def slow_add(*args: Any) -> None:
        gate.wait()
        original(*args)

    monkeypatch.setattr(log, "_add", slow_add)
    results = [log.write("/v1/timing", i, timing(i)) for i in range(50)]
    # the thread may have taken one record off the queue before it stalled
    assert 44 <= results.count(False) <= 45 and results[:5] == [True] * 5
    assert log.dropped == log.refused == results.count(False)
    gate.set()
    log.close()
    contents = read_log(tmp_path / "x.mcap")
    stats = json.loads(next(m for m in contents.messages if m.topic == LOG_STATS_TOPIC).data)
    assert stats["dropped"] == log.dropped and stats["queue_capacity"] == 5
    assert stats["written"] == len(contents.messages) == 51 - log.dropped


def test_a_record_that_cannot_be_encoded_is_counted_and_the_log_goes_on(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    with McapLog(path) as log:
        log.write("/v1/timing", 1, timing(1))
        log.write("/v1/timing", 2, timing(2, skipped=object()))
        log.write("/v1/timing", 3, timing(3))
    assert log.unencodable == 1 and log.dropped == 1
    assert isinstance(log.error, TypeError) and "object" in str(log.error)
    contents = read_log(path)
    assert contents.finished
    got = [json.loads(m.data) for m in contents.messages]
    assert [d["tick_sample"] for d in got[:2]] == [1, 3]
    assert got[2] == {"written": 3, "dropped": 1, "queue_capacity": 20_000}


def test_log_stats_record_matches_the_writer(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    with McapLog(path, queue_size=7):
        pass
    (message,) = read_log(path).messages
    assert message.topic == LOG_STATS_TOPIC and message.schema_name == LogStatsRecord.SCHEMA
    assert json.loads(message.data) == {"written": 1, "dropped": 0, "queue_capacity": 7}


WRITER_SCRIPT = """
import sys, time
from gcs.log.writer import McapLog
from gcs.station.records import LoopTimingRecord
log = McapLog(sys.argv[1], chunk_size=2048, flush_interval_s=0.05, writer=sys.argv[2])
i = 0
while True:
    log.write("/v1/timing", 1000 + i, LoopTimingRecord(i, 0.0, 0.1, 0.2, 0.1, 0.1, 1, 1, 0))
    i += 1
    if i == 3000:
        print("ready", flush=True)
    time.sleep(0.0002)
"""


def test_killed_run_leaves_readable_chunks(tmp_path: Path, writer_kind: str) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER_SCRIPT, str(path), writer_kind],
        stdout=subprocess.PIPE,
        text=True,
        cwd=PROJECT_ROOT,
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.3)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        if proc.stdout is not None:
            proc.stdout.close()
    contents = read_log(path)
    assert not contents.finished
    ticks = [json.loads(m.data)["tick_sample"] for m in contents.messages]
    assert len(ticks) > 1000
    assert ticks == list(range(len(ticks)))


def test_chunks_close_by_log_time_even_when_small(tmp_path: Path) -> None:
    """A slow topic (10 Hz of small records) never fills a 32 KB chunk: chunks are closed
    every 0.5 s of log time anyway, so a kill loses at most that much."""
    path = tmp_path / "slow.mcap"
    log = McapLog(path, chunk_interval_s=0.5)
    for i in range(50):  # 5 s of log time at 10 Hz
        log.write("/v1/timing", 10**9 + i * 100_000_000, timing(i))
    log.close()
    chunks = mcap_records(path, Chunk)
    # (the last chunk also holds /log/stats, stamped with the wall clock at close)
    spans = [(c.message_end_time - c.message_start_time) / 1e9 for c in chunks[:-1]]
    assert len(chunks) >= 9 and max(spans) <= 0.5, spans


def test_chunks_close_by_wall_time_when_the_writes_stop(tmp_path: Path) -> None:
    path = tmp_path / "idle.mcap"
    log = McapLog(path, chunk_interval_s=0.2)
    log.write("/v1/timing", 1, timing(1))
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and not read_log(path).messages:
        time.sleep(0.05)
    contents = read_log(path)  # not finished, but the one message is readable
    assert not contents.finished and len(contents.messages) == 1
    log.close()
    assert log.chunks_by_time >= 1
