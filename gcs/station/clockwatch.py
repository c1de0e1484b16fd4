"""Whether the vehicle's stamps still agree with the clock the ticks use (sans-IO).

A sensor packet stamped with vehicle sample ``k`` and received at local time ``recv`` has
an *apparent delay* on the ground station's estimate of the vehicle clock: the sample its
arrival falls in minus ``k``. On a link whose delay is at most ``tau_max`` samples it lies
in ``[low_samples, high_samples]`` (one sample of slack each side for processing). A packet
outside is suspect and held aside. What a run of suspects means depends on their delays:

- a run of ``run_packets`` suspects whose apparent delays agree (within
  ``spread_samples``) is a clock that moved: the vehicle's clock jumped, or the vehicle
  restarted and counts from zero again. The offset must be measured anew;
- a burst of late packets after a stall of the vehicle or of the network does not agree:
  their apparent delays fall by one per packet. One packet inside ends the run and the
  held packets are handed back, to be used as any late packet.

After a silence (LINK_LOST) the old offset is trusted again once ``verify_packets``
packets in a row fall inside: a blackout does not move the vehicle's clock, so the loop
can close again at once, without the half second a new measurement takes.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from enum import Enum
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class ClockWatchConfig:
    low_samples: int = -1
    high_samples: int = 4  #: tau_max + 1 for the paper's links (delays 0..3)
    run_packets: int = 8
    spread_samples: int = 4
    verify_packets: int = 5
    baseline_packets: int = 200  #: inside delays kept for the fastest delay

    @classmethod
    def for_link(cls, tau_max: int) -> ClockWatchConfig:
        """The window of a link whose delay is at most ``tau_max`` samples."""
        return cls(high_samples=tau_max + 1, spread_samples=tau_max + 1)


class ClockVerdict(Enum):
    INSIDE = "inside"  #: agrees with the clock
    SUSPECT = "suspect"  #: outside; held until the run decides
    CHANGED = "changed"  #: a run of agreeing suspects: the clock moved


@dataclass(frozen=True)
class ClockChange(Generic[T]):
    """A clock that moved: by how much, and the packets that showed it (of the new clock)."""

    shift_samples: int  #: stamps are this many samples ahead of the old clock (< 0: behind)
    first_stamp: int  #: the first stamp of the run
    newest_before: int | None  #: the newest stamp seen inside before the run
    items: tuple[T, ...]

    @property
    def restarted(self) -> bool:
        """The new stamps are nearer zero than the shift is large: the clock began again
        (the vehicle restarted) rather than stepped."""
        return self.shift_samples < 0 and 0 <= self.first_stamp < -self.shift_samples


@dataclass(frozen=True)
class Observation(Generic[T]):
    verdict: ClockVerdict
    #: Suspects handed back as late packets (not a moved clock), to be used as such.
    released: tuple[T, ...] = ()
    change: ClockChange[T] | None = None


class ClockWatch(Generic[T]):
    """Tells a moved vehicle clock from late packets; see the module docstring."""

    def __init__(self, config: ClockWatchConfig | None = None) -> None:
        self.config = config or ClockWatchConfig()
        self._suspects: list[tuple[int, int, T]] = []  # (stamp, apparent delay, item)
        self._inside: deque[int] = deque(maxlen=self.config.baseline_packets)
        self._newest: int | None = None
        #: Packets inside in a row (since the last suspect or :meth:`restart_run`).
        self.inside_run = 0
        self.changes = 0
        self.released = 0

    @property
    def holding(self) -> int:
        return len(self._suspects)

    @property
    def verified(self) -> bool:
        """Enough packets in a row agree with the clock to trust it again."""
        return self.inside_run >= self.config.verify_packets

    def restart_run(self) -> None:
        """Count the packets inside anew (after a silence, before trusting the clock)."""
        self.inside_run = 0

    def clear(self) -> None:
        """Forget everything (the clock was measured anew)."""
        self._suspects.clear()
        self._inside.clear()
        self._newest = None
        self.inside_run = 0

    def observe(self, stamp: int, delay_samples: int, item: T) -> Observation[T]:
        """One packet: its stamp and apparent delay on the current clock."""
        cfg = self.config
        if cfg.low_samples <= delay_samples <= cfg.high_samples:
            released = tuple(i for _, _, i in self._suspects)
            self.released += len(released)
            self._suspects.clear()
            self._inside.append(delay_samples)
            self._newest = stamp if self._newest is None else max(self._newest, stamp)
            self.inside_run += 1
            return Observation(ClockVerdict.INSIDE, released)
        self.inside_run = 0
        self._suspects.append((stamp, delay_samples, item))
        delays = [d for _, d, _ in self._suspects]
        dropped: list[T] = []
        # not one moved clock: the oldest that disagree with the newest were late packets
        while max(delays) - min(delays) > cfg.spread_samples:
            dropped.append(self._suspects.pop(0)[2])
            delays.pop(0)
        self.released += len(dropped)
        if len(self._suspects) < cfg.run_packets:
            return Observation(ClockVerdict.SUSPECT, tuple(dropped))
        # the smallest delay of each is the link's fastest mode, on either clock
        baseline = min(self._inside) if self._inside else 0
        shift = baseline - min(delays)
        change = ClockChange(
            shift, self._suspects[0][0], self._newest, tuple(i for _, _, i in self._suspects)
        )
        self.changes += 1
        self.clear()
        return Observation(ClockVerdict.CHANGED, tuple(dropped), change)
