"""The ground station's clock for one vehicle: where the vehicle's samples fall on ours.

TIMESYNC (:class:`gcs.station.timesync.TimeSync`) measures the round trip and a first
offset; the sample instants are then placed by the sensor packets' earliest arrivals
(:class:`gcs.station.timesync.SamplePhase`), because TIMESYNC over a link whose two
directions delay by different whole samples is off by half their difference (5 ms at
100 Hz, enough to miscount every delay). The earliest arrivals give the phase within a
sample exactly, but not how many whole samples late they are: on a link that never
delivers in the same sample (a constant latency) they are all late. That count is taken
from TIMESYNC (:data:`LATE_ROUNDING`), whose fastest exchanges are symmetric to within a
sample on such a link, as on any route that takes as long both ways; it is worked out
anew from both estimates whenever the offset is asked for, so that it follows the
earliest arrivals as they improve. Once trusted, every sensor packet is checked
against the clock (:class:`gcs.station.clockwatch.ClockWatch`): a run of packets that agree
with each other but not with the clock is a vehicle that restarted or a clock that jumped.

States and the inputs that move them (:data:`RULES`; an input not in the table for the
state changes nothing):

===========  ==========  ===========  ==================================================
state        input       next         when
===========  ==========  ===========  ==================================================
MEASURING    MEASURED    TRUSTED      TIMESYNC agreed and the sample phase is placed
TRUSTED      SILENCE     CHECKING     the supervisor declared LINK_LOST
CHECKING     AGREED      TRUSTED      enough sensor packets in a row agree with the clock
TRUSTED      MOVED       MEASURING    the vehicle's clock moved: measured anew
CHECKING     MOVED       MEASURING    (the same, after a silence)
===========  ==========  ===========  ==================================================

Ticks run only while TRUSTED. Packets that arrive before the clock is trusted are kept
(:data:`PRESYNC_BUFFER`) for the first tick; before TIMESYNC's first answer they cannot even
be placed and wait in a buffer of their own.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field
from enum import StrEnum

from gcs.station.clockwatch import ClockChange, ClockVerdict, ClockWatch, ClockWatchConfig
from gcs.station.timesync import SamplePhase, SyncSample, TimeSync, TimeSyncConfig
from gcs.units import NS_PER_S
from gcs.wire.protocol import Echo, StatusReport

#: Packets kept from before the clock is synchronised, for the first tick.
PRESYNC_BUFFER = 1000
#: Before the clock is trusted (afterwards the clock watch judges every packet), a
#: sensor packet or echo stamped ahead of the vehicle's clock (TIMESYNC's estimate) by more
#: than a sample and the fastest round trip (at most this) cannot have been sent yet, and
#: one older than the past limit is of no use; one such packet would otherwise skew the
#: sample phase.
FUTURE_LIMIT_S = 0.5
PAST_LIMIT_S = 1.0

#: Whole samples the earliest arrivals are late: TIMESYNC minus their phase, in samples,
#: plus this, rounded down (at least 0). A quarter sample: the fastest exchange on a link
#: whose S/C direction reaches delay 0 may still be half a sample asymmetric (commands one
#: sample slower), which must round to 0.
LATE_ROUNDING = 0.25

#: A sensor packet with its receive time (local ns).
Received = tuple[StatusReport, int]
#: An echo with its receive time (local ns).
ReceivedEcho = tuple[Echo, int]


class ClockState(StrEnum):
    MEASURING = "measuring"  #: TIMESYNC and the sample phase are being measured
    TRUSTED = "trusted"  #: ticks run; every sensor packet is checked against the clock
    CHECKING = "checking"  #: after a silence: trusted again once packets agree with it


class ClockInput(StrEnum):
    MEASURED = "measured"
    SILENCE = "silence"
    AGREED = "agreed"
    MOVED = "moved"


RULES: dict[tuple[ClockState, ClockInput], ClockState] = {
    (ClockState.MEASURING, ClockInput.MEASURED): ClockState.TRUSTED,
    (ClockState.TRUSTED, ClockInput.SILENCE): ClockState.CHECKING,
    (ClockState.CHECKING, ClockInput.AGREED): ClockState.TRUSTED,
    (ClockState.TRUSTED, ClockInput.MOVED): ClockState.MEASURING,
    (ClockState.CHECKING, ClockInput.MOVED): ClockState.MEASURING,
}


@dataclass(frozen=True)
class ClockTransition:
    """A change of the clock's state, with the reason to show the operator."""

    source: ClockState
    target: ClockState
    reason: str
    #: For MOVED: how the vehicle's clock moved.
    change: ClockChange[Received] | None = None


@dataclass
class Offered:
    """What one packet offered to the clock led to."""

    #: Packets taken into the inbox by this offer (it may release packets held before).
    status: list[Received] = field(default_factory=list)
    echoes: list[ReceivedEcho] = field(default_factory=list)
    transitions: list[ClockTransition] = field(default_factory=list)


@dataclass(frozen=True)
class ClockConfig:
    dt_ns: int
    #: The tick for a sample is due this long after its instant.
    tick_guard_ns: int
    #: A sensor packet arriving up to this long after a sample instant has that sample's
    #: delay.
    delay_tolerance_ns: int
    watch: ClockWatchConfig
    timesync: TimeSyncConfig | None = None
    sync_interval_s: float = 0.005  #: TIMESYNC request period before the clock is trusted
    resync_interval_s: float = 0.1  #: ... and once trusted (it keeps refining)


class StationClock:
    """The vehicle's clock as the ticks use it (sans-IO); see the module docstring."""

    def __init__(self, config: ClockConfig, now_ns: int) -> None:
        self.config = config
        self.state = ClockState.MEASURING
        #: Vehicle clocks seen (a restart or a clock jump starts a new one).
        self.epoch = 0
        #: Packets refused, by reason (``future_stamp``, ``past_stamp``).
        self.rejected: Counter[str] = Counter()
        #: Sensor packets and echoes received before TIMESYNC's first answer.
        self._unplaced: list[Received | ReceivedEcho] = []
        self._measure_anew()
        self._next_request_ns = now_ns

    def _measure_anew(self) -> None:
        """Everything measured on one vehicle clock starts over."""
        cfg = self.config
        self.sync = TimeSync(cfg.timesync)
        self.phase = SamplePhase(cfg.dt_ns)
        #: Stamps the sample phase has seen (it takes each stamp's first arrival only).
        self._phase_stamps: deque[int] = deque(maxlen=2 * self.phase.window)
        self._phase_seen: set[int] = set()
        #: MAVLink sequence number of each stamp's first sensor packet (tells copies).
        self._first_seq: dict[int, int | None] = {}
        self.watch: ClockWatch[Received] = ClockWatch(cfg.watch)
        self._status: list[Received] = []
        self._echoes: list[ReceivedEcho] = []
        #: Echoes outside the clock's window, held while the sensor packets decide.
        self._suspect_echoes: list[ReceivedEcho] = []
        self._announced_offset_ns: float | None = None
        self._next_request_ns = -(2**62)  # a new clock is measured at once
        #: Newest stamp dropped from the pre-sync buffer: older stamps arriving later are
        #: not counted (the ones between were not counted either, so their loss is unknown).
        self.presync_floor = -1

    # ------------------------------------------------------------------ state

    @property
    def trusted(self) -> bool:
        """Ticks run: TIMESYNC agreed and the sample instants are placed, and after a
        silence the vehicle's stamps agreed with the clock again."""
        return self.state is ClockState.TRUSTED

    @property
    def established(self) -> bool:
        """This clock was trusted once: every sensor packet is checked against it."""
        return self.state is not ClockState.MEASURING

    def _apply(
        self, event: ClockInput, reason: str, change: ClockChange[Received] | None = None
    ) -> ClockTransition | None:
        target = RULES.get((self.state, event))
        if target is None:
            return None
        transition = ClockTransition(self.state, target, reason, change)
        self.state = target
        if event is ClockInput.SILENCE:
            self.watch.restart_run()
        return transition

    def silence(self) -> ClockTransition | None:
        """The link went silent (LINK_LOST): stop trusting the clock until packets agree."""
        return self._apply(ClockInput.SILENCE, "link lost")

    # ------------------------------------------------------------------ conversions

    @property
    def offset_ns(self) -> float | None:
        """Vehicle clock minus ours as the ticks use it: from the sensor packets' earliest
        arrivals once there are enough (exact to the processing jitter), else TIMESYNC."""
        if not self.sync.synced:
            return None
        phase = self.phase.offset_ns
        if phase is None:
            return self.sync.offset_ns
        return phase + self.late_samples * self.config.dt_ns

    @property
    def late_samples(self) -> int:
        """Whole samples the sensor packets' earliest arrivals are late, by TIMESYNC (0
        before both are measured)."""
        sync, phase = self.sync.offset_ns, self.phase.offset_ns
        if sync is None or phase is None:
            return 0
        return max(0, math.floor((sync - phase) / self.config.dt_ns + LATE_ROUNDING))

    def sample_at(self, local_ns: int) -> int | None:
        """The vehicle sample whose tick is due at or before ``local_ns`` (None before
        sync)."""
        offset = self.offset_ns
        if offset is None:
            return None
        return math.floor((local_ns + offset - self.config.tick_guard_ns) / self.config.dt_ns)

    def tick_due_ns(self, sample: int) -> int | None:
        """Local time at which the tick for ``sample`` is due (None before sync)."""
        offset = self.offset_ns
        if offset is None:
            return None
        return round(sample * self.config.dt_ns + self.config.tick_guard_ns - offset)

    def apparent_delay(self, stamp: int, recv_ns: int) -> int | None:
        """Where on this clock a packet of sample ``stamp`` received at ``recv_ns`` falls:
        the sample its arrival counts for minus its stamp (None before sync)."""
        offset = self.offset_ns
        if offset is None:
            return None
        cfg = self.config
        return math.floor((recv_ns + offset - cfg.delay_tolerance_ns) / cfg.dt_ns) + 1 - stamp

    def delay_of(self, stamp: int, recv_ns: int, tick_sample: int) -> int:
        """S/C delay in samples of the packet of sample ``stamp`` received at ``recv_ns``:
        the sample its arrival falls in (``delay_tolerance`` after each instant counting
        for that sample), minus its stamp; at most the tick that takes it."""
        offset = self.offset_ns
        if offset is None:
            return tick_sample - stamp
        cfg = self.config
        vehicle_ns = recv_ns + offset - cfg.delay_tolerance_ns
        return min(tick_sample, math.floor(vehicle_ns / cfg.dt_ns) + 1) - stamp

    # ------------------------------------------------------------------ TIMESYNC

    def request_due(self, now_ns: int) -> int | None:
        """The ``ts1`` of a TIMESYNC request to send now, if one is due."""
        if now_ns < self._next_request_ns:
            return None
        period_s = self.config.resync_interval_s if self.trusted else self.config.sync_interval_s
        self._next_request_ns = now_ns + round(period_s * NS_PER_S)
        return self.sync.request(now_ns)

    def on_timesync_reply(
        self, tc1_ns: int, ts1_ns: int, now_ns: int
    ) -> tuple[SyncSample, list[ClockTransition], str | None]:
        """A TIMESYNC reply: the exchange, what it moved, and a notice when the offset was
        refined by more than a millisecond while trusted."""
        result = self.sync.on_reply(tc1_ns, ts1_ns, now_ns)
        offset = self.sync.offset_ns
        notice = None
        announced = self._announced_offset_ns
        if (
            self.trusted
            and result.accepted
            and offset is not None
            and announced is not None
            and abs(offset - announced) > 1e6
        ):
            notice = (
                f"TIMESYNC offset refined to {offset / 1e6:.3f} ms "
                f"(round trip {result.rtt_ns / 1e6:.2f} ms)"
            )
            self._announced_offset_ns = offset
        return result, self._check_measured(), notice

    def _check_measured(self) -> list[ClockTransition]:
        if self.state is not ClockState.MEASURING or not self.sync.synced:
            return []
        if self.phase.offset_ns is None:
            return []
        offset = self.sync.offset_ns
        assert offset is not None  # synced
        self._announced_offset_ns = offset
        placed = self.offset_ns
        rtt = self.sync.last_rtt_ns
        arrivals = (
            "earliest arrivals"
            if self.late_samples == 0
            else f"earliest arrivals, {self.late_samples} samples late by TIMESYNC"
        )
        reason = (
            f"clock offset {(placed or 0.0) / 1e6:.3f} ms from the sensor packets' "
            f"{arrivals}, TIMESYNC {offset / 1e6:.3f} ms, round trip "
            f"{(rtt or 0) / 1e6:.2f} ms"
        )
        transition = self._apply(ClockInput.MEASURED, reason)
        return [] if transition is None else [transition]

    # ------------------------------------------------------------------ packets

    def offer_status(self, report: StatusReport, now_ns: int, seq: int | None = None) -> Offered:
        """A sensor packet: checked against the clock once it was trusted, then taken.

        ``seq`` is its MAVLink sequence number: a copy (link duplicate, replay) repeats the
        first one's, while a restarted vehicle or one whose clock went back sends new
        packets with stamps seen before, which the clock watch must see."""
        out = Offered()
        self._offer_status(report, now_ns, seq, out)
        return out

    def offer_echo(self, echo: Echo, now_ns: int) -> Offered:
        """An echo: checked against the clock once it was trusted, then taken."""
        out = Offered()
        self._offer_echo(echo, now_ns, out)
        return out

    def take(self) -> tuple[list[Received], list[ReceivedEcho]]:
        """The sensor packets and echoes taken since the last tick (the tick's inbox)."""
        status, echoes = self._status, self._echoes
        self._status, self._echoes = [], []
        return status, echoes

    def _offer_status(
        self, report: StatusReport, now_ns: int, seq: int | None, out: Offered
    ) -> None:
        if not self._placeable(report.sample, now_ns, (report, now_ns), out):
            return
        first_seq = self._first_seq.setdefault(report.sample, seq)
        # Pruned to the stamps the phase still holds (up to 2 windows) once it holds twice
        # that: pruned at 2 windows, it was pruned at every packet once the phase was full
        # (a tenth of a millisecond each, 10 s into a run).
        if len(self._first_seq) > 4 * self.phase.window:
            self._first_seq = {
                k: v
                for k, v in self._first_seq.items()
                if k in self._phase_seen or k == report.sample
            }
        copy = report.sample in self._phase_seen and (seq is None or first_seq in (None, seq))
        if not self.established or copy:
            # a copy of a packet already taken (a link duplicate or a replay) is counted by
            # the tick; it tells the clock watch nothing: a run of copies is no moved clock
            self._accept_status(report, now_ns, out)
            return
        delay = self.apparent_delay(report.sample, now_ns)
        if delay is None:  # cannot happen once established; taken as is
            self._accept_status(report, now_ns, out)
            return
        seen = self.watch.observe(report.sample, delay, (report, now_ns))
        for old, recv_ns in seen.released:  # late packets, not a moved clock
            if not self._early(old.sample, recv_ns):
                self._accept_status(old, recv_ns, out)
        if seen.verdict is ClockVerdict.CHANGED and seen.change is not None:
            self._moved(seen.change, out)
        elif seen.verdict is ClockVerdict.INSIDE:
            # the echoes held meanwhile were late ones too
            held, self._suspect_echoes = self._suspect_echoes, []
            for echo, recv_ns in held:
                if not self._early(echo.sample, recv_ns):
                    self._accept_echo((echo, recv_ns), out)
            self._accept_status(report, now_ns, out)
            if self.state is ClockState.CHECKING and self.watch.verified:
                offset_ms = (self.offset_ns or 0.0) / 1e6
                reason = (
                    f"clock checked after the silence: {self.watch.inside_run} sensor "
                    f"packets agree with the offset {offset_ms:.3f} ms"
                )
                transition = self._apply(ClockInput.AGREED, reason)
                if transition is not None:
                    out.transitions.append(transition)

    def _offer_echo(self, echo: Echo, now_ns: int, out: Offered) -> None:
        if not self._placeable(echo.sample, now_ns, (echo, now_ns), out):
            return
        if self.established:
            delay = self.apparent_delay(echo.sample, now_ns)
            cfg = self.config.watch
            if delay is not None and not cfg.low_samples <= delay <= cfg.high_samples:
                # held with the sensor packets of its sample until they are decided
                self._suspect_echoes.append((echo, now_ns))
                del self._suspect_echoes[:-PRESYNC_BUFFER]
                return
        self._accept_echo((echo, now_ns), out)

    def _placeable(
        self, stamp: int, now_ns: int, item: Received | ReceivedEcho, out: Offered
    ) -> bool:
        """Whether a packet can be taken before the clock is trusted: its stamp is not from
        the vehicle's future (see :data:`FUTURE_LIMIT_S`) nor older than
        :data:`PAST_LIMIT_S` on TIMESYNC's clock. Before TIMESYNC's first answer a packet
        cannot be placed: it is held and judged once it can. Once the clock was trusted,
        the clock watch decides."""
        if self.established:
            return True
        offset = self.sync.offset_ns
        if offset is None:
            self._unplaced.append(item)
            del self._unplaced[:-PRESYNC_BUFFER]
            return False
        if self._unplaced:  # older than this one: judged first
            held, self._unplaced = self._unplaced, []
            for packet, recv_ns in held:
                if isinstance(packet, Echo):
                    self._offer_echo(packet, recv_ns, out)
                else:
                    self._offer_status(packet, recv_ns, None, out)
        vehicle_ns = now_ns + offset
        # TIMESYNC's offset is good to about half the fastest round trip
        future_ns = min(FUTURE_LIMIT_S * NS_PER_S, self.config.dt_ns + (self.sync.min_rtt_ns or 0))
        if stamp * self.config.dt_ns > vehicle_ns + future_ns:
            self.rejected["future_stamp"] += 1
            return False
        if stamp * self.config.dt_ns < vehicle_ns - PAST_LIMIT_S * NS_PER_S:
            self.rejected["past_stamp"] += 1
            return False
        return True

    def _early(self, stamp: int, recv_ns: int) -> bool:
        """A suspect handed back is used as a late packet; one from the clock's future
        cannot be late (nor a moved clock, alone): refused and counted."""
        delay = self.apparent_delay(stamp, recv_ns)
        if delay is not None and delay < self.config.watch.low_samples:
            self.rejected["future_stamp"] += 1
            return True
        return False

    def _accept_status(self, report: StatusReport, now_ns: int, out: Offered) -> None:
        if report.sample not in self._phase_seen:
            # a duplicate arrives later than the first copy and tells the phase nothing; a
            # flood of them would only shorten its window (counted in packets)
            if len(self._phase_stamps) == self._phase_stamps.maxlen:
                self._phase_seen.discard(self._phase_stamps[0])
            self._phase_stamps.append(report.sample)
            self._phase_seen.add(report.sample)
            self.phase.on_status(report.sample, now_ns)
        out.transitions.extend(self._check_measured())
        self._status.append((report, now_ns))
        out.status.append((report, now_ns))
        if not self.trusted and len(self._status) > PRESYNC_BUFFER:
            # beyond the buffer the oldest are dropped and not counted
            old, _ = self._status.pop(0)
            self.presync_floor = max(self.presync_floor, old.sample)

    def _accept_echo(self, entry: ReceivedEcho, out: Offered) -> None:
        self._echoes.append(entry)
        out.echoes.append(entry)
        if not self.trusted and len(self._echoes) > PRESYNC_BUFFER:
            self._echoes.pop(0)

    def _moved(self, change: ClockChange[Received], out: Offered) -> None:
        """The vehicle's clock moved (restart or jump): measure it anew, as at the start of
        a run. The packets that showed it are not used: they came before the new clock
        could place them, as the first packets of a run do (their stamps would otherwise
        open the new link statistics with a gap that looks like loss)."""
        dt_ms = self.config.dt_ns / 1e6
        before = "-" if change.newest_before is None else str(change.newest_before)
        if change.restarted:
            reason = (
                f"vehicle restarted: its stamps began again at {change.first_stamp} "
                f"(after {before})"
            )
        else:
            reason = (
                f"vehicle clock jumped by {change.shift_samples * dt_ms:+.0f} ms "
                f"(stamps {before} -> {change.first_stamp})"
            )
        transition = self._apply(ClockInput.MOVED, reason, change)
        if transition is None:
            return
        self.epoch += 1
        self._measure_anew()
        out.transitions.append(transition)
