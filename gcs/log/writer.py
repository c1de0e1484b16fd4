"""Run log writer: MCAP with JSON messages and jsonschema schemas, written by a thread.

Foxglove (or any MCAP reader) opens the file and plots any field. The control loop only
builds typed records (:class:`gcs.log.record.LogRecord`) and hands them to
:meth:`McapLog.write`, which appends them to a bounded queue and returns at once; a writer
thread encodes the JSON and writes chunks (closing a chunk takes milliseconds and must never
stall the loop). When the queue is full the record is dropped and counted
(:attr:`McapLog.dropped`, also logged on ``/log/stats``). A chunk is closed and handed to
the OS when it reaches ``chunk_size`` bytes or holds ``chunk_interval_s`` (0.5 s) of log
time, or has been open that long, whichever comes first; so a run that is killed leaves a
file whose finished chunks can be read, and loses at most the last half second (``gcs log
recover`` turns it into a finished file). :meth:`McapLog.close` writes the writer's
statistics, the summary and the footer (a finished file).

The loop makes 7 records per vehicle and sample (28,000 a second for 40 vehicles), so both
sides are kept cheap: :meth:`McapLog.write` appends to a deque (no lock, no wake-up: the
thread looks every ``poll_interval_s``, 2 ms, and takes all that waits), and the thread
writes with ``foxglove-sdk``'s native MCAP writer (LZ4 chunks) where that package is
installed (the ``live`` extra), else with the ``mcap`` package's (zstd). Per record, thread
CPU: about 3 µs against 10 (docs/benchmarks.md, "MCAP writer"). The thread holds the
interpreter lock while it works, so its CPU is the loop's too.

Each record type's schema (named ``SCHEMA``, made by :func:`gcs.log.record.json_schema`) is
registered once, each topic's channel once; a topic carries records of one type only. The
topics of the ground station are listed in :mod:`gcs.station.records`, those of the vehicle
and the link emulator in :mod:`sim_vehicle.records`.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Literal, Protocol

from mcap.writer import CompressionType, Writer

from gcs.log.record import LogRecord, encode, json_schema
from gcs.log.stats import LOG_STATS_TOPIC, LogStatsRecord

#: Queue item: (topic, log time in ns, record).
_Item = tuple[str, int, LogRecord]
#: Writes one message of a channel: (JSON, log time in ns).
_Add = Callable[[bytes, int], None]
WriterKind = Literal["foxglove", "mcap"]


class _Backend(Protocol):
    """The MCAP file under the writer thread."""

    def channel(self, topic: str, schema_name: str, schema: bytes) -> _Add: ...

    def flush(self) -> None:
        """Finish the open chunk and hand everything written to the OS."""

    def finish(self) -> None:
        """The summary and the footer; the file is closed."""


class _McapBackend:
    """The ``mcap`` package's writer (pure Python, zstd chunks)."""

    def __init__(self, path: str, chunk_size: int, metadata: Mapping[str, str] | None) -> None:
        self._fh: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed by finish
        try:
            self._writer = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        except Exception:  # zstandard missing: uncompressed chunks are still valid MCAP
            self._writer = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.NONE)
        self._writer.start(profile="", library="gimbal-ftc")
        if metadata:
            self._writer.add_metadata("run", dict(metadata))
        self._schemas: dict[str, int] = {}

    def channel(self, topic: str, schema_name: str, schema: bytes) -> _Add:
        schema_id = self._schemas.get(schema_name)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                name=schema_name, encoding="jsonschema", data=schema
            )
            self._schemas[schema_name] = schema_id
        channel = self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_id
        )
        add_message = self._writer.add_message
        sequence = 0

        def add(data: bytes, log_time_ns: int) -> None:
            nonlocal sequence
            sequence += 1  # from 1, as foxglove-sdk's writer counts
            add_message(
                channel_id=channel,
                log_time=log_time_ns,
                data=data,
                publish_time=log_time_ns,
                sequence=sequence,
            )

        return add

    def flush(self) -> None:
        flush = getattr(self._writer, "flush", None)  # mcap >= 1.2
        if callable(flush):
            flush()
        self._fh.flush()

    def finish(self) -> None:
        try:
            self._writer.finish()  # type: ignore[no-untyped-call]
        finally:
            self._fh.close()


class _FoxgloveBackend:
    """``foxglove-sdk``'s native writer: a third of the ``mcap`` package's cost a record.
    LZ4 chunks: zstd stalled the caller for milliseconds at a chunk close."""

    def __init__(self, path: str, chunk_size: int, metadata: Mapping[str, str] | None) -> None:
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self._foxglove = foxglove
        self._context = foxglove.Context()  # its own: the live server's channels stay out
        options = MCAPWriteOptions(
            compression=MCAPCompression.Lz4,
            chunk_size=chunk_size,
            profile="",
            compression_threads=0,
        )
        self._writer = foxglove.open_mcap(
            path, allow_overwrite=True, context=self._context, writer_options=options
        )
        if metadata:
            self._writer.write_metadata("run", dict(metadata))
        self._schemas: dict[str, object] = {}
        self._channels: list[object] = []

    def channel(self, topic: str, schema_name: str, schema: bytes) -> _Add:
        fg = self._foxglove
        channel = fg.Channel(
            topic,
            schema=fg.Schema(name=schema_name, encoding="jsonschema", data=schema),
            message_encoding="json",
            context=self._context,
        )
        self._channels.append(channel)
        log = channel.log

        def add(data: bytes, log_time_ns: int) -> None:
            log(data, log_time=log_time_ns)

        return add

    def flush(self) -> None:
        self._writer.flush()

    def finish(self) -> None:
        self._writer.close()


def default_writer() -> WriterKind:
    """``foxglove`` where ``foxglove-sdk`` is installed, else ``mcap``."""
    try:
        import foxglove.mcap  # noqa: F401
    except ImportError:
        return "mcap"
    return "foxglove"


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
    writer
        The MCAP writer under the thread (see the module docstring; None: the default).
    poll_interval_s
        How long the thread sleeps when the queue is empty.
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
        writer: WriterKind | None = None,
        poll_interval_s: float = 0.002,
    ) -> None:
        self.path = str(path)
        self._chunk_interval_s = chunk_interval_s
        #: Chunks closed by time (as opposed to by size), for tests and statistics.
        self.chunks_by_time = 0
        self.queue_size = queue_size
        #: appended by the caller, taken by the thread (both atomic: no lock needed)
        self._queue: deque[_Item] = deque()
        self._flush_interval_s = flush_interval_s
        self._poll_interval_s = poll_interval_s
        #: Records refused by :meth:`write` (queue full, or the log closed).
        self.refused = 0
        #: Records the writer thread could not encode (a value of no JSON type).
        self.unencodable = 0
        self.written = 0
        #: The first failure of the writer thread (the file, or a record it could not take).
        self.error: BaseException | None = None
        self.writer: WriterKind = writer or default_writer()
        backend = _FoxgloveBackend if self.writer == "foxglove" else _McapBackend
        self._backend: _Backend = backend(self.path, chunk_size, metadata)
        #: The record type of each topic, fixed by its first record (caller's side).
        self._topic_types: dict[str, type[LogRecord]] = {}
        self._schemas: dict[type[LogRecord], bytes] = {}
        self._channels: dict[str, _Add] = {}
        self._closed = False
        self._closing = threading.Event()
        self._close_time_ns = 0
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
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
        known = self._topic_types.get(topic)
        if known is not cls:  # a new topic, or a mistake: the checks off the common path
            if not isinstance(record, LogRecord):
                raise TypeError(f"{topic}: a log record, not a {cls.__name__}")
            known = self._topic_types.setdefault(topic, cls)
            if known is not cls:
                raise TypeError(f"{topic}: carries {known.__name__} records, not {cls.__name__}")
        if self._closed or len(self._queue) >= self.queue_size:
            self.refused += 1
            return False
        self._queue.append((topic, log_time_ns, record))
        return True

    @property
    def dropped(self) -> int:
        """Records that are not in the file: refused by :meth:`write` or not encodable."""
        return self.refused + self.unencodable

    @property
    def pending(self) -> int:
        return len(self._queue)

    def close(self, timeout_s: float = 10.0) -> None:
        """Drain the queue, write the log statistics and the summary: a finished file."""
        if self._closed:
            return
        self._closed = True
        self._close_time_ns = time.time_ns()
        self._closing.set()
        self._thread.join(timeout_s)

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ thread side

    def _channel(self, topic: str, cls: type[LogRecord]) -> _Add:
        schema = self._schemas.get(cls)
        if schema is None:
            schema = self._schemas[cls] = json.dumps(json_schema(cls)).encode()
        add = self._channels[topic] = self._backend.channel(topic, cls.SCHEMA, schema)
        return add

    def _add(self, topic: str, log_time_ns: int, record: LogRecord) -> None:
        try:
            add = self._channels.get(topic) or self._channel(topic, type(record))
            data = encode(record)
        except (TypeError, ValueError) as exc:  # one bad record must not end the log
            self.unencodable += 1
            if self.error is None:
                self.error = exc
            return
        add(data, log_time_ns)
        self.written += 1

    def _close_chunk(self) -> None:
        """Finish the open chunk and hand it to the OS (readable after a kill)."""
        self._backend.flush()
        self.chunks_by_time += 1

    def _run(self) -> None:
        interval_s = self._chunk_interval_s
        interval_ns = round(interval_s * 1e9)
        pending = self._queue
        last_flush = time.monotonic()
        opened: float | None = None  # monotonic time the open chunk got its first message
        first_log_ns: int | None = None  # log time of that message
        try:
            while True:
                if not pending:
                    if self._closing.is_set():
                        break
                    self._closing.wait(self._poll_interval_s)
                else:
                    for _ in range(len(pending)):  # what waits now; the clock once for all
                        topic, log_time_ns, record = pending.popleft()
                        if first_log_ns is None:
                            first_log_ns = log_time_ns
                        elif log_time_ns - first_log_ns >= interval_ns:
                            self._close_chunk()
                            opened, first_log_ns = None, log_time_ns
                        self._add(topic, log_time_ns, record)
                now = time.monotonic()
                if first_log_ns is not None and opened is None:
                    opened = now
                if opened is not None and now - opened >= interval_s:
                    self._close_chunk()
                    opened = first_log_ns = None
                    last_flush = now
                elif now - last_flush > self._flush_interval_s and opened is not None:
                    # chunks closed by size reach the OS, so a killed process leaves them
                    self._backend.flush()
                    last_flush = now
            stats = LogStatsRecord(
                written=self.written + 1, dropped=self.dropped, queue_capacity=self.queue_size
            )
            self._add(LOG_STATS_TOPIC, self._close_time_ns, stats)
            self._backend.finish()
        except BaseException as exc:  # keep the loop alive; report at the end
            self.error = exc
            with contextlib.suppress(Exception):
                self._backend.finish()
