"""Real-time asyncio shell of the simulated gimbal: one UDP endpoint, samples on a grid.

Sample ``k`` runs at ``t0 + k * dt`` on the event loop's monotonic clock (``loop.call_at``
at absolute times, so there is no drift; a late sample is run at once and the grid kept).

SIGINT and SIGTERM (handlers installed before the start-up line is printed) stop the run
cleanly: the socket is closed, the log finished, the stats line printed, exit status 0.
"""

from __future__ import annotations

import asyncio
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from gcs.log.writer import McapLog
from gcs.model.scenario import Scenario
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
from sim_vehicle.vehicle import ClockJump, VehicleCore

#: Boot a little after start-up so the first samples are not late.
START_DELAY_S = 0.05


@dataclass
class VehicleRun:
    """The running vehicle: core, endpoint, codec, optional log."""

    core: VehicleCore
    endpoint: UdpEndpoint
    codec: protocol.MavlinkCodec
    log: McapLog | None
    t0: float = 0.0
    not_sent: int = 0
    handler_errors: int = 0
    late_s: list[float] = field(default_factory=list)  # how late each sample ran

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


async def run_vehicle(
    scenario: Scenario,
    spec: ConnectionSpec,
    *,
    seed: int = 0,
    duration_s: float | None = None,
    log_path: str | None = None,
    announce: Callable[[str], None] = print,
    stop: asyncio.Event | None = None,
    handle_signals: bool = True,
    signing_key: bytes | None = None,
    failsafe: str = "zero",
    clock_jumps: tuple[ClockJump, ...] = (),
) -> VehicleRun:
    """Run the vehicle until ``duration_s`` (vehicle time), SIGINT/SIGTERM or ``stop``.

    With ``signing_key`` everything sent is signed, only authentic frames are handled, and
    a listening (``udpin``) vehicle answers only a sender whose frames were authentic.
    """
    loop = asyncio.get_running_loop()
    stop = stop or asyncio.Event()
    if handle_signals:  # before anything is announced: a signal from then on stops cleanly
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
    core = VehicleCore(scenario, failsafe=failsafe, clock_jumps=clock_jumps)
    signing = None if signing_key is None else SigningConfig(signing_key, VEHICLE_LINK_ID)
    codec = protocol.MavlinkCodec(
        protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID, signing=signing
    )
    run: VehicleRun

    def on_datagram(data: bytes, addr: Address, arrival: float) -> None:
        # before boot (a request right after start-up) the vehicle clock reads 0
        now_s = max(0.0, arrival - run.t0)
        messages = codec.decode(data, time.time_ns())
        if messages and signing is not None:
            endpoint.adopt_peer(addr)
        for msg in messages:
            try:
                replies = core.on_message(msg, now_s)
            except Exception:  # a message we did not foresee must not stop the gimbal
                run.handler_errors += 1
                continue
            for reply in replies:
                if not endpoint.send(codec.encode(reply, time.time_ns())):
                    run.not_sent += 1

    endpoint = UdpEndpoint(spec, on_datagram, learn_peer=signing is None)
    await endpoint.open()
    log = McapLog(log_path) if log_path else None
    run = VehicleRun(core, endpoint, codec, log)
    run.t0 = loop.time() + START_DELAY_S
    dt = scenario.dt_s
    info = VehicleInfoRecord(
        scenario=scenario.name,
        fingerprint=scenario.fingerprint,
        seed=seed,
        dt_s=dt,
        sensor_set=scenario.sensor_set,
        connection=endpoint.describe(),
        final=False,
    )
    if log:
        log.write("/vehicle/info", time.time_ns(), info)
    signed = "off" if signing_key is None else f"on key={key_id(signing_key)}"
    announce(
        f"sim-vehicle: out={endpoint.describe()} scenario={scenario.name} "
        f"rate_hz={scenario.rate_hz:g} sensors={scenario.sensor_set} signing={signed} "
        f"failsafe={failsafe}"
    )
    last_sample = None if duration_s is None else max(1, round(duration_s / dt))

    def tick() -> None:
        k = core.next_sample
        late = loop.time() - (run.t0 + k * dt)
        if len(run.late_s) < 1_000_000:
            run.late_s.append(late)
        out = core.tick(k)
        now_ns = time.time_ns()
        for msg in out.messages:
            if not endpoint.send(codec.encode(msg, now_ns)):
                run.not_sent += 1
        if log:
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
                        clock_sample=core.clock_sample,
                    ),
                )
            if out.faults_changed:
                log.write(
                    "/truth/faults",
                    now_ns,
                    FaultsRecord(
                        sample=k,
                        time_s=out.truth.time_s,
                        theta=out.truth.theta,
                        omega=out.truth.omega,
                    ),
                )
        if last_sample is not None and core.next_sample >= last_sample:
            stop.set()
            return
        run_handle[0] = loop.call_at(run.t0 + core.next_sample * dt, tick)

    run_handle = [loop.call_at(run.t0, tick)]
    try:
        await stop.wait()
    finally:
        run_handle[0].cancel()
        endpoint.close()
        if log:
            log.write("/vehicle/info", time.time_ns(), replace(info, final=True))
            log.close()
        if handle_signals:  # after the log is finished: a second signal changes nothing
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)
    return run
