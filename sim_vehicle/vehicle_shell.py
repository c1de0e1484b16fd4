"""Real-time asyncio shell of the simulated gimbal: one UDP endpoint, samples on a grid.

Sample ``k`` runs at ``t0 + k * dt`` on the event loop's monotonic clock (``loop.call_at``
at absolute times, so there is no drift; a late sample is run at once and the grid kept).

SIGINT and SIGTERM (handlers installed before the start-up line is printed) stop the run
cleanly: the socket is closed, the log finished, the stats line printed, exit status 0.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from gcs.log.writer import McapLog
from gcs.model.scenario import Scenario
from gcs.shell.signals import stop_on_signals
from gcs.shell.udp import Address, ConnectionSpec, UdpEndpoint
from gcs.wire import protocol
from gcs.wire.signing import VEHICLE_LINK_ID, SigningConfig, key_id
from sim_vehicle.records import (
    ClockJumpRecord,
    FaultsRecord,
    TruthAppliedRecord,
    TruthStateRecord,
    VehicleInfoRecord,
)
from sim_vehicle.vehicle import ClockJump, TickOutput, VehicleCore

#: Boot a little after start-up so the first samples are not late.
START_DELAY_S = 0.05
#: Lateness is kept for at most this many samples (a run of hours must not grow without end).
MAX_LATENESS_SAMPLES = 1_000_000


@dataclass(frozen=True)
class VehicleShellConfig:
    """What a vehicle run is: the scenario, where to send, and the options of ``sim-vehicle``.

    With ``signing_key`` everything sent is signed, only authentic frames are handled, and
    a listening (``udpin``) vehicle answers only a sender whose frames were authentic.
    """

    scenario: Scenario
    connection: ConnectionSpec
    seed: int = 0  #: of the sensors' noise and drift; recorded in the log
    duration_s: float | None = None  #: vehicle time to run for (None: until stopped)
    log_path: str | None = None  #: the ground truth's MCAP file
    signing_key: bytes | None = None
    failsafe: str = "zero"  #: see :data:`sim_vehicle.vehicle.FAILSAFES`
    clock_jumps: tuple[ClockJump, ...] = ()


class VehicleShell:
    """The vehicle core on a UDP endpoint in real time, with its log.

    :meth:`run` serves until ``duration_s`` (vehicle time), SIGINT/SIGTERM or ``stop``; the
    counters (:attr:`not_sent`, :attr:`handler_errors`, :attr:`late_s`) and
    :meth:`stats_line` tell what it did.
    """

    def __init__(self, config: VehicleShellConfig, announce: Callable[[str], None] = print):
        self.config = config
        self._announce = announce
        scenario = config.scenario
        self.core = VehicleCore(
            scenario, failsafe=config.failsafe, clock_jumps=config.clock_jumps, seed=config.seed
        )
        key = config.signing_key
        self._signing = None if key is None else SigningConfig(key, VEHICLE_LINK_ID)
        self.codec = protocol.MavlinkCodec(
            protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID, signing=self._signing
        )
        self.endpoint = UdpEndpoint(
            config.connection, self.on_datagram, learn_peer=self._signing is None
        )
        self.log: McapLog | None = None
        #: Loop time of sample 0 (infinite until booted: the vehicle clock reads 0 before).
        self.t0 = math.inf
        self.not_sent = 0
        self.handler_errors = 0
        self.late_s: list[float] = []  #: how late each sample ran
        duration = config.duration_s
        self._last_sample = None if duration is None else max(1, round(duration / scenario.dt_s))
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop = asyncio.Event()
        self._timer: asyncio.TimerHandle | None = None
        self._info: VehicleInfoRecord | None = None
        self._closed = False

    async def run(
        self, stop: asyncio.Event | None = None, *, handle_signals: bool = True
    ) -> VehicleShell:
        """Boot, run the samples until stopped, then close (see the class docstring)."""
        loop = self._loop = asyncio.get_running_loop()
        self._stop = stop or self._stop
        with stop_on_signals(loop, self._stop, handle_signals):
            try:
                await self.endpoint.open()
                self._start(loop)
                await self._stop.wait()
            finally:
                self.close()
        return self

    def _start(self, loop: asyncio.AbstractEventLoop) -> None:
        cfg = self.config
        scenario = cfg.scenario
        if cfg.log_path:
            self.log = McapLog(cfg.log_path)
        self.t0 = loop.time() + START_DELAY_S
        self._info = VehicleInfoRecord(
            scenario=scenario.name,
            fingerprint=scenario.fingerprint,
            seed=cfg.seed,
            dt_s=scenario.dt_s,
            sensor_set=scenario.sensor_set,
            connection=self.endpoint.describe(),
            final=False,
        )
        if self.log:
            self.log.write("/vehicle/info", time.time_ns(), self._info)
        key = cfg.signing_key
        signed = "off" if key is None else f"on key={key_id(key)}"
        self._announce(
            f"sim-vehicle: out={self.endpoint.describe()} scenario={scenario.name} "
            f"rate_hz={scenario.rate_hz:g} sensors={scenario.sensor_set} signing={signed} "
            f"failsafe={cfg.failsafe}"
        )
        self._timer = loop.call_at(self.t0, self.on_sample)

    def on_datagram(self, data: bytes, addr: Address, arrival: float) -> None:
        """Messages from the ground station (or the link): each handled, replies sent."""
        now_s = max(0.0, arrival - self.t0)
        messages = self.codec.decode(data, time.time_ns())
        if messages and self._signing is not None:
            self.endpoint.adopt_peer(addr)
        for msg in messages:
            try:
                replies = self.core.on_message(msg, now_s)
            except Exception:  # a message we did not foresee must not stop the gimbal
                self.handler_errors += 1
                continue
            for reply in replies:
                self._send(reply, time.time_ns())

    def on_sample(self) -> None:
        """The timer of the next sample: run it, send what it made, log it, re-arm."""
        assert self._loop is not None
        core = self.core
        dt = self.config.scenario.dt_s
        k = core.next_sample
        if len(self.late_s) < MAX_LATENESS_SAMPLES:
            self.late_s.append(self._loop.time() - (self.t0 + k * dt))
        out = core.tick(k)
        now_ns = time.time_ns()
        for msg in out.messages:
            self._send(msg, now_ns)
        if self.log:
            self._log_sample(self.log, k, out)
        if self._last_sample is not None and core.next_sample >= self._last_sample:
            self._timer = None
            self._stop.set()
            return
        self._timer = self._loop.call_at(self.t0 + core.next_sample * dt, self.on_sample)

    def _send(self, msg: Any, now_ns: int) -> None:
        if not self.endpoint.send(self.codec.encode(msg, now_ns)):
            self.not_sent += 1

    def _log_sample(self, log: McapLog, k: int, out: TickOutput) -> None:
        dt = self.config.scenario.dt_s
        now_ns = time.time_ns()
        log.write("/truth/state", now_ns, TruthStateRecord.of(out.truth, dt))
        log.write("/truth/applied", now_ns, TruthAppliedRecord.of(out.truth, dt))
        if out.clock_jump:
            log.write(
                "/truth/clock",
                now_ns,
                ClockJumpRecord(
                    sample=k,
                    time_s=out.truth.time_s,
                    jump_samples=out.clock_jump,
                    jump_ms=out.clock_jump * dt * 1e3,
                    clock_sample=self.core.clock_sample,
                ),
            )
        if out.faults_changed:
            log.write(
                "/truth/faults",
                now_ns,
                FaultsRecord(
                    sample=k, time_s=out.truth.time_s, theta=out.truth.theta, omega=out.truth.omega
                ),
            )

    def close(self) -> None:
        """Stop the samples, close the socket, finish the log (once)."""
        if self._closed:
            return
        self._closed = True
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self.endpoint.close()
        if self.log and self._info is not None:
            self.log.write("/vehicle/info", time.time_ns(), replace(self._info, final=True))
            self.log.close()

    def lateness_ms(self) -> tuple[float, float, float]:
        """Median, 99th percentile and maximum of how late the samples ran, in ms."""
        if not self.late_s:
            return (0.0, 0.0, 0.0)
        ordered = sorted(self.late_s)
        p99 = ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]
        return (ordered[len(ordered) // 2] * 1e3, p99 * 1e3, ordered[-1] * 1e3)

    def stats_line(self) -> str:
        c = self.core.counters
        k = self.codec.counters
        return (
            f"sim-vehicle: samples={self.core.next_sample} sent={k.sent - self.not_sent} "
            f"not_sent={self.not_sent} received={k.datagrams} messages={k.messages} "
            f"commands={c.commands} stale={c.commands_stale} invalid={c.commands_invalid} "
            f"future={c.commands_future} fresh={c.fresh} hold={c.hold} safe={c.safe} "
            f"onboard={c.onboard} timesync={c.timesync_answered} "
            f"command_long={c.command_long} garbage={k.garbage} bad_crc={k.bad_crc} "
            f"unknown={k.unknown} other_system={k.other_system} ignored={c.ignored} "
            f"signing={'on' if self.codec.signing else 'off'} unsigned={k.unsigned} "
            f"bad_signature={k.bad_signature} replayed={k.replayed} "
            f"handler_errors={self.handler_errors} "
            "late_ms median={:.2f} p99={:.2f} max={:.1f}".format(*self.lateness_ms())
            + (f" log_dropped={self.log.dropped}" if self.log else "")
        )
