"""Reading a run from its logs."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from gcs.errors import UsageError
from gcs.log.writer import McapLog
from gcs.report.run import load_run
from gcs.report.stats import time_in_states, true_errors
from sim_vehicle.records import TruthStateRecord, VehicleInfoRecord


def test_numbers_match_the_log(run_log: Path) -> None:
    run = load_run(str(run_log))
    assert list(run.vehicles) == ["v1"]
    v = run.vehicles["v1"]
    assert v.dt_s == pytest.approx(0.01)
    assert len(v.ticks) > 200
    # every stamp between the first and the newest is either received or lost
    stamps = {round(t / v.dt_s) for t, _ in v.sc.received} | {
        round(t / v.dt_s) for t in v.sc.lost_s
    }
    assert len(stamps) == max(stamps) - min(stamps) + 1
    loss = len(v.sc.lost_s) / len(stamps)
    assert 0.15 < loss < 0.45  # the scenario's links deliver 70 %
    assert all(0 <= d <= 3 for _, d in v.sc.received)  # the virtual link's delay modes
    assert v.ca.received and v.ca.final is not None and v.sc.final is not None
    states = time_in_states(v, run.span_s)
    assert states["ACTIVE"] > 1.5
    assert sum(states.values()) == pytest.approx(run.span_s - v.states[0][0], abs=1e-6)
    assert run.metadata["controller"] == "ftc" and run.label == "run (ftc, device)"
    assert run.contents.finished and run.truth_path is None and v.truth == []


def test_the_vehicle_log_beside_gives_the_truth(run_log: Path, tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    shutil.copy(run_log, path)
    with McapLog(tmp_path / "run.vehicle.mcap") as log:
        for k in range(400):
            state = TruthStateRecord(k, 10 * k, 0.01 * k, 0.0, 0.0, 0.001 * k, 0.0, ())
            log.write("/truth/state", k, state)
    run = load_run(str(path))
    v = run.vehicles["v1"]
    assert run.truth_path == str(tmp_path / "run.vehicle.mcap")
    assert len(v.truth) == 400
    assert v.truth[10] == (pytest.approx(0.1), (0.0, 0.0, pytest.approx(0.01), 0.0))
    errors = true_errors(v)
    covered = [(t, ref) for t, ref, _, _ in v.ticks if round(t / v.dt_s) < 400]
    assert len(errors) == len(covered)
    t, ref = covered[-1]
    assert errors[-1] == pytest.approx(ref - 0.001 * round(t / v.dt_s), rel=1e-9, abs=1e-12)


def test_what_is_not_a_run_log_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=r"none\.mcap: file: no such file"):
        load_run(str(tmp_path / "none.mcap"))
    with pytest.raises(UsageError, match=r": file: not a regular file"):
        load_run(str(tmp_path))
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    with pytest.raises(UsageError, match=r"junk\.mcap: file: not a readable MCAP run log"):
        load_run(str(junk))
    vehicle_only = tmp_path / "run.vehicle.mcap"
    with McapLog(vehicle_only) as log:
        info = VehicleInfoRecord("device", "0", 0, 0.01, "full", "udpin:127.0.0.1:1", False)
        log.write("/vehicle/info", 1, info)
    with pytest.raises(UsageError, match=r"no ground-station topics \(/v1/...\)"):
        load_run(str(vehicle_only))
