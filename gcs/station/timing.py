"""How long the loop takes, tick by tick: processing time (packets in to command out) and
lateness, over a window (sans-IO: the shell measures, this keeps the numbers)."""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class TickTiming:
    """The shell's measurement of one tick (local ns)."""

    sample: int
    due_ns: int
    start_ns: int
    end_ns: int  #: the command was sent
    skipped: int = 0  #: samples passed over because the tick came late
    receive_ns: int = 0  #: spent parsing and taking this tick's packets as they came

    @property
    def processing_ms(self) -> float:
        """Packet in to command out: the receive time plus the tick's own."""
        return (self.end_ns - self.start_ns + self.receive_ns) / 1e6

    @property
    def lateness_ms(self) -> float:
        return (self.start_ns - self.due_ns) / 1e6


class LoopTiming:
    """Processing times of the last ``window`` ticks, the last lateness, skipped samples."""

    def __init__(self, window: int) -> None:
        self._processing_ms: deque[float] = deque(maxlen=window)
        self.last_lateness_ms: float | None = None
        self.skipped = 0

    def add(self, timing: TickTiming) -> None:
        self._processing_ms.append(timing.processing_ms)
        self.last_lateness_ms = timing.lateness_ms
        self.skipped += timing.skipped

    @property
    def last_ms(self) -> float | None:
        return self._processing_ms[-1] if self._processing_ms else None

    @property
    def median_ms(self) -> float | None:
        return statistics.median(self._processing_ms) if self._processing_ms else None

    @property
    def p99_ms(self) -> float | None:
        if not self._processing_ms:
            return None
        ordered = sorted(self._processing_ms)
        return ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]
