"""Reading a log: every message in file order, schemas and channels, a cut file's chunks."""

from __future__ import annotations

import json
from pathlib import Path

from gcs.log.reader import read_log
from gcs.log.record import json_schema
from gcs.log.writer import McapLog
from gcs.station.records import LoopTimingRecord, SupervisorEventRecord


def timing(i: int) -> LoopTimingRecord:
    return LoopTimingRecord(i, 0.01 * i, 0.1, 0.2, 0.15, 0.05, 1, 1, 0)


def write(path: Path, n: int) -> None:
    with McapLog(path, metadata={"scenario": "paper"}, chunk_size=4096) as log:
        for i in range(n):
            log.write("/v1/timing", 10**9 + i * 10_000_000, timing(i))
            if i % 100 == 0:
                event = SupervisorEventRecord(i * 0.01, "sync", None, None, "clock")
                log.write("/v1/supervisor/events", 10**9 + i * 10_000_000, event)


def test_a_finished_file(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write(path, 300)
    contents = read_log(path)
    assert contents.finished and contents.error is None
    assert contents.metadata == {"run": {"scenario": "paper"}}
    assert set(contents.schemas) == {"gcs.LoopTiming", "gcs.SupervisorEvent", "gcs.LogStats"}
    assert json.loads(contents.schemas["gcs.LoopTiming"]) == json_schema(LoopTimingRecord)
    assert contents.channel_schema["/v1/supervisor/events"] == "gcs.SupervisorEvent"
    topics = [m.topic for m in contents.messages]
    assert topics.count("/v1/timing") == 300 and topics.count("/v1/supervisor/events") == 3
    assert topics[-1] == "/log/stats"
    times = [m.log_time_ns for m in contents.messages[:-1]]
    assert times == sorted(times)  # file order is the order written
    first = contents.messages[0]
    assert (first.schema_name, first.sequence, first.log_time_ns) == ("gcs.LoopTiming", 1, 10**9)


def test_a_cut_file_is_read_to_its_last_whole_chunk(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    write(path, 3000)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2 + 77])  # a killed run: mid-chunk, no summary
    contents = read_log(cut)
    assert not contents.finished and contents.error
    ticks = [
        json.loads(m.data)["tick_sample"] for m in contents.messages if m.topic == "/v1/timing"
    ]
    assert 100 < len(ticks) < 3000 and ticks == list(range(len(ticks)))


def test_not_an_mcap_file(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    contents = read_log(junk)
    assert not contents.finished and contents.error and not contents.messages
