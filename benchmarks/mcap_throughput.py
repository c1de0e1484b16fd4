"""MCAP log throughput: what the writer thread of ``gcs.log.writer.McapLog`` sustains.

1. Records a real run: ``gcs run`` with one simulated vehicle for ``--record`` seconds
   (the tooling of ``runtime_capacity.py``), and reads its log back: the record mix of the
   ground station (topics, sizes, records per second per vehicle).
2. Replays that mix, ``--records`` records, into a fresh ``McapLog`` as fast as the calling
   thread can (queue large enough that nothing is dropped) and times it until ``close()``
   returns: messages/s and MB/s of JSON payload and of file, and the cost of one
   ``write()`` call on the loop's side (median, p99).
   Then CPU per record of the caller and of the writer thread with the records paced as a
   loop makes them (``--paced`` records; ``--writers``: the MCAP writers under the thread).
3. Effect on the loop: N vehicles with and without ``--log`` (per-sample processing,
   median and p99 from the station's summary line), for each N in ``--compare``.

Usage: ``python benchmarks/mcap_throughput.py --gains G.json [--records 200000]
[--compare 1 10] [--quick]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from collections import Counter

from common import SCENARIOS, machine, median, percentile, required_gains, table
from runtime_capacity import run_capacity

from gcs.log.reader import read_log
from gcs.log.record import LogRecord, decode
from gcs.log.writer import McapLog, WriterKind
from gcs.model.scenario import load_scenario
from gcs.station.records import record_type_of


def record_mix(
    scenario_path: str, gains: str, seconds: float, pin: bool, tmp: str
) -> tuple[list[tuple[str, LogRecord, int]], float]:
    """The records of a real one-vehicle run: (topic, record, JSON bytes), and the seconds
    they span."""
    result = run_capacity(scenario_path, gains, 1, seconds, True, pin, tmp, keep_log=True)
    if result.log_path is None:
        raise SystemExit("the recorded run left no log")
    contents = read_log(result.log_path)
    mix = []
    for m in contents.messages:
        cls = record_type_of(m.topic)
        if cls is not None:
            mix.append((m.topic, decode(cls, json.loads(m.data)), len(m.data)))
    times = [m.log_time_ns for m in contents.messages]
    span = (max(times) - min(times)) / 1e9 if len(times) > 1 else seconds
    return mix, span


def replay(mix: list[tuple[str, LogRecord, int]], n_records: int, tmp: str) -> dict[str, float]:
    """Write ``n_records`` of the mix (cycled) into a new log; time the writer."""
    path = os.path.join(tmp, "replay.mcap")
    log = McapLog(path, queue_size=n_records + 16)
    calls: list[float] = []
    payload = 0
    t0 = time.perf_counter()
    for i in range(n_records):
        topic, record, size = mix[i % len(mix)]
        c0 = time.perf_counter_ns()
        log.write(topic, 1_700_000_000_000_000_000 + i * 100_000, record)
        calls.append((time.perf_counter_ns() - c0) / 1e3)
        payload += size
    queued = time.perf_counter() - t0
    log.close(timeout_s=600)
    total = time.perf_counter() - t0
    size = os.path.getsize(path)
    os.remove(path)
    return {
        "records": float(log.written),
        "dropped": float(log.dropped),
        "seconds": total,
        "queued_s": queued,
        "payload_mb": payload / 1e6,
        "file_mb": size / 1e6,
        "write_median_us": median(calls),
        "write_p99_us": percentile(calls, 0.99),
    }


def paced_cpu(
    mix: list[tuple[str, LogRecord, int]], n_records: int, writer: WriterKind, tmp: str
) -> dict[str, float]:
    """CPU per record of the caller and of the writer thread, the records written in bursts
    of 70 with 1 ms between (as ten vehicles' ticks make them; a burst as fast as possible
    would hand the thread one long batch)."""
    path = os.path.join(tmp, f"paced-{writer}.mcap")
    log = McapLog(path, queue_size=n_records + 16, writer=writer)
    process0, caller0 = time.process_time_ns(), time.thread_time_ns()
    for i in range(n_records):
        topic, record, _size = mix[i % len(mix)]
        log.write(topic, 1_700_000_000_000_000_000 + i * 100_000, record)
        if i % 70 == 69:
            time.sleep(0.001)
    caller = time.thread_time_ns() - caller0
    log.close(timeout_s=600)
    thread = (time.process_time_ns() - process0) - (time.thread_time_ns() - caller0)
    size = os.path.getsize(path)
    os.remove(path)
    return {
        "caller_us": caller / n_records / 1e3,
        "thread_us": thread / n_records / 1e3,
        "file_mb": size / 1e6,
        "dropped": float(log.dropped),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(SCENARIOS / "device.toml"))
    parser.add_argument("--gains", default=None, help="gain schedule (default: designed, cached)")
    parser.add_argument("--record", type=float, default=8.0, help="seconds of the real run")
    parser.add_argument("--records", type=int, default=200_000, help="records replayed")
    parser.add_argument(
        "--compare",
        type=int,
        nargs="*",
        default=[1, 10],
        help="vehicles for the with/without log comparison",
    )
    parser.add_argument("--duration", type=float, default=12.0, help="seconds per comparison")
    parser.add_argument(
        "--paced", type=int, default=70_000, help="records of the paced CPU measurement"
    )
    parser.add_argument(
        "--writers",
        nargs="+",
        choices=["foxglove", "mcap"],
        default=["foxglove", "mcap"],
        help="MCAP writers under McapLog's thread to measure paced",
    )
    parser.add_argument("--no-pin", action="store_true")
    parser.add_argument(
        "--quick", action="store_true", help="5 s record, 20000 records, no comparison"
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.record, args.records, args.compare, args.paced = 5.0, 20_000, [], 7_000
    pin = not args.no_pin and shutil.which("taskset") is not None and (os.cpu_count() or 1) > 1
    scenario = load_scenario(args.scenario)
    schedule, where = required_gains(scenario, args.scenario, args.gains)
    tmp = tempfile.mkdtemp(prefix="gcs-mcap-")
    try:
        gains = args.gains or os.path.join(tmp, "gains.json")
        if args.gains is None:
            schedule.save(gains)
        print(f"MCAP throughput: {scenario.name}, gains {where}")
        print(f"machine: {machine()}")
        mix, span = record_mix(args.scenario, gains, args.record, pin, tmp)
        if not mix:
            raise SystemExit("the recorded run logged nothing")
        by_topic = Counter(t.split("/", 2)[-1] if t.startswith("/v") else t for t, _, _ in mix)
        sizes: dict[str, list[int]] = {}
        for t, _, n in mix:
            sizes.setdefault(t.split("/", 2)[-1] if t.startswith("/v") else t, []).append(n)
        total_bytes = sum(n for _, _, n in mix)
        print(
            f"record mix of one vehicle: {len(mix)} records over {span:.1f} s = "
            f"{len(mix) / span:.0f} records/s, {total_bytes / span / 1e3:.0f} kB/s of JSON"
        )
        print(
            table(
                ["topic (per vehicle)", "share", "mean JSON bytes"],
                [
                    [k, f"{100 * v / len(mix):.1f} %", f"{sum(sizes[k]) / len(sizes[k]):.0f}"]
                    for k, v in by_topic.most_common()
                ],
            )
        )
        print()
        r = replay(mix, args.records, tmp)
        rate = r["records"] / r["seconds"]
        print(
            table(
                [
                    "records",
                    "dropped",
                    "writer s",
                    "messages/s",
                    "JSON MB/s",
                    "file MB/s",
                    "file MB",
                    "write() median µs",
                    "write() p99 µs",
                    "vehicles the writer sustains",
                ],
                [
                    [
                        f"{int(r['records'])}",
                        f"{int(r['dropped'])}",
                        f"{r['seconds']:.2f}",
                        f"{rate:.0f}",
                        f"{r['payload_mb'] / r['seconds']:.2f}",
                        f"{r['file_mb'] / r['seconds']:.2f}",
                        f"{r['file_mb']:.1f}",
                        f"{r['write_median_us']:.1f}",
                        f"{r['write_p99_us']:.1f}",
                        f"{rate / (len(mix) / span):.0f}",
                    ]
                ],
            )
        )
        print(
            "(writer s: from the first write() until close() returned; the calling thread "
            f"queued everything in {r['queued_s']:.2f} s)"
        )
        print()
        paced = [(kind, paced_cpu(mix, args.paced, kind, tmp)) for kind in args.writers]
        print(
            table(
                ["writer under the thread", "caller µs a record", "thread µs a record", "file MB"],
                [
                    [k, f"{r['caller_us']:.2f}", f"{r['thread_us']:.2f}", f"{r['file_mb']:.1f}"]
                    for k, r in paced
                ],
            )
        )
        print(f"({args.paced} records in bursts of 70, 1 ms apart; CPU of each thread)")
        if args.compare:
            print()
            rows = []
            for n in args.compare:
                for log in (True, False):
                    res = run_capacity(args.scenario, gains, n, args.duration, log, pin, tmp)
                    med = [
                        v["proc_median"] for v in res.per_vehicle if v["proc_median"] is not None
                    ]
                    p99 = [v["proc_p99"] for v in res.per_vehicle if v["proc_p99"] is not None]
                    ticks = sum(v["ticks"] for v in res.per_vehicle)
                    skipped = sum(v["skipped"] for v in res.per_vehicle)
                    rows.append(
                        [
                            str(n),
                            "on" if log else "off",
                            f"{median(med):.3f}" if med else "-",
                            f"{median(p99):.3f}" if p99 else "-",
                            f"{max(p99):.3f}" if p99 else "-",
                            f"{skipped} / {ticks + skipped}",
                            str(res.log_dropped) if log else "-",
                        ]
                    )
                    print(f"  {n} vehicles, log {'on' if log else 'off'}: done", flush=True)
            print(
                table(
                    [
                        "vehicles",
                        "MCAP log",
                        "processing median ms",
                        "processing p99 ms (median of vehicles)",
                        "p99 ms (worst vehicle)",
                        "skipped ticks",
                        "log dropped",
                    ],
                    rows,
                )
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
