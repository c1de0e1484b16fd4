"""Run log writer: MCAP with JSON messages and jsonschema schemas, written by a thread.

Foxglove (or any MCAP reader) opens the file and plots any field. The control loop only
builds typed records (:class:`gcs.log.record.LogRecord`) and hands them to
:meth:`McapLog.write`, which puts them on a bounded queue and returns at once; a writer
thread encodes the JSON and writes chunks (closing a chunk takes milliseconds and must never
stall the loop). When the queue is full the record is dropped and counted
(:attr:`McapLog.dropped`, also logged on ``/log/stats``). A chunk is closed and handed to
the OS when it reaches ``chunk_size`` bytes or holds ``chunk_interval_s`` (0.5 s) of log
time, or has been open that long, whichever comes first; so a run that is killed leaves a
file whose finished chunks can be read, and loses at most the last half second (``gcs log
recover`` turns it into a finished file). :meth:`McapLog.close` writes the writer's
statistics, the summary and the footer (a finished file).

Each record type's schema (named ``SCHEMA``, made by :func:`gcs.log.record.json_schema`) is
registered once, each topic's channel once; a topic carries records of one type only. The
topics of the ground station are listed in :mod:`gcs.station.records`, those of the vehicle
and the link emulator in :mod:`sim_vehicle.records`.
"""

from __future__ import annotations

import contextlib
import json
import queue
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType, Writer

from gcs.log.record import LogRecord, encode, json_schema
from gcs.log.stats import LOG_STATS_TOPIC, LogStatsRecord

#: Queue item: (topic, log time in ns, record); a None record asks the thread to finish.
_Item = tuple[str, int, LogRecord | None]


class McapLog:
    """MCAP file written by a background thread from a bounded queue.

    Parameters
    ----------
    path
        File to create (overwritten).
    chunk_size
        Bytes per chunk (uncompressed); small, so a killed run loses little.
    queue_size
        Records that can wait for the writer; beyond that :meth:`write` drops and counts.
    metadata
        Written once at the start as MCAP metadata ``run``.
    flush_interval_s
        While records keep coming, finished chunks are handed to the OS at least this often.
    chunk_interval_s
        A chunk is closed once it spans this much log time, or has been open this long,
        even when it is smaller: a killed run loses at most about this much.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_size: int = 32 * 1024,
        queue_size: int = 20_000,
        metadata: Mapping[str, str] | None = None,
        flush_interval_s: float = 0.25,
        chunk_interval_s: float = 0.5,
    ) -> None:
        self.path = str(path)
        self._chunk_interval_s = chunk_interval_s
        #: Chunks closed by time (as opposed to by size), for tests and statistics.
        self.chunks_by_time = 0
        self.queue_size = queue_size
        self._queue: queue.Queue[_Item] = queue.Queue(maxsize=queue_size)
        self._flush_interval_s = flush_interval_s
        #: Records refused by :meth:`write` (queue full, or the log closed).
        self.refused = 0
        #: Records the writer thread could not encode (a value of no JSON type).
        self.unencodable = 0
        self.written = 0
        #: The first failure of the writer thread (the file, or a record it could not take).
        self.error: BaseException | None = None
        self._fh: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed by the thread
        try:
            compression = CompressionType.ZSTD
            self._writer = Writer(self._fh, chunk_size=chunk_size, compression=compression)
        except Exception:  # zstandard missing: uncompressed chunks are still valid MCAP
            self._writer = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.NONE)
        #: The record type of each topic, fixed by its first record (caller's side).
        self._topic_types: dict[str, type[LogRecord]] = {}
        self._schema_ids: dict[type[LogRecord], int] = {}
        self._channel_ids: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._writer.start(profile="", library="gimbal-ftc")
        if metadata:
            self._writer.add_metadata("run", dict(metadata))
        self._thread.start()

    def write(self, topic: str, log_time_ns: int, record: LogRecord) -> bool:
        """Queue one record; never blocks. Returns False (and counts it) when dropped.

        Raises
        ------
        TypeError
            When ``record`` is not a :class:`LogRecord`, or not of the type of the records
            ``topic`` carried before (a programming error, raised where it is made).
        """
        cls = type(record)
        if not isinstance(record, LogRecord):
            raise TypeError(f"{topic}: a log record, not a {cls.__name__}")
        known = self._topic_types.setdefault(topic, cls)
        if known is not cls:
            raise TypeError(f"{topic}: carries {known.__name__} records, not {cls.__name__}")
        if self._closed:
            self.refused += 1
            return False
        try:
            self._queue.put_nowait((topic, log_time_ns, record))
        except queue.Full:
            self.refused += 1
            return False
        return True

    @property
    def dropped(self) -> int:
        """Records that are not in the file: refused by :meth:`write` or not encodable."""
        return self.refused + self.unencodable

    @property
    def pending(self) -> int:
        return self._queue.qsize()

    def close(self, timeout_s: float = 10.0) -> None:
        """Drain the queue, write the log statistics and the summary: a finished file."""
        if self._closed:
            return
        self._closed = True
        self._queue.put((LOG_STATS_TOPIC, time.time_ns(), None))
        self._thread.join(timeout_s)

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ thread side

    def _channel(self, topic: str, cls: type[LogRecord]) -> int:
        channel = self._channel_ids.get(topic)
        if channel is not None:
            return channel
        schema_id = self._schema_ids.get(cls)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                name=cls.SCHEMA, encoding="jsonschema", data=json.dumps(json_schema(cls)).encode()
            )
            self._schema_ids[cls] = schema_id
        channel = self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_id
        )
        self._channel_ids[topic] = channel
        return channel

    def _add(self, topic: str, log_time_ns: int, record: LogRecord) -> None:
        try:
            channel = self._channel(topic, type(record))
            data = encode(record)
        except (TypeError, ValueError) as exc:  # one bad record must not end the log
            self.unencodable += 1
            if self.error is None:
                self.error = exc
            return
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        self._writer.add_message(
            channel_id=channel,
            log_time=log_time_ns,
            data=data,
            publish_time=log_time_ns,
            sequence=seq,
        )
        self.written += 1

    def _close_chunk(self) -> None:
        """Finish the open chunk and hand it to the OS (readable after a kill)."""
        flush = getattr(self._writer, "flush", None)  # mcap >= 1.2
        if callable(flush):
            flush()
        else:
            self._fh.flush()
        self.chunks_by_time += 1

    def _run(self) -> None:
        last_flush = time.monotonic()
        interval_s = self._chunk_interval_s
        interval_ns = round(interval_s * 1e9)
        opened: float | None = None  # monotonic time the open chunk got its first message
        first_log_ns = 0  # log time of that message
        try:
            while True:
                wait = (
                    self._flush_interval_s
                    if opened is None
                    else max(0.0, opened + interval_s - time.monotonic())
                )
                try:
                    topic, log_time_ns, record = self._queue.get(timeout=wait)
                except queue.Empty:
                    if opened is not None and time.monotonic() - opened >= interval_s:
                        self._close_chunk()
                        opened = None
                    self._fh.flush()
                    last_flush = time.monotonic()
                    continue
                if record is None:
                    stats = LogStatsRecord(
                        written=self.written + 1,
                        dropped=self.dropped,
                        queue_capacity=self.queue_size,
                    )
                    self._add(topic, log_time_ns, stats)
                    break
                self._add(topic, log_time_ns, record)
                now = time.monotonic()
                if opened is None:
                    opened, first_log_ns = now, log_time_ns
                elif log_time_ns - first_log_ns >= interval_ns or now - opened >= interval_s:
                    self._close_chunk()
                    opened = None
                    last_flush = now
                if self._queue.empty() or now - last_flush > self._flush_interval_s:
                    # Hand chunks closed by size to the OS so a killed process leaves them.
                    self._fh.flush()
                    last_flush = now
            self._writer.finish()  # type: ignore[no-untyped-call]
        except BaseException as exc:  # keep the loop alive; report at the end
            self.error = exc
        finally:
            with contextlib.suppress(OSError):
                self._fh.close()
