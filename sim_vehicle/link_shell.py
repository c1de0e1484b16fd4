"""Real-time asyncio shell of the link emulator: two UDP sides and one delivery timer.

The core decides each datagram's fate when it arrives and keeps the deliveries in a heap;
the shell keeps a single ``loop.call_at`` timer armed for the earliest one. Run it on a loop
with a microsecond-resolution selector (:func:`sim_vehicle.cli.run_precise`); the timer is
armed ``LEAD_S`` early and everything due within ``LEAD_S`` is sent at once, which centres
the error of a wake-up (that is never early) on zero.
"""

from __future__ import annotations

import asyncio
import signal
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from gcs.log.writer import McapLog
from gcs.model.scenario import Scenario
from gcs.shell.udp import Address, ConnectionSpec, UdpEndpoint
from sim_vehicle.emulator import DIRECTION_FROM_SIDE, DIRECTIONS, EmulatorCore
from sim_vehicle.records import (
    DecisionRecord,
    DirectionStatsRecord,
    LinkInfoRecord,
    LinkRunStatsRecord,
)

LEAD_S = 0.0001


@dataclass
class LinkRun:
    core: EmulatorCore
    sides: dict[str, UdpEndpoint]
    log: McapLog | None
    errors_s: list[float] = field(default_factory=list)  # actual - scheduled send time
    not_sent: int = 0

    def stats(self) -> LinkRunStatsRecord:
        median_ms = p99_ms = None
        if self.errors_s:
            ordered = sorted(abs(e) for e in self.errors_s)
            median_ms = statistics.median(ordered) * 1e3
            p99_ms = ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))] * 1e3
        return LinkRunStatsRecord(
            sc=DirectionStatsRecord.of(self.core.stats["sc"]),
            ca=DirectionStatsRecord.of(self.core.stats["ca"]),
            not_sent=self.not_sent,
            timing_error_ms_median=median_ms,
            timing_error_ms_p99=p99_ms,
        )

    def stats_line(self) -> str:
        parts = ["sim-link:"]
        for name, st in self.core.stats.items():
            dropped = ",".join(f"{k}={v}" for k, v in sorted(st.dropped.items())) or "0"
            loss = st.dropped_total / st.offered if st.offered else 0.0
            parts.append(
                f"{name}: offered={st.offered} delivered={st.delivered} "
                f"dropped={st.dropped_total} ({dropped}) loss={loss:.3f} "
                f"dup={st.duplicated} unparsed={st.unparsed};"
            )
        s = self.stats()
        if s.timing_error_ms_median is not None and s.timing_error_ms_p99 is not None:
            parts.append(
                f"timing_error_ms median={s.timing_error_ms_median:.3f} "
                f"p99={s.timing_error_ms_p99:.3f}"
            )
        parts.append(f"not_sent={self.not_sent}")
        if self.log:
            parts.append(f"log_dropped={self.log.dropped}")
        return " ".join(parts)


async def run_link(
    scenario: Scenario,
    spec_a: ConnectionSpec,
    spec_b: ConnectionSpec,
    *,
    seed: int = 0,
    duration_s: float | None = None,
    log_path: str | None = None,
    announce: Callable[[str], None] = print,
    stop: asyncio.Event | None = None,
    handle_signals: bool = True,
) -> LinkRun:
    """Proxy datagrams between sides a (vehicle) and b (ground station) until stopped."""
    loop = asyncio.get_running_loop()
    stop = stop or asyncio.Event()
    if handle_signals:  # before anything is announced: from then on a signal stops cleanly
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
    core = EmulatorCore(scenario.sc, scenario.ca, seed)
    t_start = loop.time()
    timer: list[asyncio.TimerHandle | None] = [None]
    timer_when: list[float | None] = [None]
    sides: dict[str, UdpEndpoint] = {}
    log: McapLog | None = None
    run = LinkRun(core, sides, None)

    def on_timer() -> None:
        timer[0] = None
        timer_when[0] = None
        deliver()

    def deliver() -> None:
        now = loop.time() - t_start
        for d in core.pop_due(now + LEAD_S):
            target = sides[DIRECTIONS[d.direction][1]]
            if target.send(d.datagram):
                if len(run.errors_s) < 1_000_000:
                    run.errors_s.append((loop.time() - t_start) - d.due_s)
            else:
                run.not_sent += 1
        arm()

    def arm() -> None:
        due = core.next_due_s()
        if due is None:
            return
        when = t_start + due - LEAD_S
        if timer_when[0] is not None and timer_when[0] <= when:
            return
        if timer[0] is not None:
            timer[0].cancel()
        timer_when[0] = when
        timer[0] = loop.call_at(when, on_timer)

    def receiver(side: str) -> Callable[[bytes, Address, float], None]:
        direction = DIRECTION_FROM_SIDE[side]
        other = "b" if side == "a" else "a"

        def on_datagram(data: bytes, addr: Address, arrival: float) -> None:
            # the delay counts from the kernel's arrival time, not from when we got to it
            now = arrival - t_start
            fate = core.offer(direction, data, now, has_peer=sides[other].peer is not None)
            if log:
                now_ns = time.time_ns()
                record = DecisionRecord.of(fate, now_ns, t_start)
                log.write(f"/link/{direction}/decision", now_ns, record)
            if not fate.dropped:
                if fate.delay_s == 0.0:
                    deliver()
                else:
                    arm()

        return on_datagram

    sides["a"] = UdpEndpoint(spec_a, receiver("a"))
    sides["b"] = UdpEndpoint(spec_b, receiver("b"))
    await sides["a"].open()
    try:
        await sides["b"].open()
    except BaseException:
        sides["a"].close()
        raise
    if log_path:
        log = run.log = McapLog(log_path)
    info = LinkInfoRecord(
        scenario=scenario.name,
        seed=seed,
        dt_s=scenario.dt_s,
        a=sides["a"].describe(),
        b=sides["b"].describe(),
        sc_completion=tuple(tuple(row) for row in core.completion("sc").tolist()),
        ca_completion=tuple(tuple(row) for row in core.completion("ca").tolist()),
        final=False,
        stats=None,
    )
    if log:
        log.write("/link/info", time.time_ns(), info)
    b_local = "{}:{}".format(*sides["b"].local_address)
    a_local = "{}:{}".format(*sides["a"].local_address)
    announce(
        f"sim-link: a={sides['a'].describe()} b={sides['b'].describe()} "
        f"a_local={a_local} b_local={b_local} scenario={scenario.name} seed={seed} "
        f"(a->b: links.sc, b->a: links.ca)"
    )
    deadline = None if duration_s is None else loop.call_later(duration_s, stop.set)
    try:
        await stop.wait()
    finally:
        if deadline is not None:
            deadline.cancel()
        if timer[0] is not None:
            timer[0].cancel()
        for side in sides.values():
            side.close()
        if log:
            log.write("/link/info", time.time_ns(), replace(info, final=True, stats=run.stats()))
            log.close()
        if handle_signals:  # after the log is finished: a second signal changes nothing
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)
    return run
