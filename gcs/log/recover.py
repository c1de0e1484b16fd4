"""Recovering a killed run's log: every whole record of an unfinished file, in a finished one.

:func:`recover_log` reads the file front to back without its summary (a killed run has
none), keeps every record up to the first one that is not whole (a chunk cut short, or whose
CRC does not match), and writes them to a finished file (summary, footer, indexes) with a
``recovery`` metadata record saying what was kept; ``gcs log check`` then passes on it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from gcs.errors import UsageError

#: Name of the metadata record a recovered file carries.
RECOVERY_METADATA = "recovery"


@dataclass
class Recovery:
    """What :func:`recover_log` kept."""

    messages: int = 0
    chunks: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    finished: bool = False  #: the source had its footer (nothing was lost)
    stopped: str = ""  #: why reading stopped before the end, if it did
    skipped: int = 0  #: messages of a channel never declared (cannot be kept)

    @property
    def span_s(self) -> float:
        if self.first_ns is None or self.last_ns is None:
            return 0.0
        return (self.last_ns - self.first_ns) / 1e9


def recover_log(source: str | Path, output: str | Path) -> Recovery:
    """Copy every whole record of ``source`` (read sequentially, CRCs checked) into the
    finished file ``output``; see the module docstring.

    Raises
    ------
    UsageError
        When ``source`` does not exist, is ``output``, or holds no MCAP at all.
    """
    src, dst = Path(source), Path(output)
    if not src.exists():
        raise UsageError(f"{src}: file: no such file")
    if src.resolve() == dst.resolve():
        raise UsageError(f"{dst}: --output: must differ from the file recovered")
    out = Recovery()
    schemas: dict[int, int] = {}  # source schema id -> output id
    channels: dict[int, int] = {}
    metadata: list[tuple[str, dict[str, str]]] = []
    with open(src, "rb") as fh, open(dst, "wb") as sink:
        try:
            writer = Writer(sink, compression=CompressionType.ZSTD)
        except Exception:  # zstandard missing
            writer = Writer(sink, compression=CompressionType.NONE)
        started = False

        def start(profile: str = "", library: str = "gimbal-ftc (recovered)") -> None:
            nonlocal started
            if not started:
                writer.start(profile=profile, library=library)
                started = True

        def take(record: object) -> None:
            if isinstance(record, Header):
                start(record.profile, record.library)
            elif isinstance(record, Schema):
                start()
                schemas[record.id] = writer.register_schema(
                    record.name, record.encoding, record.data
                )
            elif isinstance(record, Channel):
                start()
                channels[record.id] = writer.register_channel(
                    record.topic,
                    record.message_encoding,
                    schemas.get(record.schema_id, 0),
                    dict(record.metadata),
                )
            elif isinstance(record, Message):
                start()
                channel = channels.get(record.channel_id)
                if channel is None:
                    out.skipped += 1
                    return
                writer.add_message(
                    channel, record.log_time, record.data, record.publish_time, record.sequence
                )
                out.messages += 1
                out.first_ns = (
                    record.log_time if out.first_ns is None else min(out.first_ns, record.log_time)
                )
                out.last_ns = (
                    record.log_time if out.last_ns is None else max(out.last_ns, record.log_time)
                )
            elif isinstance(record, Metadata) and record.name != RECOVERY_METADATA:
                metadata.append((record.name, dict(record.metadata)))
            elif isinstance(record, Footer):
                out.finished = True

        try:
            for record in StreamReader(fh, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    inner = breakup_chunk(record, validate_crc=True)  # whole, or none of it
                    out.chunks += 1
                    for r in inner:
                        take(r)
                else:
                    take(record)
        except Exception as exc:  # a truncated tail, a bad CRC: keep what came before
            where = fh.tell()
            out.stopped = f"at byte {where}: {type(exc).__name__}: {exc}".strip().rstrip(":")
        if not started and out.messages == 0 and not schemas:
            sink.close()
            dst.unlink(missing_ok=True)
            raise UsageError(f"{src}: not a readable MCAP file ({out.stopped or 'empty'})")
        start()
        for name, data in metadata:
            writer.add_metadata(name, data)
        writer.add_metadata(
            RECOVERY_METADATA,
            {
                "source": os.path.basename(src),
                "messages": str(out.messages),
                "chunks": str(out.chunks),
                "first_log_time_ns": str(out.first_ns or 0),
                "last_log_time_ns": str(out.last_ns or 0),
                "stopped": out.stopped or ("footer (finished)" if out.finished else "end of file"),
            },
        )
        writer.finish()  # type: ignore[no-untyped-call]
    return out
