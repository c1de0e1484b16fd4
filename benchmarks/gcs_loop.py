"""Ground-station loop speed: per-sample processing, packets in to command out, MCAP on.

Starts ``sim-link`` and ``sim-vehicle`` as processes on loopback and runs the ground-station
runtime in this process for ``--duration`` seconds with the MCAP writer on, then reads the
loop timing the station logged every sample (``/V/timing``) and prints a table:

- ``receive``: parsing the sample's datagrams and handing them to the core, as they came;
- ``tick``: the tick itself (link statistics, estimator and controller step, command built,
  encoded and sent, log records queued);
- ``total``: receive + tick, i.e. packets in to command out;
- ``lateness``: how late the tick timer fired after its due time (event-loop jitter).

With ``--gains`` the designed controller runs (``gcs.control.remote.RemoteController``);
without, the tests' zero-torque stand-in (``tests.standin.StandInController``), to measure
the runtime alone.

Usage: ``python benchmarks/gcs_loop.py [--scenario F] [--gains G.json] [--duration S]
[--vehicles N]``
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the stand-in controller lives with the tests

from gcs.control.interface import Controller  # noqa: E402
from gcs.log.reader import read_log  # noqa: E402
from gcs.model.scenario import load_scenario  # noqa: E402
from gcs.shell.runtime import RuntimeOptions, parse_master, run_station  # noqa: E402
from tests.standin import StandInController  # noqa: E402


def _script(name: str) -> str:
    return os.path.join(os.path.dirname(sys.executable), name)


def _percentiles(values: list[float]) -> tuple[float, float, float]:
    ordered = sorted(values)
    p99 = ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]
    return statistics.median(ordered), p99, ordered[-1]


async def _run(args: argparse.Namespace, log_path: str) -> Any:
    scenario = load_scenario(args.scenario)
    if args.gains:
        from gcs.control.gains import GainSchedule
        from gcs.control.remote import RemoteController

        schedule = GainSchedule.load(args.gains, fingerprint=scenario.fingerprint)
        controllers: list[Controller] = [RemoteController(schedule) for _ in range(args.vehicles)]
    else:
        controllers = [StandInController() for _ in range(args.vehicles)]
    loop = asyncio.get_running_loop()
    ports: asyncio.Queue[int] = asyncio.Queue()

    def announce(line: str) -> None:
        m = re.search(r"master=udpin:[\d.]+:(\d+)", line)
        if m:
            loop.call_soon(ports.put_nowait, int(m.group(1)))

    masters = [parse_master("udpin:127.0.0.1:0") for _ in range(args.vehicles)]
    task = asyncio.create_task(
        run_station(
            scenario,
            controllers,
            masters,
            RuntimeOptions(
                log_path=log_path, duration_s=args.duration, kind="ftc" if args.gains else "zero"
            ),
            announce=announce,
        )
    )
    procs: list[subprocess.Popen[str]] = []
    try:
        for i in range(args.vehicles):
            port = await ports.get()
            link = subprocess.Popen(
                [
                    _script("sim-link"),
                    "--scenario",
                    args.scenario,
                    "--a",
                    "udpin:127.0.0.1:0",
                    "--b",
                    f"udpout:127.0.0.1:{port}",
                    "--seed",
                    str(i + 1),
                ],
                stdout=subprocess.PIPE,
                text=True,
            )
            procs.append(link)
            assert link.stdout is not None
            line = await asyncio.to_thread(link.stdout.readline)
            m = re.search(r"a=udpin:[\d.]+:(\d+)", line)
            if m is None:
                raise SystemExit(f"sim-link did not start: {line!r}")
            procs.append(
                subprocess.Popen(
                    [
                        _script("sim-vehicle"),
                        "--scenario",
                        args.scenario,
                        "--out",
                        f"udpout:127.0.0.1:{m.group(1)}",
                    ],
                    stdout=subprocess.DEVNULL,
                )
            )
        return await task
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper.toml"))
    parser.add_argument("--gains", default=None)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--vehicles", type=int, default=1)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        log_path = os.path.join(tmp, "bench.mcap")
        t0 = time.monotonic()
        summary = asyncio.run(_run(args, log_path))
        wall = time.monotonic() - t0
        contents = read_log(log_path)
    print(
        f"gcs loop benchmark: {args.vehicles} vehicle(s), {args.duration:g} s, "
        f"controller={'designed' if args.gains else 'zero stand-in'}, MCAP writer on "
        f"({summary.log_written} records, {summary.log_dropped} dropped), wall {wall:.1f} s"
    )
    print(f"{'vehicle':8} {'quantity':10} {'median ms':>10} {'p99 ms':>10} {'max ms':>10}")
    for v in range(args.vehicles):
        timing = [json.loads(m.data) for m in contents.messages if m.topic == f"/v{v + 1}/timing"]
        if not timing:
            print(f"v{v + 1:<7} no ticks (never synchronised)")
            continue
        columns = {
            "receive": [r.get("receive_ms", 0.0) for r in timing],
            "tick": [r.get("tick_ms", r["processing_ms"]) for r in timing],
            "total": [r["processing_ms"] for r in timing],
            "lateness": [r["lateness_ms"] for r in timing],
        }
        for name, values in columns.items():
            med, p99, worst = _percentiles(values)
            print(f"v{v + 1:<7} {name:10} {med:10.3f} {p99:10.3f} {worst:10.3f}")
        print(f"v{v + 1:<7} ticks={len(timing)} skipped={sum(r['skipped'] for r in timing)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
