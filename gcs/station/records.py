"""The ground station's log records: one type per topic shape, the only place it is written.

:class:`gcs.station.core.Station` appends ``(topic, local_time_ns, record)`` to its
``records``; the runtime hands them to :class:`gcs.log.writer.McapLog`, which stores each
type's jsonschema (:func:`gcs.log.record.json_schema`) with its channel, so Foxglove and
``gcs log check`` know every field.

Topics
------
Per vehicle ``V`` (``v1``, ``v2``, ... in the order of ``--master``); times in records are
vehicle samples (``*_sample``), ground-station seconds (``*_s``) or ms. ``log_time`` is
the ground station's clock (epoch ns) when the record was made (for packets: the tick that
took them; their receive time, from the kernel where available, is ``receive_s``).

===========================  =========================  ===================================
topic                        record (schema)            one message per
===========================  =========================  ===================================
``/V/sensor``                SensorRecord               sensor packet processed (its stamp,
                             (gcs.SensorPacket)         delay in samples and ms,
                                                        duplicate/reordered, measured
                                                        vector, failure flags)
``/V/command``               CommandRecord              command sent (stamp, torques per
                             (gcs.Command)              age in N m and normalised, gain per
                                                        age row)
``/V/echo``                  EchoRecord                 echo received (sample, age, mode,
                             (gcs.Echo)                 torques, ages of earlier samples)
``/V/link/sc``               LinkStatsRecord            S/C statistics, 10 Hz (loss and
                             (gcs.LinkStats)            interval, reorder, duplicates,
                                                        histogram, transition counts,
                                                        inside certified set)
``/V/link/ca``               LinkStatsRecord            C/A statistics, 10 Hz (same fields)
                             (gcs.LinkStats)
``/V/delay_modes``           DelayModesRecord           tick: S/C delays of the packets
                             (gcs.DelayModes)           taken, newest S/C mode, C/A age
                                                        now, commands settled with their
                                                        first-use delay
``/V/estimator``             EstimatorRecord            tick: state estimate, fused stamp,
                             (gcs.Estimator)            S/C age
``/V/gains``                 GainsRecord                change of the gain table (gain per
                             (gcs.Gains)                age row)
``/V/gain_in_use``           GainInUseRecord            change of the gain the actuator
                             (gcs.GainInUse)            applied (the row chosen by the age,
                                                        from the echo)
``/V/supervisor/state``      SupervisorStateRecord      state change, and once a second
                             (gcs.SupervisorState)
``/V/supervisor/events``     SupervisorEventRecord      transition (source, target,
                             (gcs.SupervisorEvent)      reason) or notice
``/V/timing``                LoopTimingRecord           tick: due time, lateness,
                             (gcs.LoopTiming)           processing time (packets in to
                                                        command out: receive + tick)
``/V/timesync``              TimeSyncRecord             TIMESYNC reply (round trip, offset,
                             (gcs.TimeSync)             used?)
``/V/reference``             ReferenceRecord            tick: reference and tracking error
                             (gcs.Reference)
``/V/faults``                FaultEstimateRecord        tick (active controller): fault
                             (gcs.FaultEstimate)        estimate with its standard
                                                        deviations, gyro biases, the values
                                                        the accommodation uses, the schedule
``/V/schedule``              ScheduleRecord             change of the schedule flown (bank
                             (gcs.Schedule)             member, its fault box, why)
``/V/pointing``              PointingRecord             pointing request decided (source,
                             (gcs.Pointing)             what asked, angle or rate, accepted
                                                        / clamped / refused and why, the
                                                        target in force)
``/V/codec``                 CodecRecord                once a second and at the end:
                             (gcs.Codec)                datagrams, garbage, bad CRC, and
                                                        with signing the frames refused
                                                        (unsigned, bad signature, replayed);
                                                        then what the station's input checks
                                                        refused, by reason
``/log/stats``               LogStatsRecord             end of run: records written and
                             (gcs.LogStats)             dropped (:mod:`gcs.log.stats`)
===========================  =========================  ===================================

:data:`STATION_TOPICS` maps a topic (after ``/V/``) to its record type;
:func:`record_type_of` a whole topic.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import ClassVar, Literal

import numpy as np
from numpy.typing import NDArray

from gcs.control.faultstate import ActiveState, ScheduleInUse
from gcs.control.interface import CommandSet, ControllerState
from gcs.log.record import LogRecord
from gcs.log.stats import LOG_STATS_TOPIC, LogStatsRecord
from gcs.station.echoes import GainChange
from gcs.station.reference import Outcome, PointingDecision, Request, SourceKind
from gcs.station.snapshot import LinkFigures, LinkSnapshot
from gcs.station.timesync import SyncSample
from gcs.station.timing import TickTiming
from gcs.units import NS_PER_S
from gcs.wire.protocol import Echo, StatusReport

#: How the S/C statistics took a sensor packet: a :class:`gcs.station.linkstats.PacketKind`
#: value, or ``presync`` (older than the packets they could count once the clock was
#: trusted).
SensorKind = Literal["new", "reordered", "duplicate", "stale", "reset", "presync"]


@dataclass(frozen=True, slots=True)
class SensorRecord(LogRecord):
    """Sensor packet (GIMBAL_DEVICE_ATTITUDE_STATUS) as processed"""

    SCHEMA: ClassVar[str] = "gcs.SensorPacket"
    stamp: int  #: its vehicle sample (from ``time_boot_ms``)
    time_boot_ms: int
    tick_sample: int  #: the tick that took it
    delay_samples: int  #: S/C delay mode: the sample its arrival falls in minus its stamp
    delay_ms: float
    kind: SensorKind
    measured: tuple[float | None, ...] | None  #: the scenario's sensor vector (None: unusable)
    failure_flags: int  #: GIMBAL_DEVICE_ERROR_FLAGS
    receive_s: float  #: when it arrived (ground-station monotonic clock)

    @classmethod
    def of(
        cls,
        report: StatusReport,
        tick_sample: int,
        delay_samples: int,
        kind: SensorKind,
        measured: NDArray[np.float64] | None,
        receive_ns: int,
        dt_s: float,
    ) -> SensorRecord:
        return cls(
            stamp=report.sample,
            time_boot_ms=report.time_boot_ms,
            tick_sample=tick_sample,
            delay_samples=delay_samples,
            delay_ms=delay_samples * dt_s * 1e3,
            kind=kind,
            measured=None if measured is None else tuple(measured.tolist()),
            failure_flags=report.failure_flags,
            receive_s=receive_ns / NS_PER_S,
        )


@dataclass(frozen=True, slots=True)
class CommandRecord(LogRecord):
    """Command sent (SET_ACTUATOR_CONTROL_TARGET, group 2)"""

    SCHEMA: ClassVar[str] = "gcs.Command"
    stamp: int  #: the vehicle sample it is for
    tick_sample: int
    u_by_age_nm: tuple[tuple[float | None, ...], ...]  #: torque pair per age row
    controls: tuple[float | None, ...]  #: the normalised values on the wire
    gain_modes: tuple[int, ...]  #: gain per age row
    reference_rad: float

    @classmethod
    def of(
        cls, command: CommandSet, controls: Sequence[float], tick_sample: int, reference_rad: float
    ) -> CommandRecord:
        rows = np.asarray(command.u_by_age, dtype=float).tolist()
        return cls(
            stamp=int(command.stamp),
            tick_sample=tick_sample,
            u_by_age_nm=tuple(tuple(row) for row in rows),
            controls=tuple(float(c) for c in controls),
            gain_modes=tuple(int(g) for g in command.gain_modes),
            reference_rad=reference_rad,
        )


@dataclass(frozen=True, slots=True)
class EchoRecord(LogRecord):
    """Echo of the applied command (ACTUATOR_CONTROL_TARGET)"""

    SCHEMA: ClassVar[str] = "gcs.Echo"
    sample: int  #: the vehicle sample it reports
    age: int | None  #: age of the packet used (None: none)
    stamp: int | None  #: stamp of that packet
    mode: str  #: :class:`gcs.model.actuator.ApplyMode` value
    u_nm: tuple[float | None, ...]  #: torques applied
    tick_sample: int
    history: tuple[int | None, ...]  #: ages at the samples before (HELD: held, None: unknown)
    receive_s: float

    @classmethod
    def of(cls, echo: Echo, tick_sample: int, receive_ns: int) -> EchoRecord:
        return cls(
            sample=echo.sample,
            age=echo.age,
            stamp=echo.stamp,
            mode=echo.mode.value,
            u_nm=tuple(echo.u.tolist()),
            tick_sample=tick_sample,
            history=echo.history,
            receive_s=receive_ns / NS_PER_S,
        )


@dataclass(frozen=True, slots=True)
class LinkStatsRecord(LinkFigures, LogRecord):
    """Link statistics from packet stamps"""

    SCHEMA: ClassVar[str] = "gcs.LinkStats"
    link: str  #: "sc" or "ca"
    tick_sample: int
    #: Wilson interval of ``loss_rate`` (None: not known yet).
    loss_ci_low: float | None
    loss_ci_high: float | None

    @classmethod
    def of(cls, snapshot: LinkSnapshot, tick_sample: int) -> LinkStatsRecord:
        """The record of a link's snapshot at a tick: its :class:`LinkFigures` as they are."""
        figures = {f.name: getattr(snapshot, f.name) for f in _LINK_FIGURES}
        ci = snapshot.loss_ci
        return cls(
            **figures,
            link=snapshot.name,
            tick_sample=tick_sample,
            loss_ci_low=None if ci is None else ci[0],
            loss_ci_high=None if ci is None else ci[1],
        )


_LINK_FIGURES = dataclasses.fields(LinkFigures)


@dataclass(frozen=True, slots=True)
class DelayModesRecord(LogRecord):
    """Delay modes seen at one tick"""

    SCHEMA: ClassVar[str] = "gcs.DelayModes"
    tick_sample: int
    sc_delays: tuple[int, ...]  #: S/C delays of the packets taken
    sc_mode: int | None  #: newest S/C delay mode
    ca_age: int | None  #: age of the command the newest echo reports
    ca_first_use: tuple[tuple[int, ...], ...]  #: [stamp, delay] of commands first used


@dataclass(frozen=True, slots=True)
class EstimatorRecord(LogRecord):
    """Controller state after the tick"""

    SCHEMA: ClassVar[str] = "gcs.Estimator"
    tick_sample: int
    estimate: tuple[float | None, ...]  #: angle 1, rate 1, angle 2, rate 2, ...
    sc_age: int | None
    fused_stamp: int | None
    finite: bool  #: False once the estimate has diverged

    @classmethod
    def of(cls, state: ControllerState, tick_sample: int) -> EstimatorRecord:
        estimate = np.asarray(state.estimate, dtype=float).tolist()
        return cls(
            tick_sample=tick_sample,
            estimate=tuple(estimate),
            sc_age=state.sc_age,
            fused_stamp=state.fused_stamp,
            # on the list: numpy's calls cost more than the test for a few values
            finite=all(map(math.isfinite, estimate)),
        )


@dataclass(frozen=True, slots=True)
class GainsRecord(LogRecord):
    """Gain used per age row (logged when it changes)"""

    SCHEMA: ClassVar[str] = "gcs.Gains"
    tick_sample: int
    stamp: int
    gain_modes: tuple[int, ...]
    previous: tuple[int, ...] | None


@dataclass(frozen=True, slots=True)
class GainInUseRecord(LogRecord):
    """Gain the actuator used (from the echo), logged when it changes"""

    SCHEMA: ClassVar[str] = "gcs.GainInUse"
    sample: int
    stamp: int | None
    age: int | None
    mode: str
    gain: int | None  #: None: holding, safe, or not known
    previous: int | None

    @classmethod
    def of(cls, change: GainChange) -> GainInUseRecord:
        echo = change.echo
        return cls(
            sample=echo.sample,
            stamp=echo.stamp,
            age=echo.age,
            mode=echo.mode.value,
            gain=change.gain,
            previous=change.previous,
        )


@dataclass(frozen=True, slots=True)
class SupervisorStateRecord(LogRecord):
    """Supervisor state"""

    SCHEMA: ClassVar[str] = "gcs.SupervisorState"
    #: A :class:`gcs.station.supervisor.State` value.
    state: Literal["WAITING", "SYNCING", "ACTIVE", "DEGRADED", "LINK_LOST"]
    since_s: float
    synced: bool


@dataclass(frozen=True, slots=True)
class SupervisorEventRecord(LogRecord):
    """Supervisor transition or notice"""

    SCHEMA: ClassVar[str] = "gcs.SupervisorEvent"
    at_s: float
    kind: str  #: "transition", or the notice's kind ("sync", "clock", "controller")
    source: str | None  #: states of a transition (None for a notice)
    target: str | None
    reason: str


@dataclass(frozen=True, slots=True)
class LoopTimingRecord(LogRecord):
    """Timing of one tick"""

    SCHEMA: ClassVar[str] = "gcs.LoopTiming"
    tick_sample: int
    due_s: float
    lateness_ms: float
    processing_ms: float  #: packets in to command out: receive + tick
    tick_ms: float
    receive_ms: float
    sensor_packets: int
    echoes: int
    skipped: int

    @classmethod
    def of(cls, timing: TickTiming, sensor_packets: int, echoes: int) -> LoopTimingRecord:
        return cls(
            tick_sample=timing.sample,
            due_s=timing.due_ns / NS_PER_S,
            lateness_ms=timing.lateness_ms,
            processing_ms=timing.processing_ms,
            tick_ms=(timing.end_ns - timing.start_ns) / 1e6,
            receive_ms=timing.receive_ns / 1e6,
            sensor_packets=sensor_packets,
            echoes=echoes,
            skipped=timing.skipped,
        )


@dataclass(frozen=True, slots=True)
class TimeSyncRecord(LogRecord):
    """TIMESYNC exchange"""

    SCHEMA: ClassVar[str] = "gcs.TimeSync"
    rtt_ms: float
    offset_ms: float
    accepted: bool
    reason: str
    offset_estimate_ms: float | None

    @classmethod
    def of(cls, exchange: SyncSample, offset_estimate_ns: float | None) -> TimeSyncRecord:
        return cls(
            rtt_ms=exchange.rtt_ns / 1e6,
            offset_ms=exchange.offset_ns / 1e6,
            accepted=exchange.accepted,
            reason=exchange.reason,
            offset_estimate_ms=None if offset_estimate_ns is None else offset_estimate_ns / 1e6,
        )


@dataclass(frozen=True, slots=True)
class ReferenceRecord(LogRecord):
    """Reference and tracking error at a tick"""

    SCHEMA: ClassVar[str] = "gcs.Reference"
    tick_sample: int
    reference_rad: float
    output_rad: float | None  #: newest camera-channel measurement
    output_stamp: int | None  #: its vehicle sample
    error_rad: float | None


@dataclass(frozen=True, slots=True)
class FaultEstimateRecord(LogRecord):
    """Fault estimate of the active controller and the schedule in use, at a tick"""

    SCHEMA: ClassVar[str] = "gcs.FaultEstimate"
    tick_sample: int
    stamp: int | None  #: the vehicle sample the estimate is for (None: not started)
    omega: float | None  #: camera-sensor effectiveness
    omega_std: float | None
    omega_estimated: bool  #: False with one sensor (then theta holds the loop-gain products)
    theta: tuple[float, ...]  #: motor effectiveness per input
    theta_std: tuple[float, ...]
    gyro_bias_rad_s: tuple[float, ...]
    gyro_bias_std_rad_s: tuple[float, ...]
    identified: bool  #: every standard deviation small (the loop moved enough to tell)
    changes: int  #: changes of the faults found so far
    theta_used: tuple[float, ...]  #: what the accommodation uses (held in the box)
    omega_used: float
    schedule: int  #: bank member flown (0: the whole box)
    planned_rad: float | None  #: the camera angle of the planned move, now

    @classmethod
    def of(cls, active: ActiveState, tick_sample: int) -> FaultEstimateRecord:
        e = active.estimate
        return cls(
            tick_sample=tick_sample,
            stamp=None if e is None else e.stamp,
            omega=None if e is None else e.omega,
            omega_std=None if e is None else e.omega_std,
            omega_estimated=True if e is None else e.omega_estimated,
            theta=() if e is None else e.theta,
            theta_std=() if e is None else e.theta_std,
            gyro_bias_rad_s=() if e is None else e.gyro_bias_rad_s,
            gyro_bias_std_rad_s=() if e is None else e.gyro_bias_std_rad_s,
            identified=False if e is None else e.identified,
            changes=0 if e is None else e.changes,
            theta_used=active.theta_used,
            omega_used=active.omega_used,
            schedule=active.schedule.index,
            planned_rad=active.planned_rad,
        )


@dataclass(frozen=True, slots=True)
class ScheduleRecord(LogRecord):
    """Change of the gain schedule flown (a member of the bank)"""

    SCHEMA: ClassVar[str] = "gcs.Schedule"
    tick_sample: int
    schedule: int  #: bank member (0: the whole-box fallback)
    previous: int | None
    theta_min: tuple[float, ...]  #: the fault box it is certified for
    theta_max: tuple[float, ...]
    omega_min: float
    omega_max: float
    reason: str
    switches: int

    @classmethod
    def of(cls, s: ScheduleInUse, previous: int | None, tick_sample: int) -> ScheduleRecord:
        return cls(
            tick_sample=tick_sample,
            schedule=s.index,
            previous=previous,
            theta_min=s.box.theta_min,
            theta_max=s.box.theta_max,
            omega_min=s.box.omega_min,
            omega_max=s.box.omega_max,
            reason=s.reason,
            switches=s.switches,
        )


@dataclass(frozen=True, slots=True)
class PointingRecord(LogRecord):
    """Pointing request and what became of it"""

    SCHEMA: ClassVar[str] = "gcs.Pointing"
    source: SourceKind  #: who asked: the script, the keys, or a MAVLink component
    system: int | None  #: the MAVLink component's system and component ids
    component: int | None
    via: str  #: the message or command name, or the key
    request: Request
    requested_rad: float | None
    rate_rad_s: float | None
    outcome: Outcome
    target_rad: float | None  #: the operator's target in force after it (None: the script)
    reason: str

    @classmethod
    def of(cls, d: PointingDecision) -> PointingRecord:
        return cls(
            source=d.source.kind,
            system=d.source.system,
            component=d.source.component,
            via=d.via,
            request=d.request,
            requested_rad=d.requested_rad,
            rate_rad_s=d.rate_rad_s,
            outcome=d.outcome,
            target_rad=d.target_rad,
            reason=d.reason,
        )


@dataclass(frozen=True, slots=True)
class CodecRecord(LogRecord):
    """MAVLink codec counters of one vehicle's link (cumulative)"""

    SCHEMA: ClassVar[str] = "gcs.Codec"
    signing: bool
    datagrams: int
    messages: int
    garbage: int
    bad_crc: int
    unknown: int
    other_system: int
    sent: int
    unsigned: int
    bad_signature: int
    replayed: int
    rejected: int  #: unsigned + bad signature + replayed
    #: What the station's input checks refused after the codec, by reason.
    station_rejected: dict[str, int]


#: Topic (after the vehicle's ``/V/``) -> the record type it carries.
STATION_TOPICS: Mapping[str, type[LogRecord]] = MappingProxyType(
    {
        "sensor": SensorRecord,
        "command": CommandRecord,
        "echo": EchoRecord,
        "link/sc": LinkStatsRecord,
        "link/ca": LinkStatsRecord,
        "delay_modes": DelayModesRecord,
        "estimator": EstimatorRecord,
        "gains": GainsRecord,
        "gain_in_use": GainInUseRecord,
        "supervisor/state": SupervisorStateRecord,
        "supervisor/events": SupervisorEventRecord,
        "timing": LoopTimingRecord,
        "timesync": TimeSyncRecord,
        "reference": ReferenceRecord,
        "faults": FaultEstimateRecord,
        "schedule": ScheduleRecord,
        "pointing": PointingRecord,
        "codec": CodecRecord,
    }
)


def record_type_of(topic: str) -> type[LogRecord] | None:
    """The record type a topic of the ground station's log carries (``/v1/link/sc`` ->
    :class:`LinkStatsRecord`, ``/log/stats`` -> :class:`LogStatsRecord`); None for a topic
    that is not the station's."""
    if topic == LOG_STATS_TOPIC:
        return LogStatsRecord
    vehicle, sep, suffix = topic.removeprefix("/").partition("/")
    if not topic.startswith("/") or not vehicle or not sep:
        return None
    return STATION_TOPICS.get(suffix)
