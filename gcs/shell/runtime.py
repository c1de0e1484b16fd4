"""The ground station's asyncio shell: UDP endpoints, tick timers, log writer, display.

One :class:`gcs.station.core.Station` per vehicle (one ``--master`` each), all on one event loop.
The shell reads the clock (``time.monotonic_ns``), hands every datagram's messages to the
station with their receive time, sends what the station queues, and runs each station's
tick on a timer aligned to that vehicle's sample instants (``Station.tick_due_ns``): timers
are set at absolute times with ``loop.call_at``, so they do not drift; a tick that fires a
sample or more late skips to the current sample and counts the skipped ones. Log records go
to :class:`gcs.log.writer.McapLog` (a writer thread); the display, if any, renders immutable
snapshots in its own thread. SIGINT/SIGTERM and ``duration_s`` stop the loop cleanly and the
log is finished (exit status 0; the handlers are in place before the first line is printed).
A station without a trusted clock (LINK_LOST, or a vehicle clock measured anew) has no
ticks: its timer stops and starts again on the new clock (``Station.synced``).
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, cast

from gcs.control.interface import Controller
from gcs.log.writer import McapLog
from gcs.model.scenario import Scenario
from gcs.shell.udp import ConnectionSpec, UdpEndpoint, parse_connection
from gcs.station.core import Station, StationConfig
from gcs.station.records import CodecRecord
from gcs.station.snapshot import CodecSnapshot, StationSnapshot
from gcs.wire import protocol
from gcs.wire.signing import GCS_FIRST_LINK_ID, SigningConfig, key_id

NS = 1_000_000_000
#: Period of the codec counters in the log.
CODEC_LOG_INTERVAL_S = 1.0
#: Display refresh rate.
DISPLAY_HZ = 10.0


def _in_ns(
    on_datagram: Callable[[bytes, tuple[str, int], int], None],
) -> Callable[[bytes, tuple[str, int], float], None]:
    """The endpoint reports arrival in seconds on the loop's (monotonic) clock; the station
    counts monotonic nanoseconds."""

    def forward(data: bytes, addr: tuple[str, int], arrival_s: float) -> None:
        on_datagram(data, addr, round(arrival_s * NS))

    return forward


def parse_master(text: str) -> ConnectionSpec:
    """Parse a ``--master`` connection string (``udpin:``, ``udp:`` or ``udpout:HOST:PORT``)."""
    return parse_connection(text, "--master")


@dataclass
class _Vehicle:
    station: Station
    endpoint: UdpEndpoint
    codec: protocol.MavlinkCodec
    timer: asyncio.TimerHandle | None = None
    timer_due_ns: int | None = None
    ticks: int = 0
    receive_ns: int = 0  #: spent on this vehicle's datagrams since the last tick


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
    codec: protocol.MavlinkCodec, station_rejected: dict[str, int] | None = None
) -> CodecRecord:
    """The ``/V/codec`` log record, with what the station's input checks refused after the
    codec (``Station.rejected``)."""
    c = codec.counters
    return CodecRecord(
        signing=codec.signing is not None,
        datagrams=c.datagrams,
        messages=c.messages,
        garbage=c.garbage,
        bad_crc=c.bad_crc,
        unknown=c.unknown,
        other_system=c.other_system,
        sent=c.sent,
        unsigned=c.unsigned,
        bad_signature=c.bad_signature,
        replayed=c.replayed,
        rejected=c.rejected,
        station_rejected=dict(station_rejected or {}),
    )


@dataclass
class RunSummary:
    """What a run did, for the closing line and for tests."""

    duration_s: float
    vehicles: list[dict[str, Any]] = field(default_factory=list)
    log_path: str | None = None
    log_written: int = 0
    log_dropped: int = 0
    log_error: str | None = None

    def line(self) -> str:
        parts = [f"gcs run: {self.duration_s:.1f} s"]
        for v in self.vehicles:
            parts.append(
                f"{v['name']}: state={v['state']} ticks={v['ticks']} skipped={v['skipped']} "
                f"sc_loss={_fmt(v['sc_loss'])} ca_loss={_fmt(v['ca_loss'])} "
                f"proc_ms_median={_fmt(v['proc_ms_median'], 3)} "
                f"proc_ms_p99={_fmt(v['proc_ms_p99'], 3)}"
                + (
                    ""
                    if "rejected" not in v
                    else f" rejected={v['rejected']} (unsigned={v['unsigned']} "
                    f"bad_signature={v['bad_signature']} replayed={v['replayed']})"
                )
                + ";"
            )
        if self.log_path:
            parts.append(
                f"log={self.log_path} written={self.log_written} dropped={self.log_dropped}"
            )
        if self.log_error:
            parts.append(f"log_error={self.log_error}")
        return " ".join(parts)


def _fmt(value: float | None, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


Display = Callable[[StationSnapshot], None]


class _DisplayThread:
    """Renders the newest snapshot at a fixed rate, off the event loop's thread.

    With :mod:`gcs.ui.tui` this is its ``LiveView`` (full screen, ``q`` calls ``on_quit``);
    otherwise a minimal table refreshed by a thread of its own.
    """

    def __init__(self, on_quit: Callable[[], None] | None = None) -> None:
        self._latest: StationSnapshot | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs-display", daemon=True)
        self._view: Any = None
        self._on_quit = on_quit
        self._error: BaseException | None = None

    @property
    def error(self) -> BaseException | None:
        return self._error if self._view is None else self._view.error

    def start(self) -> None:
        try:
            tui = importlib.import_module("gcs.ui.tui")
        except ImportError:
            self._thread.start()
            return
        self._view = tui.LiveView(self._newest, on_quit=self._on_quit, rate_hz=DISPLAY_HZ)
        self._view.start()

    def offer(self, snapshot: StationSnapshot) -> None:
        with self._lock:
            self._latest = snapshot

    def _newest(self) -> StationSnapshot | None:
        with self._lock:
            return self._latest

    def _run(self) -> None:
        try:
            from rich.live import Live

            render = _renderer()
            with Live(auto_refresh=False, screen=False, transient=False) as live:
                while not self._stop.wait(1.0 / DISPLAY_HZ):
                    snap = self._newest()
                    if snap is not None:
                        live.update(render(snap), refresh=True)
        except BaseException as exc:  # the display must never take the loop down
            self._error = exc

    def stop(self) -> None:
        if self._view is not None:
            self._view.stop()
            return
        self._stop.set()
        self._thread.join(2.0)


def _renderer() -> Callable[[StationSnapshot], Any]:
    """``gcs.ui.tui.render`` when it exists, else a minimal table."""
    try:
        tui = importlib.import_module("gcs.ui.tui")
    except ImportError:
        return minimal_render
    return cast(Callable[[StationSnapshot], Any], tui.render)


def minimal_render(snapshot: StationSnapshot) -> Any:
    """A small Rich table of the snapshot (used until the full TUI is available)."""
    from rich.table import Table

    table = Table(
        title=f"gcs run - {snapshot.scenario} at {snapshot.rate_hz:.0f} Hz"
        + (f" - log {snapshot.log_path}" if snapshot.log_path else "")
    )
    for col in (
        "vehicle",
        "state",
        "S/C delay",
        "S/C loss",
        "C/A age",
        "C/A loss",
        "reference",
        "output",
        "error",
        "proc ms",
        "in set",
    ):
        table.add_column(col)
    for v in snapshot.vehicles:

        def pct(x: float | None) -> str:
            return "-" if x is None else f"{100 * x:.1f}%"

        inside = [s.inside_certified_set for s in (v.sc, v.ca)]
        table.add_row(
            v.name,
            v.supervisor.state,
            "-" if v.sc.delay_now_samples is None else str(v.sc.delay_now_samples),
            pct(v.sc.loss_rate),
            "-" if v.gimbal.applied_age is None else str(v.gimbal.applied_age),
            pct(v.ca.loss_rate),
            _fmt(v.gimbal.reference_rad),
            _fmt(v.gimbal.output_rad),
            _fmt(v.gimbal.tracking_error_rad),
            _fmt(v.timing.processing_ms_median),
            "/".join("?" if i is None else ("yes" if i else "NO") for i in inside),
        )
    return table


async def run_station(
    scenario: Scenario,
    controllers: Sequence[Controller],
    masters: Sequence[ConnectionSpec],
    *,
    log_path: str | None = None,
    duration_s: float | None = None,
    display: bool = False,
    kind: str = "ftc",
    certified_arrival: tuple[float, float] | None = None,
    announce: Callable[[str], None] = print,
    stop: asyncio.Event | None = None,
    handle_signals: bool = True,
    metadata: dict[str, str] | None = None,
    signing_key: bytes | None = None,
) -> RunSummary:
    """Serve every vehicle until stopped; returns the run's summary.

    With ``signing_key`` every link is signed (each vehicle its own link id): only authentic
    frames reach the stations, and a listening master answers only an authentic sender.
    """
    loop = asyncio.get_running_loop()
    stop = stop or asyncio.Event()
    if handle_signals:  # before anything is announced: from then on a signal stops cleanly
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
    clock_shift_ns = time.time_ns() - time.monotonic_ns()
    log = (
        McapLog(
            log_path,
            metadata={
                "scenario": scenario.name,
                "fingerprint": scenario.fingerprint,
                "controller": kind,
                "masters": " ".join(str(m) for m in masters),
                **(metadata or {}),
            },
        )
        if log_path
        else None
    )
    vehicles: list[_Vehicle] = []
    start_ns = time.monotonic_ns()

    def flush(v: _Vehicle) -> None:
        out, records = v.station.drain()
        if out:
            now_unix_ns = time.time_ns()
            for msg in out:
                v.endpoint.send(v.codec.encode(msg, now_unix_ns))
        if log is not None:
            for topic, t_ns, record in records:
                log.write(topic, t_ns + clock_shift_ns, record)

    def receiver(v_ref: list[_Vehicle]) -> Callable[[bytes, tuple[str, int], int], None]:
        def on_datagram(data: bytes, addr: tuple[str, int], recv_ns: int) -> None:
            v = v_ref[0]
            begin = time.monotonic_ns()
            where = f"{addr[0]}:{addr[1]}"
            messages = v.codec.decode(data, time.time_ns())
            if messages and signing_key is not None:
                v.endpoint.adopt_peer(addr)
            for msg in messages:
                v.station.on_message(msg, recv_ns, where)
            flush(v)
            v.receive_ns += time.monotonic_ns() - begin
            if not stop.is_set():
                arm(v)

        return on_datagram

    def arm(v: _Vehicle) -> None:
        """Keep one timer per vehicle at the time its station asks for (at absolute times:
        no drift)."""
        due = v.station.next_timer_ns()
        if v.timer is not None:
            if v.timer_due_ns == due:
                return
            v.timer.cancel()
        v.timer = loop.call_at(due / NS, on_timer, v)
        v.timer_due_ns = due

    def on_timer(v: _Vehicle) -> None:
        v.timer = None
        begin = time.monotonic_ns()
        tick = v.station.handle_timer(begin)
        flush(v)
        if tick is not None:
            end = time.monotonic_ns()
            v.station.record_timing(
                tick.sample, tick.due_ns, begin, end, tick.skipped, v.receive_ns
            )
            v.receive_ns = 0
            v.ticks += 1
        if not stop.is_set():
            arm(v)

    for i, master in enumerate(masters):
        name = f"v{i + 1}"
        ref: list[_Vehicle] = []
        endpoint = UdpEndpoint(master, _in_ns(receiver(ref)), learn_peer=signing_key is None)
        await endpoint.open()
        station = Station(
            scenario,
            controllers[i],
            StationConfig(
                name=name,
                kind=kind,
                vehicle_ids=(protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID),
            ),
            now_ns=start_ns,
            certified_arrival=certified_arrival,
        )
        signing = None if signing_key is None else SigningConfig(signing_key, GCS_FIRST_LINK_ID + i)
        v = _Vehicle(
            station,
            endpoint,
            protocol.MavlinkCodec(
                protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID, signing=signing
            ),
        )
        ref.append(v)
        vehicles.append(v)
        signed = "" if signing_key is None else f" signing=on key={key_id(signing_key)}"
        announce(
            f"gcs run: {name} master={endpoint.describe()} scenario={scenario.name} "
            f"controller={kind}{signed}"
        )

    def log_codecs() -> None:
        if log is not None:
            t_ns = time.time_ns()
            for v in vehicles:
                log.write(
                    f"/{v.station.config.name}/codec",
                    t_ns,
                    codec_record(v.codec, v.station.rejected),
                )

    async def codec_logger() -> None:
        while not stop.is_set():
            log_codecs()
            await asyncio.sleep(CODEC_LOG_INTERVAL_S)

    def quit_from_screen() -> None:
        # q on the screen stops the run like Ctrl-C (called from the key thread)
        loop.call_soon_threadsafe(stop.set)

    screen = _DisplayThread(on_quit=quit_from_screen) if display else None

    async def displayer() -> None:
        assert screen is not None
        screen.start()
        while not stop.is_set():
            screen.offer(snapshot_of(scenario, vehicles, log))
            await asyncio.sleep(1.0 / DISPLAY_HZ)

    deadline = None if duration_s is None else loop.call_later(duration_s, stop.set)
    for v in vehicles:
        arm(v)
    tasks = [asyncio.create_task(codec_logger())]
    if screen is not None:
        tasks.append(asyncio.create_task(displayer()))
    try:
        await stop.wait()
    finally:
        if deadline is not None:
            deadline.cancel()
        for v in vehicles:
            if v.timer is not None:
                v.timer.cancel()
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        if screen is not None:
            screen.offer(snapshot_of(scenario, vehicles, log))
            screen.stop()
        for v in vehicles:
            flush(v)
            v.endpoint.close()
        log_codecs()
        if log is not None:
            log.close()
        if handle_signals:  # after the log is finished: a second signal changes nothing
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)
    summary = RunSummary(duration_s=(time.monotonic_ns() - start_ns) / NS, log_path=log_path)
    for v in vehicles:
        snap = v.station.snapshot(time.monotonic_ns())
        summary.vehicles.append(
            {
                "name": snap.name,
                "state": snap.supervisor.state,
                "ticks": v.ticks,
                "skipped": snap.timing.skipped_ticks,
                "sc_loss": snap.sc.loss_rate,
                "ca_loss": v.station.ca.loss_rate(),
                "proc_ms_median": snap.timing.processing_ms_median,
                "proc_ms_p99": snap.timing.processing_ms_p99,
                **(
                    {}
                    if signing_key is None
                    else {
                        "rejected": v.codec.counters.rejected,
                        "unsigned": v.codec.counters.unsigned,
                        "bad_signature": v.codec.counters.bad_signature,
                        "replayed": v.codec.counters.replayed,
                    }
                ),
            }
        )
    if log is not None:
        summary.log_written = log.written
        summary.log_dropped = log.dropped
        summary.log_error = None if log.error is None else str(log.error)
    return summary


def snapshot_of(
    scenario: Scenario, vehicles: Sequence[_Vehicle], log: McapLog | None
) -> StationSnapshot:
    now = time.monotonic_ns()
    return StationSnapshot(
        now_s=now / NS,
        scenario=scenario.name,
        rate_hz=scenario.rate_hz,
        vehicles=tuple(
            replace(v.station.snapshot(now), codec=codec_snapshot(v.codec)) for v in vehicles
        ),
        log_path=None if log is None else log.path,
        log_dropped=0 if log is None else log.dropped,
    )
