from __future__ import annotations

import asyncio
import gc
from pathlib import Path

import pytest

from gcs.cli.main import main
from gcs.errors import UsageError
from gcs.log.reader import read_log
from gcs.model.scenario import load_scenario
from gcs.shell.runtime import RuntimeOptions, StationRuntime, parse_master, run_station
from gcs.shell.udp import ConnectionSpec as Master
from tests.helpers import PROJECT_ROOT
from tests.standin import StandInController

PAPER = str(PROJECT_ROOT / "scenarios" / "paper.toml")


def test_parse_master() -> None:
    assert parse_master("udpin:127.0.0.1:0") == Master("udpin", "127.0.0.1", 0)
    assert parse_master("udp::14550") == Master("udpin", "127.0.0.1", 14550)
    assert parse_master("udpout:10.0.0.2:14550") == Master("udpout", "10.0.0.2", 14550)
    for bad in ("tcp:1.2.3.4:5", "udpin:1.2.3.4", "udpin:h:port", "udpout:h:0", "udpin:h:70000"):
        with pytest.raises(UsageError):
            parse_master(bad)


def test_run_usage_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--scenario", PAPER, "--master", "udpin:127.0.0.1:0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--gains" in err
    assert (
        main(
            [
                "run",
                "--scenario",
                PAPER,
                "--gains",
                str(tmp_path / "none.json"),
                "--master",
                "udpin:127.0.0.1:0",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "none.json" in err
    assert main(["run", "--scenario", PAPER, "--gains", "x", "--master", "bogus"]) == 2
    assert "--master" in capsys.readouterr().err


def test_runtime_without_vehicle_stops_cleanly(tmp_path: Path) -> None:
    """No vehicle answers: the station waits, and the duration ends it with a finished log."""
    scenario = load_scenario(PAPER)
    lines: list[str] = []
    log = tmp_path / "idle.mcap"
    summary = asyncio.run(
        run_station(
            scenario,
            [StandInController(), StandInController()],
            [parse_master("udpin:127.0.0.1:0"), parse_master("udpin:127.0.0.1:0")],
            RuntimeOptions(log_path=str(log), duration_s=0.5, handle_signals=False),
            announce=lines.append,
        )
    )
    assert [line.split()[2] for line in lines] == ["v1", "v2"]
    assert [v.state for v in summary.vehicles] == ["WAITING", "WAITING"]
    assert summary.log_dropped == 0 and summary.log_error is None
    assert "v1: state=WAITING" in summary.line()
    contents = read_log(log)
    assert contents.finished
    assert {m.topic for m in contents.messages} >= {"/v1/supervisor/state", "/log/stats"}


def test_vehicles_assess_their_links_at_different_samples() -> None:
    """Vehicles sampling in phase would all test their links on one tick: each station is
    given its own phase, by vehicle number (a fleet worker's first is not v1)."""
    scenario = load_scenario(PAPER)
    runtime = StationRuntime(
        scenario,
        [StandInController(), StandInController()],
        [parse_master("udpin:127.0.0.1:0"), parse_master("udpin:127.0.0.1:0")],
        RuntimeOptions(duration_s=0.2, handle_signals=False, first_vehicle=3),
        announce=lambda _line: None,
    )
    frozen = gc.get_freeze_count()
    asyncio.run(runtime.run())
    assert [v.station.config.stats_phase for v in runtime.vehicles] == [2, 3]
    assert gc.get_freeze_count() == frozen  # start-up's objects are collectable again
