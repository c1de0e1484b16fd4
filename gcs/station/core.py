"""The ground-station core for one vehicle (sans-IO).

:class:`Station` takes parsed MAVLink messages with the local time they were received
(:meth:`Station.on_message`) and, once per vehicle sample, a tick (:meth:`Station.tick`).
It never reads a clock or a socket: the asyncio shell (:mod:`gcs.shell.runtime`) passes the time,
sends :attr:`Station.outbox` and logs :attr:`Station.records`.

Clock: TIMESYNC (:class:`gcs.station.timesync.TimeSync`) measures the round trip and a first
offset; the sample instants are then placed by the sensor packets' earliest arrivals
(:class:`gcs.station.timesync.SamplePhase`), because TIMESYNC over a link whose two directions
delay by different whole samples is off by half their difference (5 ms at 100 Hz, enough to
miscount every delay). Ticks start once both agree to run (:attr:`Station.synced`).

Silences and moved clocks (see docs/reliability.md): LINK_LOST (no telemetry, sensor
packet, echo or heartbeat, for ``gcs.telemetry_timeout_s``) stops the ticks, so nothing is
commanded and the vehicle reaches its safe state on its own timeout. When telemetry
resumes, the clock is trusted again once enough sensor packets agree with it
(:class:`gcs.station.clockwatch.ClockWatch`); a run of packets that agree with each other but not
with the clock (the vehicle restarted, or its clock jumped) starts a new clock, measured as
at the start of a run. Either way the controller's estimator is restarted
(``controller.reset()``, when it has one) at the first tick after.

At the tick for vehicle sample ``s`` (due ``tick_guard_ms`` after the vehicle's instant
``s * dt`` on that clock) the station

1. takes the sensor packets that arrived since the previous tick: the S/C delay of each is
   the sample its arrival falls in minus its stamp (``s - stamp`` for a packet on time,
   arrivals up to ``delay_tolerance_ms`` after an instant counting for it); new stamps go
   to the controller (duplicates do not);
2. takes the echoes: the record of what the actuator applied goes to the controller once per
   sample (and the ages of earlier samples, when the echo carries them); first uses of
   command stamps settle into the C/A statistics;
3. runs the controller step and queues the command stamped ``s + 1``;
4. every ``stats_every`` samples, tests both links against the certified set and feeds the
   supervisor, and logs the link statistics.

All logging is typed records appended to :attr:`Station.records` as
``(topic, local_time_ns, record)``; topics and records are listed in
:mod:`gcs.station.records`.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from gcs.control.interface import CommandSet, Controller
from gcs.log.record import LogRecord
from gcs.model.actuator import ApplyMode
from gcs.model.faultbox import requested_box
from gcs.model.plant import CAMERA_STATE_INDEX
from gcs.model.scenario import Scenario
from gcs.station.clockwatch import ClockChange, ClockVerdict, ClockWatch, ClockWatchConfig
from gcs.station.linkstats import CommandUseTracker, LinkDesign, LinkStats, LinkStatsConfig
from gcs.station.receipts import CommandReceipts
from gcs.station.records import (
    CommandRecord,
    DelayModesRecord,
    EchoRecord,
    EstimatorRecord,
    GainInUseRecord,
    GainsRecord,
    LinkStatsRecord,
    LoopTimingRecord,
    ReferenceRecord,
    SensorKind,
    SensorRecord,
    SupervisorEventRecord,
    SupervisorStateRecord,
    TimeSyncRecord,
)
from gcs.station.snapshot import (
    ControllerSnapshot,
    EventSnapshot,
    FaultSnapshot,
    GimbalSnapshot,
    SupervisorSnapshot,
    TimeSyncSnapshot,
    TimingSnapshot,
    VehicleSnapshot,
)
from gcs.station.supervisor import (
    Clock,
    ClockLost,
    Event,
    LinkAssessed,
    State,
    Supervisor,
    SupervisorConfig,
    Synced,
    Telemetry,
    Transition,
)
from gcs.station.timesync import SamplePhase, TimeSync, TimeSyncConfig
from gcs.wire import protocol

NS = 1_000_000_000
#: Packets kept from before the clock is synchronised, for the first tick.
PRESYNC_BUFFER = 1000
#: Before the clock is trusted (afterwards :mod:`gcs.station.clockwatch` judges every packet), a
#: sensor packet or echo stamped ahead of the vehicle's clock (TIMESYNC's estimate) by more
#: than a sample and the fastest round trip (at most this) cannot have been sent yet, and
#: one older than the past limit is of no use; one such packet would otherwise skew the
#: sample phase (see :meth:`Station.placeable`).
FUTURE_LIMIT_S = 0.5
PAST_LIMIT_S = 1.0

_FLAG_NAMES: tuple[tuple[int, str], ...] = tuple(
    (int(value), entry.name.removeprefix("GIMBAL_DEVICE_ERROR_FLAGS_"))
    for value, entry in sorted(mavlink2.enums["GIMBAL_DEVICE_ERROR_FLAGS"].items())
    if not entry.name.endswith("ENUM_END")
)


#: A packet waiting for the clock: the parsed sensor packet or echo, and its receive time.
_Unplaced = tuple["protocol.StatusReport | protocol.Echo", int]


def flag_names(flags: int) -> tuple[str, ...]:
    """Names of the GIMBAL_DEVICE_ERROR_FLAGS bits set in ``flags``."""
    return tuple(name for bit, name in _FLAG_NAMES if bit and flags & bit)


def camera_bound_rad(scenario: Scenario) -> float | None:
    """The camera-angle amplitude the design's sensor sector holds for (the scenario's
    ``design.output_bound_rad`` when the sector holds everywhere; None: no bound)."""
    box = requested_box(scenario)
    amplitude = scenario.faults.sensor_nonlinearity.sector_amplitude(*box.f_sector)
    if amplitude is None or not math.isfinite(amplitude):
        return scenario.design.output_bound_rad
    return amplitude


@dataclass(frozen=True)
class StationConfig:
    name: str = "v1"
    kind: str = "ftc"  #: controller kind shown to the operator
    #: Tick this long after the vehicle's sample instant: enough for the sample's own packet
    #: on a mode-0 link (loopback processing is well under 1 ms), and it leaves ~6 ms at
    #: 100 Hz for the command to reach the vehicle before its next sample even when the loop
    #: runs a few ms late.
    tick_guard_ms: float = 2.5
    #: A sensor packet arriving up to this long after a sample instant has the delay of that
    #: sample. Under load the vehicle's sends run a few ms late; the link's delay is still
    #: the whole number of samples it added. (The controller takes the packet at the next
    #: tick either way; its estimator waits tau_max samples, so a few ms do not matter.)
    delay_tolerance_ms: float = 7.0
    stats_every: int = 10  #: link statistics, assessment and log every N samples
    #: Only messages from this (system, component) are taken, e.g. the vehicle's
    #: ``(protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)`` as ``gcs run`` sets;
    #: others on the link are counted (``rejected["other_source"]``). None: from anyone.
    vehicle_ids: tuple[int, int] | None = None
    sync_interval_s: float = 0.005  #: TIMESYNC request period before sync
    resync_interval_s: float = 0.1  #: TIMESYNC request period once synced (keeps refining)
    heartbeat_interval_s: float = 1.0
    #: Housekeeping (heartbeat, TIMESYNC, timeouts) runs this often between ticks.
    poll_interval_s: float = 0.02
    #: ... and this often while the clock is not trusted: TIMESYNC requests then go out at
    #: ``sync_interval_s`` (at 50 Hz one start in ten took over 2 s on the paper's links,
    #: because only exchanges that cross both directions at the smallest delay count; at
    #: 200 Hz none of 300 simulated starts did).
    sync_poll_interval_s: float = 0.005
    recent_events: int = 30
    timing_window: int = 1000  #: ticks kept for the median/p99 processing time
    error_window: int = 500  #: samples for the RMS tracking error
    link_stats: LinkStatsConfig = field(default_factory=LinkStatsConfig)


@dataclass(frozen=True)
class TimedEvent:
    """A supervisor event to show: a transition, or a notice (e.g. sync achieved)."""

    at_s: float
    kind: str
    source: State | None
    target: State | None
    reason: str


@dataclass(frozen=True)
class Tick:
    """What :meth:`Station.handle_timer` ran for a vehicle sample."""

    sample: int
    due_ns: int  #: when the tick for ``sample`` was due (local clock)
    skipped: int  #: samples passed over because the tick came a sample or more late
    command: CommandSet | None  #: the packet sent (None: nothing commanded)


class Station:
    """One vehicle's loop: time sync, link statistics, controller, supervisor, log records."""

    def __init__(
        self,
        scenario: Scenario,
        controller: Controller,
        config: StationConfig | None = None,
        now_ns: int = 0,
        timesync: TimeSyncConfig | None = None,
        certified_arrival: tuple[float, float] | None = None,
    ) -> None:
        """``certified_arrival`` is (S/C, C/A) arrival the gains were certified for (from the
        gain schedule); by default the scenario's designed arrivals."""
        self.scenario = scenario
        self.controller = controller
        self.config = config or StationConfig()
        cfg = self.config
        self.dt_s = scenario.dt_s
        self.dt_ns = round(scenario.dt_s * NS)
        self.full_scale = tuple(scenario.vehicle.input_full_scale)
        self.prefix = f"/{cfg.name}"
        self._camera_bound_rad = camera_bound_rad(scenario)
        margin = scenario.gcs.loss_margin
        sc_design = LinkDesign.from_config(scenario.sc, margin)
        ca_design = LinkDesign.from_config(scenario.ca, margin)
        if certified_arrival is not None:
            sc_design = replace(sc_design, arrival=certified_arrival[0])
            ca_design = replace(ca_design, arrival=certified_arrival[1])
        self._designs = (sc_design, ca_design)
        self._timesync_config = timesync
        self._watch_config = ClockWatchConfig.for_link(scenario.sc.settings.tau_max)
        #: Vehicle clocks seen (a restart or a clock jump starts a new one).
        self.clock_epoch = 0
        self.clock_changes = 0
        self._start_clock(now_ns)
        self.supervisor = Supervisor(
            SupervisorConfig(
                telemetry_timeout_s=scenario.gcs.telemetry_timeout_s,
                sync_timeout_s=scenario.gcs.sync_timeout_s,
            ),
            now_s=now_ns / NS,
        )
        self.outbox: list[Any] = []
        self.records: list[tuple[str, int, LogRecord]] = []
        self.events: deque[TimedEvent] = deque(maxlen=cfg.recent_events)
        self._gain_in_use: int | None = None
        self._gain_sample = -1
        self._next_sync_ns = now_ns
        self._next_heartbeat_ns = now_ns
        self._next_poll_ns = now_ns
        #: The vehicle sample of the next tick (None: no ticks, the clock is not trusted).
        self._next_tick: int | None = None
        self._last_state_log_ns = now_ns
        self.system_id: int | None = None
        self.address: str | None = None
        self.last_heartbeat_ns: int | None = None
        self.last_tick_sample: int | None = None
        self.commands_sent = 0
        self.ignored = 0
        #: Messages refused by the input checks, by reason (``other_source``,
        #: ``future_stamp``, ``past_stamp``, ``bad_age``).
        self.rejected: dict[str, int] = {}
        #: Sensor packets and echoes received before TIMESYNC's first answer (see
        #: :meth:`placeable`).
        self._unplaced: list[_Unplaced] = []
        self._last_gain_modes: tuple[int, ...] | None = None
        self._last_command: CommandSet | None = None
        self._reference_now: float | None = None
        self._errors: deque[float] = deque(maxlen=cfg.error_window)
        self._processing_ms: deque[float] = deque(maxlen=cfg.timing_window)
        self._last_lateness_ms: float | None = None
        self.skipped_ticks = 0
        self._guard_ns = round(cfg.tick_guard_ms * 1e6)
        self._tolerance_ns = round(cfg.delay_tolerance_ms * 1e6)
        self._tick_counts = (0, 0)
        #: The controller starts again from the measurements at the next tick (after a
        #: silence or a new vehicle clock its estimate is stale).
        self._restart_controller = False
        self._log_state(now_ns)  # the log starts with the state

    def _start_clock(self, now_ns: int) -> None:
        """Everything that counts in the vehicle's samples, for a new vehicle clock (at start,
        after a restart of the vehicle or a jump of its clock): TIMESYNC and the sample
        phase are measured anew, link statistics and echo records start over."""
        cfg = self.config
        sc_design, ca_design = self._designs
        self.sc = LinkStats(sc_design, cfg.link_stats)
        ca_cfg = replace(cfg.link_stats, overtaking=True, check_transitions=False)
        self.ca = LinkStats(ca_design, ca_cfg)
        self.uses = CommandUseTracker(
            self.scenario.ca.settings.tau_max, self.scenario.sc.settings.tau_max
        )
        self.receipts = CommandReceipts(
            cfg.link_stats.window_samples,
            report_every=protocol.RECEIPTS_EVERY,
            settle_samples=protocol.N_AGES,
        )
        self.sync = TimeSync(self._timesync_config)
        self.phase = SamplePhase(self.dt_ns)
        #: Stamps the sample phase has seen (it takes each stamp's first arrival only).
        self._phase_stamps: deque[int] = deque(maxlen=2 * self.phase.window)
        self._phase_seen: set[int] = set()
        #: MAVLink sequence number of each stamp's first sensor packet (tells copies).
        self._first_seq: dict[int, int | None] = {}
        self.watch: ClockWatch[tuple[protocol.StatusReport, int]] = ClockWatch(self._watch_config)
        self._status: list[tuple[protocol.StatusReport, int]] = []
        self._echoes: list[tuple[protocol.Echo, tuple[int | None, ...], int]] = []
        #: Echoes outside the clock's window, held while the sensor packets decide.
        self._suspect_echoes: list[tuple[protocol.Echo, tuple[int | None, ...], int]] = []
        self._echo_samples: set[int] = set()
        self._age_known: set[int] = set()
        self._gain_tables: dict[int, tuple[int, ...]] = {}
        self._echo_floor = -1
        self._newest_status: protocol.StatusReport | None = None
        self._newest_echo: protocol.Echo | None = None
        self._newest_y: NDArray[np.float64] | None = None
        self._announced_offset: float | None = None
        #: The clock is trusted and ticks run (see :attr:`synced`).
        self._set_synced(False, now_ns)
        #: This clock was trusted once: packets are checked against it
        #: (:mod:`gcs.station.clockwatch`).
        self._established = False
        #: After a silence: trusted again once enough packets agree with it.
        self._verifying = False
        self._next_sync_ns = now_ns
        self._sc_snap = self.sc.snapshot()
        self._ca_snap = self.ca.snapshot()
        #: Newest stamp seen before sync: older stamps arriving later are not counted (the
        #: ones between were not counted either, so their loss cannot be told).
        self._presync_floor = -1

    # ------------------------------------------------------------------ helpers

    def _log(self, topic: str, now_ns: int, record: LogRecord) -> None:
        self.records.append((f"{self.prefix}/{topic}", now_ns, record))

    def _feed(self, event: Event, now_ns: int) -> None:
        for t in self.supervisor.handle(event):
            self._transition(t, now_ns)

    def _transition(self, t: Transition, now_ns: int) -> None:
        self.events.append(TimedEvent(t.at_s, "transition", t.source, t.target, t.reason))
        self._log(
            "supervisor/events",
            now_ns,
            SupervisorEventRecord(
                at_s=t.at_s,
                kind="transition",
                source=t.source.value,
                target=t.target.value,
                reason=t.reason,
            ),
        )
        if t.target is State.LINK_LOST and self._synced:
            # Stop commanding (the vehicle goes to its safe state on its own timeout) and
            # trust the clock again only once the vehicle's stamps agree with it.
            self._set_synced(False, now_ns)
            self._verifying = True
            self.watch.restart_run()
            self._restart_controller = True
        self._log_state(now_ns)

    def _notice(self, now_ns: int, kind: str, reason: str) -> None:
        self.events.append(TimedEvent(now_ns / NS, kind, None, self.supervisor.state, reason))
        self._log(
            "supervisor/events",
            now_ns,
            SupervisorEventRecord(
                at_s=now_ns / NS, kind=kind, source=None, target=None, reason=reason
            ),
        )

    def _log_state(self, now_ns: int) -> None:
        self._last_state_log_ns = now_ns
        self._log(
            "supervisor/state",
            now_ns,
            SupervisorStateRecord(
                state=self.supervisor.state.value,
                since_s=self.supervisor.since_s,
                synced=self._synced,
            ),
        )

    def drain(self) -> tuple[list[Any], list[tuple[str, int, LogRecord]]]:
        """Take the messages to send and the log records produced so far."""
        out, rec = self.outbox, self.records
        self.outbox, self.records = [], []
        return out, rec

    # ------------------------------------------------------------------ clock

    def _set_synced(self, synced: bool, now_ns: int) -> None:
        """Trust the clock or not; ticks run from the sample after ``now_ns`` while it is
        trusted."""
        self._synced = synced
        self._next_tick = None if not synced else self._first_tick(now_ns)

    def _first_tick(self, now_ns: int) -> int | None:
        current = self.sample_at(now_ns)
        return None if current is None else current + 1

    @property
    def synced(self) -> bool:
        """The clock is trusted and ticks run: TIMESYNC agreed on the offset and the sample
        instants are placed (see :attr:`clock_offset_ns`), and, after a silence, the
        vehicle's stamps agreed with it again (false from LINK_LOST until then)."""
        return self._synced

    def apparent_delay(self, stamp: int, recv_ns: int) -> int | None:
        """:meth:`delay_of` without the bound by a tick: where on the current clock a packet
        of sample ``stamp`` received at ``recv_ns`` falls (None before sync)."""
        offset = self.clock_offset_ns
        if offset is None:
            return None
        return math.floor((recv_ns + offset - self._tolerance_ns) / self.dt_ns) + 1 - stamp

    @property
    def clock_offset_ns(self) -> float | None:
        """Vehicle clock minus ours as the ticks use it: from the sensor packets' earliest
        arrivals once there are enough (exact to the processing jitter), else TIMESYNC."""
        if not self.sync.synced:
            return None
        phase = self.phase.offset_ns
        return phase if phase is not None else self.sync.offset_ns

    def sample_at(self, local_ns: int) -> int | None:
        """The vehicle sample whose tick is due at or before ``local_ns`` (None before sync)."""
        offset = self.clock_offset_ns
        if offset is None:
            return None
        return math.floor((local_ns + offset - self._guard_ns) / self.dt_ns)

    def delay_of(self, stamp: int, recv_ns: int, tick_sample: int) -> int:
        """S/C delay in samples of the packet of sample ``stamp`` received at ``recv_ns``:
        the sample its arrival falls in (``delay_tolerance_ms`` after each instant counting
        for that sample), minus its stamp; at most the tick that takes it."""
        offset = self.clock_offset_ns
        if offset is None:
            return tick_sample - stamp
        vehicle_ns = recv_ns + offset - self._tolerance_ns
        return min(tick_sample, math.floor(vehicle_ns / self.dt_ns) + 1) - stamp

    def tick_due_ns(self, sample: int) -> int | None:
        """Local time at which the tick for ``sample`` is due (None before sync)."""
        offset = self.clock_offset_ns
        if offset is None:
            return None
        return round(sample * self.dt_ns + self._guard_ns - offset)

    # ------------------------------------------------------------------ input

    def on_message(self, msg: Any, now_ns: int, address: str | None = None) -> None:
        """One message from the vehicle, received at ``now_ns`` (local clock)."""
        mid = msg.get_msgId()
        ids = self.config.vehicle_ids
        if ids is not None and (msg.get_srcSystem(), msg.get_srcComponent()) != ids:
            self._reject("other_source")  # another system on this vehicle's link
            return
        if address is not None:
            self.address = address
        if mid == protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS:
            self.system_id = msg.get_srcSystem()
            report = protocol.parse_status(msg, self.dt_s)
            self._on_status(report, now_ns, msg.get_seq())
            self._feed(Telemetry(now_ns / NS), now_ns)
        elif mid == protocol.MSG_ID_ACTUATOR_CONTROL_TARGET:
            echo = protocol.parse_echo(msg, self.full_scale, self.dt_s)
            if echo is None:
                self.ignored += 1
                return
            # the link is alive: an echo counts as telemetry as a sensor packet does (with
            # 30 % loss per packet the two together keep the timeout honest)
            self._feed(Telemetry(now_ns / NS), now_ns)
            if not _ages_possible(echo):
                self._reject("bad_age")
                return
            self._on_echo(echo, now_ns)
        elif mid == protocol.MSG_ID_NAMED_VALUE_INT:
            receipt = protocol.parse_receipts(msg, self.dt_s)
            if receipt is None:
                self.ignored += 1
            else:
                self.receipts.on_report(*receipt)
        elif mid == protocol.MSG_ID_TIMESYNC:
            self._on_timesync(msg, now_ns)
        elif mid == protocol.MSG_ID_HEARTBEAT:
            self.system_id = msg.get_srcSystem()
            self.last_heartbeat_ns = now_ns
            self._feed(Telemetry(now_ns / NS), now_ns)
        else:
            self.ignored += 1

    def _on_echo(self, echo: protocol.Echo, now_ns: int) -> None:
        """An echo: checked against the clock once it was trusted, then taken."""
        if not self.placeable(echo.sample, now_ns, (echo, now_ns)):
            return
        entry = (echo, tuple(echo.history), now_ns)
        if self._established:
            delay = self.apparent_delay(echo.sample, now_ns)
            cfg = self.watch.config
            if delay is not None and not cfg.low_samples <= delay <= cfg.high_samples:
                # held with the sensor packets of its sample until they are decided
                self._suspect_echoes.append(entry)
                del self._suspect_echoes[:-PRESYNC_BUFFER]
                return
        self._accept_echo(entry)

    def _on_status(
        self, report: protocol.StatusReport, now_ns: int, seq: int | None = None
    ) -> None:
        """A sensor packet: checked against the clock once it was trusted, then taken.

        ``seq`` is its MAVLink sequence number: a copy (link duplicate, replay) repeats the
        first one's, while a restarted vehicle or one whose clock went back sends new packets
        with stamps seen before, which the clock watch must see."""
        if not self.placeable(report.sample, now_ns, (report, now_ns)):
            return
        first_seq = self._first_seq.setdefault(report.sample, seq)
        if len(self._first_seq) > 2 * self.phase.window:
            self._first_seq = {
                k: v
                for k, v in self._first_seq.items()
                if k in self._phase_seen or k == report.sample
            }
        copy = report.sample in self._phase_seen and (seq is None or first_seq in (None, seq))
        if not self._established or copy:
            # (a copy of a packet already taken, a link duplicate or a replay, is counted by
            # the tick; it tells the clock watch nothing: a run of copies is no moved clock)
            self._accept_status(report, now_ns)
            return
        delay = self.apparent_delay(report.sample, now_ns)
        if delay is None:  # cannot happen once established; taken as is
            self._accept_status(report, now_ns)
            return
        seen = self.watch.observe(report.sample, delay, (report, now_ns))
        for old, recv_ns in seen.released:  # late packets, not a moved clock
            if not self._early(old.sample, recv_ns):
                self._accept_status(old, recv_ns)
        if seen.verdict is ClockVerdict.CHANGED and seen.change is not None:
            self._clock_changed(seen.change, now_ns)
        elif seen.verdict is ClockVerdict.INSIDE:
            # the echoes held meanwhile were late ones too
            echoes, self._suspect_echoes = self._suspect_echoes, []
            for entry in echoes:
                if not self._early(entry[0].sample, entry[2]):
                    self._accept_echo(entry)
            self._accept_status(report, now_ns)
            if self._verifying and self.watch.verified:
                self._clock_verified(now_ns)

    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def placeable(self, stamp: int, now_ns: int, item: _Unplaced | None = None) -> bool:
        """Whether a packet of sample ``stamp`` received at ``now_ns`` can be taken before the
        clock is trusted: the stamp is not from the vehicle's future (see
        :data:`FUTURE_LIMIT_S`) nor older than :data:`PAST_LIMIT_S` on TIMESYNC's clock.
        Refused packets are counted in :attr:`rejected`. Before TIMESYNC's first answer a
        packet cannot be placed: ``item`` is held and judged once it can. Once the clock was
        trusted, the clock watch decides (a run of packets off the clock is a restart or a
        jump of it)."""
        if self._established:
            return True
        offset = self.sync.offset_ns
        if offset is None:
            if item is not None:
                self._unplaced.append(item)
                del self._unplaced[:-PRESYNC_BUFFER]
            return False
        if self._unplaced:  # older than this one: judged first
            held, self._unplaced = self._unplaced, []
            for packet, recv_ns in held:
                if isinstance(packet, protocol.Echo):
                    self._on_echo(packet, recv_ns)
                else:
                    self._on_status(packet, recv_ns)
        vehicle_ns = now_ns + offset
        # TIMESYNC's offset is good to about half the fastest round trip
        future_ns = min(FUTURE_LIMIT_S * NS, self.dt_ns + (self.sync.min_rtt_ns or 0))
        if stamp * self.dt_ns > vehicle_ns + future_ns:
            self._reject("future_stamp")
            return False
        if stamp * self.dt_ns < vehicle_ns - PAST_LIMIT_S * NS:
            self._reject("past_stamp")
            return False
        return True

    def _early(self, stamp: int, recv_ns: int) -> bool:
        """A suspect handed back is used as a late packet; one from the clock's future cannot
        be late (nor a moved clock, alone): refused and counted (``future_stamp``)."""
        delay = self.apparent_delay(stamp, recv_ns)
        if delay is not None and delay < self.watch.config.low_samples:
            self._reject("future_stamp")
            return True
        return False

    def _accept_status(self, report: protocol.StatusReport, now_ns: int) -> None:
        if report.sample not in self._phase_seen:
            # a duplicate arrives later than the first copy and tells the phase nothing; a
            # flood of them would only shorten its window (counted in packets)
            if len(self._phase_stamps) == self._phase_stamps.maxlen:
                self._phase_seen.discard(self._phase_stamps[0])
            self._phase_stamps.append(report.sample)
            self._phase_seen.add(report.sample)
            self.phase.on_status(report.sample, now_ns)
        self._check_synced(now_ns)
        self._status.append((report, now_ns))
        if not self._synced:
            # kept for the first tick (their delays are known once the clock is);
            # beyond the buffer the oldest are dropped and not counted
            if len(self._status) > PRESYNC_BUFFER:
                old, _ = self._status.pop(0)
                self._presync_floor = max(self._presync_floor, old.sample)
            newest = self._newest_status
            if newest is None or report.sample >= newest.sample:
                self._newest_status = report
                self._newest_y = report.measurement(self.scenario.sensor_set)

    def _accept_echo(self, entry: tuple[protocol.Echo, tuple[int | None, ...], int]) -> None:
        self._echoes.append(entry)
        if not self._synced:
            if len(self._echoes) > PRESYNC_BUFFER:
                self._echoes.pop(0)
            newest = self._newest_echo
            if newest is None or entry[0].sample >= newest.sample:
                self._newest_echo = entry[0]

    def _clock_verified(self, now_ns: int) -> None:
        """After a silence, the vehicle's stamps agree with the clock again: close the loop."""
        self._verifying = False
        self._set_synced(True, now_ns)
        self._notice(
            now_ns,
            "sync",
            (
                f"clock checked after the silence: {self.watch.inside_run} sensor packets agree "
                f"with the offset {(self.clock_offset_ns or 0.0) / 1e6:.3f} ms"
            ),
        )
        self._feed(Synced(now_ns / NS), now_ns)

    def _clock_changed(
        self, change: ClockChange[tuple[protocol.StatusReport, int]], now_ns: int
    ) -> None:
        """The vehicle's clock moved (restart or jump): measure it anew, as at the start of a
        run. The packets that showed it are not used: they came before the new clock could
        place them, as the first packets of a run do (their stamps would otherwise open the
        new link statistics with a gap that looks like loss)."""
        shift_ms = change.shift_samples * self.dt_s * 1e3
        before = "-" if change.newest_before is None else str(change.newest_before)
        if change.restarted:
            reason = (
                f"vehicle restarted: its stamps began again at {change.first_stamp} "
                f"(after {before})"
            )
        else:
            reason = (
                f"vehicle clock jumped by {shift_ms:+.0f} ms (stamps {before} -> "
                f"{change.first_stamp})"
            )
        self.clock_epoch += 1
        self.clock_changes += 1
        self._notice(now_ns, "clock", reason + "; measuring the clock again")
        self._start_clock(now_ns)
        self._restart_controller = True
        self._feed(ClockLost(now_ns / NS, reason), now_ns)

    def _on_timesync(self, msg: Any, now_ns: int) -> None:
        if int(msg.tc1) == 0:  # the vehicle asks us
            self.outbox.append(protocol.build_timesync_reply(msg, now_ns))
            return
        result = self.sync.on_reply(int(msg.tc1), int(msg.ts1), now_ns)
        offset = self.sync.offset_ns
        self._log(
            "timesync",
            now_ns,
            TimeSyncRecord(
                rtt_ms=result.rtt_ns / 1e6,
                offset_ms=result.offset_ns / 1e6,
                accepted=result.accepted,
                reason=result.reason,
                offset_estimate_ms=None if offset is None else offset / 1e6,
            ),
        )
        if (
            self._synced
            and result.accepted
            and offset is not None
            and self._announced_offset is not None
            and abs(offset - self._announced_offset) > 1e6
        ):
            self._notice(
                now_ns,
                "sync",
                f"TIMESYNC offset refined to {offset / 1e6:.3f} ms "
                f"(round trip {result.rtt_ns / 1e6:.2f} ms)",
            )
            self._announced_offset = offset
        self._check_synced(now_ns)

    def _check_synced(self, now_ns: int) -> None:
        """Announce (once per clock) that ticks can run: TIMESYNC agreed and sample instants
        placed."""
        if self._synced or self._verifying or not self.sync.synced or self.phase.offset_ns is None:
            return
        self._set_synced(True, now_ns)
        self._established = True
        offset = self.sync.offset_ns
        self._announced_offset = offset
        placed = self.clock_offset_ns
        rtt = self.sync.last_rtt_ns
        self._notice(
            now_ns,
            "sync",
            (
                f"clock offset {(placed or 0.0) / 1e6:.3f} ms from the sensor packets' earliest "
                f"arrivals, TIMESYNC {(offset or 0.0) / 1e6:.3f} ms, round trip "
                f"{(rtt or 0) / 1e6:.2f} ms"
            ),
        )
        self._feed(Synced(now_ns / NS), now_ns)

    def poll(self, now_ns: int) -> None:
        """Housekeeping, called often (a few tens of Hz): heartbeat, TIMESYNC, timeouts."""
        if now_ns >= self._next_heartbeat_ns:
            self.outbox.append(protocol.build_heartbeat(mavlink2.MAV_TYPE_GCS))
            self._next_heartbeat_ns = now_ns + round(self.config.heartbeat_interval_s * NS)
        if now_ns >= self._next_sync_ns:
            ts1 = self.sync.request(now_ns)
            self.outbox.append(protocol.build_timesync_request(ts1))
            period = self.config.resync_interval_s if self._synced else self.config.sync_interval_s
            self._next_sync_ns = now_ns + round(period * NS)
        self._feed(Clock(now_ns / NS), now_ns)
        if now_ns - self._last_state_log_ns >= NS:
            self._log_state(now_ns)

    # ------------------------------------------------------------------ timer

    def next_timer_ns(self) -> int:
        """When :meth:`handle_timer` is next due (local clock): the next tick's due time
        while the clock is trusted, else the next housekeeping. Ask again after every
        message and every timer: both can move it."""
        due = self._next_poll_ns
        if self._next_tick is not None:
            tick_due = self.tick_due_ns(self._next_tick)
            if tick_due is not None:
                due = min(due, tick_due)
        return due

    def handle_timer(self, now_ns: int) -> Tick | None:
        """Run what is due at ``now_ns``: housekeeping, then the tick, if due.

        A tick that comes a sample or more late (a busy machine, or the clock estimate
        moved) runs for the current sample and counts the ones passed over: commands for
        samples already gone are of no use. Returns the tick run, if one was.
        """
        if now_ns >= self._next_poll_ns:
            self.poll(now_ns)
            interval_s = (
                self.config.poll_interval_s if self._synced else self.config.sync_poll_interval_s
            )
            self._next_poll_ns = now_ns + round(interval_s * NS)
        sample = self._next_tick
        if sample is None:
            return None
        due_ns = self.tick_due_ns(sample)
        if due_ns is None or due_ns > now_ns:
            return None
        skipped = 0
        current = self.sample_at(now_ns)
        if current is not None and current > sample:
            skipped = current - sample
            sample = current
            due_ns = self.tick_due_ns(sample) or due_ns
        command = self.tick(sample, now_ns)
        if self._next_tick is not None:  # the tick itself can lose the clock
            self._next_tick = sample + 1
        return Tick(sample, due_ns, skipped, command)

    # ------------------------------------------------------------------ the tick

    def tick(self, sample: int, now_ns: int) -> CommandSet | None:
        """Run the loop for vehicle sample ``sample``; queues the command stamped
        ``sample + 1`` and returns it (the controller's CommandSet).

        Without a trusted clock (:attr:`synced` false: from LINK_LOST until the clock is
        checked or measured again) nothing is commanded and None is returned.
        """
        if not self._synced:
            return None
        if self._restart_controller:
            self._restart_controller = False
            self.controller.reset()
            self._notice(now_ns, "controller", "estimator restarted from the measurements")
        self.last_tick_sample = sample
        sc_delays: list[int] = []
        status, self._status = self._status, []
        for report, recv_ns in status:
            # The link's delay in whole samples, from the arrival time (not from when the
            # tick ran: packets kept from before the first tick, or a late loop, would
            # otherwise look delayed).
            delay = self.delay_of(report.sample, recv_ns, sample)
            y = report.measurement(self.scenario.sensor_set)
            if report.sample <= self._presync_floor:
                kind_name: SensorKind = "presync"
                if y is not None:
                    self.controller.on_measurement(report.sample, y)
            else:
                kind = self.sc.on_packet(report.sample, delay)
                kind_name = kind.value
            if kind_name in ("new", "reordered", "reset"):
                sc_delays.append(delay)
                if y is not None:
                    self.controller.on_measurement(report.sample, y)
                newest = self._newest_status
                if newest is None or report.sample > newest.sample:
                    self._newest_status = report
                    self._newest_y = y
            self._log(
                "sensor",
                now_ns,
                SensorRecord(
                    stamp=report.sample,
                    time_boot_ms=report.time_boot_ms,
                    tick_sample=sample,
                    delay_samples=delay,
                    delay_ms=delay * self.dt_s * 1e3,
                    kind=kind_name,
                    measured=None if y is None else tuple(y.tolist()),
                    failure_flags=report.failure_flags,
                    receive_s=recv_ns / NS,
                ),
            )
        echoes, self._echoes = self._echoes, []
        self._tick_counts = (len(status), len(echoes))
        for echo, history, recv_ns in echoes:
            new = echo.sample not in self._echo_samples and echo.sample > self._echo_floor
            if new:
                self._echo_samples.add(echo.sample)
                self.controller.on_echo(echo.sample, echo.age, echo.u)
                self.uses.on_echo(echo.sample, echo.age, echo.mode is ApplyMode.FRESH)
                newest_echo = self._newest_echo
                if newest_echo is None or echo.sample > newest_echo.sample:
                    self._newest_echo = echo
                    self._note_gain(echo, now_ns)
            for back, age in enumerate(history, start=1):
                t = echo.sample - back
                if (
                    age is None
                    or t in self._echo_samples
                    or t in self._age_known
                    or t <= self._echo_floor
                ):
                    continue
                self._age_known.add(t)
                if age == protocol.HELD:  # held the last command: no packet in use
                    self.controller.on_echo(t, None, None)
                    self.uses.on_echo(t, None, False)
                else:
                    self.controller.on_echo(t, age, None)
                    self.uses.on_echo(t, age, True)
            self._log(
                "echo",
                now_ns,
                EchoRecord(
                    sample=echo.sample,
                    age=echo.age,
                    stamp=echo.stamp,
                    mode=echo.mode.value,
                    u_nm=tuple(echo.u.tolist()),
                    tick_sample=sample,
                    history=tuple(history),
                    receive_s=recv_ns / NS,
                ),
            )
        if len(self._echo_samples) > 4000:
            self._echo_floor = sample - 2000
            self._echo_samples = {s for s in self._echo_samples if s > self._echo_floor}
            self._age_known = {s for s in self._age_known if s > self._echo_floor}
            self._gain_tables = {s: g for s, g in self._gain_tables.items() if s > self._echo_floor}
        first_uses = self.uses.settle_into(sample, self.ca)

        reference = self.scenario.reference.at(sample * self.dt_s)
        self._reference_now = reference
        cmd = self.controller.step(sample, reference)
        msg = protocol.build_command(cmd.stamp, cmd.u_by_age, self.full_scale, self.dt_s)
        self.outbox.append(msg)
        self.commands_sent += 1
        self.receipts.on_sent(int(cmd.stamp))
        self._last_command = cmd
        gain_modes = tuple(int(g) for g in cmd.gain_modes)
        self._gain_tables[int(cmd.stamp)] = gain_modes
        self._log(
            "command",
            now_ns,
            CommandRecord(
                stamp=int(cmd.stamp),
                tick_sample=sample,
                u_by_age_nm=tuple(
                    tuple(row) for row in np.asarray(cmd.u_by_age, dtype=float).tolist()
                ),
                controls=tuple(float(c) for c in msg.controls),
                gain_modes=gain_modes,
                reference_rad=reference,
            ),
        )
        if gain_modes != self._last_gain_modes:
            self._log(
                "gains",
                now_ns,
                GainsRecord(
                    tick_sample=sample,
                    stamp=int(cmd.stamp),
                    gain_modes=gain_modes,
                    previous=self._last_gain_modes,
                ),
            )
            self._last_gain_modes = gain_modes
        state = self.controller.state
        estimate = np.asarray(state.estimate, dtype=float)
        self._log(
            "estimator",
            now_ns,
            EstimatorRecord(
                tick_sample=sample,
                estimate=tuple(estimate.tolist()),
                sc_age=state.sc_age,
                fused_stamp=state.fused_stamp,
                finite=bool(np.all(np.isfinite(estimate))),
            ),
        )
        echo_now = self._newest_echo
        self._log(
            "delay_modes",
            now_ns,
            DelayModesRecord(
                tick_sample=sample,
                sc_delays=tuple(sc_delays),
                sc_mode=self.sc.last_delay,
                ca_age=None if echo_now is None else echo_now.age,
                ca_first_use=tuple((s, d) for s, d in first_uses),
            ),
        )
        output, output_stamp, error = self._tracking()
        self._log(
            "reference",
            now_ns,
            ReferenceRecord(
                tick_sample=sample,
                reference_rad=reference,
                output_rad=output,
                output_stamp=output_stamp,
                error_rad=error,
            ),
        )
        if sample % self.config.stats_every == 0:
            self._assess(sample, now_ns)
        self._feed(Clock(now_ns / NS), now_ns)
        return cmd

    def _note_gain(self, echo: protocol.Echo, now_ns: int) -> None:
        """Log the gain the actuator used at the newest echoed sample when it changes."""
        stamp = echo.stamp
        if echo.age is None or stamp is None or echo.mode is not ApplyMode.FRESH:
            gain: int | None = None
        else:
            table = self._gain_tables.get(stamp)
            gain = table[echo.age] if table is not None and echo.age < len(table) else None
        if gain != self._gain_in_use:
            self._log(
                "gain_in_use",
                now_ns,
                GainInUseRecord(
                    sample=echo.sample,
                    stamp=stamp,
                    age=echo.age,
                    mode=echo.mode.value,
                    gain=gain,
                    previous=self._gain_in_use,
                ),
            )
            self._gain_in_use = gain

    def _tracking(self) -> tuple[float | None, int | None, float | None]:
        report = self._newest_status
        y = self._newest_y
        if report is None or y is None:
            return None, None, None
        cam = float(y[self.scenario.plant.camera_output_index])
        error = self.scenario.reference.at(report.sample * self.dt_s) - cam
        if math.isfinite(error):
            self._errors.append(error)
        return cam, report.sample, error

    def _loop_violation(self) -> str | None:
        """Why the loop itself is outside what the gains were certified for, if it is: the
        estimated camera angle beyond the amplitude the sensor's sector holds for."""
        bound = self._camera_bound_rad
        estimate = self.controller.state.estimate
        if bound is None or self._newest_status is None:
            return None
        values = np.asarray(estimate, dtype=float)
        if values.size <= CAMERA_STATE_INDEX:
            return None
        cam = float(values[CAMERA_STATE_INDEX])
        if math.isfinite(cam) and abs(cam) <= bound:
            return None
        return f"camera angle {cam:.3g} rad beyond the certified {bound:.2f} rad"

    def _assess(self, sample: int, now_ns: int) -> None:
        self._sc_snap = self.sc.snapshot()
        self.ca.use_receipts(self.receipts.total(), self.receipts.window())
        self._ca_snap = self.ca.snapshot()
        verdicts = []
        reasons: list[str] = []
        for snap in (self._sc_snap, self._ca_snap):
            self._log(f"link/{snap.name}", now_ns, LinkStatsRecord.of(snap, sample))
            verdicts.append(snap.inside_certified_set)
            reasons.extend(f"{snap.name.upper()}: {v}" for v in snap.violations)
        loop = self._loop_violation()
        if loop is not None:
            # a link inside the set does not make a loop that has left it safe
            verdicts.append(False)
            reasons.append(f"LOOP: {loop}")
        inside: bool | None
        if False in verdicts:
            inside = False
        elif None in verdicts:
            inside = None
        else:
            inside = True
        self._feed(LinkAssessed(now_ns / NS, inside, tuple(reasons)), now_ns)

    def record_timing(
        self,
        sample: int,
        due_ns: int,
        start_ns: int,
        end_ns: int,
        skipped: int = 0,
        receive_ns: int = 0,
    ) -> None:
        """The shell's measurement of one tick: due time, start (lateness), end (command
        sent), and ``receive_ns`` spent parsing and taking this tick's packets as they came.

        Processing per sample, packet in to command out, is ``receive + processing``.
        """
        processing_ms = (end_ns - start_ns + receive_ns) / 1e6
        lateness_ms = (start_ns - due_ns) / 1e6
        self._processing_ms.append(processing_ms)
        self._last_lateness_ms = lateness_ms
        self.skipped_ticks += skipped
        self._log(
            "timing",
            end_ns,
            LoopTimingRecord(
                tick_sample=sample,
                due_s=due_ns / NS,
                lateness_ms=lateness_ms,
                processing_ms=processing_ms,
                tick_ms=(end_ns - start_ns) / 1e6,
                receive_ms=receive_ns / 1e6,
                sensor_packets=self._tick_counts[0],
                echoes=self._tick_counts[1],
                skipped=skipped,
            ),
        )

    # ------------------------------------------------------------------ snapshot

    def snapshot(self, now_ns: int) -> VehicleSnapshot:
        """Everything the operator screen shows for this vehicle, now."""
        state = self.controller.state
        cmd = self._last_command
        estimate = tuple(float(v) for v in np.asarray(state.estimate, dtype=float))
        innovation = state.innovation_rad
        controller = ControllerSnapshot(
            kind=self.config.kind,
            gain_modes=() if cmd is None else tuple(int(g) for g in cmd.gain_modes),
            last_stamp=None if cmd is None else int(cmd.stamp),
            u_by_age=()
            if cmd is None
            else tuple(
                tuple(float(v) for v in row) for row in np.asarray(cmd.u_by_age, dtype=float)
            ),
            estimate=estimate,
            sc_age=state.sc_age,
            fused_stamp=state.fused_stamp,
            innovation_rad=None if innovation is None else float(innovation),
            estimate_finite=all(math.isfinite(v) for v in estimate),
            commands_sent=self.commands_sent,
            gain_in_use=self._gain_in_use,
        )
        report = self._newest_status
        y = self._newest_y
        echo = self._newest_echo
        output = None if y is None else float(y[self.scenario.plant.camera_output_index])
        ref = self._reference_now
        rms = math.sqrt(statistics.fmean(e * e for e in self._errors)) if self._errors else None
        gimbal = GimbalSnapshot(
            reference_rad=ref,
            output_rad=output,
            output_stamp=None if report is None else report.sample,
            tracking_error_rad=(
                None
                if output is None or report is None
                else self.scenario.reference.at(report.sample * self.dt_s) - output
            ),
            rms_error_rad=rms,
            applied_u=None if echo is None else tuple(float(v) for v in echo.u),
            applied_sample=None if echo is None else echo.sample,
            applied_age=None if echo is None else echo.age,
            apply_mode=None if echo is None else echo.mode,
            measured=None if y is None else tuple(float(v) for v in y),
        )
        design = self.scenario.design
        flags = None if report is None else report.failure_flags
        faults = FaultSnapshot(
            failure_flags=flags,
            reported=() if flags is None else flag_names(flags),
            theta_range=tuple(zip(design.theta_min, design.theta_max, strict=True)),
            omega_range=(design.omega_min, design.omega_max),
            sensor_set=self.scenario.sensor_set,
        )
        sup = self.supervisor
        supervisor = SupervisorSnapshot(
            state=sup.state.value,
            since_s=sup.since_s,
            recent_events=tuple(
                EventSnapshot(e.at_s, e.kind, (e.target or sup.state).value, e.reason)
                for e in self.events
            ),
        )
        offset = self.sync.offset_ns
        min_rtt = self.sync.min_rtt_ns
        timesync = TimeSyncSnapshot(
            synced=self.sync.synced,
            offset_ms=None if offset is None else offset / 1e6,
            rtt_ms=None if self.sync.last_rtt_ns is None else self.sync.last_rtt_ns / 1e6,
            min_rtt_ms=None if min_rtt is None else min_rtt / 1e6,
            accepted=self.sync.accepted,
            rejected=self.sync.rejected,
            sample_offset_ms=None if self.clock_offset_ns is None else self.clock_offset_ns / 1e6,
        )
        proc = sorted(self._processing_ms)
        timing = TimingSnapshot(
            tick_sample=self.last_tick_sample,
            processing_ms_last=self._processing_ms[-1] if self._processing_ms else None,
            processing_ms_median=statistics.median(proc) if proc else None,
            processing_ms_p99=proc[min(len(proc) - 1, int(0.99 * len(proc)))] if proc else None,
            lateness_ms_last=self._last_lateness_ms,
            skipped_ticks=self.skipped_ticks,
        )
        hb = self.last_heartbeat_ns
        return VehicleSnapshot(
            name=self.config.name,
            system_id=self.system_id,
            address=self.address,
            vehicle_sample=None if report is None else report.sample,
            heartbeat_age_s=None if hb is None else (now_ns - hb) / NS,
            sc=self._sc_snap,
            ca=self._ca_snap,
            controller=controller,
            gimbal=gimbal,
            faults=faults,
            supervisor=supervisor,
            timesync=timesync,
            timing=timing,
        )


def _ages_possible(echo: protocol.Echo) -> bool:
    """A fresh row is one of the packet's table, so its age is 0..N_AGES-1, and so is each
    age the echo repeats for earlier samples (or HELD, or unknown). A held command may show
    any age, even a negative one while a newer packet waits for its sample."""
    if echo.mode is ApplyMode.FRESH and (echo.age is None or not 0 <= echo.age < protocol.N_AGES):
        return False
    return all(a is None or a == protocol.HELD or 0 <= a < protocol.N_AGES for a in echo.history)
