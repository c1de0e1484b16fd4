"""Command lines: bad input is one line and status 2; connection strings; short runs."""

from __future__ import annotations

import asyncio
import socket
from pathlib import Path

import pytest

from gcs.errors import UsageError
from gcs.model.scenario import load_scenario
from gcs.shell.udp import ConnectionSpec, parse_connection
from gcs.wire import protocol
from sim_vehicle.cli import link_main, run_precise, vehicle_main
from sim_vehicle.link_shell import LinkShell, LinkShellConfig
from sim_vehicle.vehicle_shell import VehicleShell, VehicleShellConfig
from tests.helpers import PROJECT_ROOT

ROOT = PROJECT_ROOT
PAPER = str(ROOT / "scenarios" / "paper.toml")
IDEAL = str(ROOT / "tests" / "data" / "device_ideal.toml")


def test_parse_connection() -> None:
    assert parse_connection("udpin:127.0.0.1:0") == ConnectionSpec("udpin", "127.0.0.1", 0)
    assert parse_connection("udp:127.0.0.1:14550").mode == "udpin"
    assert parse_connection("udpout:localhost:14550") == ConnectionSpec(
        "udpout", "localhost", 14550
    )
    assert str(parse_connection("udpin::5000")) == "udpin:127.0.0.1:5000"
    for bad in ("tcp:127.0.0.1:1", "udpin:127.0.0.1", "udpin:h:x", "udpout:h:0", "udpin:h:70000"):
        with pytest.raises(UsageError):
            parse_connection(bad, "--out")


@pytest.mark.parametrize(
    "argv",
    [
        ["--scenario", "nope.toml", "--out", "udpin:127.0.0.1:0"],
        ["--scenario", PAPER, "--out", "serial:/dev/ttyS0"],
        ["--scenario", PAPER, "--out", "udpin:127.0.0.1:0", "--log", "/nonexistent/dir/v.mcap"],
    ],
)
def test_vehicle_bad_input(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert vehicle_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sim-vehicle: ")


def test_link_bad_input(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 3\n")
    assert (
        link_main(["--scenario", str(bad), "--a", "udpin:127.0.0.1:0", "--b", "udpout:127.0.0.1:9"])
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0]
    assert (
        link_main(["--scenario", PAPER, "--a", "udpin:127.0.0.1:x", "--b", "udpout:127.0.0.1:9"])
        == 2
    )


def test_duration_must_be_positive(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        vehicle_main(["--scenario", PAPER, "--out", "udpin:127.0.0.1:0", "--duration", "-1"])
    assert exc.value.code == 2


def test_vehicle_and_link_in_process(tmp_path: Path) -> None:
    """Vehicle -> link -> a socket, in one event loop, for one second."""
    scenario = load_scenario(IDEAL)
    lines: list[str] = []

    async def main() -> tuple[int, int]:
        stop = asyncio.Event()
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gcs.bind(("127.0.0.1", 0))
        gcs.setblocking(False)
        gcs_port = gcs.getsockname()[1]
        link_config = LinkShellConfig(
            scenario,
            parse_connection("udpin:127.0.0.1:0"),
            parse_connection(f"udpout:127.0.0.1:{gcs_port}"),
        )
        link_task = asyncio.create_task(
            LinkShell(link_config, announce=lines.append).run(stop, handle_signals=False)
        )
        while not lines:
            await asyncio.sleep(0.01)
        a_port = int(lines[0].split()[1].rsplit(":", 1)[1])
        vehicle_config = VehicleShellConfig(
            scenario, parse_connection(f"udpout:127.0.0.1:{a_port}"), duration_s=1.0
        )
        vehicle = await VehicleShell(vehicle_config, announce=lines.append).run(
            handle_signals=False
        )
        await asyncio.sleep(0.05)
        stop.set()
        link = await link_task
        rx = protocol.MavlinkCodec(255, 190)
        statuses = 0
        while True:
            try:
                data = gcs.recv(65536)
            except BlockingIOError:
                break
            statuses += sum(
                1
                for m in rx.decode(data)
                if m.get_msgId() == protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS
            )
        gcs.close()
        assert vehicle.core.next_sample == 100
        assert link.core.stats["sc"].offered == vehicle.codec.counters.sent
        return statuses, link.core.stats["sc"].delivered

    statuses, delivered = run_precise(main())
    assert statuses == 100
    # statuses, echoes, one heartbeat and a command-receipts report every 10 samples
    assert delivered == 2 * statuses + 1 + statuses // protocol.RECEIPTS_EVERY
    assert any(line.startswith("sim-link: a=udpin:127.0.0.1:") for line in lines)


def test_realtime_priority_refused_warns_only_when_asked(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import os

    from sim_vehicle.cli import realtime_priority

    def refuse(*args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with realtime_priority("sim-link", None) as granted:
        assert granted is False
    assert capsys.readouterr().err == ""
    with realtime_priority("sim-link", True) as granted:
        assert granted is False
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sim-link: --realtime: not permitted")
    with realtime_priority("sim-link", False) as granted:
        assert granted is False


@pytest.mark.parametrize("value", ["5", "x:500", "-1:500", "1:inf", "2:"])
def test_clock_jump_must_be_at_and_size(value: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        vehicle_main(["--scenario", PAPER, "--out", "udpin:127.0.0.1:0", "--clock-jump", value])
    assert exc.value.code == 2
    assert "--clock-jump" in capsys.readouterr().err


def test_clock_jump_and_failsafe_options_reach_the_vehicle(tmp_path: Path) -> None:
    from sim_vehicle.cli import clock_jump, vehicle_parser

    args = vehicle_parser().parse_args(
        [
            "--scenario",
            PAPER,
            "--out",
            "udpin:127.0.0.1:0",
            "--clock-jump",
            "0.1:50",
            "--clock-jump",
            "0.2:-30",
            "--failsafe",
            "hold",
        ]
    )
    assert args.clock_jump == [(0.1, 50.0), (0.2, -30.0)] and args.failsafe == "hold"
    assert clock_jump("3:-300") == (3.0, -300.0)
    log = tmp_path / "v.mcap"
    assert (
        vehicle_main(
            [
                "--scenario",
                PAPER,
                "--out",
                "udpin:127.0.0.1:0",
                "--duration",
                "0.4",
                "--failsafe",
                "hold",
                "--clock-jump",
                "0.1:50",
                "--clock-jump",
                "0.2:-30",
                "--log",
                str(log),
            ]
        )
        == 0
    )
    import json

    from gcs.log.reader import read_log

    jumps = [json.loads(m.data) for m in read_log(log).messages if m.topic == "/truth/clock"]
    assert [(j["sample"], j["jump_samples"], j["jump_ms"]) for j in jumps] == [
        (10, 5, 50.0),
        (20, -3, -30.0),
    ]
