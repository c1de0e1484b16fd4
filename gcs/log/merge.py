"""One log from the logs of a fleet's worker processes.

Each worker of ``gcs run --workers N`` writes its own MCAP file (its vehicles' topics are
disjoint: ``/v1/...`` to ``/v40/...`` in one, ``/v41/...`` on in the next), so no process
encodes another's records. At the end the parts are merged into the file asked for: every
message in log-time order (a streaming k-way merge: each part is already close to that
order), schemas and channels registered once per name and topic, each part's ``run``
metadata kept under its own name, and one ``/log/stats`` record for the whole (records
written, the parts' drops added up). The parts are read as the reader reads a killed run's
log, so a part cut short still gives its finished chunks.
"""

from __future__ import annotations

import heapq
import json
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from gcs.log.record import encode, json_schema
from gcs.log.stats import LOG_STATS_TOPIC, LogStatsRecord

#: (log time, part, channel id, sequence, data) of one message, and the part's records.
_Item = tuple[int, int, int, int, bytes]


def _messages(
    path: Path,
    part: int,
    schemas: dict[int, Schema],
    channels: dict[int, Channel],
    metadata: list[Metadata],
) -> Iterator[_Item]:
    with open(path, "rb") as fh:
        reader = StreamReader(fh, skip_magic=False)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Metadata):
                    metadata.append(record)
                elif isinstance(record, Message):
                    yield (record.log_time, part, record.channel_id, record.sequence, record.data)
        except Exception:  # a part cut short: what it had is kept
            return


def merge_logs(
    parts: Sequence[str | Path], out_path: str | Path, metadata: Mapping[str, str]
) -> int:
    """Merge ``parts`` into ``out_path`` (metadata ``run`` = ``metadata``); returns the
    number of messages written."""
    schemas: list[dict[int, Schema]] = [{} for _ in parts]
    channels: list[dict[int, Channel]] = [{} for _ in parts]
    metas: list[list[Metadata]] = [[] for _ in parts]
    streams = [
        _messages(Path(p), i, schemas[i], channels[i], metas[i]) for i, p in enumerate(parts)
    ]
    written = 0
    with open(out_path, "wb") as fh:
        writer = Writer(fh, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        writer.start(profile="", library="gimbal-ftc")
        writer.add_metadata("run", dict(metadata))
        schema_ids: dict[str, int] = {}
        channel_ids: dict[str, int] = {}
        mapped: dict[tuple[int, int], int] = {}
        dropped = capacity = 0
        last_ns = 0
        for log_time, part, channel_id, sequence, data in heapq.merge(*streams):
            channel = channels[part][channel_id]
            if channel.topic == LOG_STATS_TOPIC:
                stats = json.loads(data)
                dropped += int(stats.get("dropped", 0))
                capacity += int(stats.get("queue_capacity", 0))
                continue
            last_ns = max(last_ns, log_time)
            key = (part, channel_id)
            out_channel = mapped.get(key)
            if out_channel is None:
                schema = schemas[part].get(channel.schema_id)
                schema_id = 0
                if schema is not None:
                    schema_id = schema_ids.get(schema.name, 0)
                    if not schema_id:
                        schema_id = schema_ids[schema.name] = writer.register_schema(
                            schema.name, schema.encoding, schema.data
                        )
                out_channel = channel_ids.get(channel.topic)
                if out_channel is None:
                    out_channel = channel_ids[channel.topic] = writer.register_channel(
                        channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
                    )
                mapped[key] = out_channel
            writer.add_message(out_channel, log_time, data, log_time, sequence)
            written += 1
        stats_schema = writer.register_schema(
            LogStatsRecord.SCHEMA, "jsonschema", json.dumps(json_schema(LogStatsRecord)).encode()
        )
        stats_channel = writer.register_channel(LOG_STATS_TOPIC, "json", stats_schema)
        record = LogStatsRecord(written=written + 1, dropped=dropped, queue_capacity=capacity)
        writer.add_message(stats_channel, last_ns, encode(record), last_ns, 0)
        written += 1
        for i, found in enumerate(metas):
            for meta in found:
                writer.add_metadata(f"{meta.name}.worker{i + 1}", dict(meta.metadata))
        writer.finish()  # type: ignore[no-untyped-call]
    return written
