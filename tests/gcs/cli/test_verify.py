"""``gcs verify``'s command line: the table and the JSON object."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs.cli.main import main
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")
QUICK = ["--runs", "1", "--duration", "2", "--no-mss", "--workers", "1", "-q"]


@pytest.fixture(scope="module")
def gains(tmp_path_factory: pytest.TempPathFactory) -> str:
    _, schedule = lqr_schedule(DEVICE)
    path = tmp_path_factory.mktemp("verify") / "device.json"
    schedule.save(path)
    return str(path)


def test_table_has_a_row_per_controller(gains: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["verify", DEVICE, "--gains", gains, *QUICK]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert lines[0].split()[:7] == ["controller", "runs", "diverged", "rms", "(rad)", "max", "|u|"]
    assert "pointing error per step" in lines[0]
    assert [line.split()[:3] for line in lines[1:8]] == [
        ["ftc", "1", "0"],
        ["active", "1", "0"],
        ["conventional", "1", "0"],
        ["ideal", "1", "0"],
        # then the designed controller on the certified set's other links
        ["ftc@perfect", "1", "0"],
        ["ftc@iid", "1", "0"],
        ["ftc@at_bound", "1", "0"],
    ]
    assert lines[8].startswith("active: faults appear at 1 s")
    assert captured.err == ""  # -q


def test_json_is_one_object(gains: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["verify", DEVICE, "--gains", gains, *QUICK, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["controllers", "link_cases"]  # no exact test asked for
    assert list(out["controllers"]) == ["ftc", "active", "conventional", "ideal"]
    assert list(out["link_cases"]) == ["perfect", "iid", "at_bound"]
    assert all(case["ftc"]["runs"] == 1 for case in out["link_cases"].values())
    assert out["controllers"]["ftc"]["runs"] == 1 and out["controllers"]["ftc"]["rms"] > 0
    for row in out["controllers"].values():
        assert row["pointing"][0]["at_s"] == 1.0  # the one step within 2 s
    assert "to_truth_s" in out["controllers"]["active"]["faults"]


def test_controllers_and_exact_sensors(gains: str, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["verify", DEVICE, "--gains", gains, *QUICK, "--json", "--controllers", "ftc"]
    assert main([*argv, "--exact-sensors"]) == 0
    exact = json.loads(capsys.readouterr().out)["controllers"]
    assert list(exact) == ["ftc"]
    assert main(argv) == 0
    noisy = json.loads(capsys.readouterr().out)["controllers"]
    assert noisy["ftc"]["rms"] != exact["ftc"]["rms"]  # the scenario's sensor errors


def test_an_unknown_controller_is_one_line(gains: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["verify", DEVICE, "--gains", gains, *QUICK, "--controllers", "ftc,best"]) == 2
    assert capsys.readouterr().err == "gcs verify: --controllers: unknown best\n"


def test_a_bank_made_for_other_gains_is_one_line(
    gains: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bank = tmp_path / "other.bank.json"
    bank.write_text(
        json.dumps(
            {
                "version": 1,
                "scenario_name": "device",
                "scenario_fingerprint": "x",
                "fallback": {},
                "members": [],
            }
        )
    )
    assert main(["verify", DEVICE, "--gains", gains, *QUICK, "--bank", str(bank)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"gcs verify: {bank}: scenario_fingerprint:") and err.count("\n") == 1


def test_negative_runs_is_one_line(
    gains: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["verify", DEVICE, "--gains", gains, "--runs", "-1"]) == 2
    assert capsys.readouterr().err == "gcs verify: --runs: must be >= 0\n"
