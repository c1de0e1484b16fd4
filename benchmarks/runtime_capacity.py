"""Ground-station runtime: per-sample cost, vehicles per process, and the floor beneath.

1. Floor: loopback UDP round trip (a tiny echo in a second process) and the cost of one
   MAVLink message: ``gcs.wire.protocol.MavlinkCodec`` encode and decode, and raw pymavlink
   ``pack`` and ``parse_buffer``, for the four messages of the loop.
2. Capacity: for each N in ``--vehicles``, one ``gcs run`` process with N ``--master``
   (MCAP log on, pinned to core 0 with ``taskset``) and N simulated vehicles
   (``sim_vehicle.vehicle_shell.VehicleShell`` runs in one host process, pinned to
   core 1) sending directly over loopback UDP (no link emulator), for ``--duration``
   seconds. From the station's ``/vK/timing`` records after ``--warmup`` seconds: the
   per-sample processing (packets in to command out), the tick timer's lateness, and the
   samples that missed their deadline: a skipped tick, or a command sent later than
   ``dt - tick_guard`` after the tick was due (it then reaches the vehicle after the sample
   it was stamped for).
   The station's CPU (its process and, with ``--workers``, the workers; from /proc) in the
   steady state (after the warm-up, before the end): the share of a core, and per tick
   run, in all threads and in the event loop's (the rest is the log writer thread's).
3. ``--compare-log N``: N vehicles with and without the MCAP log (from the summary line of
   ``gcs run``: median and p99 of the per-sample processing, skipped ticks).
4. ``--profile N``: N vehicles with the station's main thread under cProfile: own time by
   module, the top functions, and the parts of a vehicle's sample (µs per vehicle-sample,
   inflated by the profiler; ``station_cost.py`` times the core's parts without it).

Usage: ``python benchmarks/runtime_capacity.py --gains G.json [--scenario F]
[--vehicles 1 5 10 20 30 40] [--duration 12] [--compare-log 10] [--no-pin] [--quick]``
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import multiprocessing
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from common import SCENARIOS, machine, median, percentile, required_gains, table

from gcs.model.scenario import load_scenario

#: When the station's tick for sample s is due after the vehicle's instant s (StationConfig).
TICK_GUARD_MS = 2.5

# --------------------------------------------------------------------------- floor


def _echo_server(port_queue: Any, core: int | None) -> None:
    if core is not None:
        os.sched_setaffinity(0, {core})
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port_queue.put(sock.getsockname()[1])
    while True:
        data, addr = sock.recvfrom(2048)
        if data == b"stop":
            break
        sock.sendto(data, addr)
    sock.close()


def udp_round_trip(rounds: int, size: int, pin: bool) -> list[float]:
    """Round trips (µs) of ``size``-byte datagrams to an echo process on loopback."""
    ctx = multiprocessing.get_context("fork")
    ports: Any = ctx.Queue()
    server = ctx.Process(target=_echo_server, args=(ports, 1 if pin else None), daemon=True)
    server.start()
    try:
        port = ports.get(timeout=10)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(2.0)
        payload = bytes(size)
        out = []
        for i in range(rounds + 100):
            t0 = time.perf_counter_ns()
            sock.sendto(payload, ("127.0.0.1", port))
            sock.recvfrom(2048)
            if i >= 100:  # the first ones warm the caches and the scheduler up
                out.append((time.perf_counter_ns() - t0) / 1e3)
        sock.sendto(b"stop", ("127.0.0.1", port))
        sock.close()
        return out
    finally:
        server.join(5)
        if server.is_alive():
            server.kill()


def _per_call_us(fn: Callable[[], object], rounds: int) -> float:
    """Median over 5 batches of the time per call, µs."""
    batches = []
    for _ in range(5):
        t0 = time.perf_counter_ns()
        for _ in range(rounds):
            fn()
        batches.append((time.perf_counter_ns() - t0) / rounds / 1e3)
    return median(batches)


def codec_costs(scenario: Any, rounds: int) -> list[list[str]]:
    """Per-message µs: our codec's encode/decode and raw pymavlink pack/parse_buffer."""
    from pymavlink.dialects.v20 import common as mavlink2

    from gcs.wire import protocol

    full_scale = scenario.vehicle.input_full_scale
    dt = scenario.dt_s
    y = np.array([0.01, -0.2, 0.05, 0.3])
    messages = {
        "SET_ACTUATOR_CONTROL_TARGET (command)": protocol.build_command(
            1234, np.full((4, 2), 0.1), full_scale, dt
        ),
        "GIMBAL_DEVICE_ATTITUDE_STATUS (sensor)": protocol.build_status(1234, dt, y, "full", 0),
        "ACTUATOR_CONTROL_TARGET (echo)": protocol.build_echo(
            1234, 1, "fresh", np.array([0.1, -0.1]), full_scale, dt, (0, 1, 2, 1)
        ),
        "TIMESYNC": protocol.build_timesync_request(123456789),
    }
    rows = []
    for name, msg in messages.items():
        codec = protocol.MavlinkCodec(protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)
        receiver = protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID)
        frame = codec.encode(msg)
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=154)
        raw_rx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        raw_rx.robust_parsing = True
        enc = _per_call_us(partial(codec.encode, msg), rounds)
        dec = _per_call_us(partial(receiver.decode, frame), rounds)
        pack = _per_call_us(partial(msg.pack, mav), rounds)
        parse = _per_call_us(partial(raw_rx.parse_buffer, frame), rounds)
        rows.append(
            [name, str(len(frame)), f"{enc:.1f}", f"{dec:.1f}", f"{pack:.1f}", f"{parse:.1f}"]
        )
    return rows


# --------------------------------------------------------------------------- vehicles host


async def _vehicles(
    scenario_path: str, targets: list[str], duration_s: float, stagger: bool
) -> str:
    from gcs.shell.udp import parse_connection
    from sim_vehicle.vehicle_shell import VehicleShell, VehicleShellConfig

    scenario = load_scenario(scenario_path)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)

    async def one(i: int, target: str) -> Any:
        if stagger:  # spread the vehicles' sample instants over one sample period
            await asyncio.sleep(i * scenario.dt_s / len(targets))
        config = VehicleShellConfig(
            scenario,
            parse_connection(f"udpout:{target}", "--target"),
            seed=i,
            duration_s=duration_s,
        )
        shell = VehicleShell(config, announce=lambda _line: None)
        return await shell.run(stop, handle_signals=False)

    runs = await asyncio.gather(*(one(i, t) for i, t in enumerate(targets)))
    late = sorted(v for r in runs for v in getattr(r, "late_s", []))
    if not late:
        return "vehicles: no samples"
    return (
        f"vehicles: n={len(runs)} samples={len(late)} late_ms median="
        f"{1e3 * median(late):.3f} p99={1e3 * percentile(late, 0.99):.3f} "
        f"max={1e3 * late[-1]:.3f}"
    )


def vehicles_main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="runtime_capacity.py _vehicles")
    parser.add_argument("--scenario", required=True)
    parser.add_argument("--duration", type=float, required=True)
    parser.add_argument("--target", action="append", required=True, help="HOST:PORT")
    parser.add_argument("--stagger", action="store_true")
    args = parser.parse_args(argv)
    from sim_vehicle.cli import run_precise

    print(
        run_precise(_vehicles(args.scenario, args.target, args.duration, args.stagger)), flush=True
    )
    return 0


# --------------------------------------------------------------------------- one run


@dataclass
class RunResult:
    vehicles: int
    log: bool
    summary: str = ""
    vehicles_line: str = ""
    timing: list[dict[str, Any]] = field(default_factory=list)
    per_vehicle: list[dict[str, Any]] = field(default_factory=list)
    log_written: int = 0
    log_dropped: int = 0
    wall_s: float = 0.0
    log_path: str | None = None
    gcs_cpu_s: float = math.nan
    gcs_main_cpu_s: float = math.nan  #: of it, the event loop's thread
    gcs_wall_s: float = math.nan
    #: Steady-state CPU seconds per second of the station, all threads and main thread.
    steady_cpu: tuple[float, float] = (math.nan, math.nan)


class CpuWatch:
    """CPU seconds (user + system) of a running process, read from /proc every 0.2 s by a
    thread: :attr:`seconds` all its threads, :attr:`main_seconds` its main thread (the
    event loop; the rest is the log writer's), the last readings before it exited, and
    :attr:`readings` all of them (monotonic time, all threads, main thread)."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.seconds = math.nan
        self.main_seconds = math.nan
        self.readings: list[tuple[float, float, float]] = []
        self._child_total: dict[int, tuple[float, float]] = {}
        self._stop = threading.Event()
        self._tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _read(self, path: str) -> float | None:
        try:
            with open(path) as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            return None
        return (int(fields[11]) + int(fields[12])) / self._tick  # utime, stime

    def _children(self, pid: int) -> list[int]:
        try:
            with open(f"/proc/{pid}/task/{pid}/children") as fh:
                return [int(c) for c in fh.read().split()]
        except OSError:
            return []

    def _update(self) -> bool:
        """Read the process and its children (``--workers``: the workers are forked);
        False once the process is gone."""
        value = self._read(f"/proc/{self.pid}/stat")
        main = self._read(f"/proc/{self.pid}/task/{self.pid}/stat")
        if value is None or main is None:
            return False
        for child in self._children(self.pid):
            self._child_total[child] = (
                self._read(f"/proc/{child}/stat") or self._child_total.get(child, (0.0, 0.0))[0],
                self._read(f"/proc/{child}/task/{child}/stat")
                or self._child_total.get(child, (0.0, 0.0))[1],
            )
        value += sum(c[0] for c in self._child_total.values())
        main += sum(c[1] for c in self._child_total.values())
        self.seconds, self.main_seconds = value, main
        self.readings.append((time.monotonic(), value, main))
        return True

    def rate(self, start: float, end: float) -> tuple[float, float]:
        """CPU seconds per second (all threads, main thread) between two monotonic times:
        the steady state, without the start-up's imports and design checks."""
        inside = [r for r in self.readings if start <= r[0] <= end]
        if len(inside) < 2:
            return math.nan, math.nan
        (t0, a0, m0), (t1, a1, m1) = inside[0], inside[-1]
        return (a1 - a0) / (t1 - t0), (m1 - m0) / (t1 - t0)

    def _run(self) -> None:
        while not self._stop.wait(0.2):
            if not self._update():
                return

    def stop(self) -> None:
        self._update()
        self._stop.set()
        self._thread.join(1.0)


def _pinned(cmd: list[str], core: int, pin: bool) -> list[str]:
    return ["taskset", "-c", str(core), *cmd] if pin else cmd


def _stop(proc: subprocess.Popen[str], timeout_s: float) -> str:
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    return out or ""


_SUMMARY = re.compile(
    r"(v\d+): state=(\S+) ticks=(\d+) skipped=(\d+) .*?"
    r"proc_ms_median=(\S+) proc_ms_p99=(\S+);"
)


def run_capacity(
    scenario_path: str,
    gains: str,
    n: int,
    duration_s: float,
    log: bool,
    pin: bool,
    tmp: str,
    keep_log: bool = False,
    profile: str | None = None,
    stagger: bool = False,
    switch_interval_s: float | None = None,
    workers: int = 1,
    warmup_s: float = 2.0,
) -> RunResult:
    """One ``gcs run`` with ``n`` masters and ``n`` vehicles in one host process; the log
    is read and removed unless ``keep_log`` (then it is :attr:`RunResult.log_path`)."""
    from gcs.log.reader import read_log

    log_path = os.path.join(tmp, f"run-{n}-{int(log)}.mcap")
    cmd = [
        sys.executable,
        "-m",
        "gcs.cli.main",
        "run",
        "--scenario",
        scenario_path,
        "--gains",
        gains,
        "--headless",
        "--duration",
        f"{duration_s:g}",
    ]
    cmd += [a for _ in range(n) for a in ("--master", "udpin:127.0.0.1:0")]
    cmd += ["--workers", str(workers)]
    if log:
        cmd += ["--log", log_path]
    result = RunResult(n, log)
    t0 = time.monotonic()
    if switch_interval_s is not None:  # the interpreter's GIL switch interval, for a trial
        cmd[1:3] = [
            "-c",
            f"import sys; sys.setswitchinterval({switch_interval_s!r}); "
            "sys.argv[0] = 'gcs'; from gcs.cli.main import main; sys.exit(main())",
        ]
    if profile is not None:
        cmd[1:3] = ["-m", "cProfile", "-o", profile, "-m", "gcs.cli.main"]
    gcs = subprocess.Popen(
        _pinned(cmd, 0, pin),
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    started = time.monotonic()
    watch = CpuWatch(gcs.pid)
    helper: subprocess.Popen[str] | None = None
    try:
        assert gcs.stdout is not None
        ports: list[int] = []
        while len(ports) < n:
            line = gcs.stdout.readline()
            if not line:
                raise SystemExit(f"gcs run ended before announcing {n} masters")
            m = re.search(r"master=udpin:[\d.]+:(\d+)", line)
            if m:
                ports.append(int(m.group(1)))
        helper_cmd = [
            sys.executable,
            str(Path(__file__).resolve()),
            "_vehicles",
            "--scenario",
            scenario_path,
            "--duration",
            f"{duration_s:g}",
        ]
        helper_cmd += [a for p in ports for a in ("--target", f"127.0.0.1:{p}")]
        helper_cmd += ["--stagger"] if stagger else []
        helper = subprocess.Popen(_pinned(helper_cmd, 1, pin), stdout=subprocess.PIPE, text=True)
        # steady: the vehicles synced (the warm-up and a second more), before the end
        steady = (time.monotonic() + warmup_s + 1.0, started + duration_s - 0.5)
        rest = _stop(gcs, duration_s + 30)
        watch.stop()
        result.steady_cpu = watch.rate(*steady)
        result.gcs_cpu_s, result.gcs_wall_s = watch.seconds, time.monotonic() - started
        result.gcs_main_cpu_s = watch.main_seconds
        result.summary = next(
            (ln for ln in rest.splitlines() if ln.startswith("gcs run:") and "ticks=" in ln), ""
        )
    finally:
        if gcs.poll() is None:
            gcs.kill()
            gcs.wait()
        if helper is not None:
            if helper.poll() is None:
                helper.send_signal(signal.SIGINT)
            result.vehicles_line = _stop(helper, 15).strip()
    result.wall_s = time.monotonic() - t0
    for m in _SUMMARY.finditer(result.summary):
        result.per_vehicle.append(
            {
                "name": m.group(1),
                "state": m.group(2),
                "ticks": int(m.group(3)),
                "skipped": int(m.group(4)),
                "proc_median": float(m.group(5)) if m.group(5) != "-" else None,
                "proc_p99": float(m.group(6)) if m.group(6) != "-" else None,
            }
        )
    wm = re.search(r"written=(\d+) dropped=(\d+)", result.summary)
    if wm:
        result.log_written, result.log_dropped = int(wm.group(1)), int(wm.group(2))
    if log and os.path.exists(log_path):
        contents = read_log(log_path)
        for msg in contents.messages:
            if msg.topic.endswith("/timing"):
                rec = json.loads(msg.data)
                rec["vehicle"] = msg.topic.strip("/").split("/")[0]
                result.timing.append(rec)
        if keep_log:
            result.log_path = log_path
        else:
            os.remove(log_path)
    return result


def capacity_row(r: RunResult, dt_ms: float, warmup_s: float) -> list[str]:
    """Table row: per-sample processing, lateness, missed deadlines after the warm-up."""
    by_vehicle: dict[str, list[dict[str, Any]]] = {}
    for rec in r.timing:
        by_vehicle.setdefault(rec["vehicle"], []).append(rec)
    kept: list[dict[str, Any]] = []
    for recs in by_vehicle.values():
        start = min(x["due_s"] for x in recs) + warmup_s
        kept += [x for x in recs if x["due_s"] >= start]
    budget = dt_ms - TICK_GUARD_MS
    skipped = sum(int(x["skipped"]) for x in kept)
    late = sum(1 for x in kept if x["lateness_ms"] + x.get("tick_ms", x["processing_ms"]) > budget)
    samples = len(kept) + skipped
    proc = [x["processing_ms"] for x in kept]
    lateness = [x["lateness_ms"] for x in kept]
    missed = (skipped + late) / samples if samples else float("nan")
    synced = sum(1 for v in r.per_vehicle if v["ticks"] > 0)
    veh = re.search(r"p99=([\d.]+)", r.vehicles_line)
    cpu = 100 * r.gcs_cpu_s / r.gcs_wall_s if r.gcs_wall_s > 0 else math.nan
    steady, steady_main = r.steady_cpu
    # CPU seconds per second -> µs per tick run (a skipped tick costs nothing)
    ran = len(kept) / samples if samples else math.nan
    per_sample_us = 1e6 / (r.vehicles * 1e3 / dt_ms * ran)
    return [
        str(r.vehicles),
        f"{synced}/{r.vehicles}",
        str(samples),
        f"{cpu:.0f} %",
        f"{100 * steady:.0f} %",
        f"{steady * per_sample_us:.0f} ({steady_main * per_sample_us:.0f})",
        f"{median(proc):.2f}" if proc else "-",
        f"{percentile(proc, 0.99):.2f}" if proc else "-",
        f"{median(lateness):.2f}" if lateness else "-",
        f"{percentile(lateness, 0.99):.2f}" if lateness else "-",
        str(skipped),
        str(late),
        f"{100 * missed:.2f} %",
        str(r.log_dropped),
        veh.group(1) if veh else "-",
    ]


def _module(filename: str) -> str:
    path = Path(filename)
    for pkg in ("gcs", "sim_vehicle"):
        parts = path.parts
        if pkg in parts and "site-packages" not in parts:
            return "/".join(parts[len(parts) - 1 - parts[::-1].index(pkg) :])
    for lib in ("pymavlink", "numpy", "asyncio", "json", "mcap", "selectors", "threading", "queue"):
        if f"/{lib}/" in filename or path.stem == lib:
            return lib
    return "builtins / C calls" if filename.startswith("~") else "other"


#: Where the event loop waits for the next datagram or timer: asleep, not working.
IDLE_CALLS = (
    "<method 'poll' of 'select.epoll' objects>",
    "<built-in method select.select>",
    "<method 'select' of 'select.epoll' objects>",
)


#: The parts of a vehicle's sample in the station's event loop: (label, file the function is
#: in, its name); cumulative times, so an indented part is inside the one above it.
SAMPLE_PARTS = (
    ("datagrams in (all)", "gcs/shell/udp.py", "_on_readable"),
    ("  recvmsg", "~", "<method 'recvmsg' of '_socket.socket' objects>"),
    ("  MAVLink decode", "gcs/wire/protocol.py", "decode"),
    ("  station: take the message", "gcs/station/core.py", "on_message"),
    ("  re-arm the timer", "gcs/shell/runtime.py", "_arm"),
    ("timer (all)", "gcs/shell/runtime.py", "_on_timer"),
    ("  housekeeping (heartbeat, TIMESYNC)", "gcs/station/core.py", "poll"),
    ("  station tick (all)", "gcs/station/core.py", "tick"),
    ("    controller step", "gcs/control/remote.py", "step"),
    ("    sensor packets in", "gcs/station/core.py", "_take_sensor_packets"),
    ("    echoes in", "gcs/station/core.py", "_take_echo"),
    ("    link statistics: settle commands", "gcs/station/links.py", "settle"),
    ("    link statistics: assess (every 10th)", "gcs/station/core.py", "_assess"),
    ("    build the command", "gcs/wire/protocol.py", "build_command"),
    ("    log records built (.of)", "gcs/station/records.py", "of"),
    ("    supervisor events", "gcs/station/core.py", "_feed"),
    ("  send and log (all)", "gcs/shell/runtime.py", "_flush"),
    ("    MAVLink encode", "gcs/wire/protocol.py", "encode"),
    ("    sendto", "~", "<method 'sendto' of '_socket.socket' objects>"),
    ("    log queue (McapLog.write)", "gcs/log/writer.py", "write"),
    ("  timing record", "gcs/station/core.py", "record_timing"),
    ("codec counters (1 Hz)", "gcs/shell/runtime.py", "_log_codecs"),
)


def sample_breakdown(path: str, vehicle_samples: int) -> str:
    """µs per vehicle-sample of each part (cumulative, under cProfile: the profiler's own
    cost inflates the many small calls), and the share of the loop's busy time."""
    import pstats

    stats = pstats.Stats(path).stats  # type: ignore[attr-defined]

    def cumulative(file_end: str, name: str) -> float:
        return sum(
            row[3]
            for (f, _l, n), row in stats.items()
            if n == name and f.replace("\\", "/").endswith(file_end)
        )

    busy = cumulative("asyncio/base_events.py", "run_forever") - sum(
        row[2] for k, row in stats.items() if k[2] in IDLE_CALLS
    )
    rows = []
    for label, file_end, name in SAMPLE_PARTS:
        t = cumulative(file_end, name)
        rows.append([label, f"{1e6 * t / vehicle_samples:.1f}", f"{100 * t / busy:.0f} %"])
    rows.append(["busy loop (all)", f"{1e6 * busy / vehicle_samples:.1f}", "100 %"])
    return table(["part", "µs per vehicle-sample (profiled)", "share of busy"], rows)


def profile_table(path: str, top: int = 12) -> tuple[str, str]:
    """Own time by module and the top functions of the station's main thread (the event
    loop's waits left out)."""
    import pstats

    rows = {
        k: v
        for k, v in pstats.Stats(path).stats.items()  # type: ignore[attr-defined]
        if k[2] not in IDLE_CALLS
    }
    by_module: dict[str, float] = {}
    for (filename, _line, _name), row in rows.items():
        by_module[_module(filename)] = by_module.get(_module(filename), 0.0) + row[2]
    total = sum(by_module.values())
    modules = sorted(by_module.items(), key=lambda kv: -kv[1])
    mod_rows = [
        [m, f"{t:.2f}", f"{100 * t / total:.0f} %"] for m, t in modules if t / total >= 0.01
    ]
    funcs = sorted(rows.items(), key=lambda kv: -kv[1][2])[:top]
    fn_rows = [
        [
            f"{_module(f)}:{line} {name}",
            str(row[1]),
            f"{row[2]:.2f}",
            f"{100 * row[2] / total:.1f} %",
            f"{row[3]:.2f}",
        ]
        for (f, line, name), row in funcs
    ]
    return (
        table(["module", "own s", "share of busy time"], mod_rows),
        table(["function", "calls", "own s", "share", "cumulative s"], fn_rows),
    )


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["_vehicles"]:
        return vehicles_main(argv[1:])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(SCENARIOS / "device.toml"))
    parser.add_argument("--gains", default=None, help="gain schedule (default: designed, cached)")
    parser.add_argument("--vehicles", type=int, nargs="+", default=[1, 5, 10, 20, 30, 40])
    parser.add_argument("--duration", type=float, default=12.0, help="seconds per run")
    parser.add_argument(
        "--warmup", type=float, default=2.0, help="seconds after each vehicle's first tick left out"
    )
    parser.add_argument(
        "--compare-log",
        type=int,
        default=None,
        metavar="N",
        help="also N vehicles with and without the MCAP log",
    )
    parser.add_argument(
        "--profile",
        type=int,
        default=None,
        metavar="N",
        help="also run N vehicles with the station under cProfile (its main "
        "thread: the event loop; the log writer thread is not profiled)",
    )
    parser.add_argument("--no-floor", action="store_true", help="skip the UDP and codec floor")
    parser.add_argument("--udp-rounds", type=int, default=5000)
    parser.add_argument("--codec-rounds", type=int, default=2000)
    parser.add_argument(
        "--stagger",
        action="store_true",
        help="spread the vehicles' sample instants over a sample period "
        "(default: all in phase, the worst case)",
    )
    parser.add_argument(
        "--switch-interval",
        type=float,
        default=None,
        metavar="S",
        help="run the station with this GIL switch interval (trial)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="gcs run --workers (1: one process, as pinned to core 0; more: not pinned)",
    )
    parser.add_argument("--no-pin", action="store_true", help="do not pin with taskset")
    parser.add_argument("--quick", action="store_true", help="1 and 2 vehicles, 4 s, short floor")
    args = parser.parse_args(argv)
    if args.quick:
        args.vehicles, args.duration, args.warmup = [1, 2], 4.0, 1.0
        args.udp_rounds, args.codec_rounds = 500, 200
    pin = (
        not args.no_pin
        and args.workers == 1
        and shutil.which("taskset") is not None
        and (os.cpu_count() or 1) > 1
    )
    scenario = load_scenario(args.scenario)
    schedule, where = required_gains(scenario, args.scenario, args.gains)
    gains_path = args.gains
    tmp = tempfile.mkdtemp(prefix="gcs-capacity-")
    try:
        if gains_path is None:
            gains_path = os.path.join(tmp, "gains.json")
            schedule.save(gains_path)
        print(
            f"runtime capacity: {scenario.name} at {scenario.rate_hz:g} Hz, gains {where}, "
            f"{'gcs on core 0, vehicles on core 1' if pin else 'not pinned'}, vehicles "
            f"{'staggered over a sample' if args.stagger else 'in phase'}"
            + (
                ""
                if args.switch_interval is None
                else f", GIL switch interval {args.switch_interval * 1e3:g} ms"
            )
        )
        print(f"machine: {machine()}")
        print()
        if not args.no_floor:
            if pin:
                os.sched_setaffinity(0, {0})
            rtt = udp_round_trip(args.udp_rounds, 64, pin)
            print(
                f"loopback UDP round trip, 64-byte datagrams, {len(rtt)} rounds: median "
                f"{median(rtt):.1f} µs, p99 {percentile(rtt, 0.99):.1f} µs, "
                f"max {max(rtt):.0f} µs"
            )
            print(
                table(
                    [
                        "message",
                        "bytes",
                        "codec encode µs",
                        "codec decode µs",
                        "pymavlink pack µs",
                        "pymavlink parse_buffer µs",
                    ],
                    codec_costs(scenario, args.codec_rounds),
                )
            )
            if pin:
                os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
            print()
        rows = []
        for n in args.vehicles:
            r = run_capacity(
                args.scenario,
                gains_path,
                n,
                args.duration,
                True,
                pin,
                tmp,
                stagger=args.stagger,
                switch_interval_s=args.switch_interval,
                workers=args.workers,
                warmup_s=args.warmup,
            )
            row = capacity_row(r, scenario.dt_s * 1e3, args.warmup)
            rows.append(row)
            print(
                f"  {n} vehicles: missed {row[12]}, {row[5]} µs per tick run, "
                f"processing p99 {row[7]} ms ({r.wall_s:.0f} s)",
                flush=True,
            )
        print(
            table(
                [
                    "vehicles",
                    "synced",
                    "samples",
                    "gcs CPU (one core)",
                    "gcs CPU steady",
                    "CPU µs per tick run (event loop)",
                    "processing median ms",
                    "processing p99 ms",
                    "lateness median ms",
                    "lateness p99 ms",
                    "skipped ticks",
                    "late commands",
                    "missed deadline",
                    "log dropped",
                    "vehicle host lateness p99 ms",
                ],
                rows,
            )
        )
        print(
            f"deadline: command out within dt - tick guard = "
            f"{scenario.dt_s * 1e3 - TICK_GUARD_MS:g} ms of the tick's due time, no skipped "
            f"tick; first {args.warmup:g} s of each vehicle left out"
        )
        if args.compare_log:
            print()
            rows = []
            for log in (True, False):
                r = run_capacity(
                    args.scenario,
                    gains_path,
                    args.compare_log,
                    args.duration,
                    log,
                    pin,
                    tmp,
                    stagger=args.stagger,
                    switch_interval_s=args.switch_interval,
                )
                med = [v["proc_median"] for v in r.per_vehicle if v["proc_median"] is not None]
                p99 = [v["proc_p99"] for v in r.per_vehicle if v["proc_p99"] is not None]
                ticks = sum(v["ticks"] for v in r.per_vehicle)
                skipped = sum(v["skipped"] for v in r.per_vehicle)
                rows.append(
                    [
                        str(args.compare_log),
                        "on" if log else "off",
                        f"{median(med):.3f}" if med else "-",
                        f"{max(p99):.3f}" if p99 else "-",
                        f"{skipped} / {ticks + skipped}",
                        str(r.log_written) if log else "-",
                    ]
                )
            print(
                table(
                    [
                        "vehicles",
                        "MCAP log",
                        "processing median ms (median of vehicles)",
                        "processing p99 ms (worst vehicle)",
                        "skipped ticks",
                        "records written",
                    ],
                    rows,
                )
            )
        if args.profile:
            print()
            prof = os.path.join(tmp, "gcs.prof")
            r = run_capacity(
                args.scenario,
                gains_path,
                args.profile,
                args.duration,
                True,
                pin,
                tmp,
                profile=prof,
                stagger=args.stagger,
            )
            if os.path.exists(prof):
                modules, functions = profile_table(prof)
                print(
                    f"gcs run with {args.profile} vehicles under cProfile (main thread, "
                    f"{r.gcs_wall_s:.0f} s):"
                )
                print(modules)
                print()
                print(functions)
                samples = sum(v["ticks"] + v["skipped"] for v in r.per_vehicle)
                print()
                print(sample_breakdown(prof, max(1, samples)))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
