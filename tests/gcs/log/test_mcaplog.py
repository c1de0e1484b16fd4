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

from gcs.log.mcaplog import (
    LOG_STATS_TOPIC,
    SCHEMAS,
    TOPIC_SCHEMAS,
    McapLog,
    encode_json,
    read_log,
    schema_for_topic,
)


def sample_record(schema: str) -> dict[str, Any]:
    """A minimal valid record for ``schema`` built from its properties."""

    def value(spec: dict[str, Any]) -> Any:
        if "enum" in spec:
            return spec["enum"][0]
        t = spec["type"]
        t = t[0] if isinstance(t, list) else t
        return {
            "integer": 1,
            "number": 0.5,
            "string": "x",
            "boolean": True,
            "array": [],
            "object": {},
        }[t]

    return {k: value(v) for k, v in SCHEMAS[schema]["properties"].items()}


def test_schemas_are_valid_jsonschema_and_topics_map() -> None:
    for name, schema in SCHEMAS.items():
        jsonschema.Draft202012Validator.check_schema(schema)
        jsonschema.validate(sample_record(name), schema)
    for suffix, name in TOPIC_SCHEMAS.items():
        assert schema_for_topic(f"/v1/{suffix}") == name
    assert schema_for_topic("/v1/unknown") is None
    assert schema_for_topic(LOG_STATS_TOPIC) == "gcs.LogStats"


def test_encode_json_turns_nan_into_null() -> None:
    out = json.loads(encode_json({"a": math.nan, "b": [1.0, math.inf], "c": {"d": 2.0}}))
    assert out == {"a": None, "b": [1.0, None], "c": {"d": 2.0}}


def test_round_trip_finished_file(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    log = McapLog(path, metadata={"scenario": "paper"})
    for i in range(500):
        rec = sample_record("gcs.LoopTiming")
        rec["tick_sample"] = i
        assert log.write("/v1/timing", 1_000 + i, rec)
        log.write(
            "/v1/estimator",
            1_000 + i,
            {
                "tick_sample": i,
                "estimate": [math.nan, 1.0],
                "sc_age": None,
                "fused_stamp": i,
                "finite": False,
            },
        )
    log.close()
    log.close()  # idempotent
    assert log.error is None and log.dropped == 0
    contents = read_log(path)
    assert contents.finished and contents.error is None
    assert contents.metadata["run"] == {"scenario": "paper"}
    timing = [m for m in contents.messages if m.topic == "/v1/timing"]
    assert [json.loads(m.data)["tick_sample"] for m in timing] == list(range(500))
    assert [m.sequence for m in timing] == list(range(500))
    est = json.loads(next(m for m in contents.messages if m.topic == "/v1/estimator").data)
    assert est["estimate"] == [None, 1.0]
    jsonschema.validate(est, json.loads(contents.schemas["gcs.Estimator"]))
    stats = [m for m in contents.messages if m.topic == LOG_STATS_TOPIC]
    assert len(stats) == 1 and json.loads(stats[0].data)["dropped"] == 0
    assert log.write("/v1/timing", 0, {}) is False  # after close: dropped, not raised


def test_full_queue_drops_and_counts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    gate = threading.Event()
    log = McapLog(tmp_path / "x.mcap", queue_size=5)
    original = log._add

    def slow_add(*args: Any) -> None:
        gate.wait()
        original(*args)

    monkeypatch.setattr(log, "_add", slow_add)
    results = [log.write("/v1/timing", i, sample_record("gcs.LoopTiming")) for i in range(50)]
    assert results.count(False) >= 40
    assert log.dropped == results.count(False)
    gate.set()
    log.close()
    contents = read_log(tmp_path / "x.mcap")
    stats = json.loads(next(m for m in contents.messages if m.topic == LOG_STATS_TOPIC).data)
    assert stats["dropped"] == log.dropped


def test_write_never_blocks_long(tmp_path: Path) -> None:
    log = McapLog(tmp_path / "y.mcap", chunk_size=1024)
    rec = sample_record("gcs.Command")
    worst = 0.0
    for i in range(3000):
        t0 = time.perf_counter()
        log.write("/v1/command", i, rec)
        worst = max(worst, time.perf_counter() - t0)
    log.close()
    # generous: a queue put, never a chunk close (which is done by the thread)
    assert worst < 0.05


WRITER_SCRIPT = """
import sys, time
from gcs.log.mcaplog import McapLog
log = McapLog(sys.argv[1], chunk_size=2048, flush_interval_s=0.05)
i = 0
while True:
    log.write("/v1/timing", 1000 + i, {"tick_sample": i, "due_s": 0.0, "lateness_ms": 0.1,
              "processing_ms": 0.2, "sensor_packets": 1, "echoes": 1, "skipped": 0})
    i += 1
    if i == 3000:
        print("ready", flush=True)
    time.sleep(0.0002)
"""


def test_killed_run_leaves_readable_chunks(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER_SCRIPT, str(path)], stdout=subprocess.PIPE, text=True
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
    contents = read_log(path)
    assert not contents.finished
    ticks = [json.loads(m.data)["tick_sample"] for m in contents.messages]
    assert len(ticks) > 1000
    assert ticks == list(range(len(ticks)))


# ------------------------------------------------------------------ gcs log check


def _good_log(path: Path, n: int = 200) -> None:
    log = McapLog(path)
    for i in range(n):
        rec = sample_record("gcs.LoopTiming")
        rec["tick_sample"] = i
        log.write("/v1/timing", 10_000 + i, rec)
    log.write(
        "/v1/supervisor/events",
        20_000,
        {
            "at_s": 1.0,
            "kind": "transition",
            "source": "WAITING",
            "target": "SYNCING",
            "reason": "telemetry received",
        },
    )
    log.close()


def test_log_check_passes_a_good_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from gcs.cli.main import main

    path = tmp_path / "ok.mcap"
    _good_log(path)
    assert main(["log", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "gcs log check: OK" in out and "/v1/timing" in out
    assert "WAITING -> SYNCING" in out


def test_log_check_fails_on_bad_records_and_order(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from gcs.cli.main import main

    path = tmp_path / "bad.mcap"
    log = McapLog(path)
    rec = sample_record("gcs.LoopTiming")
    log.write("/v1/timing", 2_000, rec)
    log.write("/v1/timing", 1_000, rec)  # time goes back
    log.write("/v1/timing", 3_000, {**rec, "skipped": "many"})  # wrong type
    log.close()
    assert main(["log", "check", str(path)]) == 1
    out = capsys.readouterr().out
    assert "log time goes back" in out and "skipped" in out and "FAILED" in out


def test_log_check_tolerates_unfinished_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from gcs.cli.main import main

    path = tmp_path / "full.mcap"
    _good_log(path, n=5000)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])  # a killed run: footer and summary gone
    assert main(["log", "check", str(cut)]) == 0
    out = capsys.readouterr().out
    assert "UNFINISHED" in out and "gcs log check: OK" in out
    assert main(["log", "check", "--require-finished", str(cut)]) == 1


def test_log_check_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from gcs.cli.main import main

    assert main(["log", "check", str(tmp_path / "missing.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing.mcap" in err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert main(["log", "check", str(junk)]) == 1
    assert "not a readable MCAP file" in capsys.readouterr().out


# ------------------------------------------------------------------ chunks by time, recovery


def test_chunks_close_by_log_time_even_when_small(tmp_path: Path) -> None:
    """A slow topic (10 Hz of small records) never fills a 32 KB chunk: chunks are closed
    every 0.5 s of log time anyway, so a kill loses at most that much."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    path = tmp_path / "slow.mcap"
    log = McapLog(path, chunk_interval_s=0.5)
    rec = sample_record("gcs.LoopTiming")
    for i in range(50):  # 5 s of log time at 10 Hz
        log.write("/v1/timing", 10**9 + i * 100_000_000, {**rec, "tick_sample": i})
    log.close()
    with open(path, "rb") as fh:
        chunks = [r for r in StreamReader(fh, emit_chunks=True).records if isinstance(r, Chunk)]
    # (the last chunk also holds /log/stats, stamped with the wall clock at close)
    spans = [(c.message_end_time - c.message_start_time) / 1e9 for c in chunks[:-1]]
    assert len(chunks) >= 9 and max(spans) <= 0.5, spans


def test_chunks_close_by_wall_time_when_the_writes_stop(tmp_path: Path) -> None:
    path = tmp_path / "idle.mcap"
    log = McapLog(path, chunk_interval_s=0.2)
    log.write("/v1/timing", 1, sample_record("gcs.LoopTiming"))
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and not read_log(path).messages:
        time.sleep(0.05)
    contents = read_log(path)  # not finished, but the one message is readable
    assert not contents.finished and len(contents.messages) == 1
    log.close()


def _cut_log(tmp_path: Path, n: int = 3000) -> tuple[Path, Path]:
    path = tmp_path / "full.mcap"
    log = McapLog(path, metadata={"scenario": "paper"}, chunk_size=4096)
    for i in range(n):
        log.write(
            "/v1/timing",
            10**9 + i * 10_000_000,
            {**sample_record("gcs.LoopTiming"), "tick_sample": i},
        )
    log.close()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2 + 77])  # a killed run: mid-chunk, no summary
    return path, cut


def test_recover_keeps_every_whole_chunk_and_finishes_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from gcs.cli.log import check_log
    from gcs.cli.main import main

    _, cut = _cut_log(tmp_path)
    partial = read_log(cut)
    assert not partial.finished and partial.messages
    fixed = tmp_path / "fixed.mcap"
    assert main(["log", "recover", str(cut), "-o", str(fixed)]) == 0
    out = capsys.readouterr().out
    n = len(partial.messages)
    assert f"{n} messages" in out and "unfinished" in out and "reading stopped" in out
    result = check_log(fixed)
    assert result.ok, result.problems
    assert result.contents.finished
    got = [json.loads(m.data)["tick_sample"] for m in result.contents.messages]
    assert got == list(range(n))
    assert result.contents.metadata["run"] == {"scenario": "paper"}
    recovery = result.contents.metadata["recovery"]
    assert recovery["messages"] == str(n) and recovery["source"] == "cut.mcap"
    span = (int(recovery["last_log_time_ns"]) - int(recovery["first_log_time_ns"])) / 1e9
    assert span == pytest.approx((n - 1) * 0.01)
    assert main(["log", "check", "--require-finished", str(fixed)]) == 0


def test_recover_stops_at_a_chunk_whose_crc_fails(tmp_path: Path) -> None:
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    from gcs.cli.log import recover_log

    full, _ = _cut_log(tmp_path, n=2000)
    data = bytearray(full.read_bytes())
    with open(full, "rb") as fh:
        chunks = [r for r in StreamReader(fh, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) > 4
    # flip a byte in the middle of the file: the chunk holding it fails its CRC
    data[len(data) // 2] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = recover_log(bad, tmp_path / "fixed.mcap")
    assert 0 < r.messages < 2000 and r.stopped
    got = [json.loads(m.data)["tick_sample"] for m in read_log(tmp_path / "fixed.mcap").messages]
    assert got == list(range(r.messages))


def test_recover_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from gcs.cli.main import main

    assert main(["log", "recover", str(tmp_path / "none.mcap"), "-o", "x.mcap"]) == 2
    assert "none.mcap" in capsys.readouterr().err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    assert main(["log", "recover", str(junk), "-o", str(tmp_path / "out.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "junk.mcap" in err
    assert not (tmp_path / "out.mcap").exists()
    assert main(["log", "recover", str(junk), "-o", str(junk)]) == 2
