"""The ground station and the simulated vehicle on one virtual clock: no sockets, no sleeping.

:class:`VirtualLoop` wires

- the ground-station core, :class:`gcs.station.core.Station`, behind its codec
  (:class:`gcs.wire.protocol.MavlinkCodec`), driven by its own timer as the runtime drives
  it: at :meth:`Station.next_timer_ns` it calls :meth:`Station.handle_timer` (which runs
  housekeeping and the due tick, and decides what a late tick does), then
  :meth:`Station.record_timing`;
- the vehicle core, :class:`sim_vehicle.vehicle.VehicleCore`, behind its own codec: it can
  be killed and booted again (a new clock from 0, at rest), its clock can jump, and it
  fails safe on its own timeout;
- the scenario's two link models (:class:`gcs.model.linkmodel.LinkModel`): ``scenario.sc``
  from the vehicle to the station, ``scenario.ca`` back, blackouts and timelines included.
  A packet arrives its delay mode in whole samples plus ``processing_ns`` after it was
  sent; a link duplicate 1 ns after the first copy. (Only the packets a link delivers are
  encoded: a dropped one is never looked at, and encoding costs as much as the station's
  own work on it.)

Clocks: the station's (local) clock starts at 0; the first vehicle's clock reads
``Setup.offset_ns`` more (negative: it boots that long after the station starts) and is
the links' clock. A vehicle booted again at local time ``T`` counts from 0 at ``T``.

Ground truth of every packet is kept: the S/C fate of each sample's sensor packet and the
C/A fate of each command (by stamp), what the vehicle applied at each sample, the commands
it received. Datagrams can be put before the station at any time (:meth:`VirtualLoop.inject`),
and each is counted by what became of it; a hook runs after every vehicle sample (the
fuzzer injects from it), and an exception hook lets the fuzzer carry on past a failure.
"""

from __future__ import annotations

import heapq
import operator
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from gcs.control.interface import Controller
from gcs.log.writer import McapLog
from gcs.model.linkmodel import LinkModel
from gcs.model.linkset import LinkSet
from gcs.model.scenario import Scenario
from gcs.station.core import Station, StationConfig, Tick
from gcs.station.timing import TickTiming
from gcs.units import NS_PER_S
from gcs.wire import protocol, signing
from gcs.wire.signing import SigningConfig
from sim_vehicle.vehicle import ClockJump, TruthSample, VehicleCore

#: Wall clock (Unix ns) at local time 0: what the codecs sign with.
WALL0_NS = 1_750_000_000 * NS_PER_S
VEHICLE_IDS = (protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)
#: The address the station is told every datagram comes from.
VEHICLE_ADDRESS = "127.0.0.1:14560"
#: Genuine datagrams kept for the fuzzer's mutations and replays when not all are kept.
RECENT_DATAGRAMS = 4096
#: Codec counters that name why a datagram gave the station nothing, in the order they
#: are told (a datagram may hold several frames).
CODEC_REJECTIONS = (
    "garbage",
    "bad_crc",
    "unknown",
    "other_system",
    "unsigned",
    "bad_signature",
    "replayed",
)
_COUNTS = operator.attrgetter("messages", *CODEC_REJECTIONS)
#: A station timer run this many times at one instant, with no event between, is one that
#: does not advance (a defect of the station: the run would never end).
STUCK_TIMER_RUNS = 8

Record = tuple[str, int, dict[str, Any]]
SampleHook = Callable[["VirtualLoop", int, int], None]
ExceptionHook = Callable[[str, BaseException, bytes], None]


@dataclass(frozen=True)
class Setup:
    """How a :class:`VirtualLoop` runs (the scenario gives the plant and the links)."""

    seed: int = 0  #: of the S/C link model; the C/A link model takes ``seed + 1``
    #: The first vehicle's clock minus the station's (negative: the vehicle boots later).
    offset_ns: int = 123_456_789
    processing_ns: int = 200_000  #: added to each packet's whole-sample delay
    tick_ns: int = 100_000  #: what each tick takes, as told to ``Station.record_timing``
    #: None: as ``gcs run`` configures it (messages taken from the vehicle's ids only).
    station: StationConfig | None = None
    failsafe: str = "zero"  #: the vehicle's (``sim_vehicle.vehicle.FAILSAFES``)
    clock_jumps: tuple[ClockJump, ...] = ()  #: of the first vehicle's clock
    receipts: bool = True  #: the vehicle reports its command receipts (``CMD_RX``)
    key: bytes | None = None  #: MAVLink 2 signing key of both codecs
    #: Keep every log record, message sent and datagram delivered; off (long fuzz runs),
    #: only the newest :data:`RECENT_DATAGRAMS` datagrams delivered.
    keep_all: bool = True
    #: The (S/C, C/A) link sets the gains are certified for; None: what the scenario asks.
    certified_links: tuple[LinkSet, LinkSet] | None = None


@dataclass
class VirtualRun:
    """What a :class:`VirtualLoop` did, and the ground truth of it."""

    station: Station
    ticks: list[Tick] = field(default_factory=list)  #: every tick the station ran
    #: (local ns, truth) of every vehicle sample.
    truth: list[tuple[int, TruthSample]] = field(default_factory=list)
    #: Vehicle stamp -> S/C delay mode of its sensor packet (None: dropped); after a
    #: restart or a clock jump a stamp seen before holds the newest packet's fate.
    sc_fate: dict[int, int | None] = field(default_factory=dict)
    #: Command stamp -> C/A delay mode of the command (None: dropped).
    ca_fate: dict[int, int | None] = field(default_factory=dict)
    #: (local ns, stamp) of every command the vehicle received.
    commands_received: list[tuple[int, int]] = field(default_factory=list)
    #: Local time at which each vehicle's clock read 0 (one per boot).
    boots_ns: list[int] = field(default_factory=list)
    records: list[Record] = field(default_factory=list)
    sent: list[Any] = field(default_factory=list)  #: messages the station sent
    #: (local ns, datagram) of the genuine datagrams delivered to the station.
    delivered: deque[tuple[int, bytes]] = field(default_factory=deque)
    #: Injected datagrams by (label, what became of them): ``parsed`` (at least one
    #: message reached the station), a codec counter of :data:`CODEC_REJECTIONS`, or
    #: ``uncounted`` (nothing says why: a defect).
    injected: Counter[tuple[str, str]] = field(default_factory=Counter)
    timer_errors: int = 0  #: station timers that raised (only with an exception hook)
    #: Wall time of the slowest station timer: for the fuzzer's table, never asserted.
    slowest_timer_ms: float = 0.0

    def commands(self) -> list[tuple[int, int, tuple[float, ...]]]:
        """(tick sample, stamp, torques by age flattened) of every command, in order."""
        return [
            (t.sample, t.command.stamp, tuple(float(v) for v in t.command.u_by_age.ravel()))
            for t in self.ticks
            if t.command is not None
        ]

    def topic(self, suffix: str) -> list[tuple[int, dict[str, Any]]]:
        """(local ns, record) of every record whose topic ends in ``/suffix``."""
        return [(t_ns, d) for t, t_ns, d in self.records if t.endswith("/" + suffix)]

    def transitions(self) -> list[tuple[float, str, str, str]]:
        """(at_s, source, target, reason) of every supervisor transition."""
        return [
            (d["at_s"], d["source"], d["target"], d["reason"])
            for _, d in self.topic("supervisor/events")
            if d["kind"] == "transition"
        ]

    def notices(self, kind: str) -> list[tuple[float, str]]:
        """(at_s, reason) of every supervisor notice of ``kind`` (sync, clock, ...)."""
        return [
            (d["at_s"], d["reason"])
            for _, d in self.topic("supervisor/events")
            if d["kind"] == kind
        ]


def codec_counts(counters: protocol.CodecCounters) -> tuple[int, ...]:
    """The counters :func:`datagram_outcome` compares: messages handed on, then each of
    :data:`CODEC_REJECTIONS`."""
    counts: tuple[int, ...] = _COUNTS(counters)
    return counts


def datagram_outcome(before: tuple[int, ...], after: tuple[int, ...]) -> str:
    """What the codec made of one datagram, from its :func:`codec_counts` before and
    after it."""
    if after[0] > before[0]:
        return "parsed"
    for name, was, now in zip(CODEC_REJECTIONS, before[1:], after[1:], strict=True):
        if now > was:
            return name
    return "uncounted"


class VirtualLoop:
    """A ground station and a vehicle on one virtual clock (see the module docstring).

    Schedule faults before :meth:`run`: :meth:`kill_vehicle`, :meth:`boot_vehicle`,
    :meth:`stop_station`, :meth:`inject`. ``log`` receives every record the station makes;
    ``on_exception(where, exc, datagram)``, when given, is told of an exception raised by
    the station for an injected datagram or at a timer, and the run goes on (as the
    runtime's event loop does: the timer is armed again by the next datagram); without
    it the exception ends the run.
    """

    def __init__(
        self,
        scenario: Scenario,
        controller: Controller,
        setup: Setup | None = None,
        *,
        log: McapLog | None = None,
        on_exception: ExceptionHook | None = None,
    ) -> None:
        self.scenario = scenario
        self.setup = setup = setup or Setup()
        self.log = log
        self.on_exception = on_exception
        self.dt_ns = round(scenario.dt_s * NS_PER_S)
        config = setup.station or StationConfig(vehicle_ids=VEHICLE_IDS)
        self.station = Station(
            scenario, controller, config, now_ns=0, certified_links=setup.certified_links
        )
        self.station_codec = protocol.MavlinkCodec(
            protocol.GCS_SYSTEM_ID,
            protocol.GCS_COMPONENT_ID,
            signing=self._signing(signing.GCS_FIRST_LINK_ID),
        )
        self.vehicle_codec = self._vehicle_codec()
        self.vehicle: VehicleCore | None = None
        self.sc_link = LinkModel(scenario.sc, setup.seed)
        self.ca_link = LinkModel(scenario.ca, setup.seed + 1)
        self.now_ns = 0
        self.result = VirtualRun(self.station)
        if not setup.keep_all:
            self.result.delivered = deque(maxlen=RECENT_DATAGRAMS)
        self._heap: list[tuple[int, int, str, Any]] = []
        self._seq = 0
        self._vehicle_offset_ns = setup.offset_ns  # of the vehicle running
        self._generation = 0  # of the vehicle running: samples of a killed one are void
        self._station_on = True
        self._timer_held = False  # after a timer raised: until the next event
        self._timers_at_instant = 0  # timers run since the last event, at this instant
        self._each_sample: SampleHook | None = None
        self._push(max(0, -setup.offset_ns), "boot", setup.offset_ns)

    # ------------------------------------------------------------------ scheduling

    def inject(self, at_ns: int, datagram: bytes, label: str = "injected") -> None:
        """Deliver ``datagram`` to the station at local time ``at_ns`` (counted in
        :attr:`VirtualRun.injected` under ``label``)."""
        self._push(at_ns, "inject", (label, datagram))

    def kill_vehicle(self, at_s: float) -> None:
        """The vehicle stops at local time ``at_s``: no samples, deaf to commands."""
        self._push(round(at_s * NS_PER_S), "kill", None)

    def boot_vehicle(self, at_s: float) -> None:
        """A new vehicle starts at local time ``at_s``: its clock from 0, at rest."""
        at_ns = round(at_s * NS_PER_S)
        self._push(at_ns, "boot", -at_ns)

    def stop_station(self, at_s: float) -> None:
        """The ground station stops at local time ``at_s``: no timers, deaf to datagrams."""
        self._push(round(at_s * NS_PER_S), "stop", None)

    def _push(self, at_ns: int, kind: str, payload: Any) -> None:
        self._seq += 1
        heapq.heappush(self._heap, (at_ns, self._seq, kind, payload))

    # ------------------------------------------------------------------ the run

    def run(self, duration_s: float, each_sample: SampleHook | None = None) -> VirtualRun:
        """Run until local time ``duration_s``; ``each_sample(loop, stamp, local_ns)`` after
        every vehicle sample (``stamp`` as the vehicle's messages carry it)."""
        end_ns = round(duration_s * NS_PER_S)
        self._each_sample = each_sample
        while True:
            event_ns = self._heap[0][0] if self._heap else None
            timer_ns = self._timer_due()
            # a timer due before the next event runs first (it may send packets due earlier)
            if timer_ns is not None and (event_ns is None or timer_ns <= event_ns):
                if timer_ns > end_ns:
                    break
                self._on_timer(timer_ns)
                continue
            if event_ns is None or event_ns > end_ns:
                break
            at_ns, _, kind, payload = heapq.heappop(self._heap)
            self.now_ns = at_ns
            self._timer_held = False
            self._timers_at_instant = 0
            self._dispatch(kind, at_ns, payload)
        return self.result

    def _dispatch(self, kind: str, at_ns: int, payload: Any) -> None:
        if kind == "sample":
            self._vehicle_sample(at_ns, *payload)
        elif kind == "station":
            self._station_datagram(at_ns, payload)
        elif kind == "inject":
            self._station_datagram(at_ns, payload[1], label=payload[0])
        elif kind == "vehicle":
            self._vehicle_datagram(at_ns, payload)
        elif kind == "boot":
            self._boot(at_ns, payload)
        elif kind == "kill":
            self.vehicle = None
        elif kind == "stop":
            self._station_on = False
        else:
            raise ValueError(f"unknown event {kind!r}")

    # ------------------------------------------------------------------ station side

    def _timer_due(self) -> int | None:
        if not self._station_on or self._timer_held:
            return None
        return self.station.next_timer_ns()

    def _on_timer(self, due_ns: int) -> None:
        now = max(due_ns, self.now_ns)  # a timer asked for the past fires at once
        self._timers_at_instant = self._timers_at_instant + 1 if now == self.now_ns else 1
        if self._timers_at_instant > STUCK_TIMER_RUNS:
            raise AssertionError(f"the station's timer does not advance at {now} ns")
        self.now_ns = now
        started = time.perf_counter()
        try:
            tick = self.station.handle_timer(now)
        except Exception as exc:
            if self.on_exception is None:
                raise
            self.on_exception("station timer", exc, b"")
            self.result.timer_errors += 1
            self._timer_held = True
            self._flush(now)
            return
        elapsed_ms = (time.perf_counter() - started) * 1e3
        self.result.slowest_timer_ms = max(self.result.slowest_timer_ms, elapsed_ms)
        if tick is not None:
            self.station.record_timing(
                TickTiming(tick.sample, tick.due_ns, now, now + self.setup.tick_ns, tick.skipped)
            )
            self.result.ticks.append(tick)
        self._flush(now)

    def _station_datagram(self, at_ns: int, datagram: bytes, label: str | None = None) -> None:
        """A datagram for the station: genuine, or injected under ``label``."""
        if not self._station_on:
            return
        codec = self.station_codec
        before = None if label is None else codec_counts(codec.counters)
        try:
            for msg in codec.decode(datagram, WALL0_NS + at_ns):
                self.station.on_message(msg, at_ns, VEHICLE_ADDRESS)
        except Exception as exc:
            if self.on_exception is None or label is None:
                raise
            self.on_exception("station on_message", exc, datagram)
        if label is None:
            self.result.delivered.append((at_ns, datagram))
        else:
            assert before is not None
            outcome = datagram_outcome(before, codec_counts(codec.counters))
            self.result.injected[(label, outcome)] += 1
        self._flush(at_ns)

    def _flush(self, now_ns: int) -> None:
        """Send what the station queued over the C/A link; keep and log its records."""
        out, records = self.station.drain()
        for msg in out:
            mode, reason, duplicate = self.ca_link.draw(self._link_s(now_ns))
            dropped = reason != 0  # REASONS[0] is "delivered"
            if msg.get_msgId() == protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
                stamp = protocol.usec_to_sample(msg.time_usec, self.scenario.dt_s)
                self.result.ca_fate[stamp] = None if dropped else mode
            if self.setup.keep_all:
                self.result.sent.append(msg)
            if not dropped:
                data = self.station_codec.encode(msg, WALL0_NS + now_ns)
                self._deliver(now_ns, mode, duplicate, "vehicle", data)
        if self.setup.keep_all:
            self.result.records.extend(records)
        if self.log is not None:
            for topic, t_ns, record in records:
                self.log.write(topic, t_ns, record)

    # ------------------------------------------------------------------ vehicle side

    def _boot(self, at_ns: int, offset_ns: int) -> None:
        """A vehicle whose clock reads ``offset_ns`` more than the station's; its first
        sample is the first one of its clock at or after ``at_ns``."""
        first = self._generation == 0
        self._generation += 1
        self._vehicle_offset_ns = offset_ns
        start = -(-(at_ns + offset_ns) // self.dt_ns)
        self.vehicle = VehicleCore(
            self.scenario,
            failsafe=self.setup.failsafe,
            clock_jumps=self.setup.clock_jumps if first else (),
            start_sample=start,
            receipts=self.setup.receipts,
        )
        if not first:  # a new process: its own sequence numbers and signing state
            self.vehicle_codec = self._vehicle_codec()
        self.result.boots_ns.append(-offset_ns)
        self._push(self._sample_ns(start), "sample", (self._generation, start))

    def _sample_ns(self, sample: int) -> int:
        """Local time of the running vehicle's ``sample`` (on its true time grid)."""
        return sample * self.dt_ns - self._vehicle_offset_ns

    def _vehicle_sample(self, at_ns: int, generation: int, sample: int) -> None:
        vehicle = self.vehicle
        if vehicle is None or generation != self._generation:
            return  # a sample of a vehicle that was killed
        out = vehicle.tick(sample)
        self.result.truth.append((at_ns, out.truth))
        for msg in out.messages:
            status = msg.get_msgId() == protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS
            self._to_station(at_ns, msg, out.truth.clock_sample if status else None)
        self._push(self._sample_ns(sample + 1), "sample", (generation, sample + 1))
        if self._each_sample is not None:
            self._each_sample(self, out.truth.clock_sample, at_ns)

    def _vehicle_datagram(self, at_ns: int, datagram: bytes) -> None:
        vehicle = self.vehicle
        if vehicle is None:
            return
        vehicle_s = (at_ns + self._vehicle_offset_ns) / NS_PER_S
        for msg in self.vehicle_codec.decode(datagram, WALL0_NS + at_ns):
            if msg.get_msgId() == protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
                stamp = protocol.usec_to_sample(msg.time_usec, self.scenario.dt_s)
                self.result.commands_received.append((at_ns, stamp))
            for reply in vehicle.on_message(msg, vehicle_s):
                self._to_station(at_ns, reply)

    def _to_station(self, now_ns: int, msg: Any, stamp: int | None = None) -> None:
        """Send a vehicle message over the S/C link (``stamp``: a sensor packet's, whose
        fate is kept)."""
        mode, reason, duplicate = self.sc_link.draw(self._link_s(now_ns))
        dropped = reason != 0  # REASONS[0] is "delivered"
        if stamp is not None:
            self.result.sc_fate[stamp] = None if dropped else mode
        if not dropped:
            data = self.vehicle_codec.encode(msg, WALL0_NS + now_ns)
            self._deliver(now_ns, mode, duplicate, "station", data)

    # ------------------------------------------------------------------ links

    def _link_s(self, local_ns: int) -> float:
        return max(0.0, (local_ns + self.setup.offset_ns) / NS_PER_S)

    def _deliver(self, sent_ns: int, mode: int, duplicate: bool, kind: str, data: bytes) -> None:
        at_ns = sent_ns + mode * self.dt_ns + self.setup.processing_ns
        self._push(at_ns, kind, data)
        if duplicate:
            self._push(at_ns + 1, kind, data)

    def _signing(self, link_id: int) -> SigningConfig | None:
        return None if self.setup.key is None else SigningConfig(self.setup.key, link_id)

    def _vehicle_codec(self) -> protocol.MavlinkCodec:
        return protocol.MavlinkCodec(*VEHICLE_IDS, signing=self._signing(signing.VEHICLE_LINK_ID))
