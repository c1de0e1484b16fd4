"""TIMESYNC client: round-trip time and the vehicle's clock offset (sans-IO).

A request carries ``tc1 = 0`` and ``ts1`` = our clock in ns; the vehicle answers with
``tc1`` = its clock in ns and ``ts1`` echoed. For a reply received at ``t3`` (our clock):

- round trip ``rtt = t3 - ts1``;
- offset ``tc1 - (ts1 + t3) / 2`` (vehicle clock minus ours), exact when both directions
  take the same time.

The link emulator delays each direction by whole samples drawn independently, so most
exchanges are asymmetric and their offset is off by up to half the round trip (5 ms for a
one-sample difference at 100 Hz, enough to shift every delay by a sample). Only replies
whose round trip is within ``rtt_tolerance_ns`` of the smallest recent round trip are
accepted (those crossed both directions at the smallest delay, symmetric), the offset is
the median of the accepted ones still within tolerance of the current minimum, and it is
trusted only after ``min_replies`` replies, so that the minimum has had a fair chance to be
a symmetric exchange.
Replies that match no pending request (duplicates, stale, foreign) are rejected.
"""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class TimeSyncConfig:
    #: Replies slower than this are never used (ns).
    max_rtt_ns: int = 200_000_000
    #: Accept replies at most this much slower than the fastest recent one (ns).
    rtt_tolerance_ns: int = 2_000_000
    #: Accepted samples needed before the offset is trusted.
    min_samples: int = 2
    #: Replies needed before the offset is trusted: enough exchanges that one crossing both
    #: directions at the smallest delay is likely among them (the minimum is then right).
    min_replies: int = 10
    #: Offsets kept for the median.
    history: int = 15
    #: Round trips kept to find the recent minimum.
    rtt_window: int = 200
    #: Pending requests remembered (older ones are forgotten: their replies are rejected).
    max_pending: int = 64


@dataclass(frozen=True)
class SyncSample:
    """One TIMESYNC exchange and whether it was used."""

    rtt_ns: int
    offset_ns: float
    accepted: bool
    reason: str  # "ok", "rtt_too_large", "slower_than_best", "no_request"


class TimeSync:
    """Clock offset estimator fed with TIMESYNC replies; the caller passes its clock."""

    def __init__(self, config: TimeSyncConfig | None = None) -> None:
        self.config = config or TimeSyncConfig()
        self._pending: deque[int] = deque()
        self._pending_set: set[int] = set()
        self._rtts: deque[int] = deque(maxlen=self.config.rtt_window)
        self._good: deque[tuple[int, float]] = deque(maxlen=self.config.history)
        self.accepted = 0
        self.rejected = 0
        self.replies = 0
        self._latched = False
        self.last_rtt_ns: int | None = None
        self._usable: list[float] = []
        self._offset_ns: float | None = None

    def request(self, now_ns: int) -> int:
        """Register a request sent now; returns the ``ts1`` to put in it."""
        ts1 = int(now_ns)
        while ts1 in self._pending_set:  # two requests in the same ns: keep ts1 unique
            ts1 += 1
        self._pending.append(ts1)
        self._pending_set.add(ts1)
        while len(self._pending) > self.config.max_pending:
            self._pending_set.discard(self._pending.popleft())
        return ts1

    def on_reply(self, tc1_ns: int, ts1_ns: int, now_ns: int) -> SyncSample:
        """Take a reply received at ``now_ns``."""
        if ts1_ns not in self._pending_set:
            self.rejected += 1
            return SyncSample(0, 0.0, False, "no_request")
        self._pending_set.discard(ts1_ns)
        self._pending.remove(ts1_ns)  # the set and the deque hold the same stamps
        rtt = int(now_ns) - int(ts1_ns)
        offset = tc1_ns - (ts1_ns + now_ns) / 2.0
        self.replies += 1
        if rtt < 0 or rtt > self.config.max_rtt_ns:
            self.rejected += 1
            return SyncSample(rtt, offset, False, "rtt_too_large")
        self._rtts.append(rtt)
        best = min(self._rtts)
        if rtt > best + self.config.rtt_tolerance_ns:
            self.rejected += 1
            return SyncSample(rtt, offset, False, "slower_than_best")
        self.last_rtt_ns = rtt
        self._good.append((rtt, offset))
        self.accepted += 1
        # An early reply accepted before a faster one was seen no longer counts.
        limit = best + self.config.rtt_tolerance_ns
        self._usable = [o for r, o in self._good if r <= limit]
        self._offset_ns = statistics.median(self._usable)
        return SyncSample(rtt, offset, True, "ok")

    @property
    def synced(self) -> bool:
        """Enough exchanges were seen, and enough of the fastest agreed on the offset.

        Once true it stays true: a faster exchange later refines the offset, it does not
        un-synchronise the clock.
        """
        if not self._latched:
            self._latched = (
                len(self._usable) >= self.config.min_samples
                and self.replies >= self.config.min_replies
            )
        return self._latched

    @property
    def offset_ns(self) -> float | None:
        """Vehicle clock minus ours (ns), or None before the first accepted reply."""
        return self._offset_ns

    @property
    def min_rtt_ns(self) -> int | None:
        return min(self._rtts) if self._rtts else None

    def to_vehicle_ns(self, local_ns: int) -> float | None:
        """Our time ``local_ns`` on the vehicle's clock (None until a reply is accepted)."""
        return None if self._offset_ns is None else local_ns + self._offset_ns

    def to_local_ns(self, vehicle_ns: float) -> float | None:
        """A vehicle-clock instant on our clock."""
        return None if self._offset_ns is None else vehicle_ns - self._offset_ns


class SamplePhase:
    """Where the vehicle's sample instants fall on our clock, from the sensor packets.

    The sensor packet of sample ``k`` leaves the vehicle at ``k * dt`` on its clock and the
    link delays it by a whole number of samples, so ``recv - k * dt`` (our receive time minus
    the sample instant) is the clock offset plus ``d * dt`` plus a little processing. Its
    minimum over a window is reached by packets with delay mode 0: it places the sample
    instants on our clock to within the processing jitter, which TIMESYNC alone cannot do
    when the two directions' delays differ (it is off by half the difference). This assumes
    the smallest delay mode (0) occurs within the window, as it does on any link whose
    delay chain can reach mode 0.
    """

    def __init__(self, dt_ns: int, window: int = 500, min_packets: int = 50) -> None:
        self.dt_ns = dt_ns
        self.window = window
        self.min_packets = min_packets
        self._mins: deque[tuple[int, int]] = deque()  # (index, recv - k dt), increasing
        self._index = 0
        self._last_stamp: int | None = None
        self.count = 0

    def on_status(self, stamp: int, recv_ns: int) -> None:
        if self._last_stamp is not None and stamp < self._last_stamp - 10 * self.window:
            self._mins.clear()  # the vehicle restarted: its clock began again
            self.count = 0
            self._last_stamp = None  # its new stamps are the ones to compare with
        self._last_stamp = stamp if self._last_stamp is None else max(self._last_stamp, stamp)
        r = recv_ns - stamp * self.dt_ns
        self._index += 1
        mins = self._mins
        while mins and mins[-1][1] >= r:
            mins.pop()
        mins.append((self._index, r))
        while mins[0][0] <= self._index - self.window:
            mins.popleft()
        self.count = min(self.count + 1, self.window)

    @property
    def offset_ns(self) -> float | None:
        """Vehicle clock minus ours, placing sample instants at the earliest arrivals (None
        until ``min_packets`` packets were seen)."""
        if self.count < self.min_packets or not self._mins:
            return None
        return float(-self._mins[0][1])
