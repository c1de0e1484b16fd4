"""Run logs made on the virtual clock, for the report's tests."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from gcs.control.remote import RemoteController
from gcs.log.writer import McapLog
from tests.harness import Setup, VirtualLoop
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = PROJECT_ROOT / "scenarios" / "device.toml"

MakeLog = Callable[[Path, float, int], Path]


def write_run_log(path: Path, seconds: float, seed: int) -> Path:
    """The ground station's log of a virtual run of the device scenario (LQR gains)."""
    scenario, schedule = lqr_schedule(str(DEVICE))
    metadata = {"scenario": scenario.name, "controller": "ftc", "fingerprint": scenario.fingerprint}
    with McapLog(path, metadata=metadata) as log:
        VirtualLoop(scenario, RemoteController(schedule), Setup(seed=seed), log=log).run(seconds)
    return path


@pytest.fixture(scope="session")
def make_log() -> MakeLog:
    return write_run_log


@pytest.fixture(scope="session")
def run_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 s of the device scenario, seed 4."""
    return write_run_log(tmp_path_factory.mktemp("report") / "run.mcap", 3.0, seed=4)
