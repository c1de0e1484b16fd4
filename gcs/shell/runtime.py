"""The ground station's asyncio shell: UDP endpoints, the stations' timers, log, display.

One :class:`gcs.station.core.Station` per vehicle (one ``--master`` each), all on one event
loop. The shell reads the clock (``time.monotonic_ns``), hands every datagram's messages to
its station with their receive time, sends what the station queues, and keeps one timer
per vehicle at the time the station asks for (:meth:`Station.next_timer_ns`; timers are set
at absolute times with ``loop.call_at``, so they do not drift); the station itself decides
what is due, and how a late tick is run (:meth:`Station.handle_timer`). Log records go to
:class:`gcs.log.writer.McapLog` (a writer thread); the display, if any, renders immutable
snapshots in its own thread. SIGINT/SIGTERM and ``duration_s`` stop the loop cleanly and
the log is finished (exit status 0; the handlers are in place before the first line is
printed).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import gc
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

from gcs.control.interface import Controller
from gcs.log.writer import McapLog
from gcs.model.linkset import LinkSet
from gcs.model.scenario import Scenario
from gcs.shell.clients import ClientLinks
from gcs.shell.live import LiveAddress, LiveServer, RecordSink, Tee
from gcs.shell.signals import stop_on_signals
from gcs.shell.udp import Address, ConnectionSpec, UdpEndpoint, parse_connection
from gcs.station.core import Station, StationConfig
from gcs.station.keys import Key, press
from gcs.station.records import CodecRecord
from gcs.station.reference import PointingLimits
from gcs.station.snapshot import CodecSnapshot, StationSnapshot, VehicleSnapshot
from gcs.station.timing import TickTiming
from gcs.ui.tui import LiveView
from gcs.units import NS_PER_S, number
from gcs.wire import protocol
from gcs.wire.signing import GCS_FIRST_LINK_ID, SigningConfig, key_id

#: Period of the codec counters in the log.
CODEC_LOG_INTERVAL_S = 1.0
#: Display refresh rate.
DISPLAY_HZ = 10.0


def parse_master(text: str) -> ConnectionSpec:
    """Parse a ``--master`` connection string (``udpin:``, ``udp:`` or ``udpout:HOST:PORT``)."""
    return parse_connection(text, "--master")


@dataclass(frozen=True)
class RuntimeOptions:
    log_path: str | None = None
    duration_s: float | None = None  #: None: until stopped
    display: bool = False  #: the full-screen view (needs a terminal)
    kind: str = "ftc"  #: controller kind shown and logged
    #: (S/C, C/A) links the gains were certified for; None: what the scenario asks for.
    certified_links: tuple[LinkSet, LinkSet] | None = None
    metadata: Mapping[str, str] = field(default_factory=dict)  #: more MCAP run metadata
    #: With a key every link is signed (each vehicle its own link id): only authentic frames
    #: reach the stations, and a listening master answers only an authentic sender.
    signing_key: bytes | None = None
    handle_signals: bool = True  #: SIGINT/SIGTERM stop the run cleanly
    #: Other ground stations' endpoints (``--out``): each vehicle's gimbal manager serves them.
    outs: tuple[ConnectionSpec, ...] = ()
    #: How far and fast an operator may point (None: what the scenario's design states).
    pointing: PointingLimits | None = None
    #: Serve the log's topics live over the Foxglove WebSocket protocol (``--foxglove``).
    foxglove: LiveAddress | None = None
    #: Number of the first vehicle (v1, v2, ...): a fleet worker serves a share of them.
    first_vehicle: int = 1
    #: Called on the loop with a snapshot ``publish_hz`` times a second (a fleet worker
    #: sends them to the process that shows the screen).
    on_snapshot: Callable[[StationSnapshot], None] | None = None
    publish_hz: float = DISPLAY_HZ


@dataclass(frozen=True)
class VehicleSummary:
    name: str
    state: str
    ticks: int
    skipped: int
    sc_loss: float | None
    ca_loss: float | None
    proc_ms_median: float | None
    proc_ms_p99: float | None
    codec: CodecSnapshot

    def line(self) -> str:
        c = self.codec
        signing = (
            f" rejected={c.unsigned + c.bad_signature + c.replayed} (unsigned={c.unsigned} "
            f"bad_signature={c.bad_signature} replayed={c.replayed})"
            if c.signing
            else ""
        )
        return (
            f"{self.name}: state={self.state} ticks={self.ticks} skipped={self.skipped} "
            f"sc_loss={_num(self.sc_loss)} ca_loss={_num(self.ca_loss)} "
            f"proc_ms_median={_num(self.proc_ms_median)} proc_ms_p99={_num(self.proc_ms_p99)}"
            f"{signing};"
        )


def _num(value: float | None) -> str:
    return number(value, missing="-")  # the summary line is read by scripts too


@dataclass
class RunSummary:
    """What a run did, for the closing line and for tests."""

    duration_s: float
    vehicles: list[VehicleSummary] = field(default_factory=list)
    log_path: str | None = None
    log_written: int = 0
    log_dropped: int = 0
    log_error: str | None = None

    def line(self) -> str:
        parts = [f"gcs run: {self.duration_s:.1f} s", *(v.line() for v in self.vehicles)]
        if self.log_path:
            parts.append(
                f"log={self.log_path} written={self.log_written} dropped={self.log_dropped}"
            )
        if self.log_error:
            parts.append(f"log_error={self.log_error}")
        return " ".join(parts)


def codec_snapshot(codec: protocol.MavlinkCodec) -> CodecSnapshot:
    c = codec.counters
    return CodecSnapshot(
        signing=codec.signing is not None,
        datagrams=c.datagrams,
        messages=c.messages,
        garbage=c.garbage,
        bad_crc=c.bad_crc,
        unknown=c.unknown,
        other_system=c.other_system,
        unsigned=c.unsigned,
        bad_signature=c.bad_signature,
        replayed=c.replayed,
    )


def codec_record(
    codec: protocol.MavlinkCodec, station_rejected: Mapping[str, int] | None = None
) -> CodecRecord:
    """The ``/V/codec`` log record, with what the station's input checks refused after the
    codec (``Station.rejected``)."""
    c = codec.counters
    return CodecRecord(
        **dataclasses.asdict(codec_snapshot(codec)),
        sent=c.sent,
        rejected=c.rejected,
        station_rejected=dict(station_rejected or {}),
    )


class VehicleLink:
    """One vehicle: its station core, UDP endpoint and codec, and the station's timer."""

    def __init__(
        self,
        station: Station,
        spec: ConnectionSpec,
        codec: protocol.MavlinkCodec,
        log: RecordSink | None,
        clock_shift_ns: int,
    ) -> None:
        self.station = station
        #: Told every message of the vehicle with its receive time (the ``--out`` managers).
        self.on_vehicle_message: Callable[[object, int], None] | None = None
        self.codec = codec
        self._signed = codec.signing is not None
        self.endpoint = UdpEndpoint(spec, self._on_datagram, learn_peer=not self._signed)
        self._log = log
        self._clock_shift_ns = clock_shift_ns  #: monotonic to Unix time, for the log
        self._timer: asyncio.TimerHandle | None = None
        self._timer_due_ns: int | None = None
        self._stopped = False
        self.ticks = 0
        self._receive_ns = 0  #: spent on this vehicle's datagrams since the last tick

    async def open(self) -> None:
        await self.endpoint.open()
        self._arm()

    def close(self) -> None:
        self._stopped = True
        if self._timer is not None:
            self._timer.cancel()
        self._flush()
        self.endpoint.close()

    def _on_datagram(self, data: bytes, addr: Address, arrival_s: float) -> None:
        begin = time.monotonic_ns()
        recv_ns = round(arrival_s * NS_PER_S)  # the endpoint's arrival, on the loop's clock
        messages = self.codec.decode(data, time.time_ns())
        if messages and self._signed:
            self.endpoint.adopt_peer(addr)
        where = f"{addr[0]}:{addr[1]}"
        hook = self.on_vehicle_message
        for msg in messages:
            self.station.on_message(msg, recv_ns, where)
            if hook is not None:
                hook(msg, recv_ns)
        self._flush()
        self._receive_ns += time.monotonic_ns() - begin
        self._arm()

    def _arm(self) -> None:
        if self._stopped:
            return
        due = self.station.next_timer_ns()
        if self._timer is not None:
            if self._timer_due_ns == due:
                return
            self._timer.cancel()
        self._timer = asyncio.get_running_loop().call_at(due / NS_PER_S, self._on_timer)
        self._timer_due_ns = due

    def _on_timer(self) -> None:
        self._timer = None
        begin = time.monotonic_ns()
        tick = self.station.handle_timer(begin)
        self._flush()
        if tick is not None:
            self.station.record_timing(
                TickTiming(
                    tick.sample,
                    tick.due_ns,
                    begin,
                    time.monotonic_ns(),
                    tick.skipped,
                    self._receive_ns,
                )
            )
            self._receive_ns = 0
            self.ticks += 1
        self._arm()

    def _flush(self) -> None:
        station = self.station
        if not (station.outbox or station.records):  # most datagrams make nothing to send
            return
        out, records = station.drain()
        if out:
            now_unix_ns = time.time_ns()
            for msg in out:
                self.endpoint.send(self.codec.encode(msg, now_unix_ns))
        if self._log is not None:
            write, shift_ns = self._log.write, self._clock_shift_ns
            for topic, t_ns, record in records:
                write(topic, t_ns + shift_ns, record)

    def send(self, msg: protocol.MAVLinkMessage) -> None:
        """A message of the station's own for the vehicle (its gimbal manager's request)."""
        self.endpoint.send(self.codec.encode(msg, time.time_ns()))

    def flush(self) -> None:
        """Send and log what the station made outside its timer and datagrams (a key)."""
        self._flush()
        self._arm()

    def log_codec(self) -> None:
        if self._log is not None:
            self._log.write(
                f"{self.station.prefix}/codec",
                time.time_ns(),
                codec_record(self.codec, self.station.rejected),
            )

    def snapshot(self, now_ns: int) -> VehicleSnapshot:
        return replace(self.station.snapshot(now_ns), codec=codec_snapshot(self.codec))

    def summary(self) -> VehicleSummary:
        snap = self.station.snapshot(time.monotonic_ns())
        return VehicleSummary(
            name=snap.name,
            state=snap.supervisor.state,
            ticks=self.ticks,
            skipped=snap.timing.skipped_ticks,
            sc_loss=snap.sc.loss_rate,
            ca_loss=self.station.ca.loss_rate(),
            proc_ms_median=snap.timing.processing_ms_median,
            proc_ms_p99=snap.timing.processing_ms_p99,
            codec=codec_snapshot(self.codec),
        )


class StationRuntime:
    """Serves every vehicle of a run until stopped (see the module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        controllers: Sequence[Controller],
        masters: Sequence[ConnectionSpec],
        options: RuntimeOptions | None = None,
        announce: Callable[[str], None] = print,
    ) -> None:
        if len(controllers) != len(masters):
            raise ValueError("one controller per master")
        self.scenario = scenario
        self.controllers = controllers
        self.masters = masters
        self.options = options or RuntimeOptions()
        self.announce = announce
        self.vehicles: list[VehicleLink] = []
        self.log: McapLog | None = None
        self.clients: ClientLinks | None = None
        self.live: LiveServer | None = None
        self._stop = asyncio.Event()
        self._view: LiveView | None = None
        self._latest: StationSnapshot | None = None

    def stop(self) -> None:
        self._stop.set()

    async def run(self, stop: asyncio.Event | None = None) -> RunSummary:
        """Serve until ``stop`` (or :meth:`stop`, a signal, the duration, q on the screen)."""
        if stop is not None:
            self._stop = stop
        loop = asyncio.get_running_loop()
        opts = self.options
        with stop_on_signals(loop, self._stop, opts.handle_signals):
            start_ns = time.monotonic_ns()
            try:
                await self._open(start_ns)
                # What start-up made (modules, scenario, gains: a million objects) out of the
                # collector's sight: a full collection over it stalled every vehicle for
                # 40-60 ms, several samples each, once every few seconds of a run.
                gc.collect()
                gc.freeze()
                deadline = None
                if opts.duration_s is not None:
                    deadline = loop.call_later(opts.duration_s, self._stop.set)
                tasks = [asyncio.create_task(self._log_codecs())]
                if opts.display:
                    tasks.append(asyncio.create_task(self._show()))
                if opts.on_snapshot is not None:
                    tasks.append(asyncio.create_task(self._publish(opts.on_snapshot)))
                try:
                    await self._stop.wait()
                finally:
                    if deadline is not None:
                        deadline.cancel()
                    for task in tasks:
                        task.cancel()
                    for task in tasks:
                        with contextlib.suppress(asyncio.CancelledError):
                            await task
            finally:
                self._close()
                gc.unfreeze()
        return self._summary((time.monotonic_ns() - start_ns) / NS_PER_S)

    async def _open(self, start_ns: int) -> None:
        opts = self.options
        if opts.log_path:
            self.log = McapLog(
                opts.log_path,
                metadata={
                    "scenario": self.scenario.name,
                    "fingerprint": self.scenario.fingerprint,
                    "controller": opts.kind,
                    "masters": " ".join(str(m) for m in self.masters),
                    **opts.metadata,
                },
            )
        sink: RecordSink | None = self.log
        if opts.foxglove is not None:
            self.live = LiveServer(opts.foxglove)
            self.live.start()
            sink = self.live if self.log is None else Tee(self.log, self.live)
            self.announce(f"gcs run: foxglove=ws://{self.live.host}:{self.live.port}")
        clock_shift_ns = time.time_ns() - time.monotonic_ns()
        key = opts.signing_key
        for j, (master, controller) in enumerate(zip(self.masters, self.controllers, strict=True)):
            i = opts.first_vehicle - 1 + j
            name = f"v{i + 1}"
            station = Station(
                self.scenario,
                controller,
                StationConfig(
                    name=name,
                    kind=opts.kind,
                    vehicle_ids=(protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID),
                    stats_phase=i,
                ),
                now_ns=start_ns,
                certified_links=opts.certified_links,
                pointing=opts.pointing,
            )
            signing = None if key is None else SigningConfig(key, GCS_FIRST_LINK_ID + i)
            codec = protocol.MavlinkCodec(
                protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID, signing=signing
            )
            vehicle = VehicleLink(station, master, codec, sink, clock_shift_ns)
            await vehicle.open()
            self.vehicles.append(vehicle)
            signed = "" if key is None else f" signing=on key={key_id(key)}"
            self.announce(
                f"gcs run: {name} master={vehicle.endpoint.describe()} "
                f"scenario={self.scenario.name} controller={opts.kind}{signed}"
            )
        if opts.outs:
            await self._open_clients(start_ns)

    async def _open_clients(self, start_ns: int) -> None:
        clients = ClientLinks(
            self.options.outs,
            [v.station.reference for v in self.vehicles],
            [v.send for v in self.vehicles],
            start_ns,
        )
        await clients.open()
        self.clients = clients
        for i, vehicle in enumerate(self.vehicles):
            vehicle.on_vehicle_message = lambda msg, now_ns, i=i: clients.from_vehicle(
                i, msg, now_ns
            )
        for spec in clients.describe():
            systems = ", ".join(
                f"{v.station.prefix[1:]}=system {i + 1}" for i, v in enumerate(self.vehicles)
            )
            self.announce(f"gcs run: out={spec} gimbal manager {systems}")

    def _close(self) -> None:
        if self._view is not None:
            self._latest = self._snapshot()
            self._view.stop()
        if self.clients is not None:
            self.clients.close()
        for vehicle in self.vehicles:
            vehicle.close()
            vehicle.log_codec()
        if self.log is not None:
            self.log.close()
        if self.live is not None:
            self.live.stop()

    async def _log_codecs(self) -> None:
        while not self._stop.is_set():
            for vehicle in self.vehicles:
                vehicle.log_codec()
            await asyncio.sleep(CODEC_LOG_INTERVAL_S)

    async def _show(self) -> None:
        loop = asyncio.get_running_loop()

        def quit_from_screen() -> None:  # q on the screen stops the run like Ctrl-C
            loop.call_soon_threadsafe(self._stop.set)

        def key_from_screen(key: Key) -> None:  # pointing keys act on the loop's thread
            loop.call_soon_threadsafe(self._press, key)

        self._latest = self._snapshot()
        self._view = LiveView(
            lambda: self._latest,
            on_quit=quit_from_screen,
            on_key=key_from_screen,
            rate_hz=DISPLAY_HZ,
        )
        self._view.start()
        while not self._stop.is_set():
            # built on the loop's thread, handed over whole: the view thread only reads it
            self._latest = self._snapshot()
            await asyncio.sleep(1.0 / DISPLAY_HZ)

    def _press(self, key: Key) -> None:
        """A pointing key, for the vehicle shown (the first)."""
        if not self.vehicles:
            return
        vehicle = self.vehicles[0]
        press(vehicle.station.reference, key, time.monotonic_ns())
        vehicle.flush()

    async def _publish(self, sink: Callable[[StationSnapshot], None]) -> None:
        while not self._stop.is_set():
            sink(self._snapshot())
            await asyncio.sleep(1.0 / self.options.publish_hz)

    def _snapshot(self) -> StationSnapshot:
        now = time.monotonic_ns()
        log = self.log
        return StationSnapshot(
            now_s=now / NS_PER_S,
            scenario=self.scenario.name,
            rate_hz=self.scenario.rate_hz,
            vehicles=tuple(v.snapshot(now) for v in self.vehicles),
            log_path=None if log is None else log.path,
            log_dropped=0 if log is None else log.dropped,
        )

    def _summary(self, duration_s: float) -> RunSummary:
        summary = RunSummary(duration_s=duration_s, log_path=self.options.log_path)
        summary.vehicles = [v.summary() for v in self.vehicles]
        if self.log is not None:
            summary.log_written = self.log.written
            summary.log_dropped = self.log.dropped
            summary.log_error = None if self.log.error is None else str(self.log.error)
        return summary


async def run_station(
    scenario: Scenario,
    controllers: Sequence[Controller],
    masters: Sequence[ConnectionSpec],
    options: RuntimeOptions | None = None,
    *,
    announce: Callable[[str], None] = print,
    stop: asyncio.Event | None = None,
) -> RunSummary:
    """Serve every vehicle until stopped; returns the run's summary."""
    runtime = StationRuntime(scenario, controllers, masters, options, announce)
    return await runtime.run(stop)
