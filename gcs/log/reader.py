"""Reading a run log: every message in file order, also from a file a killed run left."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel as McapChannel
from mcap.records import Footer, Metadata
from mcap.records import Message as McapMessage
from mcap.records import Schema as McapSchema
from mcap.stream_reader import StreamReader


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
