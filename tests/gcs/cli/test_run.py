"""``gcs run``'s command line."""

from __future__ import annotations

import re

import pytest

from gcs.cli.main import main
from tests.helpers import PROJECT_ROOT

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
