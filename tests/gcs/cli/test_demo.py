"""``gcs demo``'s command line: argument errors before any design, and one whole demo."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from gcs.cli.main import main
from gcs.design.cache import GainsCache, design_digest
from gcs.model.scenario import load_scenario
from tests.helpers import PROJECT_ROOT, lqr_schedule

SCENARIOS = PROJECT_ROOT / "scenarios"
FAILED = "the design certifies no gain schedule (fault x1.000 sectors x1.000: failed at loop)"


@pytest.fixture
def cache_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = tmp_path / "cache"
    monkeypatch.setenv("GCS_CACHE_DIR", str(path))
    return path


def one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err.strip()


def test_report_without_log_is_refused_before_any_design(
    cache_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["demo", "--report", "rep"]) == 2
    assert one_line_error(capsys) == (
        "gcs demo: --report: needs --log (the report is made from the log)"
    )
    assert not cache_dir.exists()


def test_bad_key_file_is_refused_before_any_design(
    cache_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    key = tmp_path / "none.key"
    assert main(["demo", "--signing-key-file", str(key)]) == 2
    assert one_line_error(capsys) == f"gcs demo: {key}: signing key: no such file"
    assert not cache_dir.exists()


def test_duration_must_be_positive(cache_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--duration", "0"])
    assert exc.value.code == 2
    assert "argument --duration: must be > 0" in capsys.readouterr().err


def test_a_scenario_the_design_does_not_certify_is_one_line(
    cache_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paper = SCENARIOS / "paper.toml"
    GainsCache(cache_dir, design_digest()).store_failure(load_scenario(paper), FAILED)
    assert main(["demo", "--scenario", str(paper), "--headless"]) == 2
    assert one_line_error(capsys) == f"gcs demo: {paper}: {FAILED}"


@pytest.mark.e2e
def test_a_whole_demo_with_cached_gains(tmp_path: Path) -> None:
    """The three programs on loopback, headless, with gains already in the cache (the
    nominal LQR schedule: no minute of design), and the logs they leave."""
    device = SCENARIOS / "device.toml"
    scenario, schedule = lqr_schedule(str(device))
    gains = GainsCache(tmp_path / "cache", design_digest()).store_gains(scenario, schedule)
    log = tmp_path / "run.mcap"
    demo = ["demo", "--scenario", str(device), "--headless", "--duration", "2"]
    res = subprocess.run(
        [sys.executable, "-m", "gcs.cli.main", *demo, "--log", str(log), "--seed", "3"],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "GCS_CACHE_DIR": str(tmp_path / "cache")},
    )
    assert res.returncode == 0, res.stdout + res.stderr
    lines = res.stdout.splitlines()
    assert lines[0] == f"gcs demo: scenario {device}; gains cached {gains}"
    assert re.fullmatch(
        r"gcs demo: running device\.toml for 2 s: sim-vehicle -> sim-link "
        r"\(a=\d+, b=\d+\) -> gcs run",
        lines[1],
    )
    assert any(line.startswith("gcs run: v1 master=") for line in lines)
    assert any(re.match(r"gcs run: \d+\.\d s v1: state=\w+ ticks=\d+", line) for line in lines)
    assert lines[-3].startswith("sim-link: sc: offered=")
    assert lines[-2].startswith("sim-vehicle: samples=")
    vehicle_log, link_log = tmp_path / "run.vehicle.mcap", tmp_path / "run.link.mcap"
    assert lines[-1] == (
        f"gcs demo: log {log} (vehicle truth and link decisions: {vehicle_log} {link_log}); "
        f"check it with: gcs log check {log}"
    )
    assert "Traceback" not in res.stderr
    assert main(["log", "check", str(log)]) == 0
    assert vehicle_log.stat().st_size > 0 and link_log.stat().st_size > 0
