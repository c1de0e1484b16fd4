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
from typing import Any

import numpy as np

from gcs.actuator import AgeSelector, ApplyMode
from gcs.linkmodel import LinkConfig, LinkModel


@dataclass(frozen=True)
class EchoRecord:
    """What the vehicle applied at ``sample`` (as the echo reports it)."""

    sample: int
    age: int | None
    fresh: bool
    stamp: int | None


def simulate_command_link(config: LinkConfig, n_samples: int, seed: int,
                          n_ages: int = 4, timeout_samples: int = 20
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
        echoes.append(EchoRecord(t, applied.age, applied.mode is ApplyMode.FRESH,
                                 applied.stamp))
    return echoes, truth


def simulate_sensor_link(config: LinkConfig, n_samples: int, seed: int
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
        raise AssertionError(f"no line matching {pattern!r} within {timeout_s} s; "
                             f"seen: {self.seen!r}; exit: {self.proc.poll()}")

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
        return self.proc.stderr.read() if self.proc.stderr and self.proc.poll() is not None \
            else ""


def start_process(args: Sequence[str], env: dict[str, str] | None = None,
                  cwd: str | None = None) -> ManagedProcess:
    """Start ``args`` with stdout/stderr piped and a thread reading stdout lines."""
    full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    proc = subprocess.Popen(list(args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=full_env, cwd=cwd)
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
    p = start_process([venv_script("sim-vehicle"), "--scenario", scenario, "--out", out,
                       *extra])
    m = p.wait_for_line(r"^sim-vehicle: out=(\S+)")
    return p, m.group(1)


def start_sim_link(scenario: str, a: str, b: str, *extra: str
                   ) -> tuple[ManagedProcess, str, str]:
    """Start ``sim-link``; returns it and the a and b connections it announced."""
    p = start_process([venv_script("sim-link"), "--scenario", scenario, "--a", a, "--b", b,
                       *extra])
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

    def __init__(self, n_states: int = 4, n_ages: int = 4, n_inputs: int = 2,
                 gain_for: object = None) -> None:
        from types import SimpleNamespace
        self.n_ages = n_ages
        self.n_inputs = n_inputs
        self.measurements: list[tuple[int, np.ndarray]] = []
        self.echoes: list[tuple[int, int | None, np.ndarray | None]] = []
        self.steps: list[tuple[int, float]] = []
        self.state = SimpleNamespace(estimate=np.zeros(n_states), sc_age=None,
                                     fused_stamp=None)
        self._gain_for = gain_for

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
        return SimpleNamespace(stamp=sample + 1, u_by_age=np.zeros((self.n_ages, self.n_inputs)),
                               gain_modes=gains)


@dataclass
class VirtualResult:
    station: object
    sc_truth: dict[int, int | None]  # stamp -> delay mode (None: dropped)
    ca_truth: dict[int, int | None]  # command stamp -> delay mode (None: dropped)
    applied: list[tuple[int, int | None, str]]  # (sample, age, mode) at the vehicle
    records: list[tuple[str, int, dict]]
    sent: list[object]


def run_virtual(scenario: object, controller: object, duration_s: float, *, seed: int = 0,
                offset_ns: int = 123_456_789, processing_ns: int = 200_000,
                station_config: object = None, log: object = None,
                echo_history: int = 4) -> VirtualResult:
    """Run one :class:`gcs.station.Station` against a simulated vehicle on a virtual clock.

    Local clock = vehicle clock - ``offset_ns``. Packets cross the link models with their
    whole-sample delays plus ``processing_ns``. ``log`` (a McapLog) receives the records.
    Each echo carries the ages of the ``echo_history`` samples before it in controls[4..].
    """
    from gcs import protocol
    from gcs.physics import GimbalPhysics
    from gcs.station import Station

    sc = scenario  # type: ignore[assignment]
    dt_ns = round(sc.dt_s * NS)  # type: ignore[attr-defined]
    station = Station(sc, controller, station_config, now_ns=0)  # type: ignore[arg-type]
    physics = GimbalPhysics(sc.plant, sc.faults,  # type: ignore[attr-defined]
                            input_limit=np.asarray(sc.vehicle.input_full_scale))  # type: ignore[attr-defined]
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
                None if d.dropped else d.mode)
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
                station.record_timing(next_tick, due, due, due + 100_000)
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
            history = [(b_age if b_mode == "fresh" else protocol.HELD if b_mode == "hold"
                        else None) for _, b_age, b_mode in reversed(applied[-1 - echo_history:-1])]
            echo = protocol.build_echo(k, age, a.mode.value, a.u, full_scale, sc.dt_s,  # type: ignore[attr-defined]
                                       history)
            to_gcs(at, echo)
            physics.step(a.u)
        elif where == "vehicle":
            for m in veh_codec.decode(data):
                mid = m.get_msgId()
                if mid == protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
                    cmd = protocol.parse_command(m, full_scale, sc.dt_s)  # type: ignore[attr-defined]
                    if cmd is not None:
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

    from gcs.runtime import parse_master, run_station
    from gcs.scenario import load_scenario

    p = argparse.ArgumentParser()
    p.add_argument("--scenario", required=True)
    p.add_argument("--master", action="append", required=True)
    p.add_argument("--log")
    p.add_argument("--duration", type=float)
    args = p.parse_args(list(argv))
    scenario = load_scenario(args.scenario)
    masters = [parse_master(m) for m in args.master]
    summary = asyncio.run(run_station(
        scenario, [FakeController() for _ in masters], masters, log_path=args.log,
        duration_s=args.duration, kind="fake", announce=lambda s: print(s, flush=True)))
    print(summary.line(), flush=True)
    return 0


def start_gcs(args: Sequence[str], fake: bool = False) -> tuple[ManagedProcess, list[str]]:
    """Start ``gcs run ARGS`` (or the fake-controller runtime); returns it and the masters it
    announced (``udpin:HOST:PORT`` with the ports bound), one per ``--master``."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if fake:
        cmd = [sys.executable, "-c", "import sys; from tests.helpers import fake_gcs_main; "
               "sys.exit(fake_gcs_main(sys.argv[1:]))", *args]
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

    from gcs.mcaplog import read_log

    contents = read_log(path)
    validators = {name: jsonschema.Draft202012Validator(json.loads(data))
                  for name, data in contents.schemas.items()}
    for m in contents.messages:
        validators[m.schema_name].validate(json.loads(m.data))
    return len(contents.messages)


def lqr_schedule(scenario_path: str, lag: int | None = None) -> tuple[Any, Any]:
    """``(scenario, schedule)`` with the nominal LQR schedule (no LMIs): for fast tests."""
    from gcs.design import nominal_schedule
    from gcs.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    if lag is None:
        lag = scenario.sc.settings.tau_max
    return scenario, nominal_schedule(scenario, lag=lag)
