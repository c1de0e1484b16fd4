"""A fleet per ground station: the vehicles of one ``gcs run`` shared out to worker processes.

One Python process serves about ten vehicles at 100 Hz on a core (docs/benchmarks.md,
"Runtime capacity"); a fleet needs every core. ``gcs run --workers N`` starts N worker
processes (forked), each a :class:`gcs.shell.runtime.StationRuntime` over a contiguous
share of the ``--master`` connections with its own sockets, timers and log writer:
vehicles ``v1 .. vK`` in the first, ``vK+1 ..`` in the next, named as one process would
name them. This process only gathers:

- what the workers announce (the masters they bound), printed in vehicle order;
- their snapshots, a few times a second, into one :class:`StationSnapshot` for the screen
  (the fleet panel, :mod:`gcs.ui.fleet`), when there is a screen;
- their summaries, into one closing line;
- their logs: each worker writes its own part (``RUN.w1.mcap``, ...), merged into the
  ``--log`` file when the run ends (:mod:`gcs.log.merge`) and then removed. Sending the
  records here instead would put pickling on every worker's 100 Hz path and one writer
  thread in this process for all of them (40 vehicles make 28,000 records a second); a
  part per worker costs nothing across processes, and a run that is killed leaves the
  parts, each readable as a killed run's log is.

SIGINT and SIGTERM (and q on the screen) stop every worker cleanly; each finishes its log.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from gcs.control.bank import ScheduleBank
from gcs.control.factory import ControllerKind, make_controllers
from gcs.control.gains import GainSchedule
from gcs.log.merge import merge_logs
from gcs.model.scenario import Scenario
from gcs.shell.runtime import DISPLAY_HZ, RunSummary, RuntimeOptions, run_station
from gcs.shell.udp import ConnectionSpec
from gcs.station.snapshot import StationSnapshot
from gcs.ui.tui import LiveView
from gcs.units import NS_PER_S

#: How often a worker sends its snapshot when there is a screen.
PUBLISH_HZ = 4.0


@dataclass(frozen=True)
class WorkerSpec:
    """What one worker serves."""

    index: int  #: 1-based
    first_vehicle: int
    masters: tuple[ConnectionSpec, ...]
    log_path: str | None


def shares(masters: Sequence[ConnectionSpec], workers: int) -> list[WorkerSpec]:
    """Contiguous shares of the masters, as even as they can be, one per worker."""
    workers = max(1, min(workers, len(masters)))
    base, extra = divmod(len(masters), workers)
    out, start = [], 0
    for w in range(workers):
        count = base + (1 if w < extra else 0)
        out.append(WorkerSpec(w + 1, start + 1, tuple(masters[start : start + count]), None))
        start += count
    return out


def part_path(log_path: str, index: int) -> str:
    """The log part of worker ``index``: ``run.mcap`` -> ``run.w1.mcap``."""
    path = Path(log_path)
    return str(path.with_name(f"{path.stem}.w{index}{path.suffix or '.mcap'}"))


def _worker(
    spec: WorkerSpec,
    scenario: Scenario,
    kind: ControllerKind,
    schedule: GainSchedule | None,
    bank: ScheduleBank | None,
    options: RuntimeOptions,
    publish: bool,
    out: Any,
) -> None:
    import asyncio

    made = make_controllers(kind, scenario, schedule, len(spec.masters), bank)

    def announce(line: str) -> None:
        out.put(("announce", spec.index, line))

    def snapshot(snap: StationSnapshot) -> None:
        with contextlib.suppress(queue.Full):
            out.put_nowait(("snapshot", spec.index, snap))

    worker_options = replace(
        options,
        log_path=spec.log_path,
        display=False,
        first_vehicle=spec.first_vehicle,
        on_snapshot=snapshot if publish else None,
        publish_hz=PUBLISH_HZ,
    )
    try:
        summary = asyncio.run(
            run_station(scenario, made.controllers, spec.masters, worker_options, announce=announce)
        )
        out.put(("summary", spec.index, summary))
    except BaseException as exc:
        out.put(("failed", spec.index, f"{type(exc).__name__}: {exc}"))
        raise


class Fleet:
    """Runs the workers and gathers them (see the module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        kind: ControllerKind,
        schedule: GainSchedule | None,
        masters: Sequence[ConnectionSpec],
        options: RuntimeOptions,
        workers: int,
        bank: ScheduleBank | None = None,
        announce: Callable[[str], None] = print,
    ) -> None:
        self.scenario = scenario
        self.options = options
        self.announce = announce
        specs = shares(masters, workers)
        if options.log_path:
            specs = [replace(s, log_path=part_path(options.log_path, s.index)) for s in specs]
        self.specs = specs
        self._kind, self._schedule, self._bank = kind, schedule, bank
        self._stop = False
        self._snapshots: dict[int, StationSnapshot] = {}
        self._latest: StationSnapshot | None = None

    def stop(self) -> None:
        self._stop = True

    def run(self) -> RunSummary:
        ctx = multiprocessing.get_context("fork")
        out: Any = ctx.Queue(maxsize=1000)
        publish = self.options.display
        procs = [
            ctx.Process(
                target=_worker,
                args=(
                    spec,
                    self.scenario,
                    self._kind,
                    self._schedule,
                    self._bank,
                    self.options,
                    publish,
                    out,
                ),
                name=f"gcs-worker-{spec.index}",
            )
            for spec in self.specs
        ]
        start = time.monotonic()
        for p in procs:
            p.start()
        saved = {
            sig: signal.signal(sig, lambda *_: self.stop())
            for sig in (signal.SIGINT, signal.SIGTERM)
        }
        view = None
        if self.options.display:
            view = LiveView(lambda: self._latest, on_quit=self.stop, rate_hz=DISPLAY_HZ)
            view.start()
        summaries: dict[int, RunSummary] = {}
        failures: list[str] = []
        announced: dict[int, list[str]] = {s.index: [] for s in self.specs}
        printed = {s.index: 0 for s in self.specs}
        signalled = False
        try:
            while len(summaries) + len(failures) < len(procs):
                if self._stop and not signalled:
                    signalled = True
                    for p in procs:
                        if p.is_alive() and p.pid is not None:
                            os.kill(p.pid, signal.SIGTERM)
                try:
                    kind, index, payload = out.get(timeout=0.1)
                except queue.Empty:
                    if not any(p.is_alive() for p in procs):
                        break
                    continue
                if kind == "announce":
                    announced[index].append(payload)
                    self._announce_in_order(announced, printed)
                elif kind == "snapshot":
                    self._snapshots[index] = payload
                    self._latest = self._merged()
                elif kind == "summary":
                    summaries[index] = payload
                else:
                    failures.append(f"worker {index}: {payload}")
        finally:
            if view is not None:
                view.stop()
            for sig, handler in saved.items():
                signal.signal(sig, handler)
            for p in procs:
                p.join(10)
                if p.is_alive():
                    p.kill()
                    p.join()
        summary = self._summary(summaries, time.monotonic() - start)
        if failures:
            summary.log_error = "; ".join(failures)
        return summary

    def _announce_in_order(self, announced: dict[int, list[str]], printed: dict[int, int]) -> None:
        for spec in self.specs:
            lines = announced[spec.index]
            while printed[spec.index] < len(lines):
                self.announce(lines[printed[spec.index]])
                printed[spec.index] += 1
            if printed[spec.index] < len(spec.masters):
                return  # the next worker's lines wait for this one's

    def _merged(self) -> StationSnapshot:
        snaps = [self._snapshots[i] for i in sorted(self._snapshots)]
        first = snaps[0]
        return StationSnapshot(
            now_s=time.monotonic_ns() / NS_PER_S,
            scenario=first.scenario,
            rate_hz=first.rate_hz,
            vehicles=tuple(v for s in snaps for v in s.vehicles),
            log_path=self.options.log_path,
            log_dropped=sum(s.log_dropped for s in snaps),
            messages=tuple(m for s in snaps for m in s.messages),
        )

    def _summary(self, summaries: dict[int, RunSummary], duration_s: float) -> RunSummary:
        out = RunSummary(duration_s=duration_s, log_path=self.options.log_path)
        for i in sorted(summaries):
            part = summaries[i]
            out.vehicles += part.vehicles
            out.log_written += part.log_written
            out.log_dropped += part.log_dropped
            if part.log_error:
                out.log_error = part.log_error
        if self.options.log_path:
            parts = [s.log_path for s in self.specs if s.log_path and os.path.exists(s.log_path)]
            metadata = {
                "scenario": self.scenario.name,
                "fingerprint": self.scenario.fingerprint,
                "controller": self.options.kind,
                "workers": str(len(self.specs)),
                **self.options.metadata,
            }
            try:
                out.log_written = merge_logs(parts, self.options.log_path, metadata)
            except OSError as exc:
                out.log_error = f"merging the worker logs: {exc} (the parts are kept)"
            else:
                for p in parts:
                    os.remove(p)
        return out


def run_fleet(
    scenario: Scenario,
    kind: ControllerKind,
    schedule: GainSchedule | None,
    masters: Sequence[ConnectionSpec],
    options: RuntimeOptions,
    workers: int,
    bank: ScheduleBank | None = None,
    announce: Callable[[str], None] = print,
) -> RunSummary:
    """Serve every vehicle on ``workers`` processes until stopped; one summary for all
    (``bank``: the schedules ``active`` controllers switch among)."""
    return Fleet(scenario, kind, schedule, masters, options, workers, bank, announce).run()
