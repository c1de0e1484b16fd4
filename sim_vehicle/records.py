"""The log records of the simulated vehicle and of the link emulator, one type per shape.

Both logs are written by :class:`gcs.log.writer.McapLog` (which also ends each with its
``/log/stats``), each record type with the jsonschema made from its fields.

The vehicle's log (``sim-vehicle --log``, ``run.vehicle.mcap`` of the demo):

======================  ====================  ============================================
topic                   record (schema)       one message per
======================  ====================  ============================================
``/truth/state``        TruthStateRecord      sample: the true state before the step,
                        (truth.State)         what the sensors reported
``/truth/applied``      TruthAppliedRecord    sample: what the actuator applied (mode,
                        (truth.Applied)       packet, age, command, torque after faults)
``/truth/clock``        ClockJumpRecord       step of the vehicle's clock (``--clock-jump``)
                        (truth.ClockJump)
``/truth/faults``       FaultsRecord          change of the actuator and sensor
                        (truth.Faults)        effectiveness
``/vehicle/info``       VehicleInfoRecord     start and end of the run
                        (vehicle.Info)
======================  ====================  ============================================

The emulator's log (``sim-link --log``, ``run.link.mcap``):

======================  ====================  ============================================
topic                   record (schema)       one message per
======================  ====================  ============================================
``/link/sc/decision``   DecisionRecord        datagram vehicle -> ground station: its fate
                        (link.Decision)       (mode, dropped and why, delay, duplicate)
``/link/ca/decision``   DecisionRecord        datagram ground station -> vehicle
                        (link.Decision)
``/link/info``          LinkInfoRecord        start and end of the run (the drawn
                        (link.Info)           completions of the matrices; at the end the
                                              counts, :class:`LinkRunStatsRecord`)
======================  ====================  ============================================

``sample`` and ``time_s`` are the simulation's true time; ``time_boot_ms``, ``time_usec``
and the stamps are the vehicle's clock as sent (they differ after a clock jump).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import ClassVar

from gcs.log.record import LogRecord
from gcs.log.stats import LOG_STATS_TOPIC, LogStatsRecord
from gcs.wire import protocol
from sim_vehicle.emulator import DirectionStats, PacketFate
from sim_vehicle.vehicle import TruthSample


@dataclass(frozen=True, slots=True)
class TruthStateRecord(LogRecord):
    """True state of the gimbal and what its sensors reported"""

    SCHEMA: ClassVar[str] = "truth.State"
    sample: int
    time_boot_ms: int
    time_s: float
    # null once a diverged state is no longer finite (JSON has no NaN or inf)
    angle1_rad: float | None
    rate1_rad_s: float | None
    angle2_rad: float | None
    rate2_rad_s: float | None
    y: tuple[float | None, ...]

    @classmethod
    def of(cls, t: TruthSample, dt_s: float) -> TruthStateRecord:
        return cls(
            sample=t.sample,
            time_boot_ms=protocol.sample_to_ms(_clock_sample(t), dt_s),
            time_s=t.time_s,
            angle1_rad=t.x[0],
            rate1_rad_s=t.x[1],
            angle2_rad=t.x[2],
            rate2_rad_s=t.x[3],
            y=t.y,
        )


@dataclass(frozen=True, slots=True)
class TruthAppliedRecord(LogRecord):
    """What the actuator applied at a sample"""

    SCHEMA: ClassVar[str] = "truth.Applied"
    sample: int
    time_usec: int
    mode: str  #: :class:`gcs.model.actuator.ApplyMode` value
    stamp: int | None  #: the command packet used (None: none)
    stamp_usec: int | None
    age: int | None
    u: tuple[float | None, ...]  #: command applied (plant units)
    torque: tuple[float | None, ...]  #: what the plant received (saturation, faults)
    failure_flags: int

    @classmethod
    def of(cls, t: TruthSample, dt_s: float) -> TruthAppliedRecord:
        return cls(
            sample=t.sample,
            time_usec=protocol.sample_to_usec(_clock_sample(t), dt_s),
            mode=t.mode.value,
            stamp=t.stamp,
            stamp_usec=None if t.stamp is None else protocol.sample_to_usec(t.stamp, dt_s),
            age=t.age,
            u=t.u,
            torque=t.torque,
            failure_flags=t.failure_flags,
        )


def _clock_sample(t: TruthSample) -> int:
    return t.sample if t.clock_sample < 0 else t.clock_sample


@dataclass(frozen=True, slots=True)
class ClockJumpRecord(LogRecord):
    """Step of the vehicle's clock"""

    SCHEMA: ClassVar[str] = "truth.ClockJump"
    sample: int
    time_s: float
    jump_samples: int
    jump_ms: float
    clock_sample: int  #: the sample on the vehicle's clock after the step


@dataclass(frozen=True, slots=True)
class FaultsRecord(LogRecord):
    """Actuator and sensor effectiveness, logged when they change"""

    SCHEMA: ClassVar[str] = "truth.Faults"
    sample: int
    time_s: float
    theta: tuple[float, ...]  #: actuator effectiveness per input
    omega: tuple[float, ...]  #: sensor effectiveness


@dataclass(frozen=True, slots=True)
class VehicleInfoRecord(LogRecord):
    """The simulated vehicle's run"""

    SCHEMA: ClassVar[str] = "vehicle.Info"
    scenario: str
    fingerprint: str
    seed: int
    dt_s: float
    sensor_set: str
    connection: str
    final: bool  #: False at the start, True at the end


@dataclass(frozen=True, slots=True)
class DecisionRecord(LogRecord):
    """The link emulator's decision for one datagram"""

    SCHEMA: ClassVar[str] = "link.Decision"
    index: int  #: per direction, from 0
    direction: str  #: "sc" or "ca"
    received_time_ns: int  #: wall clock (epoch ns) when it was taken
    received_s: float  #: from the emulator's start
    #: The same instant on the machine's monotonic clock, for other processes to compare.
    received_monotonic_s: float
    link_time_s: float  #: the link model's time for it
    sample: int
    mode: int  #: delay mode (samples)
    dropped: bool
    reason: str  #: delivered, loss, burst, blackout, no_peer
    delay_ms: float
    duplicate: bool
    due_s: float | None  #: when it is to be sent on (None: dropped)
    size: int
    #: The first message it held (None: no MAVLink in it), then every one.
    msg_id: int | None
    msg_type: str | None
    seq: int | None
    stamp: int | None
    msg_ids: tuple[int, ...]
    seqs: tuple[int, ...]
    stamps: tuple[int | None, ...]

    @classmethod
    def of(
        cls, fate: PacketFate, received_time_ns: int, clock_origin_s: float = 0.0
    ) -> DecisionRecord:
        """The record of one datagram's fate; ``clock_origin_s`` is the emulator's start on
        the monotonic clock."""
        info = fate.info
        return cls(
            index=fate.index,
            direction=fate.direction,
            received_time_ns=received_time_ns,
            received_s=fate.received_s,
            received_monotonic_s=clock_origin_s + fate.received_s,
            link_time_s=fate.link_time_s,
            sample=fate.sample,
            mode=fate.mode,
            dropped=fate.dropped,
            reason=fate.reason,
            delay_ms=fate.delay_s * 1e3,
            duplicate=fate.duplicate,
            due_s=fate.due_s,
            size=fate.size,
            msg_id=info.msg_ids[0] if info.msg_ids else None,
            msg_type=info.msg_types[0] if info.msg_types else None,
            seq=info.seqs[0] if info.seqs else None,
            stamp=info.stamps[0] if info.stamps else None,
            msg_ids=info.msg_ids,
            seqs=info.seqs,
            stamps=info.stamps,
        )


@dataclass(frozen=True, slots=True)
class DirectionStatsRecord(LogRecord):
    """What the emulator did with one direction's datagrams"""

    SCHEMA: ClassVar[str] = "link.DirectionStats"
    offered: int
    delivered: int
    dropped: dict[str, int]  #: by reason
    duplicated: int
    unparsed: int  #: datagrams that held no MAVLink message
    sent: int  #: copies handed to the socket

    @classmethod
    def of(cls, st: DirectionStats) -> DirectionStatsRecord:
        return cls(
            offered=st.offered,
            delivered=st.delivered,
            dropped=dict(st.dropped),
            duplicated=st.duplicated,
            unparsed=st.unparsed,
            sent=st.sent,
        )


@dataclass(frozen=True, slots=True)
class LinkRunStatsRecord(LogRecord):
    """The emulator's counts at the end of a run"""

    SCHEMA: ClassVar[str] = "link.RunStats"
    sc: DirectionStatsRecord
    ca: DirectionStatsRecord
    not_sent: int  #: deliveries the socket refused
    #: |actual - scheduled| send time (None: nothing was delayed).
    timing_error_ms_median: float | None
    timing_error_ms_p99: float | None


@dataclass(frozen=True, slots=True)
class LinkInfoRecord(LogRecord):
    """The link emulator's run"""

    SCHEMA: ClassVar[str] = "link.Info"
    scenario: str
    seed: int
    dt_s: float
    a: str  #: the vehicle's side
    b: str  #: the ground station's side
    #: The drawn completions of the partly unknown transition matrices.
    sc_completion: tuple[tuple[float, ...], ...]
    ca_completion: tuple[tuple[float, ...], ...]
    final: bool  #: False at the start, True at the end
    stats: LinkRunStatsRecord | None  #: at the end


#: Topic -> record type of the vehicle's log.
VEHICLE_TOPICS: Mapping[str, type[LogRecord]] = MappingProxyType(
    {
        "/truth/state": TruthStateRecord,
        "/truth/applied": TruthAppliedRecord,
        "/truth/clock": ClockJumpRecord,
        "/truth/faults": FaultsRecord,
        "/vehicle/info": VehicleInfoRecord,
    }
)

#: Topic -> record type of the link emulator's log.
LINK_TOPICS: Mapping[str, type[LogRecord]] = MappingProxyType(
    {
        "/link/sc/decision": DecisionRecord,
        "/link/ca/decision": DecisionRecord,
        "/link/info": LinkInfoRecord,
    }
)


def record_type_of(topic: str) -> type[LogRecord] | None:
    """The record type a topic of the vehicle's or the emulator's log carries."""
    if topic == LOG_STATS_TOPIC:
        return LogStatsRecord
    return VEHICLE_TOPICS.get(topic) or LINK_TOPICS.get(topic)
