"""``gcs log check RUN.mcap``: validate a run log and print a summary;
``gcs log recover BROKEN.mcap -o FIXED.mcap``: make a finished file of a killed run's log.

Checks every message against the JSON schema stored with its channel (and that ground
station topics use the schema they are documented with, see :mod:`gcs.log.mcaplog`), that log
times never go back and sequence numbers increase on each topic, and that the writer's own
count (``/log/stats``) matches what is in the file. An unfinished file (a killed run) is
read up to its last finished chunk and reported as such; it passes unless
``--require-finished``. Exit status 0 when the log is valid, 1 when it is not, 2 when the
file cannot be read at all.

``recover`` reads the file front to back without its summary (a killed run has none),
keeps every record up to the first one that is not whole (a chunk cut short, or whose CRC
does not match), and writes them to a finished file (summary, footer, indexes) with a
``recovery`` metadata record saying what was kept; ``gcs log check`` then passes on it. It
prints how many messages and what time span were recovered.
"""

from __future__ import annotations

import argparse
import json
import os
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jsonschema

from gcs.errors import UsageError
from gcs.log.mcaplog import LOG_STATS_TOPIC, LogContents, read_log, schema_for_topic

#: Name of the metadata record a recovered file carries.
RECOVERY_METADATA = "recovery"

#: At most this many problems are printed (all are counted).
MAX_PRINTED = 20


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="log_command", metavar="ACTION", required=True)
    check = sub.add_parser("check", help="validate schemas, ordering and counts; summarise")
    check.add_argument("path", help="MCAP file written by gcs run (or any JSON-encoded MCAP)")
    check.add_argument(
        "--require-finished",
        action="store_true",
        help="fail when the file has no footer (the run did not end cleanly)",
    )
    check.add_argument("--quiet", action="store_true", help="print only problems and verdict")
    recover = sub.add_parser(
        "recover",
        help="write a finished file with every whole record of an unfinished one (a killed run)",
    )
    recover.add_argument("path", help="the unfinished (or damaged) MCAP file")
    recover.add_argument("-o", "--output", required=True, help="the finished file to write")


@dataclass
class CheckResult:
    """Outcome of :func:`check_log`."""

    contents: LogContents
    problems: list[str] = field(default_factory=list)
    counts: Counter[str] = field(default_factory=Counter)
    first_ns: dict[str, int] = field(default_factory=dict)
    last_ns: dict[str, int] = field(default_factory=dict)
    transitions: list[dict[str, Any]] = field(default_factory=list)
    writer_stats: dict[str, Any] | None = None
    decoded: dict[str, list[dict[str, Any]]] = field(default_factory=lambda: defaultdict(list))

    @property
    def ok(self) -> bool:
        return not self.problems


#: Topics whose decoded records the summary uses (kept in memory; others are not).
_KEEP = ("supervisor/events", "link/sc", "link/ca", "timing", "reference")


def check_log(path: str | Path) -> CheckResult:
    """Read and validate a log (see the module docstring)."""
    p = Path(path)
    if not p.exists():
        raise UsageError(f"{p}: file: no such file")
    contents = read_log(p)
    result = CheckResult(contents)
    problems = result.problems
    if contents.error and not contents.messages and not contents.schemas:
        problems.append(f"not a readable MCAP file ({contents.error})")
        return result
    validators: dict[str, jsonschema.protocols.Validator] = {}
    for name, raw in contents.schemas.items():
        try:
            schema = json.loads(raw)
            cls = jsonschema.validators.validator_for(schema)
            cls.check_schema(schema)
            validators[name] = cls(schema)
        except (ValueError, jsonschema.SchemaError) as exc:
            problems.append(f"schema {name}: not a valid JSON schema ({exc})")
    for topic, name in contents.channel_schema.items():
        expected = schema_for_topic(topic)
        if expected is not None and name != expected:
            problems.append(f"topic {topic}: schema {name!r}, expected {expected!r}")
    last_seq: dict[str, int] = {}
    for m in contents.messages:
        result.counts[m.topic] += 1
        prev = result.last_ns.get(m.topic)
        if prev is not None and m.log_time_ns < prev:
            problems.append(
                f"topic {m.topic}: log time goes back at message "
                f"{result.counts[m.topic]} ({m.log_time_ns} < {prev})"
            )
        seq = last_seq.get(m.topic)
        if seq is not None and m.sequence <= seq:
            problems.append(f"topic {m.topic}: sequence {m.sequence} after {seq}")
        last_seq[m.topic] = m.sequence
        result.first_ns.setdefault(m.topic, m.log_time_ns)
        result.last_ns[m.topic] = m.log_time_ns
        try:
            data = json.loads(m.data)
        except ValueError as exc:
            problems.append(
                f"topic {m.topic}: message {result.counts[m.topic]} is not JSON ({exc})"
            )
            continue
        validator = validators.get(m.schema_name)
        if validator is None:
            problems.append(f"topic {m.topic}: no schema")
            continue
        error = next(iter(validator.iter_errors(data)), None)
        if error is not None:
            where = "/".join(str(x) for x in error.absolute_path) or "(record)"
            problems.append(
                f"topic {m.topic}: message {result.counts[m.topic]}: {where}: {error.message}"
            )
            continue  # the summary uses valid records only
        if m.topic == LOG_STATS_TOPIC:
            result.writer_stats = data
        elif m.topic.split("/", 2)[-1] in _KEEP:
            result.decoded[m.topic].append(data)
        if m.topic.endswith("/supervisor/events") and data.get("kind") == "transition":
            result.transitions.append({"topic": m.topic, "log_time_ns": m.log_time_ns, **data})
    if contents.finished:
        stats = result.writer_stats
        if stats is None and RECOVERY_METADATA in contents.metadata:
            pass  # recovered from a killed run: the writer never wrote its statistics
        elif stats is None:
            problems.append(f"{LOG_STATS_TOPIC}: missing in a finished file")
        elif stats.get("written") != len(contents.messages):
            problems.append(
                f"{LOG_STATS_TOPIC}: writer wrote {stats.get('written')} messages, "
                f"the file holds {len(contents.messages)}"
            )
    return result


def _summary_lines(result: CheckResult) -> list[str]:
    c = result.contents
    lines = []
    total = sum(result.counts.values())
    if result.first_ns:
        t0 = min(result.first_ns.values())
        t1 = max(result.last_ns.values())
        span = (t1 - t0) / 1e9
    else:
        span = 0.0
    lines.append(
        f"{'finished' if c.finished else 'UNFINISHED (read to the last whole chunk)'}"
        f": {total} messages, {len(result.counts)} topics, {span:.1f} s"
    )
    meta = c.metadata.get("run")
    if meta:
        lines.append("run: " + ", ".join(f"{k}={v}" for k, v in sorted(meta.items()) if v))
    recovery = c.metadata.get(RECOVERY_METADATA)
    if recovery:
        lines.append("recovered: " + ", ".join(f"{k}={v}" for k, v in sorted(recovery.items())))
    if result.writer_stats is not None:
        lines.append(
            f"writer: written={result.writer_stats.get('written')} "
            f"dropped={result.writer_stats.get('dropped')}"
        )
    width = max((len(t) for t in result.counts), default=10)
    for topic in sorted(result.counts):
        n = result.counts[topic]
        dt = (result.last_ns[topic] - result.first_ns[topic]) / 1e9
        rate = f"{(n - 1) / dt:8.1f} Hz" if n > 1 and dt > 0 else "        -"
        lines.append(f"  {topic:<{width}}  {n:7d}  {rate}")
    t_start = min(result.first_ns.values(), default=0)
    for t in result.transitions:
        vehicle = t["topic"].split("/")[1]
        lines.append(
            f"  {vehicle} {(t['log_time_ns'] - t_start) / 1e9:8.3f} s  "
            f"{t.get('source')} -> {t.get('target')}: {t.get('reason')}"
        )
    for topic, records in sorted(result.decoded.items()):
        if topic.endswith("/link/sc") or topic.endswith("/link/ca"):
            last = records[-1]
            loss = last.get("loss_rate")
            lines.append(
                f"  {topic}: received={last.get('received')} lost={last.get('lost')} "
                f"dup={last.get('duplicates')} reordered={last.get('reordered')} "
                f"loss={'-' if loss is None else f'{loss:.3f}'} "
                f"inside={last.get('inside_certified_set')}"
            )
        elif topic.endswith("/timing") and records:
            proc = sorted(r["processing_ms"] for r in records)
            late = sorted(r["lateness_ms"] for r in records)
            p99 = proc[min(len(proc) - 1, int(0.99 * len(proc)))]
            lines.append(
                f"  {topic}: ticks={len(records)} processing_ms median="
                f"{proc[len(proc) // 2]:.3f} p99={p99:.3f} lateness_ms median="
                f"{late[len(late) // 2]:.3f} skipped="
                f"{sum(r['skipped'] for r in records)}"
            )
        elif topic.endswith("/reference"):
            errors = [r["error_rad"] for r in records if r.get("error_rad") is not None]
            if errors:
                rms = (sum(e * e for e in errors) / len(errors)) ** 0.5
                lines.append(
                    f"  {topic}: tracking error rms={rms:.4f} rad "
                    f"max={max(abs(e) for e in errors):.4f} rad"
                )
    return lines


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
    finished file ``output``; see the module docstring."""
    from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk
    from mcap.writer import CompressionType, Writer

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


def run_recover(args: argparse.Namespace) -> int:
    r = recover_log(args.path, args.output)
    state = "finished already" if r.finished else "unfinished"
    print(
        f"gcs log recover: {args.path} ({state}) -> {args.output}: {r.messages} messages "
        f"in {r.chunks} whole chunks, {r.span_s:.3f} s of log time"
        + (f"; {r.skipped} messages of undeclared channels left out" if r.skipped else "")
    )
    if r.stopped:
        print(f"  reading stopped {r.stopped}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.log_command == "recover":
        return run_recover(args)
    result = check_log(args.path)
    if not args.quiet:
        print(f"{args.path}:")
        for line in _summary_lines(result):
            print(line)
    if result.contents.error and result.contents.finished is False and not args.quiet:
        print(f"  note: reading stopped at: {result.contents.error}")
    if args.require_finished and not result.contents.finished:
        result.problems.append("file is not finished (no footer)")
    for problem in result.problems[:MAX_PRINTED]:
        print(f"problem: {problem}")
    if len(result.problems) > MAX_PRINTED:
        print(f"... and {len(result.problems) - MAX_PRINTED} more problems")
    verdict = "OK" if result.ok else f"FAILED ({len(result.problems)} problems)"
    print(f"gcs log check: {verdict}")
    return 0 if result.ok else 1
