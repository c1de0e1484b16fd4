"""The link emulator's real-time shell on loopback: both directions, the delivery timer, its
log and a clean stop."""

from __future__ import annotations

import asyncio
import json
import socket
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.log.reader import read_log
from gcs.model.scenario import load_scenario
from gcs.shell.udp import parse_connection
from gcs.wire import protocol
from sim_vehicle.cli import run_precise
from sim_vehicle.link_shell import LinkShell, LinkShellConfig
from tests.helpers import PROJECT_ROOT, assert_log_matches_schemas

IDEAL = PROJECT_ROOT / "tests" / "data" / "device_ideal.toml"
PAPER = PROJECT_ROOT / "scenarios" / "paper.toml"


def udp_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


def drain(sock: socket.socket, into: list[bytes]) -> None:
    while True:
        try:
            into.append(sock.recv(65536))
        except BlockingIOError:
            return


async def until(condition: Any, timeout_s: float = 10.0) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not condition() and loop.time() < deadline:
        await asyncio.sleep(0.005)


def status(codec: protocol.MavlinkCodec, sample: int) -> bytes:
    msg = protocol.build_status(sample, 0.01, np.zeros(4), "full", 0)
    return codec.encode(msg)


def decisions(path: Path) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for m in read_log(path).messages:
        out.setdefault(m.topic, []).append(json.loads(m.data))
    return out


def test_both_directions_pass_and_are_logged(tmp_path: Path) -> None:
    scenario = load_scenario(IDEAL)
    log = tmp_path / "l.mcap"
    lines: list[str] = []
    vehicle, ground = udp_socket(), udp_socket()
    at_vehicle: list[bytes] = []
    at_ground: list[bytes] = []

    async def main() -> LinkShell:
        stop = asyncio.Event()
        config = LinkShellConfig(
            scenario,
            parse_connection("udpin:127.0.0.1:0"),
            parse_connection(f"udpout:127.0.0.1:{ground.getsockname()[1]}"),
            seed=3,
            log_path=str(log),
        )
        shell = LinkShell(config, announce=lines.append)
        task = asyncio.create_task(shell.run(stop, handle_signals=False))
        await until(lambda: lines)
        a, b = shell.sides["a"].local_address, shell.sides["b"].local_address
        tx = protocol.MavlinkCodec(protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)
        for k in range(20):
            vehicle.sendto(status(tx, k), a)
        vehicle.sendto(b"not mavlink", a)
        await until(lambda: drain(ground, at_ground) or len(at_ground) >= 21)
        for k in range(5):  # the vehicle's side learnt its peer from what it sent
            ground.sendto(status(tx, 100 + k), b)
        await until(lambda: drain(vehicle, at_vehicle) or len(at_vehicle) >= 5)
        stop.set()
        return await task

    try:
        shell = run_precise(main())
    finally:
        vehicle.close()
        ground.close()
    assert lines[0].startswith("sim-link: a=udpin:127.0.0.1:") and "seed=3" in lines[0]
    assert len(at_ground) == 21 and at_ground[-1] == b"not mavlink" and len(at_vehicle) == 5
    assert all(side.sock is None for side in shell.sides.values())
    stats = shell.stats()
    assert (stats.sc.offered, stats.sc.delivered, stats.sc.sent, stats.sc.unparsed) == (
        21,
        21,
        21,
        1,
    )
    assert (stats.ca.offered, stats.ca.delivered, stats.ca.sent) == (5, 5, 5)
    assert stats.not_sent == 0 and stats.timing_error_ms_median is not None
    assert "sc: offered=21 delivered=21 dropped=0 (0) loss=0.000" in shell.stats_line()

    assert assert_log_matches_schemas(log) == 21 + 5 + 2 + 1
    by_topic = decisions(log)
    sc = by_topic["/link/sc/decision"]
    assert [d["index"] for d in sc] == list(range(21))
    assert [d["stamp"] for d in sc] == [*range(0, 200, 10), None]  # time_boot_ms
    assert sc[-1]["msg_id"] is None and sc[-1]["msg_ids"] == []
    assert all(not d["dropped"] and d["delay_ms"] == 0.0 for d in sc)
    assert [d["stamp"] for d in by_topic["/link/ca/decision"]] == list(range(1000, 1050, 10))
    first, last = by_topic["/link/info"]
    assert (first["final"], first["stats"], last["final"]) == (False, None, True)
    assert last["stats"]["sc"]["offered"] == 21 and last["stats"]["ca"]["delivered"] == 5
    assert np.array(first["sc_completion"]).shape == (4, 4)


def test_delayed_datagrams_leave_on_the_timer(tmp_path: Path) -> None:
    """On the paper's links (delay modes up to 3 samples, losses): every datagram is either
    dropped or sent on, the delayed ones by the delivery timer, and what arrives is what
    the emulator sent."""
    scenario = load_scenario(PAPER)
    log = tmp_path / "p.mcap"
    vehicle, ground = udp_socket(), udp_socket()
    at_ground: list[bytes] = []

    async def main() -> LinkShell:
        lines: list[str] = []
        config = LinkShellConfig(
            scenario,
            parse_connection("udpin:127.0.0.1:0"),
            parse_connection(f"udpout:127.0.0.1:{ground.getsockname()[1]}"),
            seed=1,
            duration_s=1.0,
            log_path=str(log),
        )
        shell = LinkShell(config, announce=lines.append)
        task = asyncio.create_task(shell.run(handle_signals=False))
        await until(lambda: lines)
        tx = protocol.MavlinkCodec(protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)
        for k in range(50):
            vehicle.sendto(status(tx, k), shell.sides["a"].local_address)
            await asyncio.sleep(0.01)
        return await task  # the duration ends it, well after the last delivery was due

    try:
        shell = run_precise(main())
        drain(ground, at_ground)
    finally:
        vehicle.close()
        ground.close()
    sc = shell.stats().sc
    assert sc.offered == 50 and sc.delivered + sum(sc.dropped.values()) == 50
    assert len(at_ground) == sc.sent == sc.delivered + sc.duplicated == len(shell.errors_s)
    delivered = [d for d in decisions(log)["/link/sc/decision"] if not d["dropped"]]
    assert len(delivered) == sc.delivered
    assert {d["mode"] for d in delivered} - {0}  # some were delayed: sent by the timer
    assert all(d["delay_ms"] == pytest.approx(d["mode"] * 10.0, rel=1e-9) for d in delivered)
