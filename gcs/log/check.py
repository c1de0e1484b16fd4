"""Checking a run log: every message against the schema stored in its file, and the counts.

:func:`check_log` validates every message against the JSON schema stored with its channel,
checks that log times never go back and sequence numbers increase on each topic, and that
the writer's own count (``/log/stats``) matches what is in the file. An unfinished file (a
killed run) is read up to its last finished chunk and reported as such.

A log of another version is still checked against its own schemas; for each topic whose
record type this version knows (``record_type_of``), a difference between the stored schema
and this version's (:func:`gcs.log.record.json_schema`) is noted, with the fields that
differ, so that a reader of the log knows why its fields are not what it expects.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jsonschema

from gcs.errors import UsageError
from gcs.log.reader import LogContents, read_log
from gcs.log.record import LogRecord, json_schema
from gcs.log.recover import RECOVERY_METADATA
from gcs.log.stats import LOG_STATS_TOPIC

#: Topic -> the record type this version writes on it (None: not one it knows).
RecordTypes = Callable[[str], type[LogRecord] | None]

#: Topics (after ``/V/``) whose decoded records a summary uses (kept in memory; others not).
KEPT_TOPICS = ("supervisor/events", "link/sc", "link/ca", "timing", "reference")


@dataclass
class CheckResult:
    """Outcome of :func:`check_log`."""

    contents: LogContents
    problems: list[str] = field(default_factory=list)
    #: Topics written with another version's schema, one line each (not problems).
    other_version: list[str] = field(default_factory=list)
    counts: Counter[str] = field(default_factory=Counter)
    first_ns: dict[str, int] = field(default_factory=dict)
    last_ns: dict[str, int] = field(default_factory=dict)
    transitions: list[dict[str, Any]] = field(default_factory=list)
    writer_stats: dict[str, Any] | None = None
    decoded: dict[str, list[dict[str, Any]]] = field(default_factory=lambda: defaultdict(list))

    @property
    def ok(self) -> bool:
        return not self.problems


def check_log(path: str | Path, record_type_of: RecordTypes | None = None) -> CheckResult:
    """Read and validate a log (see the module docstring).

    Raises
    ------
    UsageError
        When the file does not exist.
    """
    p = Path(path)
    if not p.exists():
        raise UsageError(f"{p}: file: no such file")
    contents = read_log(p)
    result = CheckResult(contents)
    problems = result.problems
    if contents.error and not contents.messages and not contents.schemas:
        problems.append(f"not a readable MCAP file ({contents.error})")
        return result
    stored: dict[str, Any] = {}
    validators: dict[str, jsonschema.protocols.Validator] = {}
    for name, raw in contents.schemas.items():
        try:
            schema = json.loads(raw)
            cls = jsonschema.validators.validator_for(schema)
            cls.check_schema(schema)
        except (ValueError, jsonschema.SchemaError) as exc:
            problems.append(f"schema {name}: not a valid JSON schema ({exc})")
            continue
        stored[name] = schema
        validators[name] = cls(schema)
    if record_type_of is not None:
        for topic, name in contents.channel_schema.items():
            note = _version_note(topic, name, stored.get(name), record_type_of(topic))
            if note is not None:
                result.other_version.append(note)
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
        elif m.topic.split("/", 2)[-1] in KEPT_TOPICS:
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


def _version_note(
    topic: str, name: str, stored: Mapping[str, Any] | None, cls: type[LogRecord] | None
) -> str | None:
    """What differs between a topic's stored schema and this version's record type (None:
    nothing, or a topic this version does not know, or a stored schema that is unusable)."""
    if cls is None or stored is None:
        return None
    current = json_schema(cls)
    same = _same(stored, current)
    if name == cls.SCHEMA and same:
        return None
    note = f"topic {topic}: written by another version"
    if name != cls.SCHEMA:
        note += f" (schema {name!r}, this version's is {cls.SCHEMA!r})"
    if not same:
        note += ": " + (schema_difference(stored, current) or "the same fields, other keywords")
    return note


def _same(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Equal schemas, whatever the order of ``required``."""

    def normal(s: Mapping[str, Any]) -> dict[str, Any]:
        required = s.get("required")
        if not isinstance(required, list):
            return dict(s)
        return {**s, "required": sorted(map(str, required))}

    return normal(a) == normal(b)


def schema_difference(stored: Mapping[str, Any], current: Mapping[str, Any]) -> str:
    """How the object schema ``stored`` differs from ``current``, field by field: fields only
    in one of them, fields of another type, fields required in only one ('' when the fields
    are the same and only the title or other keywords differ)."""
    old = stored.get("properties") or {}
    new = current.get("properties") or {}
    old_required = set(stored.get("required") or ())
    new_required = set(current.get("required") or ())
    parts = []
    changes = (
        ("fields only in the file", [k for k in old if k not in new]),
        ("fields only in this version", [k for k in new if k not in old]),
        ("of another type", [k for k in new if k in old and old[k] != new[k]]),
        ("required only in this version", sorted((new_required - old_required) & set(old))),
        ("required only in the file", sorted((old_required - new_required) & set(new))),
    )
    for label, names in changes:
        if names:
            parts.append(f"{label}: {', '.join(names)}")
    if not parts and stored.get("title") != current.get("title"):
        parts.append(f"title {stored.get('title')!r}, this version's {current.get('title')!r}")
    return "; ".join(parts)
