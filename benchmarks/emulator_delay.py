"""How precisely does sim-link give each packet the delay it drew? (real time, loopback)

Starts ``sim-link`` with a decision log, plays a vehicle on side a (one STATUS per sample)
and a ground station on side b (one command per sample), timestamps every send and every
arrival with one monotonic clock, and compares the delay each packet really got with the
delay the emulator logged for it (matched by message and stamp). Prints a table.

    python benchmarks/emulator_delay.py [--packets 2000] [--scenario scenarios/paper.toml]

With ``--fidelity N`` it instead checks the emulator core on a virtual clock for seeds
0..N-1: 10,000 packets per direction, measured loss and empirical delay-mode transition
matrix against the configured arrival and the completion drawn.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import select
import signal
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gcs.log.reader import read_log
from gcs.wire import protocol

ROOT = Path(__file__).resolve().parents[1]


SO_TIMESTAMPNS = 35  # Linux
TIMESPEC = struct.Struct("@qq")


def kernel_arrival(ancdata: list[tuple[int, int, bytes]]) -> float:
    """When the kernel received the datagram, on the monotonic clock."""
    now_mono, now_wall = time.monotonic(), time.time()
    for level, kind, data in ancdata:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            sec, nsec = TIMESPEC.unpack(data[: TIMESPEC.size])
            return float(now_mono - (now_wall - (int(sec) + int(nsec) * 1e-9)))
    return now_mono


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def fidelity(scenario_path: str, n_seeds: int, n_packets: int = 10_000) -> int:
    """Loss and transition-matrix errors of the emulator core on a virtual clock."""
    from gcs.model.scenario import load_scenario
    from sim_vehicle.emulator import EmulatorCore, empirical_transitions

    scenario = load_scenario(scenario_path)
    rows = []
    for seed in range(n_seeds):
        for direction in ("sc", "ca"):
            core = EmulatorCore(scenario.sc, scenario.ca, seed)
            config = scenario.sc if direction == "sc" else scenario.ca
            fates = [core.offer(direction, b"x", 0.3 + k * scenario.dt_s) for k in range(n_packets)]
            loss = sum(f.dropped for f in fates) / n_packets
            empirical, _ = empirical_transitions(
                [f.mode for f in fates], config.settings.tau_max + 1
            )
            err = float(np.nanmax(np.abs(empirical - core.completion(direction))))
            rows.append((seed, direction, abs(loss - (1 - config.settings.arrival)), err))
    loss_err = np.array([r[2] for r in rows])
    p_err = np.array([r[3] for r in rows])
    print(
        f"emulator fidelity on a virtual clock: {n_packets} packets per direction, "
        f"seeds 0..{n_seeds - 1}, scenario {Path(scenario_path).name}"
    )
    print()
    print("| measure | median | max | share within bound |")
    print("|---|---|---|---|")
    print(
        f"| loss error (abs), bound 0.02 | {np.median(loss_err):.4f} | {loss_err.max():.4f} "
        f"| {np.mean(loss_err <= 0.02):.0%} |"
    )
    print(
        f"| transition matrix max-entry error, bound 0.03 | {np.median(p_err):.4f} "
        f"| {p_err.max():.4f} | {np.mean(p_err <= 0.03):.0%} |"
    )
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper.toml"))
    parser.add_argument("--packets", type=int, default=2000, help="per direction")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--normal-priority",
        action="store_true",
        help="run sim-link with --no-realtime (default: its default, "
        "real-time priority when permitted)",
    )
    parser.add_argument(
        "--fidelity",
        type=int,
        default=0,
        metavar="N",
        help="virtual-clock fidelity over seeds 0..N-1 instead",
    )
    args = parser.parse_args()
    if args.fidelity:
        return fidelity(args.scenario, args.fidelity)

    tmp = tempfile.mkdtemp(prefix="emulator-delay-")
    log_path = os.path.join(tmp, "link.mcap")
    sim_link = os.path.join(os.path.dirname(sys.executable), "sim-link")
    priority = ["--no-realtime"] if args.normal_priority else []
    proc = subprocess.Popen(
        [
            sim_link,
            "--scenario",
            args.scenario,
            "--seed",
            str(args.seed),
            "--a",
            "udpin:127.0.0.1:0",
            "--b",
            "udpin:127.0.0.1:0",
            "--log",
            log_path,
            *priority,
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        m = re.search(r"a=udpin:[\d.]+:(\d+) b=udpin:[\d.]+:(\d+)", line)
        if not m:
            print(f"unexpected output from sim-link: {line!r}", file=sys.stderr)
            return 1
        ports = {"a": int(m.group(1)), "b": int(m.group(2))}
        socks = {}
        for side in ("a", "b"):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            # kernel receive timestamps: the client's own scheduling is not measured
            s.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            socks[side] = s
        veh = protocol.MavlinkCodec(1, 154)
        gcs = protocol.MavlinkCodec(255, 190)
        rx = protocol.MavlinkCodec(0, 0)
        for side, codec in (("a", veh), ("b", gcs)):
            socks[side].sendto(
                codec.encode(protocol.build_heartbeat(6)), ("127.0.0.1", ports[side])
            )
        time.sleep(0.2)
        sent: dict[tuple[int, int], float] = {}
        arrived: dict[tuple[int, int], float] = {}
        start = time.monotonic() + 0.05
        dt = 0.01
        k = 0
        end = start + args.packets * dt + 0.2
        while True:
            now = time.monotonic()
            if k < args.packets and now >= start + k * dt:
                status = veh.encode(protocol.build_status(k, dt, np.array([0.0]), "camera", 0))
                socks["a"].sendto(status, ("127.0.0.1", ports["a"]))
                sent[(protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS, 10 * k)] = time.monotonic()
                cmd = gcs.encode(protocol.build_command(k + 1, np.zeros((4, 2)), (1.0, 1.0), dt))
                socks["b"].sendto(cmd, ("127.0.0.1", ports["b"]))
                sent[(protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET, 10_000 * (k + 1))] = (
                    time.monotonic()
                )
                k += 1
                continue
            if now > end:
                break
            timeout = max(0.0, min(start + k * dt, end) - now)
            ready, _, _ = select.select(list(socks.values()), [], [], timeout)
            for s in ready:
                data, anc, _, _ = s.recvmsg(65536, 64)
                t = kernel_arrival(anc)
                for msg in rx.parse(data):
                    stamp = protocol.stamp_of(msg)
                    if stamp is not None:
                        arrived.setdefault((msg.get_msgId(), stamp), t)
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=15)
    contents = read_log(log_path)
    given: dict[str, list[float]] = {}
    end_to_end: dict[str, list[float]] = {}
    dropped: dict[str, int] = {}
    for direction in ("sc", "ca"):
        given[direction], end_to_end[direction], dropped[direction] = [], [], 0
        for msg in contents.messages:
            if msg.topic != f"/link/{direction}/decision":
                continue
            r = json.loads(msg.data)
            key = (r["msg_id"], r["stamp"])
            if key not in sent:
                continue
            if r["dropped"]:
                dropped[direction] += 1
                continue
            if key in arrived:
                # kernel arrival at the emulator -> kernel arrival at the receiver
                given[direction].append(
                    (arrived[key] - r["received_monotonic_s"]) * 1e3 - r["delay_ms"]
                )
                # from the client's own send timestamp (includes the client's scheduling)
                end_to_end[direction].append((arrived[key] - sent[key]) * 1e3 - r["delay_ms"])
    summary = out.strip().splitlines()[-1] if out.strip() else ""
    print(
        f"sim-link delay precision on loopback: {args.packets} packets per direction at "
        f"100 Hz, scenario {Path(args.scenario).name}, seed {args.seed}"
        + (", sim-link --no-realtime" if args.normal_priority else "")
    )
    for title, table in (
        (
            "delay given - delay drawn (kernel arrival at the emulator to kernel arrival at "
            "the receiver)",
            given,
        ),
        ("from the sending client's timestamp (adds the client's own scheduling)", end_to_end),
    ):
        print()
        print(title)
        print()
        print(
            "| link | delivered | dropped | median abs error ms | p99 abs error ms "
            "| max abs error ms | mean error ms |"
        )
        print("|---|---|---|---|---|---|---|")
        for d, errors in table.items():
            absolute = [abs(e) for e in errors]
            print(
                f"| {d} | {len(errors)} | {dropped[d]} | {statistics.median(absolute):.3f} "
                f"| {percentile(absolute, 99):.3f} | {max(absolute):.3f} "
                f"| {statistics.mean(errors):+.3f} |"
            )
    print()
    print(f"emulator's own stats: {summary}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
