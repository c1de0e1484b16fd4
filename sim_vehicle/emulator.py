"""The link emulator's core, sans-IO: per-direction link models and a delivery scheduler.

Side ``a`` is the vehicle, side ``b`` the ground station. Datagrams from a to b cross the
sensor-to-controller link (the scenario's ``links.sc``), datagrams from b to a the
controller-to-actuator link (``links.ca``). Each direction has its own
:class:`gcs.model.linkmodel.LinkModel`, seeded from the emulator's seed.

Every datagram is forwarded or dropped as a network would, whatever it contains; it is
parsed only to log what it was (message ids, seq, stamps) and garbage is counted.

Sample phase: a link's delay mode changes once per sample period. A datagram stamped with
a vehicle sample (GIMBAL_DEVICE_ATTITUDE_STATUS, SET_/ACTUATOR_CONTROL_TARGET) takes the
chain step of its stamp, so consecutive stamps get consecutive steps however late each is
sent, and the delay modes the ground station measures from stamps follow the chain. For
other traffic the emulator aligns its sample grid to the traffic: the first datagram of a
direction falls in the middle of a sample. Link time (for timelines and blackouts) counts
from the first datagram the emulator saw, in either direction.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs.model.linkmodel import LinkConfig, LinkModel
from gcs.wire import protocol

#: Stamps further than this from the emulator's clock re-anchor the stamp axis (a sender
#: restarted, or a stamp not to be believed: it must not make the chain run ahead).
MAX_STAMP_GAP_S = 1.0
#: For this long after a stamped datagram, unstamped ones follow the stamped chain step.
STAMP_HOLD_S = 1.0

#: direction name -> (from side, to side)
DIRECTIONS: dict[str, tuple[str, str]] = {"sc": ("a", "b"), "ca": ("b", "a")}
DIRECTION_FROM_SIDE: dict[str, str] = {"a": "sc", "b": "ca"}


@dataclass(frozen=True)
class PacketInfo:
    """What a datagram held, as far as it parses (for matching log records)."""

    msg_ids: tuple[int, ...] = ()
    msg_types: tuple[str, ...] = ()
    seqs: tuple[int, ...] = ()
    src_systems: tuple[int, ...] = ()
    stamps: tuple[int | None, ...] = ()
    parsed: bool = False


@dataclass(frozen=True)
class PacketFate:
    """The emulator's decision for one datagram."""

    index: int  # per direction, from 0
    direction: str  # "sc" or "ca"
    received_s: float  # emulator clock when it arrived
    link_time_s: float  # the link model's time for it
    sample: int
    mode: int
    dropped: bool
    reason: str  # delivered, loss, burst, blackout, no_peer
    delay_s: float
    duplicate: bool
    due_s: float | None  # emulator clock when it is to be sent on (None: dropped)
    size: int
    info: PacketInfo


@dataclass(order=True)
class Delivery:
    due_s: float
    order: int
    direction: str = field(compare=False)
    datagram: bytes = field(compare=False)
    fate_index: int = field(compare=False)
    copy: int = field(compare=False, default=0)


@dataclass
class DirectionStats:
    offered: int = 0
    delivered: int = 0
    duplicated: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    unparsed: int = 0  # datagrams that held no MAVLink message
    bytes: int = 0
    sent: int = 0  # copies actually handed to the shell

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


def direction_seeds(seed: int) -> dict[str, int]:
    """Independent seeds for the two directions derived from the emulator's seed."""
    children = np.random.SeedSequence(seed).spawn(2)
    return {
        "sc": int(children[0].generate_state(1)[0]),
        "ca": int(children[1].generate_state(1)[0]),
    }


class EmulatorCore:
    """Decides each datagram's fate and holds the delivery schedule (a heap)."""

    def __init__(self, sc: LinkConfig, ca: LinkConfig, seed: int, phase_lock: bool = True) -> None:
        seeds = direction_seeds(seed)
        self.configs = {"sc": sc, "ca": ca}
        self.links = {"sc": LinkModel(sc, seeds["sc"]), "ca": LinkModel(ca, seeds["ca"])}
        self.stats = {"sc": DirectionStats(), "ca": DirectionStats()}
        self.phase_lock = phase_lock
        self._origin_s: float | None = None
        self._start_s: dict[str, float] = {}
        self._heap: list[Delivery] = []
        self._order = 0
        self._codec = protocol.MavlinkCodec(0, 0)
        # stamp sample -> chain step, per direction: (stamp, step) at the anchor
        self._stamp_base: dict[str, tuple[int, int]] = {}
        self._stamped_at: dict[str, float] = {}  # emulator time of the newest stamped datagram
        self._stamped_time: dict[str, float] = {}  # its link time

    def completion(self, direction: str) -> NDArray[np.float64]:
        """The completion of the partly unknown delay-mode matrix drawn for ``direction``."""
        return self.links[direction].completion

    def clock_time(self, direction: str, now_s: float) -> float:
        """Link time of a datagram at ``now_s`` from the emulator's clock (phase-locked)."""
        dt = self.configs[direction].dt_s
        if self._origin_s is None:
            self._origin_s = now_s
        if direction not in self._start_s:
            if self.phase_lock:
                whole = math.floor((now_s - self._origin_s) / dt)
                self._start_s[direction] = now_s - dt / 2 - whole * dt
            else:
                self._start_s[direction] = self._origin_s
        return max(0.0, now_s - self._start_s[direction])

    def link_time(self, direction: str, now_s: float, stamp_sample: int | None = None) -> float:
        """Link-model time of a datagram that arrives at ``now_s`` (see module docstring).

        A datagram stamped with its sample (``stamp_sample``) takes the chain step of that
        sample: consecutive stamps get consecutive steps however late each one is sent.
        An unstamped datagram in a stamped stream takes the newest stamped step (it does not
        advance the chain); without stamped traffic the emulator's clock decides.
        """
        dt = self.configs[direction].dt_s
        clock_t = self.clock_time(direction, now_s)
        recent = self._stamped_at.get(direction)
        if stamp_sample is None:
            if recent is not None and now_s - recent < STAMP_HOLD_S:
                return max(clock_t - STAMP_HOLD_S, self._stamped_time[direction])
            return clock_t
        clock_sample = math.floor(clock_t / dt)
        base = self._stamp_base.get(direction)
        max_gap = round(MAX_STAMP_GAP_S / dt)
        if base is None or abs(stamp_sample - base[0] + base[1] - clock_sample) > max_gap:
            # first stamp, a restarted sender, or a stamp we cannot believe: re-anchor
            base = (stamp_sample, clock_sample)
            self._stamp_base[direction] = base
        t = (stamp_sample - base[0] + base[1] + 0.5) * dt
        self._stamped_at[direction] = now_s
        self._stamped_time[direction] = max(t, self._stamped_time.get(direction, 0.0))
        return t

    def stamp_sample(self, direction: str, info: PacketInfo) -> int | None:
        """The vehicle sample a datagram is stamped with (STATUS, command, echo), if any."""
        dt = self.configs[direction].dt_s
        for msg_id, stamp in zip(info.msg_ids, info.stamps, strict=True):
            if stamp is None:
                continue
            if msg_id == protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS:
                return protocol.ms_to_sample(stamp, dt)
            if msg_id in (
                protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
                protocol.MSG_ID_ACTUATOR_CONTROL_TARGET,
            ):
                return protocol.usec_to_sample(stamp, dt)
        return None

    def inspect(self, datagram: bytes) -> PacketInfo:
        msgs = self._codec.parse(datagram)
        if not msgs:
            return PacketInfo()
        return PacketInfo(
            msg_ids=tuple(int(m.get_msgId()) for m in msgs),
            msg_types=tuple(str(m.get_type()) for m in msgs),
            seqs=tuple(int(m.get_seq()) for m in msgs),
            src_systems=tuple(int(m.get_srcSystem()) for m in msgs),
            stamps=tuple(protocol.stamp_of(m) for m in msgs),
            parsed=True,
        )

    def offer(
        self, direction: str, datagram: bytes, now_s: float, has_peer: bool = True
    ) -> PacketFate:
        """A datagram arrived at ``now_s`` for ``direction``; decide and schedule it.

        ``has_peer`` is False when the far side's address is not known yet (a ``udpin`` side
        that has not heard from anyone): the datagram is dropped as ``no_peer``, but the
        link model still draws its fate so that the random stream does not depend on it.
        """
        stats = self.stats[direction]
        index = stats.offered
        stats.offered += 1
        stats.bytes += len(datagram)
        info = self.inspect(datagram)
        if not info.parsed:
            stats.unparsed += 1
        t = self.link_time(direction, now_s, self.stamp_sample(direction, info))
        decision = self.links[direction].decide(t)
        dropped, reason = decision.dropped, decision.reason
        if not dropped and not has_peer:
            dropped, reason = True, "no_peer"
        due: float | None = None
        if dropped:
            stats.dropped[reason] = stats.dropped.get(reason, 0) + 1
        else:
            stats.delivered += 1
            due = now_s + decision.delay_s
            copies = 2 if decision.duplicate else 1
            if decision.duplicate:
                stats.duplicated += 1
            for copy in range(copies):
                heapq.heappush(
                    self._heap, Delivery(due, self._order, direction, datagram, index, copy)
                )
                self._order += 1
        return PacketFate(
            index=index,
            direction=direction,
            received_s=now_s,
            link_time_s=t,
            sample=decision.sample,
            mode=decision.mode,
            dropped=dropped,
            reason=reason,
            delay_s=decision.delay_s,
            duplicate=decision.duplicate,
            due_s=due,
            size=len(datagram),
            info=info,
        )

    def next_due_s(self) -> float | None:
        """When the next scheduled datagram is due (None when nothing is scheduled)."""
        return self._heap[0].due_s if self._heap else None

    def pop_due(self, now_s: float) -> list[Delivery]:
        """Every scheduled datagram due at or before ``now_s``, in due order."""
        out = []
        while self._heap and self._heap[0].due_s <= now_s:
            d = heapq.heappop(self._heap)
            self.stats[d.direction].sent += 1
            out.append(d)
        return out

    @property
    def pending(self) -> int:
        return len(self._heap)

    def garbage_count(self) -> int:
        c = self._codec.counters
        return c.garbage + c.bad_crc + c.unknown


def empirical_transitions(
    modes: list[int], n_modes: int
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Row-normalised transition matrix of a mode sequence, and the counts behind it."""
    counts = np.zeros((n_modes, n_modes), dtype=np.int64)
    for i, j in itertools.pairwise(modes):
        counts[i, j] += 1
    sums = counts.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(sums > 0, counts / np.maximum(sums, 1), np.nan)
    return p, counts
