"""Real-time asyncio shell of the link emulator: two UDP sides and one delivery timer.

The core decides each datagram's fate when it arrives and keeps the deliveries in a heap;
the shell keeps a single ``loop.call_at`` timer armed for the earliest one. Run it on a loop
with a microsecond-resolution selector (:func:`sim_vehicle.cli.run_precise`); the timer is
armed ``LEAD_S`` early and everything due within ``LEAD_S`` is sent at once, which centres
the error of a wake-up (that is never early) on zero.
"""

from __future__ import annotations

import asyncio
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial

from gcs.log.writer import McapLog
from gcs.model.scenario import Scenario
from gcs.shell.signals import stop_on_signals
from gcs.shell.udp import Address, ConnectionSpec, UdpEndpoint
from sim_vehicle.emulator import DIRECTION_FROM_SIDE, DIRECTIONS, EmulatorCore
from sim_vehicle.records import (
    DecisionRecord,
    DirectionStatsRecord,
    LinkInfoRecord,
    LinkRunStatsRecord,
)

LEAD_S = 0.0001
#: Send-time errors are kept for at most this many deliveries.
MAX_TIMING_ERRORS = 1_000_000


@dataclass(frozen=True)
class LinkShellConfig:
    """What an emulator run is: the scenario's links and the two sides (``sim-link``).

    Side ``a`` is the vehicle (a->b crosses ``links.sc``), side ``b`` the ground station
    (b->a crosses ``links.ca``).
    """

    scenario: Scenario
    a: ConnectionSpec
    b: ConnectionSpec
    seed: int = 0  #: seed of the link models
    duration_s: float | None = None  #: seconds to run for (None: until stopped)
    log_path: str | None = None  #: MCAP file of every decision


class LinkShell:
    """The emulator core between two UDP endpoints in real time, with its log.

    :meth:`run` proxies datagrams until ``duration_s``, SIGINT/SIGTERM or ``stop``; the
    counters (:attr:`not_sent`, :attr:`errors_s`), :meth:`stats` and :meth:`stats_line`
    tell what it did.
    """

    def __init__(self, config: LinkShellConfig, announce: Callable[[str], None] = print):
        self.config = config
        self._announce = announce
        scenario = config.scenario
        self.core = EmulatorCore(scenario.sc, scenario.ca, config.seed)
        self.sides: dict[str, UdpEndpoint] = {
            side: UdpEndpoint(spec, partial(self.on_datagram, side))
            for side, spec in (("a", config.a), ("b", config.b))
        }
        self.log: McapLog | None = None
        self.errors_s: list[float] = []  #: actual - scheduled send time
        self.not_sent = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop = asyncio.Event()
        self._t_start = 0.0  #: loop time of the emulator's start (its clock's origin)
        self._timer: asyncio.TimerHandle | None = None
        self._timer_when: float | None = None
        self._info: LinkInfoRecord | None = None
        self._closed = False

    async def run(
        self, stop: asyncio.Event | None = None, *, handle_signals: bool = True
    ) -> LinkShell:
        """Open both sides, proxy until stopped, then close (see the class docstring)."""
        loop = self._loop = asyncio.get_running_loop()
        self._stop = stop or self._stop
        with stop_on_signals(loop, self._stop, handle_signals):
            self._t_start = loop.time()
            deadline: asyncio.TimerHandle | None = None
            try:
                await self.sides["a"].open()
                await self.sides["b"].open()
                self._start()
                if self.config.duration_s is not None:
                    deadline = loop.call_later(self.config.duration_s, self._stop.set)
                await self._stop.wait()
            finally:
                if deadline is not None:
                    deadline.cancel()
                self.close()
        return self

    def _start(self) -> None:
        cfg = self.config
        a, b = self.sides["a"], self.sides["b"]
        if cfg.log_path:
            self.log = McapLog(cfg.log_path)
        self._info = LinkInfoRecord(
            scenario=cfg.scenario.name,
            seed=cfg.seed,
            dt_s=cfg.scenario.dt_s,
            a=a.describe(),
            b=b.describe(),
            sc_completion=tuple(tuple(row) for row in self.core.completion("sc").tolist()),
            ca_completion=tuple(tuple(row) for row in self.core.completion("ca").tolist()),
            final=False,
            stats=None,
        )
        if self.log:
            self.log.write("/link/info", time.time_ns(), self._info)
        b_local = "{}:{}".format(*b.local_address)
        a_local = "{}:{}".format(*a.local_address)
        self._announce(
            f"sim-link: a={a.describe()} b={b.describe()} "
            f"a_local={a_local} b_local={b_local} scenario={cfg.scenario.name} seed={cfg.seed} "
            f"(a->b: links.sc, b->a: links.ca)"
        )

    def on_datagram(self, side: str, data: bytes, addr: Address, arrival: float) -> None:
        """A datagram from ``side``: its fate decided and logged, then sent or scheduled."""
        direction = DIRECTION_FROM_SIDE[side]
        other = self.sides["b" if side == "a" else "a"]
        # the delay counts from the kernel's arrival time, not from when we got to it
        now = arrival - self._t_start
        fate = self.core.offer(direction, data, now, has_peer=other.peer is not None)
        if self.log:
            now_ns = time.time_ns()
            record = DecisionRecord.of(fate, now_ns, self._t_start)
            self.log.write(f"/link/{direction}/decision", now_ns, record)
        if not fate.dropped:
            if fate.delay_s == 0.0:
                self._deliver()
            else:
                self._arm()

    def on_timer(self) -> None:
        """The delivery timer: send what is due, re-arm for the next."""
        self._timer = None
        self._timer_when = None
        self._deliver()

    def _deliver(self) -> None:
        assert self._loop is not None
        now = self._loop.time() - self._t_start
        for d in self.core.pop_due(now + LEAD_S):
            target = self.sides[DIRECTIONS[d.direction][1]]
            if target.send(d.datagram):
                if len(self.errors_s) < MAX_TIMING_ERRORS:
                    self.errors_s.append((self._loop.time() - self._t_start) - d.due_s)
            else:
                self.not_sent += 1
        self._arm()

    def _arm(self) -> None:
        assert self._loop is not None
        due = self.core.next_due_s()
        if due is None:
            return
        when = self._t_start + due - LEAD_S
        if self._timer_when is not None and self._timer_when <= when:
            return
        if self._timer is not None:
            self._timer.cancel()
        self._timer_when = when
        self._timer = self._loop.call_at(when, self.on_timer)

    def close(self) -> None:
        """Stop the timer, close both sides, finish the log (once)."""
        if self._closed:
            return
        self._closed = True
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        for side in self.sides.values():
            side.close()
        if self.log and self._info is not None:
            final = replace(self._info, final=True, stats=self.stats())
            self.log.write("/link/info", time.time_ns(), final)
            self.log.close()

    def stats(self) -> LinkRunStatsRecord:
        """What each direction did, what the sockets refused, how precise the sends were."""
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
