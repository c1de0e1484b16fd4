"""The ground station's cost per vehicle-sample, part by part, without sockets or profiler.

The station core and its codec run against the simulated vehicle on one virtual clock
(``tests.harness.VirtualLoop``: the scenario's lossy links, the designed controller, the
MCAP log on, as ``gcs run`` has them) for ``--duration`` seconds of vehicle time, as fast
as the machine goes. The station's parts are wrapped, each adding its time (inclusive:
an indented part is inside the one above) over the ticks the station ran; the vehicle's
side is not counted. ``--repeat`` runs, and each part's smallest total is kept (another
job sharing the core only ever adds to a part). The log writer thread's CPU is measured
apart (process CPU minus this thread's).

What this leaves out is the shell's: the event loop, the sockets, the timers; the
difference to ``runtime_capacity.py``'s CPU per vehicle-sample is that.

Usage: ``python benchmarks/station_cost.py [--gains G.json] [--duration 20] [--repeat 3]``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the virtual loop lives with the tests

from common import SCENARIOS, machine, required_gains, table  # noqa: E402

from gcs.control.factory import make_controllers  # noqa: E402
from gcs.log.writer import McapLog  # noqa: E402
from gcs.model.scenario import load_scenario  # noqa: E402
from gcs.station import core, links, records  # noqa: E402
from gcs.wire import protocol  # noqa: E402
from tests.harness import Setup, VirtualLoop  # noqa: E402

#: (label, object, attribute): the parts timed, in the order of the table.
PartSpec = tuple[str, Any, str]


def _parts(loop: VirtualLoop) -> list[PartSpec]:
    station_codec = loop.station_codec
    return [
        ("MAVLink decode (station's codec)", station_codec, "decode"),
        ("station: take the messages", core.Station, "on_message"),
        ("timer: housekeeping and the tick", core.Station, "handle_timer"),
        ("  tick", core.Station, "tick"),
        ("    sensor packets in", core.Station, "_take_sensor_packets"),
        ("    echoes in", core.Station, "_take_echo"),
        ("    link statistics: settle commands", links.LinkMonitor, "settle"),
        ("    controller step", loop.station.controller, "step"),
        ("    build the command", protocol, "build_command"),
        ("    link statistics: assess (every 10th sample)", core.Station, "_assess"),
        ("    supervisor events", core.Station, "_feed"),
        ("    log records: sensor", records.SensorRecord, "of"),
        ("    log records: echo", records.EchoRecord, "of"),
        ("    log records: command", records.CommandRecord, "of"),
        ("    log records: estimator", records.EstimatorRecord, "of"),
        ("timing record", core.Station, "record_timing"),
        ("MAVLink encode (station's codec)", station_codec, "encode"),
        ("log queue (McapLog.write)", McapLog, "write"),
    ]


def _wrap(
    totals: dict[str, int], label: str, fn: Callable[..., Any], clock: Callable[[], int]
) -> Callable[..., Any]:
    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = clock()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[label] += clock() - t0

    return timed


def one_run(scenario: Any, schedule: Any, duration_s: float, tmp: str) -> dict[str, float]:
    """µs per vehicle-sample of each part, and of the writer thread, for one run."""
    controller = make_controllers("ftc", scenario, schedule, 1, None).controllers[0]
    log = McapLog(os.path.join(tmp, "cost.mcap"))
    loop = VirtualLoop(scenario, controller, Setup(keep_all=False), log=log)
    totals: dict[str, int] = {}
    undo: list[tuple[Any, str, Any]] = []
    for label, owner, name in _parts(loop):
        totals[label] = 0
        original = owner.__dict__[name] if isinstance(owner, type) else getattr(owner, name)
        if isinstance(original, classmethod):
            fn = original.__func__
            wrapped: Any = classmethod(_wrap(totals, label, fn, time.perf_counter_ns))
        else:  # a function of a class or module, or an instance's bound method
            wrapped = _wrap(totals, label, original, time.perf_counter_ns)
        setattr(owner, name, wrapped)
        undo.append((owner, name, original))
    try:
        cpu0, proc0 = time.thread_time_ns(), time.process_time_ns()
        result = loop.run(duration_s)
        cpu1 = time.thread_time_ns()
        log.close()
        proc1 = time.process_time_ns()
    finally:
        for owner, name, original in reversed(undo):
            if owner is loop.station.controller or owner is loop.station_codec:
                delattr(owner, name)  # back to the class's method
            else:
                setattr(owner, name, original)
    samples = len(result.ticks) + sum(t.skipped for t in result.ticks)
    out = {label: ns / 1e3 / samples for label, ns in totals.items()}
    out["log writer thread (CPU)"] = ((proc1 - proc0) - (time.thread_time_ns() - cpu0)) / 1e3
    out["log writer thread (CPU)"] /= samples
    out["_this thread CPU, vehicle included"] = (cpu1 - cpu0) / 1e3 / samples
    out["_samples"] = float(samples)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(SCENARIOS / "device.toml"))
    parser.add_argument("--gains", default=None, help="gain schedule (default: designed, cached)")
    parser.add_argument("--duration", type=float, default=20.0, help="vehicle seconds per run")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    schedule, where = required_gains(scenario, args.scenario, args.gains)
    print(f"station cost: {scenario.name} at {scenario.rate_hz:g} Hz, gains {where}")
    print(f"machine: {machine()}")
    with tempfile.TemporaryDirectory(prefix="gcs-cost-") as tmp:
        runs = [one_run(scenario, schedule, args.duration, tmp) for _ in range(args.repeat)]
    labels = [k for k in runs[0] if not k.startswith("_")]
    best = {k: min(r[k] for r in runs) for k in labels}
    top = [k for k in labels if not k.startswith(" ")]
    rows = [[k, f"{best[k]:.1f}"] for k in labels]
    rows.append(["station core, codec and log, all (sum of the unindented)", ""])
    rows[-1][1] = f"{sum(best[k] for k in top):.1f}"
    print(table(["part", "µs per vehicle-sample"], rows))
    print(
        f"{int(runs[0]['_samples'])} vehicle-samples a run, best of {args.repeat}; "
        f"this thread's CPU per sample, the vehicle's side included: "
        f"{min(r['_this thread CPU, vehicle included'] for r in runs):.1f} µs"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
