"""Everything an operator screen shows, as immutable values: one :class:`StationSnapshot`.

The ground-station core (:mod:`gcs.station.core`) builds a :class:`VehicleSnapshot` per vehicle on
request; the runtime gathers them into a :class:`StationSnapshot` and hands it to the display
(``gcs.ui.tui.render(snapshot)``). A snapshot is plain data (tuples, floats, ints, strings,
``None``), frozen, with no reference back to live objects, so a renderer may keep it, compare
it with the previous one or render it from another thread without locks.

Conventions
-----------
- ``None`` means "not known yet" (no packet, not synced); it is never NaN.
- Delays are given in samples (the delay mode) and in milliseconds.
- Times named ``*_s`` are seconds of the ground station's monotonic clock unless named
  ``vehicle_*`` (the vehicle's clock, sample ``k`` at ``k * dt_s``).
- Matrices are tuples of rows. ``designed_*`` fields are what the gains were certified for
  (from the scenario), the other fields are what the link shows now.

Layout a screen is expected to follow (see ``docs`` for the TUI):

========================  =====================================================
panel                     fields
========================  =====================================================
header                    :class:`StationSnapshot` (time, log, drops), vehicle name, state
S/C link, C/A link        :class:`LinkSnapshot` (delay now, histogram, loss and its
                          interval, reorder/duplicates, transition matrix, inside/outside)
controller                :class:`ControllerSnapshot` (kind, gain per age row, estimate)
gimbal                    :class:`GimbalSnapshot` (reference, output, error, applied torque)
faults                    :class:`FaultSnapshot` (what the device reports, designed box)
supervisor                :class:`SupervisorSnapshot` (state, since when, recent events)
timing                    :class:`TimingSnapshot` and :class:`TimeSyncSnapshot`
========================  =====================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field

from gcs.control.faultstate import FaultEstimate, ScheduleInUse

#: Row-major matrix of plain floats (tuples so snapshots stay hashable and immutable).
FloatMatrix = tuple[tuple[float, ...], ...]
#: A partly known matrix: ``None`` marks an entry the design leaves unknown ('?').
PartialMatrix = tuple[tuple[float | tuple[float, float] | None, ...], ...]
IntMatrix = tuple[tuple[int, ...], ...]


@dataclass(frozen=True)
class LinkFigures:
    """What the ground station measures of one network direction, as the screen shows it and
    the log records it (``/V/link/sc``, ``/V/link/ca``: the fields of
    :class:`gcs.station.records.LinkStatsRecord` are these and a few of its own)."""

    tau_max: int  #: largest delay mode the design allows (samples)
    #: Delay of the newest packet, in samples and ms (None before the first packet).
    delay_now_samples: int | None
    delay_now_ms: float | None
    #: Packets counted per delay 0..tau_max, and a last bin for delays beyond tau_max.
    delay_histogram: tuple[int, ...]
    received: int  #: distinct stamps received (duplicates not counted)
    duplicates: int  #: packets whose stamp had already been received
    reordered: int  #: packets that arrived after a packet with a newer stamp
    #: Packets older than the statistics' memory (late beyond use, or old duplicates).
    stale: int
    #: C/A: command stamps whose use the echoes cannot tell (echoes lost); not counted.
    unobserved: int
    expected: int  #: stamps from the first to the newest (the packets that should have come)
    lost: int  #: expected minus received (raw, never negative)
    #: Estimated loss probability (C/A: corrected for overtaken commands).
    loss_rate: float | None
    #: Loss on the recent window the certification test uses (packets later than tau_max
    #: count as lost there: an estimator waiting tau_max cannot use them).
    window_loss_rate: float | None
    window_samples: int
    #: Empirical transitions between delay modes of consecutive stamps (counts).
    transition_counts: IntMatrix
    #: Whether the measured link lies in the certified set (None: too few packets to say),
    #: and why not (one short sentence per violated condition).
    inside_certified_set: bool | None
    violations: tuple[str, ...]
    designed_arrival: float  #: lowest arrival probability the gains were certified for
    #: The certified link set in words ("delays 0..3 samples in any Markov pattern,
    #: arrival 0.7..1"), what the measured figures are judged against.
    certified: str


@dataclass(frozen=True)
class LinkSnapshot(LinkFigures):
    """One direction of the network as the ground station measures it.

    For S/C every sensor packet (GIMBAL_DEVICE_ATTITUDE_STATUS) counts, its delay being the
    ground-station tick sample minus its ``time_boot_ms`` sample. For C/A the echo
    (ACTUATOR_CONTROL_TARGET) tells which command the vehicle applied and its age; a command
    counts as delivered when it is first applied, with its age then as its delay. A command
    that was delivered but overtaken by a newer one before its first use cannot be told from a
    lost one; ``loss_rate`` for C/A corrects for that (``unused`` is the raw count).
    """

    name: str  #: "sc" or "ca"
    dt_ms: float  #: one sample in milliseconds
    #: Wilson interval of ``loss_rate`` at the configured confidence.
    loss_ci: tuple[float, float] | None
    #: The row-normalised ``transition_counts`` (rows without counts are all zero).
    transition_matrix: FloatMatrix
    designed_matrix: PartialMatrix  #: the design's transition matrix, None = unknown
    loss_margin: float  #: allowed loss above the designed loss before "outside"


@dataclass(frozen=True)
class ControllerSnapshot:
    """The remote controller: which law, the gain used per age row, the estimate."""

    kind: str  #: "ftc" (designed schedule) or "conventional"
    #: Gain index used for each age row of the last command (age 0..n_ages-1).
    gain_modes: tuple[int, ...]
    last_stamp: int | None  #: stamp (vehicle sample) of the last command sent
    #: The last command's torque pair per age row, plant units (N m), before normalising.
    u_by_age: FloatMatrix
    estimate: tuple[float, ...]  #: state estimate (angle1, rate1, angle2, rate2, ...)
    sc_age: int | None  #: age of the newest fused measurement (samples)
    fused_stamp: int | None  #: stamp of the newest fused measurement
    #: Camera-channel innovation of the newest fused measurement (rad), a health indicator.
    innovation_rad: float | None
    estimate_finite: bool  #: False once the estimate has gone NaN/inf (diverged)
    commands_sent: int
    #: Gain the actuator used at the newest echoed sample: the row its age selected in the
    #: command it applied (None: holding, safe, or not known yet).
    gain_in_use: int | None = None


@dataclass(frozen=True)
class GimbalSnapshot:
    """Reference, measured output and what the actuator really applied (from the echo)."""

    reference_rad: float | None
    output_rad: float | None  #: newest camera-channel measurement (faults included)
    output_stamp: int | None  #: its vehicle sample
    tracking_error_rad: float | None  #: reference minus output
    rms_error_rad: float | None  #: RMS tracking error over the recent window
    applied_u: tuple[float, ...] | None  #: torques applied at the newest echoed sample (N m)
    applied_sample: int | None
    applied_age: int | None  #: age of the command packet used there (None: none)
    apply_mode: str | None  #: "fresh", "hold" or "safe"
    measured: tuple[float, ...] | None  #: the full sensor vector of the newest packet


@dataclass(frozen=True)
class PointingSnapshot:
    """Where the reference comes from, the operator's target, and the last decision."""

    source: str  #: ``script``, ``key`` or ``mavlink SYS/COMP``
    target_rad: float | None  #: the operator's target (None: the script drives)
    rate_rad_s: float  #: the target's own motion (a rate request)
    range_rad: float  #: a target may ask for at most this (the certified range)
    last: str | None  #: the last decision, in words (``refused +0.300 rad: ...``)
    last_source: str | None  #: who asked for it


@dataclass(frozen=True)
class FaultSnapshot:
    """Faults as the device reports them, and the fault set the design certifies."""

    failure_flags: int | None  #: GIMBAL_DEVICE_FLAGS bits of the newest sensor packet
    reported: tuple[str, ...]  #: names of the set flags ("MOTOR_ERROR", "COMMS_ERROR", ...)
    theta_range: tuple[tuple[float, float], ...]  #: designed actuator effectiveness per input
    omega_range: tuple[float, float]  #: designed sensor effectiveness
    sensor_set: str  #: "camera" (one sensor) or "full" (both angles and rates)
    #: The active controller's fault estimate (None: a passive controller, or not yet).
    estimate: FaultEstimate | None = None
    schedule: ScheduleInUse | None = None  #: the bank member flown
    bank_size: int = 0  #: schedules in the bank (0: a passive controller)
    #: Estimates outside the certified box ("omega 0.42, below the certified 0.5").
    alarms: tuple[str, ...] = ()


@dataclass(frozen=True)
class EventSnapshot:
    """One supervisor event (state change or notable condition)."""

    at_s: float
    kind: str  #: e.g. "transition", "link_outside", "link_inside", "sync"
    state: str  #: state after the event
    reason: str


@dataclass(frozen=True)
class SupervisorSnapshot:
    state: str  #: WAITING, SYNCING, ACTIVE, DEGRADED or LINK_LOST
    since_s: float  #: when the state was entered
    recent_events: tuple[EventSnapshot, ...]  #: newest last, at most a few dozen


@dataclass(frozen=True)
class TimeSyncSnapshot:
    synced: bool
    offset_ms: float | None  #: vehicle clock minus ground-station clock
    rtt_ms: float | None  #: round trip of the last accepted TIMESYNC exchange
    min_rtt_ms: float | None
    accepted: int
    rejected: int  #: replies refused for large round trip or no matching request
    #: Offset the ticks use: placed by the earliest sensor-packet arrivals (see
    #: ``gcs.station.timesync.SamplePhase``), TIMESYNC's until enough packets came.
    sample_offset_ms: float | None = None


@dataclass(frozen=True)
class TimingSnapshot:
    """Loop timing: how long one sample's processing takes and how late ticks fire."""

    tick_sample: int | None  #: vehicle sample of the last tick
    processing_ms_last: float | None  #: packets in to command out, last tick
    processing_ms_median: float | None  #: over the recent window
    processing_ms_p99: float | None
    lateness_ms_last: float | None  #: tick fired this late after its due time
    skipped_ticks: int  #: ticks missed because the loop was late by a sample or more


@dataclass(frozen=True)
class CodecSnapshot:
    """What the MAVLink codec of one vehicle's link received and refused before any handler
    saw it. With signing on, a duplicate made by the link counts as ``replayed`` (it cannot
    be told from a replay)."""

    signing: bool  #: frames are signed and checked (see docs/signing.md)
    datagrams: int
    messages: int  #: handed to the station
    garbage: int  #: not MAVLink, truncated, bad header
    bad_crc: int
    unknown: int  #: message id not in the dialect
    other_system: int  #: addressed to someone else
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0

    @property
    def rejected(self) -> int:
        """Refused by signing: unsigned + bad signature + replayed."""
        return self.unsigned + self.bad_signature + self.replayed


@dataclass(frozen=True)
class VehicleSnapshot:
    """Everything shown for one vehicle."""

    name: str  #: label given on the command line order ("v1", "v2", ...)
    system_id: int | None
    address: str | None  #: where its packets come from (host:port)
    vehicle_sample: int | None  #: newest sensor stamp (vehicle sample)
    heartbeat_age_s: float | None
    sc: LinkSnapshot
    ca: LinkSnapshot
    controller: ControllerSnapshot
    gimbal: GimbalSnapshot
    faults: FaultSnapshot
    supervisor: SupervisorSnapshot
    timesync: TimeSyncSnapshot
    timing: TimingSnapshot
    codec: CodecSnapshot | None = None  #: the link's codec (filled in by the runtime)
    pointing: PointingSnapshot | None = None


@dataclass(frozen=True)
class StationSnapshot:
    """The whole ground station: one entry per vehicle, plus process-wide facts."""

    now_s: float
    scenario: str
    rate_hz: float
    vehicles: tuple[VehicleSnapshot, ...]
    log_path: str | None = None
    log_dropped: int = 0  #: log records dropped because the writer queue was full
    messages: tuple[str, ...] = field(default=())  #: process-wide notices for the operator
