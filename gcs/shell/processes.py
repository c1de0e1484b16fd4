"""Child processes, and the loopback chain of ``gcs demo`` made of them.

:class:`ChildProcess` starts a program with its output read line by line on threads, waits
for the line it prints once it is ready, and stops it with SIGINT: every program of the
product takes SIGINT as the clean stop (logs finished, a closing summary line), and is
killed only when it does not stop in time.

:func:`run_loopback` runs the demo's chain on one machine: ``sim-link`` with both sides
listening on ports the system chooses, ``sim-vehicle`` sending to the link's vehicle side,
``gcs run`` sending to its ground-station side; it forwards what the ground station prints,
stops the three after the run (or on Ctrl-C), and gives back the closing lines.
"""

from __future__ import annotations

import collections
import contextlib
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from gcs.errors import UsageError

#: Lines of a child's standard error kept for the message when it fails.
STDERR_LINES = 20
LINK_READY = r"^sim-link: a=udpin:([\d.]+):(\d+) b=udpin:([\d.]+):(\d+)"
VEHICLE_READY = r"^sim-vehicle: out="


class ChildProcess:
    """A started program; with ``capture``, its output is collected (else it inherits the
    terminal: the ground station's live screen)."""

    def __init__(self, name: str, argv: Sequence[str], capture: bool = True) -> None:
        self.name = name
        self.capture = capture
        #: Lines of standard output taken so far (by :meth:`next_line` and after a stop).
        self.seen: list[str] = []
        self._lines: queue.Queue[str] = queue.Queue()
        self._stderr: collections.deque[str] = collections.deque(maxlen=STDERR_LINES)
        self._readers: list[threading.Thread] = []
        pipe = subprocess.PIPE if capture else None
        self.proc = subprocess.Popen(
            list(argv),
            stdout=pipe,
            stderr=pipe,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        if capture:
            assert self.proc.stdout is not None and self.proc.stderr is not None
            self._read(self.proc.stdout, self._lines.put)
            # read as it comes: a full stderr pipe would block the child
            self._read(self.proc.stderr, self._stderr.append)

    def _read(self, stream: IO[str], sink: Callable[[str], None]) -> None:
        def read() -> None:
            for line in stream:
                sink(line.rstrip("\n"))

        thread = threading.Thread(target=read, name=f"{self.name} reader", daemon=True)
        thread.start()
        self._readers.append(thread)

    @property
    def running(self) -> bool:
        """It has not ended yet."""
        return self.proc.poll() is None

    @property
    def returncode(self) -> int | None:
        """Its exit status (negative: the signal that ended it), None while it runs."""
        return self.proc.poll()

    def _output_done(self) -> bool:
        return not any(t.is_alive() for t in self._readers) and self._lines.empty()

    def next_line(self, timeout_s: float) -> str | None:
        """The next line of standard output, or None when none came within ``timeout_s``."""
        try:
            line = self._lines.get(timeout=timeout_s)
        except queue.Empty:
            return None
        self.seen.append(line)
        return line

    def lines_until(self, deadline_s: float, poll_s: float = 0.1) -> Iterator[str]:
        """Its lines as they come, until it has ended and said everything, or until the
        monotonic clock reaches ``deadline_s``."""
        while time.monotonic() < deadline_s:
            if not self.capture:
                if not self.running:
                    return
                time.sleep(poll_s)
                continue
            line = self.next_line(poll_s)
            if line is not None:
                yield line
            elif not self.running and self._output_done():
                return

    def wait_for(self, pattern: str, timeout_s: float = 20.0) -> re.Match[str]:
        """The first line matching ``pattern``; a UsageError saying what the program said
        when it ends or keeps silent first."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        for line in self.lines_until(deadline, poll_s=0.05):
            m = regex.search(line)
            if m:
                return m
        raise UsageError(f"{self.name} did not start: {self.tail()}")

    def tail(self) -> str:
        """The last thing it said: its last line of standard error, else of output."""
        if not self.running:
            for thread in self._readers:
                thread.join(timeout=1.0)
        said = [*self._stderr] or self.seen
        return said[-1] if said else "no output"

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGINT, then a kill when it has not ended after ``timeout_s``; its exit status."""
        if self.running:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for thread in self._readers:
            thread.join(timeout=2.0)
        while True:
            try:
                self.seen.append(self._lines.get_nowait())
            except queue.Empty:
                break
        return self.proc.returncode


# --------------------------------------------------------------------------- the demo's chain


def _entry_point(module: str, function: str) -> tuple[str, ...]:
    # the interpreter running this one, whether or not its console scripts are installed
    return (
        sys.executable,
        "-c",
        f"import sys; from {module} import {function}; sys.exit({function}())",
    )


@dataclass(frozen=True)
class Programs:
    """How each program of the chain is started (arguments follow)."""

    link: tuple[str, ...] = _entry_point("sim_vehicle.cli", "link_main")
    vehicle: tuple[str, ...] = _entry_point("sim_vehicle.cli", "vehicle_main")
    station: tuple[str, ...] = (sys.executable, "-m", "gcs.cli.main", "run")


@dataclass(frozen=True)
class LoopbackPlan:
    """One run of the chain."""

    scenario_path: str
    gains_path: str
    duration_s: float
    seed: int = 0
    #: False: the ground station shows its live screen on this terminal.
    headless: bool = True
    #: The ground station's MCAP log; the vehicle's and the link's are written beside it.
    log_path: str | None = None
    signing_key_path: str | None = None
    controller: str = "ftc"  #: ``gcs run --controller``
    bank_path: str | None = None  #: ``gcs run --bank`` (the active controller's schedules)
    exact_sensors: bool = False  #: ``sim-vehicle --exact-sensors``
    #: More options of ``gcs run`` (``--out``, ``--foxglove``).
    station_args: tuple[str, ...] = ()

    def _beside_log(self, what: str) -> str | None:
        if self.log_path is None:
            return None
        return f"{Path(self.log_path).with_suffix('')}.{what}.mcap"

    @property
    def vehicle_log(self) -> str | None:
        """The vehicle's log of its true state (beside the ground station's)."""
        return self._beside_log("vehicle")

    @property
    def link_log(self) -> str | None:
        """The link emulator's log of its decisions (beside the ground station's)."""
        return self._beside_log("link")


@dataclass(frozen=True)
class LoopbackResult:
    """How the chain ended."""

    #: None: the ground station never started.
    station_returncode: int | None
    interrupted: bool
    #: The closing summary lines of the link emulator and the vehicle.
    closing_lines: tuple[str, ...]


def run_loopback(
    plan: LoopbackPlan,
    say: Callable[[str], None],
    forward: Callable[[str], None],
    programs: Programs | None = None,
    start_timeout_s: float = 20.0,
    stop_margin_s: float = 30.0,
) -> LoopbackResult:
    """Run the chain for ``plan.duration_s``; ``say`` tells what happens, ``forward`` gets
    every line the ground station prints (headless). A program that does not start is a
    UsageError with what it said; Ctrl-C stops the chain cleanly."""
    programs = programs or Programs()
    signing = [] if plan.signing_key_path is None else ["--signing-key-file", plan.signing_key_path]
    link_log = [] if plan.link_log is None else ["--log", plan.link_log]
    vehicle_log = [] if plan.vehicle_log is None else ["--log", plan.vehicle_log]
    common = ["--scenario", plan.scenario_path]
    children: list[ChildProcess] = []
    station: ChildProcess | None = None
    interrupted = False
    try:
        link = ChildProcess(
            "sim-link",
            [
                *programs.link,
                *common,
                "--a",
                "udpin:127.0.0.1:0",
                "--b",
                "udpin:127.0.0.1:0",
                "--seed",
                str(plan.seed),
                *link_log,
            ],
        )
        children.append(link)
        m = link.wait_for(LINK_READY, start_timeout_s)
        a_port, b_port = m.group(2), m.group(4)
        vehicle = ChildProcess(
            "sim-vehicle",
            [
                *programs.vehicle,
                *common,
                "--out",
                f"udpout:127.0.0.1:{a_port}",
                "--seed",
                str(plan.seed),
                *vehicle_log,
                *signing,
                *(["--exact-sensors"] if plan.exact_sensors else []),
            ],
        )
        children.append(vehicle)
        vehicle.wait_for(VEHICLE_READY, start_timeout_s)
        say(
            f"running {Path(plan.scenario_path).name} for {plan.duration_s:g} s: sim-vehicle -> "
            f"sim-link (a={a_port}, b={b_port}) -> gcs run"
        )
        station = ChildProcess(
            "gcs run",
            [
                *programs.station,
                *common,
                "--gains",
                plan.gains_path,
                "--master",
                f"udpout:127.0.0.1:{b_port}",
                "--duration",
                str(plan.duration_s),
                *(["--controller", plan.controller] if plan.controller != "ftc" else []),
                *(["--bank", plan.bank_path] if plan.bank_path else []),
                *(["--log", plan.log_path] if plan.log_path else []),
                *(["--headless"] if plan.headless else []),
                *signing,
                *plan.station_args,
            ],
            capture=plan.headless,
        )
        children.append(station)
        for line in station.lines_until(time.monotonic() + plan.duration_s + stop_margin_s):
            forward(line)
        if station.running:
            say("ground station did not stop in time; stopping it")
        elif station.returncode != 0 and plan.headless:
            say(f"ground station failed: {station.tail()}")
    except KeyboardInterrupt:
        interrupted = True
    finally:
        for child in reversed(children):
            with contextlib.suppress(KeyboardInterrupt):
                child.stop()
    # past its start-up line, the last line a program prints is its closing summary
    closing = tuple(c.seen[-1] for c in children if c is not station and len(c.seen) > 1)
    return LoopbackResult(None if station is None else station.returncode, interrupted, closing)
