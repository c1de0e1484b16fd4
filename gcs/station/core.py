"""The ground-station core for one vehicle (sans-IO).

:class:`Station` takes parsed MAVLink messages with the local time they were received
(:meth:`Station.on_message`) and the time whenever it asked for it
(:meth:`Station.next_timer_ns`, :meth:`Station.handle_timer`). It never reads a clock or a
socket: the asyncio shell (:mod:`gcs.shell.runtime`) or a virtual clock passes the time,
sends what :meth:`Station.drain` gives and logs its records.

It orchestrates small parts, each with one job:

==============================  ==========================================================
part                            job
==============================  ==========================================================
:mod:`gcs.station.clock`        where the vehicle's samples fall on our clock; whether it
                                is trusted (a state table); the packets taken for a tick
:mod:`gcs.station.linkstats`    per link: delays, loss, reordering, the certified-set test
:mod:`gcs.station.echoes`       what the actuator applied, sample by sample, and the gain
:mod:`gcs.station.receipts`     the vehicle's count of commands received (exact C/A loss)
the controller                  :class:`gcs.control.interface.Controller`
:mod:`gcs.station.supervisor`   ACTIVE / DEGRADED / LINK_LOST ..., with reasons
:mod:`gcs.station.faultwatch`   an active controller's fault estimate outside the certified
                                box (an alarm, and DEGRADED while it lasts)
:mod:`gcs.station.reference`    the reference: the script, or an operator's shaped setpoint
:mod:`gcs.station.tracking`     measured output against the reference, RMS error
:mod:`gcs.station.timing`       processing time and lateness of the ticks
:mod:`gcs.station.records`      the log's record types
:mod:`gcs.station.view`         the operator's snapshot
==============================  ==========================================================

Silences and moved clocks (see docs/reliability.md): LINK_LOST (no telemetry, sensor
packet, echo or heartbeat, for ``gcs.telemetry_timeout_s``) stops the ticks, so nothing is
commanded and the vehicle reaches its safe state on its own timeout; the clock is trusted
again once enough sensor packets agree with it. A vehicle that restarted, or whose clock
jumped, gets a new clock, measured as at the start of a run, and new link statistics.
Either way the controller's estimator is restarted at the first tick after.

At the tick for vehicle sample ``s`` (due ``tick_guard_ms`` after the vehicle's instant
``s * dt`` on that clock) the station

1. takes the sensor packets that arrived since the previous tick: the S/C delay of each is
   the sample its arrival falls in minus its stamp; new stamps go to the controller
   (duplicates do not);
2. takes the echoes: each sample's applied command goes to the controller once; first uses
   of command stamps settle into the C/A statistics;
3. runs the controller step and queues the command stamped ``s + 1``;
4. every ``stats_every`` samples (offset by ``stats_phase``), tests both links (and the
   loop's amplitude, and with an active controller the fault estimate) against the
   certified set and feeds the supervisor, and logs the link statistics.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from gcs.control.faultstate import ActiveState
from gcs.control.interface import CommandSet, Controller
from gcs.log.record import LogRecord
from gcs.model.actuator import ApplyMode
from gcs.model.faultbox import camera_bound_rad
from gcs.model.linkset import LinkSet
from gcs.model.plant import CAMERA_STATE_INDEX
from gcs.model.scenario import Scenario
from gcs.station.clock import (
    ClockConfig,
    ClockState,
    ClockTransition,
    Offered,
    StationClock,
)
from gcs.station.clockwatch import ClockWatch, ClockWatchConfig
from gcs.station.echoes import EchoLedger
from gcs.station.faultwatch import FaultWatch
from gcs.station.links import LinkMonitor
from gcs.station.linkstats import LinkDesign, LinkStats, LinkStatsConfig
from gcs.station.receipts import CommandReceipts
from gcs.station.records import (
    CommandRecord,
    DelayModesRecord,
    EchoRecord,
    EstimatorRecord,
    FaultEstimateRecord,
    GainInUseRecord,
    GainsRecord,
    LinkStatsRecord,
    LoopTimingRecord,
    PointingRecord,
    ReferenceRecord,
    ScheduleRecord,
    SensorKind,
    SensorRecord,
    SupervisorEventRecord,
    SupervisorStateRecord,
    TimeSyncRecord,
)
from gcs.station.reference import CameraReference, PointingLimits
from gcs.station.snapshot import VehicleSnapshot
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
from gcs.station.timesync import TimeSync, TimeSyncConfig
from gcs.station.timing import LoopTiming, TickTiming
from gcs.station.tracking import TrackingMonitor
from gcs.station.view import vehicle_snapshot
from gcs.units import NS_PER_S
from gcs.wire import protocol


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
    #: ... at the samples ``stats_phase`` past a multiple of N: vehicles sampling in phase
    #: are each given another, so that their assessments (a quarter of a millisecond
    #: each) do not all fall on one tick and make its commands late.
    stats_phase: int = 0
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
    """One vehicle's loop: clock, link statistics, controller, supervisor, log records."""

    def __init__(
        self,
        scenario: Scenario,
        controller: Controller,
        config: StationConfig | None = None,
        now_ns: int = 0,
        timesync: TimeSyncConfig | None = None,
        certified_links: tuple[LinkSet, LinkSet] | None = None,
        pointing: PointingLimits | None = None,
    ) -> None:
        """``certified_links``: the (S/C, C/A) links the gains were certified for (from the
        gain schedule); by default the set the scenario asks to certify. ``pointing``: how far
        and fast an operator may move the reference (by default what the scenario's design
        section states)."""
        self.scenario = scenario
        self.controller = controller
        self.config = cfg = config or StationConfig()
        self.dt_s = scenario.dt_s
        self.full_scale = tuple(scenario.vehicle.input_full_scale)
        self.prefix = f"/{cfg.name}"
        self._camera_bound_rad = camera_bound_rad(scenario)
        if certified_links is None:
            certified_links = (
                LinkSet.requested(scenario.sc, scenario.design.links),
                LinkSet.requested(scenario.ca, scenario.design.links),
            )
        margin = scenario.gcs.loss_margin
        self._designs = (
            LinkDesign.certified("sc", certified_links[0], scenario.dt_s, margin),
            LinkDesign.certified("ca", certified_links[1], scenario.dt_s, margin),
        )
        self.clock = StationClock(
            ClockConfig(
                dt_ns=round(scenario.dt_s * NS_PER_S),
                tick_guard_ns=round(cfg.tick_guard_ms * 1e6),
                delay_tolerance_ns=round(cfg.delay_tolerance_ms * 1e6),
                watch=ClockWatchConfig.for_link(scenario.sc.settings.tau_max),
                timesync=timesync,
                sync_interval_s=cfg.sync_interval_s,
                resync_interval_s=cfg.resync_interval_s,
            ),
            now_ns,
        )
        self._count_anew()
        self.supervisor = Supervisor(
            SupervisorConfig(
                telemetry_timeout_s=scenario.gcs.telemetry_timeout_s,
                sync_timeout_s=scenario.gcs.sync_timeout_s,
            ),
            now_s=now_ns / NS_PER_S,
        )
        self.outbox: list[Any] = []
        self.records: list[tuple[str, int, LogRecord]] = []
        self.events: deque[TimedEvent] = deque(maxlen=cfg.recent_events)
        self._next_heartbeat_ns = now_ns
        self._next_poll_ns = now_ns
        #: The vehicle sample of the next tick (None: no ticks, the clock is not trusted).
        self._next_tick: int | None = None
        self._last_state_log_ns = now_ns
        self.system_id: int | None = None
        self.address: str | None = None
        self.last_heartbeat_ns: int | None = None
        self.last_tick_sample: int | None = None
        self.last_command: CommandSet | None = None
        self._last_gain_modes: tuple[int, ...] | None = None
        self.commands_sent = 0
        self.ignored = 0
        self._rejected: Counter[str] = Counter()
        self.reference = CameraReference(
            scenario.reference.at,
            scenario.dt_s,
            pointing or PointingLimits.of(scenario),
            log=lambda now_ns, d: self._log("pointing", now_ns, PointingRecord.of(d)),
        )
        self.tracking = TrackingMonitor(self.reference.at, cfg.error_window)
        self.timing = LoopTiming(cfg.timing_window)
        self._tick_counts = (0, 0)
        #: The controller starts again from the measurements at the next tick (after a
        #: silence or a new vehicle clock its estimate is stale).
        self._restart_controller = False
        self._schedule: int | None = None  #: bank member flown (active controller)
        #: The alarms of the last fault assessment (:mod:`gcs.station.faultwatch`).
        self.fault_alarms: tuple[str, ...] = ()
        self.fault_watch = FaultWatch()
        self._log_state(now_ns)  # the log starts with the state

    def _count_anew(self) -> None:
        """Everything counted in the vehicle's samples starts over (at start, and for a new
        vehicle clock): link statistics, command receipts, the echo ledger."""
        sc_design, ca_design = self._designs
        self.links = LinkMonitor(
            sc_design,
            ca_design,
            self.config.link_stats,
            sc_tau_max=self.scenario.sc.settings.tau_max,
            ca_tau_max=self.scenario.ca.settings.tau_max,
        )
        self.ledger = EchoLedger()
        self.newest_status: protocol.StatusReport | None = None
        self.newest_measurement: NDArray[np.float64] | None = None

    @property
    def sc(self) -> LinkStats:
        return self.links.sc

    @property
    def ca(self) -> LinkStats:
        return self.links.ca

    @property
    def receipts(self) -> CommandReceipts:
        return self.links.receipts

    # ------------------------------------------------------------------ the clock, outside

    @property
    def synced(self) -> bool:
        """The clock is trusted and ticks run (see :mod:`gcs.station.clock`)."""
        return self.clock.trusted

    @property
    def clock_offset_ns(self) -> float | None:
        return self.clock.offset_ns

    def sample_at(self, local_ns: int) -> int | None:
        return self.clock.sample_at(local_ns)

    def tick_due_ns(self, sample: int) -> int | None:
        return self.clock.tick_due_ns(sample)

    @property
    def sync(self) -> TimeSync:
        return self.clock.sync

    @property
    def watch(self) -> ClockWatch[tuple[protocol.StatusReport, int]]:
        return self.clock.watch

    @property
    def clock_epoch(self) -> int:
        """Vehicle clocks seen after the first (a restart or a jump starts a new one)."""
        return self.clock.epoch

    @property
    def rejected(self) -> dict[str, int]:
        """Messages refused by the input checks, by reason (``other_source``,
        ``future_stamp``, ``past_stamp``, ``bad_age``)."""
        return dict(self._rejected + self.clock.rejected)

    # ------------------------------------------------------------------ input

    def on_message(self, msg: Any, now_ns: int, address: str | None = None) -> None:
        """One message from the vehicle, received at ``now_ns`` (local clock)."""
        mid = msg.get_msgId()
        ids = self.config.vehicle_ids
        if ids is not None and (msg.get_srcSystem(), msg.get_srcComponent()) != ids:
            self._rejected["other_source"] += 1  # another system on this vehicle's link
            return
        if address is not None:
            self.address = address
        if mid == protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS:
            self.system_id = msg.get_srcSystem()
            report = protocol.parse_status(msg, self.dt_s)
            self._offered(self.clock.offer_status(report, now_ns, msg.get_seq()), now_ns)
            self._feed(Telemetry(now_ns / NS_PER_S), now_ns)
        elif mid == protocol.MSG_ID_ACTUATOR_CONTROL_TARGET:
            echo = protocol.parse_echo(msg, self.full_scale, self.dt_s)
            if echo is None:
                self.ignored += 1
                return
            # the link is alive: an echo counts as telemetry as a sensor packet does (with
            # 30 % loss per packet the two together keep the timeout honest)
            self._feed(Telemetry(now_ns / NS_PER_S), now_ns)
            if not _ages_possible(echo):
                self._rejected["bad_age"] += 1
                return
            self._offered(self.clock.offer_echo(echo, now_ns), now_ns)
        elif mid == protocol.MSG_ID_NAMED_VALUE_INT:
            receipt = protocol.parse_receipts(msg, self.dt_s)
            if receipt is None:
                self.ignored += 1
            else:
                self.links.on_receipts(*receipt)
        elif mid == protocol.MSG_ID_TIMESYNC:
            self._on_timesync(msg, now_ns)
        elif mid == protocol.MSG_ID_HEARTBEAT:
            self.system_id = msg.get_srcSystem()
            self.last_heartbeat_ns = now_ns
            self._feed(Telemetry(now_ns / NS_PER_S), now_ns)
        else:
            self.ignored += 1

    def _offered(self, offered: Offered, now_ns: int) -> None:
        if not self.synced:  # shown at once; a trusted clock's packets are shown at ticks
            for report, _ in offered.status:
                newest = self.newest_status
                if newest is None or report.sample >= newest.sample:
                    self.newest_status = report
                    self.newest_measurement = report.measurement(self.scenario.sensor_set)
            for echo, _ in offered.echoes:
                self.ledger.show(echo)
        for transition in offered.transitions:
            self._clock_moved_to(transition, now_ns)

    def _on_timesync(self, msg: Any, now_ns: int) -> None:
        if int(msg.tc1) == 0:  # the vehicle asks us
            self.outbox.append(protocol.build_timesync_reply(msg, now_ns))
            return
        result, transitions, notice = self.clock.on_timesync_reply(
            int(msg.tc1), int(msg.ts1), now_ns
        )
        offset = self.clock.sync.offset_ns
        self._log("timesync", now_ns, TimeSyncRecord.of(result, offset))
        if notice is not None:
            self._notice(now_ns, "sync", notice)
        for transition in transitions:
            self._clock_moved_to(transition, now_ns)

    def _clock_moved_to(self, t: ClockTransition, now_ns: int) -> None:
        """React to a change of the clock's state (the table in :mod:`gcs.station.clock`)."""
        if t.target is ClockState.TRUSTED:
            sample = self.clock.sample_at(now_ns)
            self._next_tick = None if sample is None else sample + 1
            self._notice(now_ns, "sync", t.reason)
            self._feed(Synced(now_ns / NS_PER_S), now_ns)
            return
        self._next_tick = None
        self._restart_controller = True
        if t.target is ClockState.MEASURING:  # the vehicle's clock moved
            self._notice(now_ns, "clock", t.reason + "; measuring the clock again")
            self._count_anew()
            self._feed(ClockLost(now_ns / NS_PER_S, t.reason), now_ns)

    # ------------------------------------------------------------------ the supervisor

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
        if t.target is State.LINK_LOST:
            # Stop commanding (the vehicle goes to its safe state on its own timeout) and
            # trust the clock again only once the vehicle's stamps agree with it.
            silenced = self.clock.silence()
            if silenced is not None:
                self._clock_moved_to(silenced, now_ns)
        self._log_state(now_ns)

    def _notice(self, now_ns: int, kind: str, reason: str) -> None:
        self.events.append(TimedEvent(now_ns / NS_PER_S, kind, None, self.supervisor.state, reason))
        self._log(
            "supervisor/events",
            now_ns,
            SupervisorEventRecord(
                at_s=now_ns / NS_PER_S, kind=kind, source=None, target=None, reason=reason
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
                synced=self.synced,
            ),
        )

    # ------------------------------------------------------------------ output

    def _log(self, topic: str, now_ns: int, record: LogRecord) -> None:
        self.records.append((f"{self.prefix}/{topic}", now_ns, record))

    def drain(self) -> tuple[list[Any], list[tuple[str, int, LogRecord]]]:
        """Take the messages to send and the log records produced so far."""
        out, rec = self.outbox, self.records
        self.outbox, self.records = [], []
        return out, rec

    def snapshot(self, now_ns: int) -> VehicleSnapshot:
        """Everything the operator screen shows for this vehicle, now."""
        return vehicle_snapshot(self, now_ns)

    # ------------------------------------------------------------------ timer

    def next_timer_ns(self) -> int:
        """When :meth:`handle_timer` is next due (local clock): the next tick's due time
        while the clock is trusted, else the next housekeeping. Ask again after every
        message and every timer: both can move it."""
        due = self._next_poll_ns
        if self._next_tick is not None:
            tick_due = self.clock.tick_due_ns(self._next_tick)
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
            cfg = self.config
            interval_s = cfg.poll_interval_s if self.synced else cfg.sync_poll_interval_s
            self._next_poll_ns = now_ns + round(interval_s * NS_PER_S)
        sample = self._next_tick
        if sample is None:
            return None
        due_ns = self.clock.tick_due_ns(sample)
        if due_ns is None or due_ns > now_ns:
            return None
        skipped = 0
        current = self.clock.sample_at(now_ns)
        if current is not None and current > sample:
            skipped = current - sample
            sample = current
            due_ns = self.clock.tick_due_ns(sample) or due_ns
        command = self.tick(sample, now_ns)
        if self._next_tick is not None:  # the tick itself can lose the clock
            self._next_tick = sample + 1
        return Tick(sample, due_ns, skipped, command)

    def poll(self, now_ns: int) -> None:
        """Housekeeping: heartbeat, TIMESYNC, timeouts, the state once a second."""
        if now_ns >= self._next_heartbeat_ns:
            self.outbox.append(protocol.build_heartbeat(mavlink2.MAV_TYPE_GCS))
            self._next_heartbeat_ns = now_ns + round(self.config.heartbeat_interval_s * NS_PER_S)
        ts1 = self.clock.request_due(now_ns)
        if ts1 is not None:
            self.outbox.append(protocol.build_timesync_request(ts1))
        self._feed(Clock(now_ns / NS_PER_S), now_ns)
        if now_ns - self._last_state_log_ns >= NS_PER_S:
            self._log_state(now_ns)

    # ------------------------------------------------------------------ the tick

    def tick(self, sample: int, now_ns: int) -> CommandSet | None:
        """Run the loop for vehicle sample ``sample``; queues the command stamped
        ``sample + 1`` and returns it.

        Without a trusted clock (:attr:`synced` false: from LINK_LOST until the clock is
        checked or measured again) nothing is commanded and None is returned.
        """
        if not self.synced:
            return None
        if self._restart_controller:
            self._restart_controller = False
            self.controller.reset()
            self._notice(now_ns, "controller", "estimator restarted from the measurements")
        self.last_tick_sample = sample
        status, echoes = self.clock.take()
        self._tick_counts = (len(status), len(echoes))
        sc_delays = self._take_sensor_packets(status, sample, now_ns)
        for echo, recv_ns in echoes:
            self._take_echo(echo, recv_ns, sample, now_ns)
        self.ledger.prune(sample)
        first_uses = self.links.settle(sample)
        self.reference.on_tick(sample, now_ns)
        reference = self.tracking.on_tick(sample)
        command = self.controller.step(sample, reference)
        self._send(command, sample, reference, now_ns)
        state = self.controller.state
        self._log("estimator", now_ns, EstimatorRecord.of(state, sample))
        if state.active is not None:
            self._log_active(state.active, sample, now_ns)
        newest_echo = self.ledger.newest
        self._log(
            "delay_modes",
            now_ns,
            DelayModesRecord(
                tick_sample=sample,
                sc_delays=tuple(sc_delays),
                sc_mode=self.sc.last_delay,
                ca_age=None if newest_echo is None else newest_echo.age,
                ca_first_use=tuple((s, d) for s, d in first_uses),
            ),
        )
        self._log_tracking(sample, reference, now_ns)
        if sample % self.config.stats_every == self.config.stats_phase % self.config.stats_every:
            self._assess(sample, now_ns)
        self._feed(Clock(now_ns / NS_PER_S), now_ns)
        return command

    def _take_sensor_packets(
        self, status: list[tuple[protocol.StatusReport, int]], sample: int, now_ns: int
    ) -> list[int]:
        """The tick's sensor packets into the S/C statistics and the controller; returns the
        delays of the new ones."""
        delays: list[int] = []
        floor = self.clock.presync_floor
        for report, recv_ns in status:
            # The link's delay in whole samples, from the arrival time (not from when the
            # tick ran: packets kept from before the first tick, or a late loop, would
            # otherwise look delayed).
            delay = self.clock.delay_of(report.sample, recv_ns, sample)
            y = report.measurement(self.scenario.sensor_set)
            kind: SensorKind
            if report.sample <= floor:
                kind = "presync"
                if y is not None:
                    self.controller.on_measurement(report.sample, y)
            else:
                kind = self.links.on_sensor_packet(report.sample, delay).value
            if kind in ("new", "reordered", "reset"):
                delays.append(delay)
                if y is not None:
                    self.controller.on_measurement(report.sample, y)
                newest = self.newest_status
                if newest is None or report.sample > newest.sample:
                    self.newest_status = report
                    self.newest_measurement = y
            record = SensorRecord.of(report, sample, delay, kind, y, recv_ns, self.dt_s)
            self._log("sensor", now_ns, record)
        return delays

    def _take_echo(self, echo: protocol.Echo, recv_ns: int, sample: int, now_ns: int) -> None:
        """One echo into the ledger; what it newly tells goes to the controller and the C/A
        statistics."""
        known, change = self.ledger.take(echo)
        for applied in known:
            self.controller.on_echo(applied.sample, applied.age, applied.u)
            self.links.on_applied(applied.sample, applied.age, applied.fresh)
        if change is not None:
            self._log("gain_in_use", now_ns, GainInUseRecord.of(change))
        self._log("echo", now_ns, EchoRecord.of(echo, sample, recv_ns))

    def _send(self, command: CommandSet, sample: int, reference: float, now_ns: int) -> None:
        msg = protocol.build_command(command.stamp, command.u_by_age, self.full_scale, self.dt_s)
        self.outbox.append(msg)
        self.commands_sent += 1
        self.last_command = command
        record = CommandRecord.of(command, msg.controls, sample, reference)
        stamp, gain_modes = record.stamp, record.gain_modes
        self.links.on_command_sent(stamp)
        self.ledger.on_command(stamp, gain_modes)
        self._log("command", now_ns, record)
        if gain_modes != self._last_gain_modes:
            self._log(
                "gains",
                now_ns,
                GainsRecord(
                    tick_sample=sample,
                    stamp=stamp,
                    gain_modes=gain_modes,
                    previous=self._last_gain_modes,
                ),
            )
            self._last_gain_modes = gain_modes

    def _log_active(self, active: ActiveState, sample: int, now_ns: int) -> None:
        """The fault estimate, and the schedule when it changed."""
        self._log("faults", now_ns, FaultEstimateRecord.of(active, sample))
        schedule = active.schedule
        if schedule.index != self._schedule:
            previous, self._schedule = self._schedule, schedule.index
            self._log("schedule", now_ns, ScheduleRecord.of(schedule, previous, sample))
            if previous is not None:
                self._notice(
                    now_ns,
                    "schedule",
                    f"schedule {schedule.index} ({schedule.box.label()}): {schedule.reason}",
                )

    def _log_tracking(self, sample: int, reference: float, now_ns: int) -> None:
        report, y = self.newest_status, self.newest_measurement
        output = output_stamp = error = None
        if report is not None and y is not None:
            seen = self.tracking.observe(
                float(y[self.scenario.plant.camera_output_index]), report.sample
            )
            output, output_stamp, error = seen.output_rad, seen.output_stamp, seen.error_rad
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

    # ------------------------------------------------------------------ the certified set

    def _loop_violation(self) -> str | None:
        """Why the loop itself is outside what the gains were certified for, if it is: the
        estimated camera angle beyond the amplitude the sensor's sector holds for."""
        bound = self._camera_bound_rad
        if bound is None or self.newest_status is None:
            return None
        values = np.asarray(self.controller.state.estimate, dtype=float)
        if values.size <= CAMERA_STATE_INDEX:
            return None
        cam = float(values[CAMERA_STATE_INDEX])
        if math.isfinite(cam) and abs(cam) <= bound:
            return None
        return f"camera angle {cam:.3g} rad beyond the certified {bound:.2f} rad"

    def _assess(self, sample: int, now_ns: int) -> None:
        verdict = self.links.assess()
        for snap in (verdict.sc, verdict.ca):
            self._log(f"link/{snap.name}", now_ns, LinkStatsRecord.of(snap, sample))
        inside, reasons = verdict.inside, verdict.reasons
        loop = self._loop_violation()
        if loop is not None:
            # a link inside the set does not make a loop that has left it safe
            inside, reasons = False, (*reasons, f"LOOP: {loop}")
        before = self.fault_watch.verdict.names
        faults = self.fault_watch.assess(self.controller.state.active)
        alarms = faults.reasons
        if faults.names != before:  # a notice when what is outside changes
            if alarms:
                self._notice(now_ns, "fault", "outside the certified box: " + "; ".join(alarms))
            else:
                self._notice(now_ns, "fault", "fault estimates back inside the certified box")
        self.fault_alarms = alarms
        if alarms:
            inside, reasons = False, (*reasons, *(f"FAULT: {a}" for a in alarms))
        self._feed(LinkAssessed(now_ns / NS_PER_S, inside, reasons), now_ns)

    # ------------------------------------------------------------------ timing

    def record_timing(self, timing: TickTiming) -> None:
        """The shell's measurement of one tick (processing, packet in to command out, is the
        receive time plus the tick's own)."""
        self.timing.add(timing)
        self._log("timing", timing.end_ns, LoopTimingRecord.of(timing, *self._tick_counts))


def _ages_possible(echo: protocol.Echo) -> bool:
    """A fresh row is one of the packet's table, so its age is 0..N_AGES-1, and so is each
    age the echo repeats for earlier samples (or HELD, or unknown). A held command may show
    any age, even a negative one while a newer packet waits for its sample."""
    if echo.mode is ApplyMode.FRESH and (echo.age is None or not 0 <= echo.age < protocol.N_AGES):
        return False
    return all(a is None or a == protocol.HELD or 0 <= a < protocol.N_AGES for a in echo.history)
