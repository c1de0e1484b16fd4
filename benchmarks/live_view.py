"""Loop timing with and without the Foxglove live view (real time, loopback).

For each setting, ``gcs run`` (device.toml's designed gains, MCAP log on) serves
``sim-vehicle`` through ``sim-link`` for ``--duration`` seconds; with the live view on,
``--foxglove 127.0.0.1:0`` and a Foxglove WebSocket client subscribed to every topic the
server advertises. From the station's ``/v1/timing`` records after ``--warmup`` seconds:
the per-sample processing (packets in to command out) and the tick timer's lateness, median
and p99, and the ticks skipped; and how many messages the client received.

Usage: ``python benchmarks/live_view.py [--gains G.json] [--duration 20] [--warmup 3]
[--runs 2] [--quick]``
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the process helpers and the client live with the tests

from common import machine, median, percentile, table  # noqa: E402

from gcs.log.reader import read_log  # noqa: E402
from gcs.model.scenario import load_scenario  # noqa: E402
from tests.e2e.foxglove_client import FoxgloveClient  # noqa: E402
from tests.helpers import (  # noqa: E402
    ManagedProcess,
    port_of,
    start_gcs,
    start_sim_link,
    start_sim_vehicle,
)

DEVICE = ROOT / "scenarios" / "device.toml"


def one_run(gains: str, duration_s: float, warmup_s: float, live: bool) -> list[object]:
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "gcs.mcap"
        extra = ["--foxglove", "127.0.0.1:0"] if live else []
        procs: list[ManagedProcess] = []
        received = 0
        try:
            args = ["--scenario", str(DEVICE), "--gains", gains, "--master", "udpin:127.0.0.1:0"]
            gcs, masters = start_gcs([*args, "--log", str(log), "--duration", "60", *extra])
            procs.append(gcs)
            link, a, _ = start_sim_link(
                str(DEVICE), "udpin:127.0.0.1:0", f"udpout:127.0.0.1:{port_of(masters[0])}"
            )
            procs.append(link)
            vehicle, _ = start_sim_vehicle(str(DEVICE), f"udpout:127.0.0.1:{port_of(a)}")
            procs.append(vehicle)
            client = None
            if live:
                url = gcs.wait_for_line(r"^gcs run: foxglove=(\S+)").group(1)
                client = FoxgloveClient(url)
                client.pump(2.0)
                client.subscribe(sorted(client.channels))
            end = time.monotonic() + duration_s
            while time.monotonic() < end:
                if client is not None:
                    client.pump(0.5)
                    known = set(client._topic_of.values())
                    new = sorted(set(client.channels) - known)
                    if new:
                        client.subscribe(new)
                else:
                    time.sleep(0.5)
            if client is not None:
                received = sum(len(m) for m in client.messages.values())
                client.close()
        finally:
            for p in reversed(procs):
                p.stop()
        records = [json.loads(m.data) for m in read_log(log).messages if m.topic == "/v1/timing"]
    start = records[0]["due_s"] + warmup_s if records else 0.0
    kept = [r for r in records if r["due_s"] >= start]
    proc = [r["processing_ms"] for r in kept]
    late = [r["lateness_ms"] for r in kept]
    skipped = sum(r["skipped"] for r in kept)
    return [
        "on" if live else "off",
        len(kept),
        f"{median(proc):.3f}",
        f"{percentile(proc, 0.99):.3f}",
        f"{median(late):.3f}",
        f"{percentile(late, 0.99):.3f}",
        skipped,
        received if live else "-",
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gains", default=None, help="device.toml's gains (default: cached)")
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--warmup", type=float, default=3.0)
    parser.add_argument("--runs", type=int, default=2, help="runs of each setting, alternated")
    parser.add_argument("--quick", action="store_true", help="one 8 s run of each")
    args = parser.parse_args()
    if args.quick:
        args.duration, args.runs = 8.0, 1
    gains = args.gains
    if gains is None:
        from gcs.design.cache import gains_for

        path, reason = gains_for(load_scenario(DEVICE))
        if path is None:
            raise SystemExit(f"no gains for device.toml: {reason}")
        gains = str(path)
    rows = []
    for _ in range(args.runs):
        for live in (False, True):
            rows.append(one_run(gains, args.duration, args.warmup, live))
    headers = [
        "live view",
        "ticks",
        "processing median ms",
        "processing p99 ms",
        "lateness median ms",
        "lateness p99 ms",
        "skipped",
        "messages to the client",
    ]
    print(table(headers, rows))
    print()
    print(machine())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
