"""``gcs run``'s command line."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from gcs.cli.main import main
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")
MASTER = ["--master", "udpin:127.0.0.1:0", "--headless", "--duration", "0.5"]


def test_ftc_without_gains_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--scenario", DEVICE, *MASTER]) == 2
    assert capsys.readouterr().err == (
        "gcs run: --gains: required with --controller ftc (run gcs design)\n"
    )


def test_conventional_runs_without_gains(capsys: pytest.CaptureFixture[str]) -> None:
    """No vehicle answers: the station listens for the duration and says so."""
    assert main(["run", "--scenario", DEVICE, "--controller", "conventional", *MASTER]) == 0
    out = capsys.readouterr().out.splitlines()
    assert re.match(r"gcs run: v1 master=udpin:127\.0\.0\.1:\d+", out[0])
    assert re.match(r"gcs run: 0\.\d s v1: state=WAITING ticks=0 ", out[-1])


def test_a_fleet_shares_the_vehicles_out_and_merges_one_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Three masters on two worker processes: v1..v3 announced in order, one summary line,
    one log holding every vehicle's topics (no vehicle answers: each waits)."""
    from gcs.log.check import check_log

    _, schedule = lqr_schedule(DEVICE)
    gains = tmp_path / "gains.json"
    schedule.save(gains)
    log = tmp_path / "fleet.mcap"
    args = ["run", "--scenario", DEVICE, "--gains", str(gains), "--workers", "2"]
    args += [a for _ in range(3) for a in ("--master", "udpin:127.0.0.1:0")]
    args += ["--headless", "--duration", "1", "--log", str(log)]
    assert main(args) == 0
    out = capsys.readouterr().out.splitlines()
    announced = [ln.split()[2] for ln in out if ln.startswith("gcs run: v")]
    assert announced == ["v1", "v2", "v3"]
    summary = out[-1]
    assert all(f"{v}: state=WAITING" in summary for v in ("v1", "v2", "v3"))
    assert list(tmp_path.glob("fleet.w*.mcap")) == []  # the parts are merged and removed
    report = check_log(str(log))
    assert report.ok, report.problems
    topics = set(report.counts)
    assert {"/v1/supervisor/state", "/v3/supervisor/state", "/log/stats"} <= topics
