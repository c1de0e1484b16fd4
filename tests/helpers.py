"""Shared test helpers: link simulators, process management, fakes and small schedules."""

from __future__ import annotations

import heapq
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

import numpy as np

from gcs.model.actuator import AgeSelector, ApplyMode
from gcs.model.linkmodel import LinkConfig, LinkModel
from gcs.station.timing import TickTiming

#: The project's root (scenarios/, tests/data/ and the packages are below it).
PROJECT_ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class EchoRecord:
    """What the vehicle applied at ``sample`` (as the echo reports it)."""

    sample: int
    age: int | None
    fresh: bool
    stamp: int | None


def simulate_command_link(
    config: LinkConfig, n_samples: int, seed: int, n_ages: int = 4, timeout_samples: int = 20
) -> tuple[list[EchoRecord], dict[int, int | None]]:
    """Commands over a C/A link model into an :class:`AgeSelector`, one per sample.

    The command stamped ``s + 1`` is sent at the tick for sample ``s`` (3 ms after it); with
    delay mode ``d`` it is usable from sample ``s + 1 + d`` on. Returns the echoes (one per
    sample) and the ground truth: stamp -> delay mode (None when dropped).
    """
    model = LinkModel(config, seed)
    selector = AgeSelector(2, n_ages, timeout_samples)
    dt = config.dt_s
    in_flight: list[tuple[int, int]] = []  # (usable sample, stamp)
    truth: dict[int, int | None] = {}
    echoes: list[EchoRecord] = []
    for t in range(n_samples):
        # the tick for sample t - 1 sent stamp t (before the vehicle applies at t)
        if t >= 1:
            stamp = t
            decision = model.decide((t - 1) * dt + 0.003)
            truth[stamp] = None if decision.dropped else decision.mode
            if not decision.dropped:
                heapq.heappush(in_flight, (stamp + decision.mode, stamp))
        while in_flight and in_flight[0][0] <= t:
            _, stamp = heapq.heappop(in_flight)
            selector.receive(stamp, np.zeros((n_ages, 2)) + stamp)
        applied = selector.apply(t)
        echoes.append(EchoRecord(t, applied.age, applied.mode is ApplyMode.FRESH, applied.stamp))
    return echoes, truth


def simulate_sensor_link(
    config: LinkConfig, n_samples: int, seed: int
) -> tuple[list[tuple[int, int]], dict[int, int | None]]:
    """Sensor packets over an S/C link model: ``(stamp, delay)`` in arrival order (with
    duplicates) and the ground truth stamp -> delay mode (None when dropped)."""
    model = LinkModel(config, seed)
    arrivals: list[tuple[int, int, int]] = []  # (arrival sample, seq, stamp)
    truth: dict[int, int | None] = {}
    seq = 0
    for k in range(n_samples):
        decision = model.decide(k * config.dt_s)
        truth[k] = None if decision.dropped else decision.mode
        if decision.dropped:
            continue
        copies = 2 if decision.duplicate else 1
        for _ in range(copies):
            arrivals.append((k + decision.mode, seq, k))
            seq += 1
    arrivals.sort()
    return [(stamp, at - stamp) for at, _, stamp in arrivals], truth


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


def port_of(connection: str) -> int:
    """The port of ``udpin:HOST:PORT``."""
    return int(connection.rsplit(":", 1)[1])


# --------------------------------------------------------------------------- virtual loop
# A ground-station core wired to a small simulated vehicle and two link models on a virtual
# clock (no sockets, no sleeping): used by the station tests and the loop benchmark.

NS = 1_000_000_000


class FakeController:
    """The documented controller interface with a trivial law (zero torque, a counter)."""

    def __init__(
        self, n_states: int = 4, n_ages: int = 4, n_inputs: int = 2, gain_for: object = None
    ) -> None:
        from types import SimpleNamespace

        self.n_ages = n_ages
        self.n_inputs = n_inputs
        self.measurements: list[tuple[int, np.ndarray]] = []
        self.echoes: list[tuple[int, int | None, np.ndarray | None]] = []
        self.steps: list[tuple[int, float]] = []
        self.state = SimpleNamespace(
            estimate=np.zeros(n_states), sc_age=None, fused_stamp=None, innovation_rad=None
        )
        self.resets = 0
        self._gain_for = gain_for

    def reset(self) -> None:
        self.resets += 1

    def on_measurement(self, stamp_sample: int, y: np.ndarray) -> None:
        self.measurements.append((stamp_sample, np.asarray(y, dtype=float)))
        if self.state.fused_stamp is None or stamp_sample > self.state.fused_stamp:
            self.state.fused_stamp = stamp_sample

    def on_echo(self, sample: int, age: int | None, u: np.ndarray | None) -> None:
        self.echoes.append((sample, age, None if u is None else np.asarray(u, dtype=float)))

    def step(self, sample: int, reference_rad: float) -> object:
        from types import SimpleNamespace

        self.steps.append((sample, reference_rad))
        if self.state.fused_stamp is not None:
            self.state.sc_age = sample - self.state.fused_stamp
        gains = tuple(range(self.n_ages))
        if callable(self._gain_for):
            gains = self._gain_for(sample)
        return SimpleNamespace(
            stamp=sample + 1, u_by_age=np.zeros((self.n_ages, self.n_inputs)), gain_modes=gains
        )


@dataclass
class VirtualResult:
    station: object
    sc_truth: dict[int, int | None]  # stamp -> delay mode (None: dropped)
    ca_truth: dict[int, int | None]  # command stamp -> delay mode (None: dropped)
    applied: list[tuple[int, int | None, str]]  # (sample, age, mode) at the vehicle
    records: list[tuple[str, int, dict]]
    sent: list[object]


def run_virtual(
    scenario: object,
    controller: object,
    duration_s: float,
    *,
    seed: int = 0,
    offset_ns: int = 123_456_789,
    processing_ns: int = 200_000,
    station_config: object = None,
    log: object = None,
    echo_history: int = 4,
    receipts: bool = False,
) -> VirtualResult:
    """Run one :class:`gcs.station.core.Station` against a simulated vehicle on a virtual clock.

    Local clock = vehicle clock - ``offset_ns``. Packets cross the link models with their
    whole-sample delays plus ``processing_ns``. ``log`` (a McapLog) receives the records.
    Each echo carries the ages of the ``echo_history`` samples before it in controls[4..].
    With ``receipts`` the vehicle also reports the command stamps it received (``CMD_RX``).
    """
    from gcs.model.physics import GimbalPhysics
    from gcs.station.core import Station
    from gcs.wire import protocol

    sc = scenario  # type: ignore[assignment]
    dt_ns = round(sc.dt_s * NS)  # type: ignore[attr-defined]
    station = Station(sc, controller, station_config, now_ns=0)  # type: ignore[arg-type]
    physics = GimbalPhysics(
        sc.plant,
        sc.faults,  # type: ignore[attr-defined]
        input_limit=np.asarray(sc.vehicle.input_full_scale),
    )  # type: ignore[attr-defined]
    full_scale = tuple(sc.vehicle.input_full_scale)  # type: ignore[attr-defined]
    timeout = max(1, round(sc.vehicle.command_timeout_s / sc.dt_s))  # type: ignore[attr-defined]
    selector = AgeSelector(sc.plant.n_inputs, protocol.N_AGES, timeout)  # type: ignore[attr-defined]
    sc_link = LinkModel(sc.sc, seed)  # type: ignore[attr-defined]
    ca_link = LinkModel(sc.ca, seed + 1)  # type: ignore[attr-defined]
    gcs_codec = protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID)
    veh_codec = protocol.MavlinkCodec(protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)
    heap: list[tuple[int, int, str, bytes]] = []  # (local time, seq, where, datagram)
    seq = [0]
    sc_truth: dict[int, int | None] = {}
    ca_truth: dict[int, int | None] = {}
    applied: list[tuple[int, int | None, str]] = []
    records: list[tuple[str, int, dict]] = []
    sent: list[object] = []
    received_stamps: set[int] = set()

    def push(at: int, where: str, data: bytes) -> None:
        seq[0] += 1
        heapq.heappush(heap, (at, seq[0], where, data))

    def to_gcs(local_ns: int, msg: object, stamp: int | None = None) -> None:
        d = sc_link.decide((local_ns + offset_ns) / NS)
        if stamp is not None:
            sc_truth[stamp] = None if d.dropped else d.mode
        if d.dropped:
            return
        data = veh_codec.encode(msg)  # type: ignore[arg-type]
        at = local_ns + d.mode * dt_ns + processing_ns
        push(at, "gcs", data)
        if d.duplicate:
            push(at + 1, "gcs", data)

    def to_vehicle(local_ns: int, msg: object) -> None:
        d = ca_link.decide((local_ns + offset_ns) / NS)
        if msg.get_msgId() == protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET:  # type: ignore[attr-defined]
            ca_truth[protocol.usec_to_sample(msg.time_usec, sc.dt_s)] = (  # type: ignore[attr-defined]
                None if d.dropped else d.mode
            )
        if d.dropped:
            return
        push(local_ns + d.mode * dt_ns + processing_ns, "vehicle", gcs_codec.encode(msg))  # type: ignore[arg-type]

    def flush(now: int) -> None:
        out, rec = station.drain()
        for m in out:
            sent.append(m)
            to_vehicle(now, m)
        records.extend(rec)
        if log is not None:
            for topic, t, data in rec:
                log.write(topic, t, data)  # type: ignore[attr-defined]

    n_samples = round(duration_s / sc.dt_s)  # type: ignore[attr-defined]
    # vehicle sample k at local time k*dt - offset; first sample at local 0 or later
    k0 = -(-offset_ns // dt_ns) if offset_ns > 0 else 0
    k0 = max(k0, 0)
    first_local = k0 * dt_ns - offset_ns
    for k in range(k0, k0 + n_samples):
        push(k * dt_ns - offset_ns, "sample", k.to_bytes(8, "little"))
    poll_every = 20_000_000
    for p in range(0, n_samples * dt_ns // poll_every + 1):
        push(first_local + p * poll_every, "poll", b"")
    next_tick: int | None = None
    end = first_local + n_samples * dt_ns
    physics.sample = k0
    while heap:
        # a tick due before the next event runs first (it may send packets due earlier)
        if next_tick is not None:
            due = station.tick_due_ns(next_tick)
            if due is not None and due <= heap[0][0]:
                station.tick(next_tick, due)
                station.record_timing(TickTiming(next_tick, due, due, due + 100_000))
                flush(due)
                next_tick += 1
                continue
        at, _, where, data = heapq.heappop(heap)
        if at > end:
            break
        if where == "sample":
            k = int.from_bytes(data, "little")
            y = physics.measure()
            a = selector.apply(k)
            age = a.age if a.mode.value != "safe" else None
            applied.append((k, age, a.mode.value))
            faults = sc.faults.at(k * sc.dt_s)  # type: ignore[attr-defined]
            flags = protocol.failure_flags_for(faults.theta, faults.omega, a.mode.value == "safe")
            to_gcs(at, protocol.build_status(k, sc.dt_s, y, sc.sensor_set, flags), stamp=k)  # type: ignore[attr-defined]
            history = [
                (b_age if b_mode == "fresh" else protocol.HELD if b_mode == "hold" else None)
                for _, b_age, b_mode in reversed(applied[-1 - echo_history : -1])
            ]
            echo = protocol.build_echo(
                k,
                age,
                a.mode.value,
                a.u,
                full_scale,
                sc.dt_s,  # type: ignore[attr-defined]
                history,
            )
            to_gcs(at, echo)
            if receipts and k % protocol.RECEIPTS_EVERY == 0:
                settled = sum(1 for t in received_stamps if t <= k - protocol.N_AGES)
                to_gcs(at, protocol.build_receipts(k, sc.dt_s, settled))  # type: ignore[attr-defined]
            physics.step(a.u)
        elif where == "vehicle":
            for m in veh_codec.decode(data):
                mid = m.get_msgId()
                if mid == protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
                    cmd = protocol.parse_command(m, full_scale, sc.dt_s)  # type: ignore[attr-defined]
                    if cmd is not None:
                        if physics.sample - cmd.stamp < protocol.N_AGES:
                            received_stamps.add(cmd.stamp)
                        selector.receive(cmd.stamp, cmd.u_by_age)
                elif mid == protocol.MSG_ID_TIMESYNC and int(m.tc1) == 0:
                    to_gcs(at, protocol.build_timesync_reply(m, at + offset_ns))
        elif where == "gcs":
            for m in gcs_codec.decode(data):
                station.on_message(m, at, "127.0.0.1:1")
            flush(at)
        elif where == "poll":
            station.poll(at)
            flush(at)
            if next_tick is None and station.synced:
                s = station.sample_at(at)
                next_tick = None if s is None else s + 1
    return VirtualResult(station, sc_truth, ca_truth, applied, records, sent)


# --------------------------------------------------------------------------- ground station
# ``gcs run`` needs a designed gain schedule; link measurements do not. This runs the same
# runtime (sockets, timers, log) with the zero-torque FakeController in its own process.


def fake_gcs_main(argv: Sequence[str]) -> int:
    """``python -c 'from tests.helpers import fake_gcs_main; ...' --scenario F --master M
    [--master ...] [--log L] [--duration S]``"""
    import argparse
    import asyncio

    from gcs.model.scenario import load_scenario
    from gcs.shell.runtime import RuntimeOptions, parse_master, run_station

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
            [FakeController() for _ in masters],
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

    contents = read_log(path)
    validators = {
        name: jsonschema.Draft202012Validator(json.loads(data))
        for name, data in contents.schemas.items()
    }
    for m in contents.messages:
        validators[m.schema_name].validate(json.loads(m.data))
    return len(contents.messages)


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


# --------------------------------------------------------------------------- station + vehicle
# The ground-station core and the vehicle core (sim_vehicle.vehicle) on one virtual clock,
# through two link models (the scenario's, blackouts included): for failsafe, restart and
# clock-jump tests that need the vehicle's own behaviour (safe state, clock) exactly.


@dataclass
class StationVehicleRun:
    """What :func:`run_station_vehicle` saw: the station, every log record, the vehicle's
    truth per sample with its local time, and the local times of the vehicle's boots."""

    station: Any
    records: list[tuple[str, int, dict[str, Any]]]
    truth: list[tuple[int, Any]]  # (local ns, TruthSample)
    boots_ns: list[int]
    commands_received: list[tuple[int, int]]  # (local ns, stamp) of each command received

    def transitions(self) -> list[tuple[float, str, str, str]]:
        """(at_s, source, target, reason) of every supervisor transition."""
        return [
            (d["at_s"], d["source"], d["target"], d["reason"])
            for t, _, d in self.records
            if t.endswith("/supervisor/events") and d["kind"] == "transition"
        ]

    def notices(self, kind: str) -> list[tuple[float, str]]:
        return [
            (d["at_s"], d["reason"])
            for t, _, d in self.records
            if t.endswith("/supervisor/events") and d["kind"] == kind
        ]

    def topic(self, suffix: str) -> list[tuple[int, dict[str, Any]]]:
        return [(t_ns, d) for t, t_ns, d in self.records if t.endswith("/" + suffix)]


def run_station_vehicle(
    scenario: Any,
    controller: Any,
    duration_s: float,
    *,
    seed: int = 0,
    boot_ns: int = 50_000_000,
    processing_ns: int = 200_000,
    failsafe: str = "zero",
    clock_jumps: Sequence[Any] = (),
    restart_at_s: float | None = None,
    restart_gap_s: float = 1.0,
    gcs_stop_s: float | None = None,
    poll_ns: int = 20_000_000,
    station_config: Any = None,
) -> StationVehicleRun:
    """One :class:`gcs.station.core.Station` and one :class:`sim_vehicle.vehicle.VehicleCore` on
    a virtual clock (local ns from 0), run for ``duration_s``.

    The vehicle boots at ``boot_ns``; packets cross ``scenario.sc`` / ``scenario.ca`` link
    models (link time = time since the first boot) with whole-sample delays plus
    ``processing_ns``. ``restart_at_s`` (local time) kills the vehicle and boots a new one
    ``restart_gap_s`` later (its clock from 0 again, its state at rest); ``gcs_stop_s``
    stops the ground station (no ticks, polls or replies from then on). The station's ticks
    follow the runtime: due at ``tick_due_ns``, only while ``station.synced``.
    """
    from gcs.station.core import Station
    from gcs.wire import protocol
    from sim_vehicle.vehicle import VehicleCore

    sc = scenario
    dt_ns = round(sc.dt_s * NS)
    station = Station(sc, controller, station_config, now_ns=0)
    sc_link = LinkModel(sc.sc, seed)
    ca_link = LinkModel(sc.ca, seed + 1)
    gcs_codec = protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID)
    veh_codec = protocol.MavlinkCodec(protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)
    heap: list[tuple[int, int, str, Any]] = []
    seq = [0]
    end_ns = round(duration_s * NS)
    first_boot = boot_ns
    run = StationVehicleRun(station, [], [], [boot_ns], [])
    vehicle: list[Any] = [VehicleCore(sc, failsafe=failsafe, clock_jumps=tuple(clock_jumps))]
    alive = [True]
    gcs_alive = [True]

    def push(at: int, kind: str, payload: Any) -> None:
        seq[0] += 1
        heapq.heappush(heap, (at, seq[0], kind, payload))

    def link_s(local_ns: int) -> float:
        return max(0.0, (local_ns - first_boot) / NS)

    def to_gcs(local_ns: int, msg: Any) -> None:
        d = sc_link.decide(link_s(local_ns))
        if not d.dropped:
            data = veh_codec.encode(msg)
            push(local_ns + d.mode * dt_ns + processing_ns, "gcs", data)
            if d.duplicate:
                push(local_ns + d.mode * dt_ns + processing_ns + 1, "gcs", data)

    def to_vehicle(local_ns: int, msg: Any) -> None:
        d = ca_link.decide(link_s(local_ns))
        if not d.dropped:
            push(local_ns + d.mode * dt_ns + processing_ns, "vehicle", gcs_codec.encode(msg))

    def flush(now: int) -> None:
        out, rec = station.drain()
        run.records.extend(rec)
        for m in out:
            to_vehicle(now, m)

    push(boot_ns, "sample", 0)
    for p in range(0, end_ns // poll_ns + 1):
        push(p * poll_ns, "poll", None)
    if restart_at_s is not None:
        push(round(restart_at_s * NS), "kill", None)
        push(round((restart_at_s + restart_gap_s) * NS), "boot", None)
    if gcs_stop_s is not None:
        push(round(gcs_stop_s * NS), "gcs_stop", None)
    next_tick: int | None = None
    while heap:
        if next_tick is not None and gcs_alive[0]:
            due = station.tick_due_ns(next_tick)
            if not station.synced or due is None:
                next_tick = None
            elif due <= heap[0][0]:
                current = station.sample_at(due)
                sample = next_tick if current is None or current <= next_tick else current
                due = station.tick_due_ns(sample) or due
                station.tick(sample, due)
                station.record_timing(TickTiming(sample, due, due, due + 100_000))
                flush(due)
                next_tick = sample + 1
                continue
        at, _, kind, payload = heapq.heappop(heap)
        if at > end_ns:
            break
        core = vehicle[0]
        if kind == "sample":
            if not alive[0] or payload != core.next_sample:
                continue  # a sample of a vehicle that was killed
            out = core.tick(payload)
            run.truth.append((at, out.truth))
            for m in out.messages:
                to_gcs(at, m)
            push(run.boots_ns[-1] + (payload + 1) * dt_ns, "sample", payload + 1)
        elif kind == "vehicle":
            if not alive[0]:
                continue
            now_s = max(0.0, (at - run.boots_ns[-1]) / NS)
            for m in veh_codec.decode(payload):
                if m.get_msgId() == protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
                    run.commands_received.append((at, int(m.time_usec) // round(dt_ns / 1000)))
                for reply in core.on_message(m, now_s):
                    to_gcs(at, reply)
        elif kind == "gcs":
            if not gcs_alive[0]:
                continue
            for m in gcs_codec.decode(payload):
                station.on_message(m, at, "127.0.0.1:1")
            flush(at)
        elif kind == "poll":
            if not gcs_alive[0]:
                continue
            station.poll(at)
            flush(at)
        elif kind == "kill":
            alive[0] = False
        elif kind == "boot":
            alive[0] = True
            vehicle[0] = VehicleCore(sc, failsafe=failsafe)
            run.boots_ns.append(at)
            push(at, "sample", 0)
        elif kind == "gcs_stop":
            gcs_alive[0] = False
            next_tick = None
        if next_tick is None and gcs_alive[0] and station.synced:
            s = station.sample_at(at)
            next_tick = None if s is None else s + 1
    return run
