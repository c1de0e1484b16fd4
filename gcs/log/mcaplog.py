"""Run log: MCAP with JSON messages and jsonschema schemas, written by a background thread.

Foxglove (or any MCAP reader) opens the file and plots any field. The control loop only
builds plain dicts and hands them to :meth:`McapLog.write`, which puts them on a bounded
queue and returns at once; a writer thread encodes JSON and writes chunks (closing a chunk
takes milliseconds and must never stall the loop). When the queue is full the record is
dropped and counted (:attr:`McapLog.dropped`, also logged on ``/log/stats``). A chunk is
closed and handed to the OS when it reaches ``chunk_size`` bytes or holds
``chunk_interval_s`` (0.5 s) of log time, or has been open that long, whichever comes
first; so a run that is killed leaves a file whose finished chunks can be read, and loses at
most the last half second (``gcs log recover`` turns it into a finished file).
:meth:`McapLog.close` writes the summary and the footer (a finished file).

Topics
------
Per vehicle ``V`` (``v1``, ``v2``, ... in the order of ``--master``); times in records are
vehicle samples (``*_sample``), ground-station seconds (``*_s``) or ms. ``log_time`` is
the ground station's clock (epoch ns) when the record was made (for packets: the tick that
took them; their receive time, from the kernel where available, is ``receive_s``).

===========================  ==================  ==========================================
topic                        schema              one message per
===========================  ==================  ==========================================
``/V/sensor``                gcs.SensorPacket    sensor packet processed (its stamp, delay
                                                 in samples and ms, duplicate/reordered,
                                                 measured vector, failure flags)
``/V/command``               gcs.Command         command sent (stamp, torques per age in
                                                 N m and normalised, gain per age row)
``/V/echo``                  gcs.Echo            echo received (sample, age, mode, torques,
                                                 ages of earlier samples if carried)
``/V/link/sc``               gcs.LinkStats       S/C statistics, 10 Hz (loss and interval,
                                                 reorder, duplicates, histogram,
                                                 transition counts, inside certified set)
``/V/link/ca``               gcs.LinkStats       C/A statistics, 10 Hz (same fields)
``/V/delay_modes``           gcs.DelayModes      tick: S/C delays of the packets taken,
                                                 newest S/C mode, C/A age now, commands
                                                 settled with their first-use delay
``/V/estimator``             gcs.Estimator       tick: state estimate, fused stamp, S/C age
``/V/gains``                 gcs.Gains           change of the gain table (gain per age row)
``/V/gain_in_use``           gcs.GainInUse       change of the gain the actuator applied
                                                 (the row chosen by the age, from the echo)
``/V/supervisor/state``      gcs.SupervisorState state change, and once a second
``/V/supervisor/events``     gcs.SupervisorEvent transition (source, target, reason) or notice
``/V/timing``                gcs.LoopTiming      tick: due time, lateness, processing time
                                                 (packets in to command out: receive + tick)
``/V/timesync``              gcs.TimeSync        TIMESYNC reply (round trip, offset, used?)
``/V/reference``             gcs.Reference       tick: reference and tracking error
``/V/codec``                 gcs.Codec           once a second and at the end: datagrams,
                                                 garbage, bad CRC, and with signing the
                                                 frames refused (unsigned, bad signature,
                                                 replayed); then what the station's input
                                                 checks refused, by reason
``/log/stats``               gcs.LogStats        end of run: records written and dropped
===========================  ==================  ==========================================

The schemas are :data:`SCHEMAS`; :func:`schema_for_topic` maps a topic to its schema name.
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.records import Channel as McapChannel
from mcap.records import Footer, Metadata
from mcap.records import Message as McapMessage
from mcap.records import Schema as McapSchema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

JsonSchema = dict[str, Any]

# --------------------------------------------------------------------------- schemas

_INT: JsonSchema = {"type": "integer"}
_NUM: JsonSchema = {"type": "number"}
_STR: JsonSchema = {"type": "string"}
_BOOL: JsonSchema = {"type": "boolean"}


def _opt(schema: JsonSchema) -> JsonSchema:
    """``schema`` or null (JSON has no NaN: unknown numbers are null)."""
    types = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
    return {**schema, "type": [*types, "null"]}


def _arr(items: JsonSchema, **extra: Any) -> JsonSchema:
    return {"type": "array", "items": items, **extra}


def _obj(title: str, props: Mapping[str, JsonSchema], optional: tuple[str, ...] = ()) -> JsonSchema:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": dict(props),
        "required": [k for k in props if k not in optional],
    }


_OPT_NUM = _opt(_NUM)
_OPT_INT = _opt(_INT)

_LINK_PROPS: dict[str, JsonSchema] = {
    "link": _STR,
    "tick_sample": _INT,
    "delay_now_samples": _OPT_INT,
    "delay_now_ms": _OPT_NUM,
    "delay_histogram": _arr(_INT),
    "received": _INT,
    "duplicates": _INT,
    "reordered": _INT,
    "stale": _INT,
    "unobserved": _INT,
    "expected": _INT,
    "lost": _INT,
    "loss_rate": _OPT_NUM,
    "loss_ci_low": _OPT_NUM,
    "loss_ci_high": _OPT_NUM,
    "window_loss_rate": _OPT_NUM,
    "window_samples": _INT,
    "transition_counts": _arr(_arr(_INT)),
    "inside_certified_set": _opt(_BOOL),
    "violations": _arr(_STR),
    "designed_arrival": _NUM,
    "tau_max": _INT,
}

SCHEMAS: dict[str, JsonSchema] = {
    "gcs.SensorPacket": _obj(
        "Sensor packet (GIMBAL_DEVICE_ATTITUDE_STATUS) as processed",
        {
            "stamp": _INT,
            "time_boot_ms": _INT,
            "tick_sample": _INT,
            "delay_samples": _INT,
            "delay_ms": _NUM,
            "kind": {"enum": ["new", "reordered", "duplicate", "stale", "reset", "presync"]},
            "measured": _opt(_arr(_OPT_NUM)),
            "failure_flags": _INT,
            "receive_s": _NUM,
        },
    ),
    "gcs.Command": _obj(
        "Command sent (SET_ACTUATOR_CONTROL_TARGET, group 2)",
        {
            "stamp": _INT,
            "tick_sample": _INT,
            "u_by_age_nm": _arr(_arr(_OPT_NUM)),
            "controls": _arr(_OPT_NUM),
            "gain_modes": _arr(_INT),
            "reference_rad": _NUM,
        },
    ),
    "gcs.Echo": _obj(
        "Echo of the applied command (ACTUATOR_CONTROL_TARGET)",
        {
            "sample": _INT,
            "age": _OPT_INT,
            "stamp": _OPT_INT,
            "mode": _STR,
            "u_nm": _arr(_OPT_NUM),
            "tick_sample": _INT,
            "history": _arr(_OPT_INT),
            "receive_s": _NUM,
        },
        optional=("history", "receive_s"),
    ),
    "gcs.LinkStats": _obj("Link statistics from packet stamps", _LINK_PROPS),
    "gcs.DelayModes": _obj(
        "Delay modes seen at one tick",
        {
            "tick_sample": _INT,
            "sc_delays": _arr(_INT),
            "sc_mode": _OPT_INT,
            "ca_age": _OPT_INT,
            "ca_first_use": _arr(_arr(_INT)),
        },
    ),
    "gcs.Estimator": _obj(
        "Controller state after the tick",
        {
            "tick_sample": _INT,
            "estimate": _arr(_OPT_NUM),
            "sc_age": _OPT_INT,
            "fused_stamp": _OPT_INT,
            "finite": _BOOL,
        },
    ),
    "gcs.Gains": _obj(
        "Gain used per age row (logged when it changes)",
        {
            "tick_sample": _INT,
            "stamp": _INT,
            "gain_modes": _arr(_INT),
            "previous": _opt(_arr(_INT)),
        },
    ),
    "gcs.GainInUse": _obj(
        "Gain the actuator used (from the echo), logged when it changes",
        {
            "sample": _INT,
            "stamp": _OPT_INT,
            "age": _OPT_INT,
            "mode": _STR,
            "gain": _OPT_INT,
            "previous": _OPT_INT,
        },
    ),
    "gcs.SupervisorState": _obj(
        "Supervisor state",
        {
            "state": {"enum": ["WAITING", "SYNCING", "ACTIVE", "DEGRADED", "LINK_LOST"]},
            "since_s": _NUM,
            "synced": _BOOL,
        },
    ),
    "gcs.SupervisorEvent": _obj(
        "Supervisor transition or notice",
        {"at_s": _NUM, "kind": _STR, "source": _opt(_STR), "target": _opt(_STR), "reason": _STR},
    ),
    "gcs.LoopTiming": _obj(
        "Timing of one tick",
        {
            "tick_sample": _INT,
            "due_s": _NUM,
            "lateness_ms": _NUM,
            "processing_ms": _NUM,
            "tick_ms": _NUM,
            "receive_ms": _NUM,
            "sensor_packets": _INT,
            "echoes": _INT,
            "skipped": _INT,
        },
        optional=("tick_ms", "receive_ms"),
    ),
    "gcs.TimeSync": _obj(
        "TIMESYNC exchange",
        {
            "rtt_ms": _NUM,
            "offset_ms": _NUM,
            "accepted": _BOOL,
            "reason": _STR,
            "offset_estimate_ms": _OPT_NUM,
        },
    ),
    "gcs.Reference": _obj(
        "Reference and tracking error at a tick",
        {
            "tick_sample": _INT,
            "reference_rad": _NUM,
            "output_rad": _OPT_NUM,
            "output_stamp": _OPT_INT,
            "error_rad": _OPT_NUM,
        },
    ),
    "gcs.Codec": _obj(
        "MAVLink codec counters of one vehicle's link (cumulative)",
        {
            "signing": _BOOL,
            "datagrams": _INT,
            "messages": _INT,
            "garbage": _INT,
            "bad_crc": _INT,
            "unknown": _INT,
            "other_system": _INT,
            "sent": _INT,
            "unsigned": _INT,
            "bad_signature": _INT,
            "replayed": _INT,
            "rejected": _INT,
            "station_rejected": {"type": "object", "additionalProperties": _INT},
        },
        optional=("station_rejected",),
    ),
    "gcs.LogStats": _obj(
        "Log writer statistics", {"written": _INT, "dropped": _INT, "queue_capacity": _INT}
    ),
}

#: Topic suffix (after ``/V/``) -> schema name.
TOPIC_SCHEMAS: dict[str, str] = {
    "sensor": "gcs.SensorPacket",
    "command": "gcs.Command",
    "echo": "gcs.Echo",
    "link/sc": "gcs.LinkStats",
    "link/ca": "gcs.LinkStats",
    "delay_modes": "gcs.DelayModes",
    "estimator": "gcs.Estimator",
    "gains": "gcs.Gains",
    "gain_in_use": "gcs.GainInUse",
    "supervisor/state": "gcs.SupervisorState",
    "supervisor/events": "gcs.SupervisorEvent",
    "timing": "gcs.LoopTiming",
    "timesync": "gcs.TimeSync",
    "reference": "gcs.Reference",
    "codec": "gcs.Codec",
}

LOG_STATS_TOPIC = "/log/stats"


def schema_for_topic(topic: str) -> str | None:
    """Schema name of a topic (``/v1/link/sc`` -> ``gcs.LinkStats``), None if unknown."""
    if topic == LOG_STATS_TOPIC:
        return "gcs.LogStats"
    parts = topic.strip("/").split("/", 1)
    if len(parts) != 2:
        return None
    return TOPIC_SCHEMAS.get(parts[1])


def _finite(value: Any) -> Any:
    """Replace NaN/inf by None, recursively (only called when plain dumping fails)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def encode_json(data: Mapping[str, Any]) -> bytes:
    """Strict JSON (no NaN literals): non-finite numbers become null."""
    try:
        return json.dumps(data, allow_nan=False, separators=(",", ":")).encode()
    except ValueError:
        return json.dumps(_finite(data), allow_nan=False, separators=(",", ":")).encode()


# --------------------------------------------------------------------------- writer

_STOP = object()


class McapLog:
    """MCAP file written by a background thread from a bounded queue.

    Parameters
    ----------
    path
        File to create (overwritten).
    chunk_size
        Bytes per chunk (uncompressed); small, so a killed run loses little.
    chunk_interval_s
        A chunk is closed once it spans this much log time, or has been open this long,
        even when it is smaller: a killed run loses at most about this much.
    queue_size
        Records that can wait for the writer; beyond that :meth:`write` drops and counts.
    metadata
        Written once at the start as MCAP metadata ``run``.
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
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        self._chunk_size = chunk_size
        self._metadata = dict(metadata or {})
        self._flush_interval_s = flush_interval_s
        self.dropped = 0
        self.written = 0
        self.error: BaseException | None = None
        self._fh: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed by the thread
        try:
            compression = CompressionType.ZSTD
            self._writer = Writer(self._fh, chunk_size=chunk_size, compression=compression)
        except Exception:  # zstandard missing: uncompressed chunks are still valid MCAP
            self._writer = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.NONE)
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._writer.start(profile="", library="gimbal-ftc")
        if self._metadata:
            self._writer.add_metadata("run", self._metadata)
        self._thread.start()

    def write(self, topic: str, log_time_ns: int, data: Mapping[str, Any]) -> bool:
        """Queue one record; never blocks. Returns False (and counts it) when dropped."""
        if self._closed:
            self.dropped += 1
            return False
        try:
            self._queue.put_nowait((topic, log_time_ns, data))
        except queue.Full:
            self.dropped += 1
            return False
        return True

    @property
    def pending(self) -> int:
        return self._queue.qsize()

    def close(self, timeout_s: float = 10.0) -> None:
        """Drain the queue, write the log statistics and the summary: a finished file."""
        if self._closed:
            return
        self._closed = True
        self._queue.put((LOG_STATS_TOPIC, time.time_ns(), _STOP))
        self._thread.join(timeout_s)

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ thread side

    def _schema(self, topic: str) -> tuple[str, Mapping[str, Any]]:
        """Name and jsonschema of ``topic`` (the ground station's topic table)."""
        name = schema_for_topic(topic) or "gcs.Unknown"
        return name, SCHEMAS.get(name, {"type": "object", "title": name})

    def _channel(self, topic: str) -> int:
        channel = self._channel_ids.get(topic)
        if channel is not None:
            return channel
        name, schema = self._schema(topic)
        schema_id = self._schema_ids.get(name)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                name=name, encoding="jsonschema", data=json.dumps(schema).encode()
            )
            self._schema_ids[name] = schema_id
        channel = self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_id
        )
        self._channel_ids[topic] = channel
        return channel

    def _add(self, topic: str, log_time_ns: int, data: Mapping[str, Any]) -> None:
        channel = self._channel(topic)
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        self._writer.add_message(
            channel_id=channel,
            log_time=log_time_ns,
            data=encode_json(data),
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
                    item = self._queue.get(timeout=wait)
                except queue.Empty:
                    if opened is not None and time.monotonic() - opened >= interval_s:
                        self._close_chunk()
                        opened = None
                    self._fh.flush()
                    last_flush = time.monotonic()
                    continue
                topic, log_time_ns, data = item
                if data is _STOP:
                    self._add(
                        topic,
                        log_time_ns,
                        {
                            "written": self.written + 1,
                            "dropped": self.dropped,
                            "queue_capacity": self.queue_size,
                        },
                    )
                    break
                self._add(topic, log_time_ns, data)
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


# --------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class LoggedMessage:
    topic: str
    schema_name: str
    log_time_ns: int
    sequence: int
    data: bytes


@dataclass
class LogContents:
    """What a (possibly unfinished) log holds, read sequentially."""

    messages: list[LoggedMessage] = field(default_factory=list)
    schemas: dict[str, bytes] = field(default_factory=dict)  #: schema name -> schema JSON
    channel_schema: dict[str, str] = field(default_factory=dict)  #: topic -> schema name
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    finished: bool = False  #: the footer and closing magic were read
    error: str | None = None  #: why reading stopped early (truncated chunk, bad magic)


def read_log(path: str | Path) -> LogContents:
    """Read every message of a log in file order, stopping cleanly at a truncated end.

    A killed run leaves finished chunks followed by a partial one; the partial chunk is
    skipped and ``finished`` is False.
    """
    out = LogContents()
    schema_names: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with open(path, "rb") as fh:
        reader = StreamReader(fh, skip_magic=False)
        try:
            for record in reader.records:
                if isinstance(record, McapSchema):
                    schema_names[record.id] = record.name
                    out.schemas[record.name] = record.data
                elif isinstance(record, McapChannel):
                    name = schema_names.get(record.schema_id, "")
                    channels[record.id] = (record.topic, name)
                    out.channel_schema[record.topic] = name
                elif isinstance(record, McapMessage):
                    topic, name = channels.get(record.channel_id, ("?", ""))
                    out.messages.append(
                        LoggedMessage(topic, name, record.log_time, record.sequence, record.data)
                    )
                elif isinstance(record, Metadata):
                    out.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    out.finished = True
        except Exception as exc:  # truncated or corrupt tail: keep what was read
            out.finished = False
            out.error = f"{type(exc).__name__}: {exc}".strip().rstrip(":")
    return out
