"""The ground-station core for one vehicle (sans-IO).

:class:`Station` takes parsed MAVLink messages with the local time they were received
(:meth:`Station.on_message`) and, once per vehicle sample, a tick (:meth:`Station.tick`).
It never reads a clock or a socket: the asyncio shell (:mod:`gcs.runtime`) passes the time,
sends :attr:`Station.outbox` and logs :attr:`Station.records`.

Clock: TIMESYNC (:class:`gcs.timesync.TimeSync`) measures the round trip and a first
offset; the sample instants are then placed by the sensor packets' earliest arrivals
(:class:`gcs.timesync.SamplePhase`), because TIMESYNC over a link whose two directions
delay by different whole samples is off by half their difference (5 ms at 100 Hz, enough to
miscount every delay). Ticks start once both agree to run (:attr:`Station.synced`).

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

All logging is plain dicts appended to :attr:`Station.records` as
``(topic, local_time_ns, dict)``; topics are listed in :mod:`gcs.mcaplog`.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from gcs import protocol
from gcs.linkstats import CommandUseTracker, LinkDesign, LinkStats, LinkStatsConfig
from gcs.scenario import Scenario
from gcs.snapshot import (
    ControllerSnapshot,
    EventSnapshot,
    FaultSnapshot,
    GimbalSnapshot,
    LinkSnapshot,
    SupervisorSnapshot,
    TimeSyncSnapshot,
    TimingSnapshot,
    VehicleSnapshot,
)
from gcs.supervisor import (
    Clock,
    Event,
    LinkAssessed,
    State,
    Supervisor,
    SupervisorConfig,
    Synced,
    Telemetry,
    Transition,
)
from gcs.timesync import SamplePhase, TimeSync, TimeSyncConfig

NS = 1_000_000_000
#: Packets kept from before the clock is synchronised, for the first tick.
PRESYNC_BUFFER = 1000

_FLAG_NAMES: tuple[tuple[int, str], ...] = tuple(
    (int(value), entry.name.removeprefix("GIMBAL_DEVICE_ERROR_FLAGS_"))
    for value, entry in sorted(mavlink2.enums["GIMBAL_DEVICE_ERROR_FLAGS"].items())
    if not entry.name.endswith("ENUM_END"))


def flag_names(flags: int) -> tuple[str, ...]:
    """Names of the GIMBAL_DEVICE_ERROR_FLAGS bits set in ``flags``."""
    return tuple(name for bit, name in _FLAG_NAMES if bit and flags & bit)


class CommandLike(Protocol):
    stamp: int
    u_by_age: NDArray[np.float64]
    gain_modes: tuple[int, ...]


class ControllerLike(Protocol):
    """What the station needs of a controller (``gcs.controller.RemoteController``)."""

    def on_measurement(self, stamp_sample: int, y: NDArray[np.float64]) -> None: ...

    def on_echo(self, sample: int, age: int | None,
                u: NDArray[np.float64] | None) -> None: ...

    def step(self, sample: int, reference_rad: float) -> Any: ...

    # ``state`` (estimate, sc_age, fused_stamp) is optional: shown and logged when present.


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
    sync_interval_s: float = 0.02  #: TIMESYNC request period before sync
    resync_interval_s: float = 0.1  #: TIMESYNC request period once synced (keeps refining)
    heartbeat_interval_s: float = 1.0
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


class Station:
    """One vehicle's loop: time sync, link statistics, controller, supervisor, log records."""

    def __init__(self, scenario: Scenario, controller: ControllerLike,
                 config: StationConfig | None = None, now_ns: int = 0,
                 timesync: TimeSyncConfig | None = None,
                 certified_arrival: tuple[float, float] | None = None) -> None:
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
        margin = scenario.gcs.loss_margin
        sc_design = LinkDesign.from_config(scenario.sc, margin)
        ca_design = LinkDesign.from_config(scenario.ca, margin)
        if certified_arrival is not None:
            sc_design = replace(sc_design, arrival=certified_arrival[0])
            ca_design = replace(ca_design, arrival=certified_arrival[1])
        self.sc = LinkStats(sc_design, cfg.link_stats)
        ca_cfg = replace(cfg.link_stats, overtaking=True, check_transitions=False)
        self.ca = LinkStats(ca_design, ca_cfg)
        self.uses = CommandUseTracker(scenario.ca.settings.tau_max, scenario.sc.settings.tau_max)
        self.sync = TimeSync(timesync)
        self.phase = SamplePhase(self.dt_ns)
        self.supervisor = Supervisor(SupervisorConfig(
            telemetry_timeout_s=scenario.gcs.telemetry_timeout_s,
            sync_timeout_s=scenario.gcs.sync_timeout_s), now_s=now_ns / NS)
        self.outbox: list[Any] = []
        self.records: list[tuple[str, int, dict[str, Any]]] = []
        self.events: deque[TimedEvent] = deque(maxlen=cfg.recent_events)
        self._status: list[tuple[protocol.StatusReport, int]] = []
        self._echoes: list[tuple[protocol.Echo, tuple[int | None, ...], int]] = []
        self._echo_samples: set[int] = set()
        self._age_known: set[int] = set()
        self._gain_tables: dict[int, tuple[int, ...]] = {}
        self._gain_in_use: int | None = None
        self._gain_sample = -1
        self._echo_floor = -1
        self._next_sync_ns = now_ns
        self._next_heartbeat_ns = now_ns
        self._last_state_log_ns = now_ns
        self.system_id: int | None = None
        self.address: str | None = None
        self.last_heartbeat_ns: int | None = None
        self.last_tick_sample: int | None = None
        self.commands_sent = 0
        self.ignored = 0
        self._last_gain_modes: tuple[int, ...] | None = None
        self._last_command: Any = None
        self._newest_status: protocol.StatusReport | None = None
        self._newest_echo: protocol.Echo | None = None
        self._newest_y: NDArray[np.float64] | None = None
        self._reference_now: float | None = None
        self._errors: deque[float] = deque(maxlen=cfg.error_window)
        self._processing_ms: deque[float] = deque(maxlen=cfg.timing_window)
        self._last_lateness_ms: float | None = None
        self.skipped_ticks = 0
        self._sc_snap = self.sc.snapshot()
        self._ca_snap = self.ca.snapshot()
        self._guard_ns = round(cfg.tick_guard_ms * 1e6)
        self._tolerance_ns = round(cfg.delay_tolerance_ms * 1e6)
        self._tick_counts = (0, 0)
        self._announced_offset: float | None = None
        self._synced = False
        self._log_state(now_ns)  # the log starts with the state
        #: Newest stamp seen before sync: older stamps arriving later are not counted (the
        #: ones between were not counted either, so their loss cannot be told).
        self._presync_floor = -1

    # ------------------------------------------------------------------ helpers

    def _log(self, topic: str, now_ns: int, data: dict[str, Any]) -> None:
        self.records.append((f"{self.prefix}/{topic}", now_ns, data))

    def _feed(self, event: Event, now_ns: int) -> None:
        for t in self.supervisor.handle(event):
            self._transition(t, now_ns)

    def _transition(self, t: Transition, now_ns: int) -> None:
        self.events.append(TimedEvent(t.at_s, "transition", t.source, t.target, t.reason))
        self._log("supervisor/events", now_ns, {
            "at_s": t.at_s, "kind": "transition", "source": t.source.value,
            "target": t.target.value, "reason": t.reason})
        self._log_state(now_ns)

    def _notice(self, now_ns: int, kind: str, reason: str) -> None:
        self.events.append(TimedEvent(now_ns / NS, kind, None, self.supervisor.state, reason))
        self._log("supervisor/events", now_ns, {"at_s": now_ns / NS, "kind": kind,
                                                "source": None, "target": None,
                                                "reason": reason})

    def _log_state(self, now_ns: int) -> None:
        self._last_state_log_ns = now_ns
        self._log("supervisor/state", now_ns, {"state": self.supervisor.state.value,
                                               "since_s": self.supervisor.since_s,
                                               "synced": self.sync.synced})

    def drain(self) -> tuple[list[Any], list[tuple[str, int, dict[str, Any]]]]:
        """Take the messages to send and the log records produced so far."""
        out, rec = self.outbox, self.records
        self.outbox, self.records = [], []
        return out, rec

    # ------------------------------------------------------------------ clock

    @property
    def synced(self) -> bool:
        """TIMESYNC agrees on the offset and the sample instants are placed (see
        :attr:`clock_offset_ns`): ticks can run."""
        return self.sync.synced and self.phase.offset_ns is not None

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
        if address is not None:
            self.address = address
        if mid == protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS:
            self.system_id = msg.get_srcSystem()
            report = protocol.parse_status(msg, self.dt_s)
            self.phase.on_status(report.sample, now_ns)
            self._check_synced(now_ns)
            self._status.append((report, now_ns))
            if not self._synced:
                # kept for the first tick (their delays are known once the clock is);
                # beyond the buffer the oldest are dropped and not counted
                if len(self._status) > PRESYNC_BUFFER:
                    old, _ = self._status.pop(0)
                    self._presync_floor = max(self._presync_floor, old.sample)
                self._newest_status = report
                self._newest_y = report.measurement(self.scenario.sensor_set)
            self._feed(Telemetry(now_ns / NS), now_ns)
        elif mid == protocol.MSG_ID_ACTUATOR_CONTROL_TARGET:
            echo = protocol.parse_echo(msg, self.full_scale, self.dt_s)
            if echo is None:
                self.ignored += 1
                return
            self._echoes.append((echo, tuple(echo.history), now_ns))
            if not self._synced:
                if len(self._echoes) > PRESYNC_BUFFER:
                    self._echoes.pop(0)
                self._newest_echo = echo
        elif mid == protocol.MSG_ID_TIMESYNC:
            self._on_timesync(msg, now_ns)
        elif mid == protocol.MSG_ID_HEARTBEAT:
            self.system_id = msg.get_srcSystem()
            self.last_heartbeat_ns = now_ns
            self._feed(Telemetry(now_ns / NS), now_ns)
        else:
            self.ignored += 1

    def _on_timesync(self, msg: Any, now_ns: int) -> None:
        if int(msg.tc1) == 0:  # the vehicle asks us
            self.outbox.append(protocol.build_timesync_reply(msg, now_ns))
            return
        result = self.sync.on_reply(int(msg.tc1), int(msg.ts1), now_ns)
        offset = self.sync.offset_ns
        self._log("timesync", now_ns, {
            "rtt_ms": result.rtt_ns / 1e6, "offset_ms": result.offset_ns / 1e6,
            "accepted": result.accepted, "reason": result.reason,
            "offset_estimate_ms": None if offset is None else offset / 1e6})
        if (self._synced and result.accepted and offset is not None
                and self._announced_offset is not None
                and abs(offset - self._announced_offset) > 1e6):
            self._notice(now_ns, "sync", f"TIMESYNC offset refined to {offset / 1e6:.3f} ms "
                                         f"(round trip {result.rtt_ns / 1e6:.2f} ms)")
            self._announced_offset = offset
        self._check_synced(now_ns)

    def _check_synced(self, now_ns: int) -> None:
        """Announce (once) that ticks can run: TIMESYNC agreed and sample instants placed."""
        if self._synced or not self.synced:
            return
        self._synced = True
        offset = self.sync.offset_ns
        self._announced_offset = offset
        placed = self.clock_offset_ns
        rtt = self.sync.last_rtt_ns
        self._notice(now_ns, "sync", (
            f"clock offset {(placed or 0.0) / 1e6:.3f} ms from the sensor packets' earliest "
            f"arrivals, TIMESYNC {(offset or 0.0) / 1e6:.3f} ms, round trip "
            f"{(rtt or 0) / 1e6:.2f} ms"))
        self._feed(Synced(now_ns / NS), now_ns)

    def poll(self, now_ns: int) -> None:
        """Housekeeping, called often (a few tens of Hz): heartbeat, TIMESYNC, timeouts."""
        if now_ns >= self._next_heartbeat_ns:
            self.outbox.append(protocol.build_heartbeat(mavlink2.MAV_TYPE_GCS))
            self._next_heartbeat_ns = now_ns + round(self.config.heartbeat_interval_s * NS)
        if now_ns >= self._next_sync_ns:
            ts1 = self.sync.request(now_ns)
            self.outbox.append(protocol.build_timesync_request(ts1))
            period = (self.config.resync_interval_s if self.sync.synced
                      else self.config.sync_interval_s)
            self._next_sync_ns = now_ns + round(period * NS)
        self._feed(Clock(now_ns / NS), now_ns)
        if now_ns - self._last_state_log_ns >= NS:
            self._log_state(now_ns)

    # ------------------------------------------------------------------ the tick

    def tick(self, sample: int, now_ns: int) -> Any:
        """Run the loop for vehicle sample ``sample``; queues the command stamped
        ``sample + 1`` and returns it (the controller's CommandSet)."""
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
                kind_name = "presync"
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
            self._log("sensor", now_ns, {
                "stamp": report.sample, "time_boot_ms": report.time_boot_ms,
                "tick_sample": sample, "delay_samples": delay,
                "delay_ms": delay * self.dt_s * 1e3, "kind": kind_name,
                "measured": None if y is None else y.tolist(),
                "failure_flags": report.failure_flags, "receive_s": recv_ns / NS})
        echoes, self._echoes = self._echoes, []
        self._tick_counts = (len(status), len(echoes))
        for echo, history, recv_ns in echoes:
            new = echo.sample not in self._echo_samples and echo.sample > self._echo_floor
            if new:
                self._echo_samples.add(echo.sample)
                self.controller.on_echo(echo.sample, echo.age, echo.u)
                self.uses.on_echo(echo.sample, echo.age, echo.mode == "fresh")
                newest_echo = self._newest_echo
                if newest_echo is None or echo.sample > newest_echo.sample:
                    self._newest_echo = echo
                    self._note_gain(echo, now_ns)
            for back, age in enumerate(history, start=1):
                t = echo.sample - back
                if (age is None or t in self._echo_samples or t in self._age_known
                        or t <= self._echo_floor):
                    continue
                self._age_known.add(t)
                if age == protocol.HELD:  # held the last command: no packet in use
                    self.controller.on_echo(t, None, None)
                    self.uses.on_echo(t, None, False)
                else:
                    self.controller.on_echo(t, age, None)
                    self.uses.on_echo(t, age, True)
            self._log("echo", now_ns, {
                "sample": echo.sample, "age": echo.age, "stamp": echo.stamp,
                "mode": echo.mode, "u_nm": echo.u.tolist(), "tick_sample": sample,
                "history": list(history), "receive_s": recv_ns / NS})
        if len(self._echo_samples) > 4000:
            self._echo_floor = sample - 2000
            self._echo_samples = {s for s in self._echo_samples if s > self._echo_floor}
            self._age_known = {s for s in self._age_known if s > self._echo_floor}
            self._gain_tables = {s: g for s, g in self._gain_tables.items()
                                 if s > self._echo_floor}
        first_uses = self.uses.settle_into(sample, self.ca)

        reference = self.scenario.reference.at(sample * self.dt_s)
        self._reference_now = reference
        cmd = self.controller.step(sample, reference)
        msg = protocol.build_command(cmd.stamp, cmd.u_by_age, self.full_scale, self.dt_s)
        self.outbox.append(msg)
        self.commands_sent += 1
        self._last_command = cmd
        gain_modes = tuple(int(g) for g in cmd.gain_modes)
        self._gain_tables[int(cmd.stamp)] = gain_modes
        self._log("command", now_ns, {
            "stamp": int(cmd.stamp), "tick_sample": sample,
            "u_by_age_nm": np.asarray(cmd.u_by_age, dtype=float).tolist(),
            "controls": [float(c) for c in msg.controls], "gain_modes": list(gain_modes),
            "reference_rad": reference})
        if gain_modes != self._last_gain_modes:
            self._log("gains", now_ns, {
                "tick_sample": sample, "stamp": int(cmd.stamp), "gain_modes": list(gain_modes),
                "previous": None if self._last_gain_modes is None
                else list(self._last_gain_modes)})
            self._last_gain_modes = gain_modes
        state = getattr(self.controller, "state", None)  # optional: shown when present
        estimate = np.asarray(getattr(state, "estimate", ()), dtype=float)
        self._log("estimator", now_ns, {
            "tick_sample": sample, "estimate": estimate.tolist(),
            "sc_age": getattr(state, "sc_age", None),
            "fused_stamp": getattr(state, "fused_stamp", None),
            "finite": bool(np.all(np.isfinite(estimate)))})
        echo_now = self._newest_echo
        self._log("delay_modes", now_ns, {
            "tick_sample": sample, "sc_delays": sc_delays,
            "sc_mode": self.sc.last_delay,
            "ca_age": None if echo_now is None else echo_now.age,
            "ca_first_use": [[s, d] for s, d in first_uses]})
        output, output_stamp, error = self._tracking()
        self._log("reference", now_ns, {
            "tick_sample": sample, "reference_rad": reference, "output_rad": output,
            "output_stamp": output_stamp, "error_rad": error})
        if sample % self.config.stats_every == 0:
            self._assess(sample, now_ns)
        self._feed(Clock(now_ns / NS), now_ns)
        return cmd

    def _note_gain(self, echo: protocol.Echo, now_ns: int) -> None:
        """Log the gain the actuator used at the newest echoed sample when it changes."""
        stamp = echo.stamp
        if echo.age is None or stamp is None or echo.mode != "fresh":
            gain: int | None = None
        else:
            table = self._gain_tables.get(stamp)
            gain = table[echo.age] if table is not None and echo.age < len(table) else None
        if gain != self._gain_in_use:
            self._log("gain_in_use", now_ns, {
                "sample": echo.sample, "stamp": stamp, "age": echo.age, "mode": echo.mode,
                "gain": gain, "previous": self._gain_in_use})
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

    def _assess(self, sample: int, now_ns: int) -> None:
        self._sc_snap = self.sc.snapshot()
        self._ca_snap = self.ca.snapshot()
        verdicts = []
        reasons: list[str] = []
        for snap in (self._sc_snap, self._ca_snap):
            self._log(f"link/{snap.name}", now_ns, _link_record(snap, sample))
            verdicts.append(snap.inside_certified_set)
            reasons.extend(f"{snap.name.upper()}: {v}" for v in snap.violations)
        inside: bool | None
        if False in verdicts:
            inside = False
        elif None in verdicts:
            inside = None
        else:
            inside = True
        self._feed(LinkAssessed(now_ns / NS, inside, tuple(reasons)), now_ns)

    def record_timing(self, sample: int, due_ns: int, start_ns: int, end_ns: int,
                      skipped: int = 0, receive_ns: int = 0) -> None:
        """The shell's measurement of one tick: due time, start (lateness), end (command
        sent), and ``receive_ns`` spent parsing and taking this tick's packets as they came.

        Processing per sample, packet in to command out, is ``receive + processing``.
        """
        processing_ms = (end_ns - start_ns + receive_ns) / 1e6
        lateness_ms = (start_ns - due_ns) / 1e6
        self._processing_ms.append(processing_ms)
        self._last_lateness_ms = lateness_ms
        self.skipped_ticks += skipped
        self._log("timing", end_ns, {
            "tick_sample": sample, "due_s": due_ns / NS, "lateness_ms": lateness_ms,
            "processing_ms": processing_ms, "tick_ms": (end_ns - start_ns) / 1e6,
            "receive_ms": receive_ns / 1e6, "sensor_packets": self._tick_counts[0],
            "echoes": self._tick_counts[1], "skipped": skipped})

    # ------------------------------------------------------------------ snapshot

    def snapshot(self, now_ns: int) -> VehicleSnapshot:
        """Everything the operator screen shows for this vehicle, now."""
        state = getattr(self.controller, "state", None)  # optional: shown when present
        cmd = self._last_command
        estimate = tuple(float(v) for v in np.asarray(getattr(state, "estimate", ()),
                                                      dtype=float))
        innovation = getattr(state, "innovation", None)
        controller = ControllerSnapshot(
            kind=self.config.kind,
            gain_modes=() if cmd is None else tuple(int(g) for g in cmd.gain_modes),
            last_stamp=None if cmd is None else int(cmd.stamp),
            u_by_age=() if cmd is None else tuple(
                tuple(float(v) for v in row) for row in np.asarray(cmd.u_by_age, dtype=float)),
            estimate=estimate, sc_age=getattr(state, "sc_age", None),
            fused_stamp=getattr(state, "fused_stamp", None),
            innovation_rad=None if innovation is None else float(innovation),
            estimate_finite=all(math.isfinite(v) for v in estimate),
            commands_sent=self.commands_sent, gain_in_use=self._gain_in_use)
        report = self._newest_status
        y = self._newest_y
        echo = self._newest_echo
        output = None if y is None else float(y[self.scenario.plant.camera_output_index])
        ref = self._reference_now
        rms = (math.sqrt(statistics.fmean(e * e for e in self._errors))
               if self._errors else None)
        gimbal = GimbalSnapshot(
            reference_rad=ref, output_rad=output,
            output_stamp=None if report is None else report.sample,
            tracking_error_rad=(None if output is None or report is None else
                                self.scenario.reference.at(report.sample * self.dt_s) - output),
            rms_error_rad=rms,
            applied_u=None if echo is None else tuple(float(v) for v in echo.u),
            applied_sample=None if echo is None else echo.sample,
            applied_age=None if echo is None else echo.age,
            apply_mode=None if echo is None else echo.mode,
            measured=None if y is None else tuple(float(v) for v in y))
        design = self.scenario.design
        flags = None if report is None else report.failure_flags
        faults = FaultSnapshot(
            failure_flags=flags, reported=() if flags is None else flag_names(flags),
            theta_range=tuple(zip(design.theta_min, design.theta_max, strict=True)),
            omega_range=(design.omega_min, design.omega_max),
            sensor_set=self.scenario.sensor_set)
        sup = self.supervisor
        supervisor = SupervisorSnapshot(
            state=sup.state.value, since_s=sup.since_s,
            recent_events=tuple(EventSnapshot(
                e.at_s, e.kind, (e.target or sup.state).value, e.reason) for e in self.events))
        offset = self.sync.offset_ns
        min_rtt = self.sync.min_rtt_ns
        timesync = TimeSyncSnapshot(
            synced=self.sync.synced, offset_ms=None if offset is None else offset / 1e6,
            rtt_ms=None if self.sync.last_rtt_ns is None else self.sync.last_rtt_ns / 1e6,
            min_rtt_ms=None if min_rtt is None else min_rtt / 1e6,
            accepted=self.sync.accepted, rejected=self.sync.rejected,
            sample_offset_ms=None if self.clock_offset_ns is None
            else self.clock_offset_ns / 1e6)
        proc = sorted(self._processing_ms)
        timing = TimingSnapshot(
            tick_sample=self.last_tick_sample,
            processing_ms_last=self._processing_ms[-1] if self._processing_ms else None,
            processing_ms_median=statistics.median(proc) if proc else None,
            processing_ms_p99=proc[min(len(proc) - 1, int(0.99 * len(proc)))] if proc else None,
            lateness_ms_last=self._last_lateness_ms, skipped_ticks=self.skipped_ticks)
        hb = self.last_heartbeat_ns
        return VehicleSnapshot(
            name=self.config.name, system_id=self.system_id, address=self.address,
            vehicle_sample=None if report is None else report.sample,
            heartbeat_age_s=None if hb is None else (now_ns - hb) / NS,
            sc=self._sc_snap, ca=self._ca_snap, controller=controller, gimbal=gimbal,
            faults=faults, supervisor=supervisor, timesync=timesync, timing=timing)


def _link_record(snap: LinkSnapshot, sample: int) -> dict[str, Any]:
    ci = snap.loss_ci
    return {
        "link": snap.name, "tick_sample": sample, "delay_now_samples": snap.delay_now_samples,
        "delay_now_ms": snap.delay_now_ms, "delay_histogram": list(snap.delay_histogram),
        "received": snap.received, "duplicates": snap.duplicates, "reordered": snap.reordered,
        "stale": snap.stale, "unobserved": snap.unobserved, "expected": snap.expected,
        "lost": snap.lost,
        "loss_rate": snap.loss_rate, "loss_ci_low": None if ci is None else ci[0],
        "loss_ci_high": None if ci is None else ci[1],
        "window_loss_rate": snap.window_loss_rate, "window_samples": snap.window_samples,
        "transition_counts": [list(r) for r in snap.transition_counts],
        "inside_certified_set": snap.inside_certified_set,
        "violations": list(snap.violations), "designed_arrival": snap.designed_arrival,
        "tau_max": snap.tau_max}
