"""``gcs report``'s command line: what it prints, its exit status on bad input."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from gcs.cli.main import main
from gcs.log.writer import McapLog
from sim_vehicle.records import VehicleInfoRecord
from tests.harness import Setup, VirtualLoop
from tests.helpers import PROJECT_ROOT, lqr_schedule


@pytest.fixture(scope="module")
def run_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from gcs.control.remote import RemoteController

    scenario, schedule = lqr_schedule(str(PROJECT_ROOT / "scenarios" / "device.toml"))
    path = tmp_path_factory.mktemp("cli-report") / "run.mcap"
    with McapLog(path, metadata={"scenario": scenario.name, "controller": "ftc"}) as log:
        VirtualLoop(scenario, RemoteController(schedule), Setup(seed=4), log=log).run(1.5)
    return path


def test_report_says_what_it_wrote(
    run_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib", reason="the report extra: pip install -e '.[report]'")
    out = tmp_path / "rep"
    assert main(["report", str(run_log), "-o", str(out), "--dpi", "30"]) == 0
    assert capsys.readouterr().out == f"gcs report: 5 figures and {out / 'summary.md'} in {out}\n"


def one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err.strip()


def test_bad_input_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "none.mcap"
    assert main(["report", str(missing), "-o", str(tmp_path / "o")]) == 2
    assert one_line_error(capsys) == f"gcs report: {missing}: file: no such file"
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    assert main(["report", str(junk), "-o", str(tmp_path / "o")]) == 2
    assert one_line_error(capsys).startswith(f"gcs report: {junk}: file: not a readable MCAP")
    # a vehicle's own log is valid MCAP but not a ground-station run
    other = tmp_path / "run.vehicle.mcap"
    with McapLog(other) as log:
        info = VehicleInfoRecord("device", "0", 0, 0.01, "full", "udpin:127.0.0.1:1", False)
        log.write("/vehicle/info", 1, info)
    assert main(["report", str(other), "-o", str(tmp_path / "o")]) == 2
    assert "no ground-station topics" in one_line_error(capsys)
    assert not (tmp_path / "o").exists()


def test_missing_matplotlib_is_one_line(
    run_log: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import now raises ImportError
    assert main(["report", str(run_log), "-o", str(tmp_path / "o")]) == 2
    err = one_line_error(capsys)
    assert err.startswith("gcs report: matplotlib is not installed") and "[report]" in err


@pytest.mark.parametrize("option", [["--window-s", "0"], ["--dpi", "-1"]])
def test_bad_numbers_are_argument_errors(
    run_log: Path, tmp_path: Path, option: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["report", str(run_log), "-o", str(tmp_path / "o"), *option])
    assert exc.value.code == 2
    assert f"argument {option[0]}: must be > 0" in capsys.readouterr().err
