"""Shared test helpers: real processes (start, stop, their output), log checks and small
schedules. The virtual-clock harness is :mod:`tests.harness`."""

from __future__ import annotations

import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: The project's root (scenarios/, tests/data/ and the packages are below it).
PROJECT_ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- processes


@dataclass
class ManagedProcess:
    """A child process whose stdout lines are collected by a reader thread."""

    proc: subprocess.Popen[str]
    lines: queue.Queue[str] = field(default_factory=queue.Queue)
    seen: list[str] = field(default_factory=list)

    def wait_for_line(self, pattern: str, timeout_s: float = 10.0) -> re.Match[str]:
        """The first stdout line (seen or coming) matching ``pattern``; fails on timeout."""
        regex = re.compile(pattern)
        for line in self.seen:
            m = regex.search(line)
            if m:
                return m
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.05)
            except queue.Empty:
                if self.proc.poll() is not None and self.lines.empty():
                    break
                continue
            self.seen.append(line)
            m = regex.search(line)
            if m:
                return m
        raise AssertionError(
            f"no line matching {pattern!r} within {timeout_s} s; "
            f"seen: {self.seen!r}; exit: {self.proc.poll()}"
        )

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 10.0) -> int:
        """Signal the process, wait for it (kill it on timeout); returns its exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.drain()
        return int(self.proc.returncode)

    def drain(self, timeout_s: float = 2.0) -> list[str]:
        """Collect what the reader thread still has (after the process ended)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                self.seen.append(self.lines.get(timeout=0.05))
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
        return self.seen

    def stderr(self) -> str:
        return self.proc.stderr.read() if self.proc.stderr and self.proc.poll() is not None else ""


def start_process(
    args: Sequence[str], env: dict[str, str] | None = None, cwd: str | None = None
) -> ManagedProcess:
    """Start ``args`` with stdout/stderr piped and a thread reading stdout lines."""
    full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    proc = subprocess.Popen(
        list(args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=full_env, cwd=cwd
    )
    managed = ManagedProcess(proc)

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            managed.lines.put(line.rstrip("\n"))

    threading.Thread(target=read, daemon=True).start()
    return managed


def venv_script(name: str) -> str:
    """Path of a console script installed beside the running interpreter."""
    return os.path.join(os.path.dirname(sys.executable), name)


def start_sim_vehicle(scenario: str, out: str, *extra: str) -> tuple[ManagedProcess, str]:
    """Start ``sim-vehicle``; returns it and the connection it announced (port bound)."""
    p = start_process([venv_script("sim-vehicle"), "--scenario", scenario, "--out", out, *extra])
    m = p.wait_for_line(r"^sim-vehicle: out=(\S+)")
    return p, m.group(1)


def start_sim_link(scenario: str, a: str, b: str, *extra: str) -> tuple[ManagedProcess, str, str]:
    """Start ``sim-link``; returns it and the a and b connections it announced."""
    p = start_process([venv_script("sim-link"), "--scenario", scenario, "--a", a, "--b", b, *extra])
    m = p.wait_for_line(r"^sim-link: a=(\S+) b=(\S+)")
    return p, m.group(1), m.group(2)


def free_udp_port() -> int:
    """A loopback port the OS chose, for a program that must be told one on its command
    line (MAVProxy's ``udpin``)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def designed_gains(scenario_path: str | os.PathLike[str]) -> Path:
    """The scenario's designed gains, cached as ``gcs demo`` caches them (designed the first
    time on a new machine); fails the test when the design certifies nothing."""
    import pytest

    from gcs.design.cache import gains_for
    from gcs.model.scenario import load_scenario

    gains, reason = gains_for(load_scenario(scenario_path))
    if gains is None:
        pytest.fail(f"{scenario_path} has no designed gains: {reason}")
    return gains


def port_of(connection: str) -> int:
    """The port of ``udpin:HOST:PORT``."""
    return int(connection.rsplit(":", 1)[1])


# --------------------------------------------------------------------------- ground station
# ``gcs run`` needs a designed gain schedule; link measurements do not. This runs the same
# runtime (sockets, timers, log) with the zero-torque stand-in controller in its own process.


def fake_gcs_main(argv: Sequence[str]) -> int:
    """``python -c 'from tests.helpers import fake_gcs_main; ...' --scenario F --master M
    [--master ...] [--log L] [--duration S]``"""
    import argparse
    import asyncio

    from gcs.model.scenario import load_scenario
    from gcs.shell.runtime import RuntimeOptions, parse_master, run_station
    from tests.standin import StandInController

    p = argparse.ArgumentParser()
    p.add_argument("--scenario", required=True)
    p.add_argument("--master", action="append", required=True)
    p.add_argument("--log")
    p.add_argument("--duration", type=float)
    args = p.parse_args(list(argv))
    scenario = load_scenario(args.scenario)
    masters = [parse_master(m) for m in args.master]
    summary = asyncio.run(
        run_station(
            scenario,
            [StandInController() for _ in masters],
            masters,
            RuntimeOptions(log_path=args.log, duration_s=args.duration, kind="fake"),
            announce=lambda s: print(s, flush=True),
        )
    )
    print(summary.line(), flush=True)
    return 0


def start_gcs(args: Sequence[str], fake: bool = False) -> tuple[ManagedProcess, list[str]]:
    """Start ``gcs run ARGS`` (or the fake-controller runtime); returns it and the masters it
    announced (``udpin:HOST:PORT`` with the ports bound), one per ``--master``."""
    root = str(PROJECT_ROOT)
    if fake:
        cmd = [
            sys.executable,
            "-c",
            "import sys; from tests.helpers import fake_gcs_main; "
            "sys.exit(fake_gcs_main(sys.argv[1:]))",
            *args,
        ]
    else:
        cmd = [venv_script("gcs"), "run", "--headless", *args]
    p = start_process(cmd, cwd=root)
    n = sum(1 for a in args if a == "--master")
    masters = []
    for i in range(n):
        m = p.wait_for_line(rf"^gcs run: v{i + 1} master=(\S+)", timeout_s=20.0)
        masters.append(m.group(1))
    return p, masters


def assert_log_matches_schemas(path: str | os.PathLike[str]) -> int:
    """Every record of an MCAP log validates against its channel's jsonschema; returns count."""
    import json

    import jsonschema

    from gcs.log.reader import read_log

    contents = read_log(os.fspath(path))
    validators = {
        name: jsonschema.Draft202012Validator(json.loads(data))
        for name, data in contents.schemas.items()
    }
    for m in contents.messages:
        validators[m.schema_name].validate(json.loads(m.data))
    return len(contents.messages)


def without_script(scenario: Any) -> Any:
    """``scenario`` with its links' timelines and blackouts removed: the links as designed."""
    from dataclasses import replace

    return replace(
        scenario,
        sc=replace(scenario.sc, timeline=(), blackouts=()),
        ca=replace(scenario.ca, timeline=(), blackouts=()),
    )


def lqr_schedule(scenario_path: str, lag: int | None = None) -> tuple[Any, Any]:
    """``(scenario, schedule)`` with the nominal LQR schedule (no LMIs): for fast tests."""
    from gcs.design.designer import nominal_schedule
    from gcs.model.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    if lag is None:
        lag = scenario.sc.settings.tau_max
    return scenario, nominal_schedule(scenario, lag=lag)


# --------------------------------------------------------------------------- one whole loop
# Vehicle, emulator and ground station as processes, every exit status and stream kept, for
# tests that check a run end to end (nothing crashed, the logs have it all).


@dataclass(frozen=True)
class ProcessResult:
    """How one process of a run ended: exit status, stdout lines and stderr."""

    name: str
    returncode: int
    stdout: tuple[str, ...]
    stderr: str


@dataclass(frozen=True)
class LoopRun:
    """The logs and process results of :func:`run_loop`."""

    gcs_log: str
    link_log: str
    vehicle_log: str
    results: tuple[ProcessResult, ...]

    def result(self, name: str) -> ProcessResult:
        return next(r for r in self.results if r.name == name)


def run_loop(
    workdir: str | os.PathLike[str],
    gcs_scenario: str,
    link_scenario: str,
    duration_s: float,
    *,
    gains: str | None = None,
    seed: int = 1,
    vehicle_scenario: str | None = None,
    vehicle_args: Sequence[str] = (),
) -> LoopRun:
    """``gcs run`` (with ``gains``; else the zero-torque runtime) serving one ``sim-vehicle``
    through one ``sim-link``, all on loopback with OS-chosen ports, for ``duration_s`` of
    vehicle time (however long the processes take to start on a busy machine).

    The emulator and the vehicle read ``link_scenario`` (the vehicle ``vehicle_scenario``
    when given); ``vehicle_args`` are more options of ``sim-vehicle``. Once the vehicle has
    ended (``--duration``) the ground station and the emulator are stopped with SIGINT;
    every process is stopped (killed on timeout) whatever happens.
    """
    import contextlib

    work = os.fspath(workdir)
    os.makedirs(work, exist_ok=True)
    gcs_log = os.path.join(work, "gcs.mcap")
    link_log = os.path.join(work, "link.mcap")
    vehicle_log = os.path.join(work, "vehicle.mcap")
    procs: list[tuple[str, ManagedProcess]] = []
    try:
        extra = ("--gains", gains) if gains is not None else ()
        gcs, bound = start_gcs(
            ["--scenario", gcs_scenario, "--master", "udpin:127.0.0.1:0", "--log", gcs_log, *extra],
            fake=gains is None,
        )
        procs.append(("gcs", gcs))
        link, a, _ = start_sim_link(
            link_scenario,
            "udpin:127.0.0.1:0",
            f"udpout:127.0.0.1:{port_of(bound[0])}",
            "--seed",
            str(seed),
            "--log",
            link_log,
        )
        procs.append(("sim-link", link))
        vehicle, _ = start_sim_vehicle(
            vehicle_scenario or link_scenario,
            f"udpout:127.0.0.1:{port_of(a)}",
            "--log",
            vehicle_log,
            "--duration",
            str(duration_s),
            *vehicle_args,
        )
        procs.append(("sim-vehicle", vehicle))
        with contextlib.suppress(subprocess.TimeoutExpired):  # stopped below either way
            vehicle.proc.wait(duration_s + 60)
    finally:
        results = {}
        # the vehicle first (it ends the run), then the ground station, then the emulator
        order = {"sim-vehicle": 0, "gcs": 1, "sim-link": 2}
        for name, p in sorted(procs, key=lambda item: order[item[0]]):
            code = p.stop()
            results[name] = ProcessResult(name, code, tuple(p.seen), p.stderr())
    return LoopRun(gcs_log, link_log, vehicle_log, tuple(results[name] for name, _ in procs))


def records(path: str, topic: str) -> list[dict[str, Any]]:
    """The JSON records of one topic of an MCAP log, in log order."""
    import json

    from gcs.log.reader import read_log

    return [json.loads(m.data) for m in read_log(path).messages if m.topic == topic]


@dataclass(frozen=True)
class Transition:
    """A supervisor transition of a ground station's log."""

    at_s: float  #: vehicle time
    source: str
    target: str
    reason: str


def supervisor_transitions(
    gcs_log: str, duration_s: float, dt_s: float
) -> tuple[list[Transition], float]:
    """The supervisor's transitions in vehicle time, up to the last sample the ground station
    ticked for (once the vehicle has ended it hears nothing: not part of the run), and that
    last sample's time."""
    import statistics

    from gcs.station.core import StationConfig

    ticks = records(gcs_log, "/v1/timing")
    guard_s = StationConfig().tick_guard_ms / 1e3
    # vehicle seconds minus the ground station's clock, from the ticks' due times
    offset = statistics.median(t["tick_sample"] * dt_s + guard_s - t["due_s"] for t in ticks)
    last_tick_s = min(duration_s, max(t["tick_sample"] for t in ticks) * dt_s)
    transitions = [
        Transition(r["at_s"] + offset, r["source"], r["target"], r["reason"])
        for r in records(gcs_log, "/v1/supervisor/events")
        if r["kind"] == "transition"
    ]
    return [t for t in transitions if t.at_s <= last_tick_s], last_tick_s


def crash_signs(result: ProcessResult) -> list[str]:
    """What says a process did not end cleanly: exit status, a traceback on stderr, errors
    counted in its closing summary line (``handler_errors=N``, ``log_error=...``)."""
    signs = []
    if result.returncode != 0:
        signs.append(f"{result.name}: exit status {result.returncode}")
    if "Traceback" in result.stderr:
        signs.append(f"{result.name}: traceback on stderr: {result.stderr[-2000:]}")
    for line in result.stdout:
        for m in re.finditer(r"\b(\w*errors?)=(\S+)", line):
            if m.group(2).rstrip(";") not in ("0", "-"):
                signs.append(f"{result.name}: {m.group(0)} in {line!r}")
    return signs
