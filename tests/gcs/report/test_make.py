"""The whole report: figures and summary in a directory (needs the report extra)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from gcs.log.writer import McapLog
from gcs.report.make import make_report
from gcs.station.core import StationConfig
from tests.harness import Setup, VirtualLoop
from tests.helpers import PROJECT_ROOT, lqr_schedule
from tests.standin import StandInController

pytest.importorskip("matplotlib", reason="the report extra: pip install -e '.[report]'")

FIGURES = ("network.png", "delay_modes.png", "tracking.png", "states.png", "supervisor.png")


def test_report_writes_figures_and_summary(run_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "rep" / "nested"
    summary, figures = make_report(str(run_log), str(out))
    assert figures == list(FIGURES)
    assert summary == out / "summary.md"
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        assert 5_000 < len(data) < 150_000, (name, len(data))
    assert all(f"]({name})" in summary.read_text() for name in FIGURES)


def test_compare_and_unfinished_log(
    run_log: Path, make_log: Callable[[Path, float, int], Path], tmp_path: Path
) -> None:
    other = make_log(tmp_path / "other.mcap", 2.0, 5)
    # a killed run: cut the file in the middle; the finished chunks are still reported
    cut = tmp_path / "cut.mcap"
    data = other.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    summary, figures = make_report(str(run_log), str(tmp_path / "cmp"), compare=[str(cut)], dpi=40)
    assert figures == [*FIGURES, "compare.png"]
    text = summary.read_text()
    assert "## Compared runs" in text and "cut (ftc, device)" in text
    summary2, _ = make_report(str(cut), str(tmp_path / "cut-report"), dpi=40)
    assert "UNFINISHED" in summary2.read_text()


def test_two_vehicles_get_their_own_figures(tmp_path: Path) -> None:
    scenario, _ = lqr_schedule(str(PROJECT_ROOT / "scenarios" / "device.toml"))
    path = tmp_path / "two.mcap"
    with McapLog(path, metadata={"scenario": scenario.name, "controller": "fake"}) as log:
        for name, seed in (("v1", 1), ("v2", 2)):
            setup = Setup(seed=seed, station=StationConfig(name=name))
            VirtualLoop(scenario, StandInController(), setup, log=log).run(1.5)
    summary, figures = make_report(str(path), str(tmp_path / "rep"), dpi=40)
    assert figures == [*FIGURES, *(f"v2-{name}" for name in FIGURES)]
    text = summary.read_text()
    assert "## Vehicle v1" in text and "## Vehicle v2" in text


def test_a_directory_that_cannot_be_made_is_one_line(run_log: Path, tmp_path: Path) -> None:
    from gcs.errors import UsageError

    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(UsageError, match=r"file/rep: directory: cannot create"):
        make_report(str(run_log), str(blocker / "rep"))


def test_an_active_run_gets_its_fault_estimates_with_the_truth(tmp_path: Path) -> None:
    """The estimates against the true faults of the vehicle's log beside the station's."""
    from gcs.control.active import ActiveController, design_box
    from gcs.control.bank import ScheduleBank
    from gcs.report.run import load_run
    from sim_vehicle.records import FaultsRecord

    scenario, schedule = lqr_schedule(str(PROJECT_ROOT / "scenarios" / "device-fault-change.toml"))
    controller = ActiveController(scenario, ScheduleBank.single(schedule, design_box(scenario)))
    path = tmp_path / "active.mcap"
    with McapLog(path, metadata={"scenario": scenario.name, "controller": "active"}) as log:
        run = VirtualLoop(scenario, controller, Setup(seed=3), log=log).run(9.0)
    with McapLog(tmp_path / "active.vehicle.mcap") as truth:
        last = None
        for t_ns, sample in run.truth:
            key = (sample.theta, sample.omega)
            if key != last:
                record = FaultsRecord(sample.sample, sample.time_s, sample.theta, sample.omega)
                truth.write("/truth/faults", t_ns, record)
                last = key
    loaded = next(iter(load_run(str(path)).vehicles.values()))
    assert len(loaded.faults) > 800 and [k for _, k, _ in loaded.schedules] == [0]
    assert [x for _, x in loaded.true_faults] == [(0.6, 1.0, 0.7), (0.8, 1.0, 0.5)]
    _, figures = make_report(str(path), str(tmp_path / "rep"), dpi=40)
    assert figures == [*FIGURES, "faults.png"]
    assert (tmp_path / "rep" / "faults.png").read_bytes()[:4] == b"\x89PNG"
