"""The log writer's own record: how many records it wrote and dropped (``/log/stats``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from gcs.log.record import LogRecord

#: Topic of the writer's statistics, written once when the log is closed.
LOG_STATS_TOPIC = "/log/stats"


@dataclass(frozen=True, slots=True)
class LogStatsRecord(LogRecord):
    """Log writer statistics"""

    SCHEMA: ClassVar[str] = "gcs.LogStats"
    written: int  #: messages in the file, this one included
    dropped: int  #: records refused because the queue was full, the log closed, or unencodable
    queue_capacity: int
