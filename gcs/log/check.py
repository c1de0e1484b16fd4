"""Checking a run log: every message against the schema stored in its file, and the counts.

:func:`check_log` validates every message against the JSON schema stored with its channel,
checks that log times never go back and sequence numbers increase on each topic, and that
the writer's own count (``/log/stats``) matches what is in the file. An unfinished file (a
killed run) is read up to its last finished chunk and reported as such.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jsonschema

from gcs.errors import UsageError
from gcs.log.reader import LogContents, read_log
from gcs.log.recover import RECOVERY_METADATA
from gcs.log.stats import LOG_STATS_TOPIC

#: Topics (after ``/V/``) whose decoded records a summary uses (kept in memory; others not).
KEPT_TOPICS = ("supervisor/events", "link/sc", "link/ca", "timing", "reference")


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


def check_log(path: str | Path) -> CheckResult:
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
    validators: dict[str, jsonschema.protocols.Validator] = {}
    for name, raw in contents.schemas.items():
        try:
            schema = json.loads(raw)
            cls = jsonschema.validators.validator_for(schema)
            cls.check_schema(schema)
        except (ValueError, jsonschema.SchemaError) as exc:
            problems.append(f"schema {name}: not a valid JSON schema ({exc})")
            continue
        validators[name] = cls(schema)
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
