"""The vehicle's real-time shell on loopback: samples on the grid, replies, its log, a clean
stop."""

from __future__ import annotations

import asyncio
import json
import socket
from pathlib import Path
from typing import Any

import pytest

from gcs.log.reader import read_log
from gcs.model.scenario import load_scenario
from gcs.shell.udp import parse_connection
from gcs.wire import protocol
from sim_vehicle.cli import run_precise
from sim_vehicle.vehicle_shell import VehicleShell, VehicleShellConfig
from tests.helpers import PROJECT_ROOT, assert_log_matches_schemas

IDEAL = PROJECT_ROOT / "tests" / "data" / "device_ideal.toml"


def ground_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


def received(sock: socket.socket) -> list[Any]:
    rx = protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID)
    out = []
    while True:
        try:
            out += rx.decode(sock.recv(65536))
        except BlockingIOError:
            return out


async def started(lines: list[str]) -> None:
    while not lines:
        await asyncio.sleep(0.005)


def test_a_run_samples_answers_and_logs(tmp_path: Path) -> None:
    scenario = load_scenario(IDEAL)
    log = tmp_path / "v.mcap"
    lines: list[str] = []
    gcs = ground_socket()

    port = gcs.getsockname()[1]

    async def main() -> VehicleShell:
        config = VehicleShellConfig(
            scenario,
            parse_connection(f"udpout:127.0.0.1:{port}"),
            seed=7,
            duration_s=0.3,
            log_path=str(log),
        )
        shell = VehicleShell(config, announce=lines.append)
        task = asyncio.create_task(shell.run(handle_signals=False))
        await started(lines)
        tx = protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID)
        gcs.sendto(tx.encode(protocol.build_timesync_request(42)), shell.endpoint.local_address)
        gcs.sendto(b"not mavlink", shell.endpoint.local_address)
        return await task

    try:
        shell = run_precise(main())
        messages = received(gcs)
    finally:
        gcs.close()
    assert lines == [
        f"sim-vehicle: out=udpout:127.0.0.1:{port} scenario=device-ideal rate_hz=100 "
        "sensors=full signing=off failsafe=zero"
    ]
    assert shell.core.next_sample == 30 and len(shell.late_s) == 30
    assert shell.endpoint.sock is None  # closed
    statuses = [
        m for m in messages if m.get_msgId() == protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS
    ]
    assert [protocol.ms_to_sample(m.time_boot_ms, 0.01) for m in statuses] == list(range(30))
    (reply,) = (m for m in messages if m.get_msgId() == protocol.MSG_ID_TIMESYNC)
    assert reply.ts1 == 42 and reply.tc1 > 0
    assert shell.codec.counters.garbage == 1 and shell.handler_errors == 0
    assert shell.core.counters.timesync_answered == 1
    assert shell.stats_line().startswith("sim-vehicle: samples=30 ")
    assert "garbage=1" in shell.stats_line() and shell.stats_line().endswith("log_dropped=0")

    # state and applied per sample, the faults once (the first sample), info twice, stats
    assert assert_log_matches_schemas(log) == 30 + 30 + 1 + 2 + 1
    contents = read_log(log)
    assert contents.finished
    by_topic: dict[str, list[dict[str, Any]]] = {}
    for m in contents.messages:
        by_topic.setdefault(m.topic, []).append(json.loads(m.data))
    assert [s["sample"] for s in by_topic["/truth/state"]] == list(range(30))
    assert [a["time_usec"] for a in by_topic["/truth/applied"]] == [k * 10_000 for k in range(30)]
    first, last = by_topic["/vehicle/info"]
    assert (first["final"], last["final"]) == (False, True)
    assert first == {**last, "final": False}
    assert first["seed"] == 7 and first["scenario"] == "device-ideal" and first["dt_s"] == 0.01
    assert [(f["sample"], f["theta"], f["omega"]) for f in by_topic["/truth/faults"]] == [
        (0, [1.0, 1.0], [1.0, 1.0, 1.0, 1.0])
    ]
    assert by_topic["/log/stats"] == [{"written": 64, "dropped": 0, "queue_capacity": 20_000}]


def test_stop_ends_a_run_cleanly() -> None:
    scenario = load_scenario(IDEAL)
    lines: list[str] = []

    async def main() -> VehicleShell:
        stop = asyncio.Event()
        config = VehicleShellConfig(scenario, parse_connection("udpin:127.0.0.1:0"))
        shell = VehicleShell(config, announce=lines.append)
        task = asyncio.create_task(shell.run(stop, handle_signals=False))
        await started(lines)
        while shell.core.next_sample < 5:
            await asyncio.sleep(0.005)
        stop.set()
        return await task

    shell = run_precise(main())
    assert lines[0].startswith("sim-vehicle: out=udpin:127.0.0.1:")
    assert shell.core.next_sample >= 5 and shell.endpoint.sock is None
    samples = shell.core.next_sample
    shell.close()  # a second close changes nothing
    assert shell.core.next_sample == samples and shell.log is None
    assert "log_dropped" not in shell.stats_line()


def test_a_log_that_cannot_be_made_closes_the_socket(tmp_path: Path) -> None:
    scenario = load_scenario(IDEAL)
    config = VehicleShellConfig(
        scenario,
        parse_connection("udpin:127.0.0.1:0"),
        log_path=str(tmp_path / "missing" / "v.mcap"),
    )
    shell = VehicleShell(config, announce=lambda _line: None)
    with pytest.raises(OSError):
        run_precise(shell.run(handle_signals=False))
    assert shell.endpoint.sock is None and shell.core.next_sample == 0


def test_a_failing_handler_is_counted_and_the_others_run() -> None:
    """A message the core did not foresee must not stop the gimbal (the event method alone,
    no loop: the vehicle's clock reads 0 before it boots)."""
    scenario = load_scenario(IDEAL)
    shell = VehicleShell(VehicleShellConfig(scenario, parse_connection("udpin:127.0.0.1:0")))
    seen: list[float] = []

    def on_message(msg: Any, now_s: float) -> list[Any]:
        seen.append(now_s)
        if msg.get_msgId() == protocol.MSG_ID_HEARTBEAT:
            raise ValueError("unforeseen")
        return [protocol.build_heartbeat(0)]

    shell.core.on_message = on_message  # type: ignore[method-assign]
    tx = protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID)
    shell.on_datagram(tx.encode(protocol.build_heartbeat(6)), ("127.0.0.1", 9), 123.0)
    shell.on_datagram(tx.encode(protocol.build_timesync_request(1)), ("127.0.0.1", 9), 124.0)
    assert shell.handler_errors == 1 and seen == [0.0, 0.0]
    assert shell.not_sent == 1  # the reply: no socket yet
