"""``gcs log recover``: every whole record of a killed run's log in a finished file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from gcs.cli.main import main
from gcs.errors import UsageError
from gcs.log.check import check_log
from gcs.log.reader import read_log
from gcs.log.recover import RECOVERY_METADATA, recover_log
from gcs.log.writer import McapLog
from gcs.station.records import LoopTimingRecord


def cut_log(tmp_path: Path, n: int = 3000) -> tuple[Path, Path]:
    """A finished log of ``n`` timing records, and a copy cut in the middle of a chunk."""
    path = tmp_path / "full.mcap"
    with McapLog(path, metadata={"scenario": "paper"}, chunk_size=4096) as log:
        for i in range(n):
            record = LoopTimingRecord(i, 0.01 * i, 0.1, 0.2, 0.15, 0.05, 1, 1, 0)
            log.write("/v1/timing", 10**9 + i * 10_000_000, record)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2 + 77])  # a killed run: mid-chunk, no summary
    return path, cut


def test_recover_keeps_every_whole_chunk_and_finishes_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, cut = cut_log(tmp_path)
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
    recovery = result.contents.metadata[RECOVERY_METADATA]
    assert recovery["messages"] == str(n) and recovery["source"] == "cut.mcap"
    span = (int(recovery["last_log_time_ns"]) - int(recovery["first_log_time_ns"])) / 1e9
    assert span == pytest.approx((n - 1) * 0.01, rel=1e-9)
    assert main(["log", "check", "--require-finished", str(fixed)]) == 0


def test_recover_of_a_finished_file_keeps_everything(tmp_path: Path) -> None:
    full, _ = cut_log(tmp_path, n=500)
    r = recover_log(full, tmp_path / "copy.mcap")
    assert r.finished and not r.stopped and r.skipped == 0
    assert r.messages == len(read_log(full).messages) == 501  # with /log/stats


def test_recover_stops_at_a_chunk_whose_crc_fails(tmp_path: Path) -> None:
    full, _ = cut_log(tmp_path, n=2000)
    data = bytearray(full.read_bytes())
    with open(full, "rb") as fh:
        indexes = make_reader(fh).get_summary().chunk_indexes  # type: ignore[union-attr]
        fh.seek(0)
        chunks = [r for r in StreamReader(fh, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) == len(indexes) > 4
    # flip a byte in the middle of a middle chunk: its CRC fails
    damaged = len(indexes) // 2
    index = indexes[damaged]
    data[index.chunk_start_offset + index.chunk_length // 2] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = recover_log(bad, tmp_path / "fixed.mcap")
    before = sum(isinstance(r, Message) for c in chunks[:damaged] for r in breakup_chunk(c))
    assert r.messages == before and r.chunks == damaged and r.stopped
    got = [json.loads(m.data)["tick_sample"] for m in read_log(tmp_path / "fixed.mcap").messages]
    assert got == list(range(before))


def test_recover_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["log", "recover", str(tmp_path / "none.mcap"), "-o", "x.mcap"]) == 2
    assert "none.mcap" in capsys.readouterr().err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    assert main(["log", "recover", str(junk), "-o", str(tmp_path / "out.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "junk.mcap" in err
    assert not (tmp_path / "out.mcap").exists()
    with pytest.raises(UsageError, match="must differ"):
        recover_log(junk, junk)
