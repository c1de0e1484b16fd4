"""Command receipts: the vehicle's own count of the command packets it received (sans-IO).

The echoes say which command packets were *used*. On a link that reorders, a packet that
arrives after a newer one is never used although it was not lost: on the paper's C/A
delay matrix about one packet in five is overtaken that way, so loss read from the echoes
has to be inferred through a model of the delays, and inherits its errors. The vehicle
therefore also reports, every few samples, how many distinct command stamps it has
received in time to be used since it booted (``NAMED_VALUE_INT`` ``CMD_RX``, stamped with
its sample ``k``), counting only stamps up to ``k - settle`` (``settle`` = the rows of a
packet: later stamps may still arrive in time). The loss over a span is one minus the
increase of that count over the commands the station sent with stamps in the span: exact,
whatever the link reorders or duplicates.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class ReceiptCounts:
    """Commands sent with stamps in a span and how many of them the vehicle received."""

    first_sample: int
    last_sample: int
    sent: int
    received: int

    @property
    def lost(self) -> int:
        return max(0, self.sent - self.received)

    @property
    def loss_rate(self) -> float | None:
        return None if self.sent <= 0 else self.lost / self.sent


@dataclass(frozen=True)
class _Report:
    sample: int
    received: int
    sent: int  # commands sent with stamps <= sample, counted since the first report's base


class CommandReceipts:
    """Pairs the station's sent command stamps with the vehicle's receipt reports."""

    def __init__(
        self,
        window_samples: int,
        keep_sent: int = 4000,
        report_every: int = 10,
        settle_samples: int = 0,
    ) -> None:
        """``settle_samples``: a report at sample ``k`` counts the stamps up to
        ``k - settle_samples``."""
        self.window_samples = window_samples
        self.settle_samples = settle_samples
        self._stamps: deque[int] = deque(maxlen=keep_sent)
        self._base = 0  # sent commands that fell out of ``_stamps``
        self._first: _Report | None = None
        self._recent: deque[_Report] = deque(maxlen=window_samples // max(1, report_every) + 2)
        #: Reports ignored: older than the newest one, or from before a restart.
        self.stale_reports = 0
        self.resets = 0
        self._max_gap = 20 * max(1, report_every) + keep_sent // 2

    def on_sent(self, stamp: int) -> None:
        """A command packet stamped ``stamp`` was sent (stamps increase)."""
        if self._stamps and stamp <= self._stamps[-1]:
            return
        if len(self._stamps) == self._stamps.maxlen:
            self._base += 1
        self._stamps.append(stamp)

    def _sent_through(self, sample: int) -> int:
        return self._base + bisect.bisect_right(self._stamps, sample)

    def on_report(self, sample: int, received: int) -> None:
        """The vehicle had received ``received`` distinct commands by its sample ``sample``."""
        newest = self._recent[-1] if self._recent else None
        if newest is not None:
            if sample <= newest.sample:
                self.stale_reports += 1
                return
            if received < newest.received or sample - newest.sample > self._max_gap:
                # the vehicle restarted (its count began again) or its clock moved: the
                # stamps we sent no longer line up with its samples
                self._first = None
                self._recent.clear()
                self.resets += 1
        report = _Report(sample, received, self._sent_through(sample - self.settle_samples))
        if self._first is None:
            self._first = report
        self._recent.append(report)

    def _between(self, a: _Report, b: _Report) -> ReceiptCounts:
        return ReceiptCounts(a.sample, b.sample, b.sent - a.sent, b.received - a.received)

    def total(self) -> ReceiptCounts | None:
        """Counts since the first report (None before two reports)."""
        if self._first is None or not self._recent or self._recent[-1] is self._first:
            return None
        return self._between(self._first, self._recent[-1])

    def window(self) -> ReceiptCounts | None:
        """Counts over about the last ``window_samples`` (None before two reports)."""
        if len(self._recent) < 2:
            return None
        last = self._recent[-1]
        start = next(
            (r for r in self._recent if r.sample >= last.sample - self.window_samples),
            self._recent[0],
        )
        if start is last:
            start = self._recent[-2]
        return self._between(start, last)
