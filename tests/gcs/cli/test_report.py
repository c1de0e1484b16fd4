"""``gcs report``: figures and summary from a run log made on the virtual clock."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from gcs.cli.main import main
from gcs.cli.report import load_run, make_report, time_in_states
from gcs.log.mcaplog import McapLog
from tests.harness import Setup, VirtualLoop
from tests.helpers import PROJECT_ROOT, lqr_schedule

ROOT = PROJECT_ROOT
FIGURES = ("network.png", "delay_modes.png", "tracking.png", "states.png", "supervisor.png")


def _log(path: Path, seconds: float, seed: int) -> Path:
    from gcs.control.remote import RemoteController

    scenario, schedule = lqr_schedule(str(ROOT / "scenarios" / "device.toml"))
    log = McapLog(
        path,
        metadata={
            "scenario": scenario.name,
            "controller": "ftc",
            "fingerprint": scenario.fingerprint,
        },
    )
    try:
        VirtualLoop(scenario, RemoteController(schedule), Setup(seed=seed), log=log).run(seconds)
    finally:
        log.close()
    return path


@pytest.fixture(scope="module")
def run_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _log(tmp_path_factory.mktemp("report") / "run.mcap", 3.0, seed=4)


def test_report_writes_figures_and_numbers(
    run_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rep"
    assert main(["report", str(run_log), "-o", str(out)]) == 0
    assert "5 figures" in capsys.readouterr().out
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        assert 5_000 < len(data) < 150_000, (name, len(data))
    summary = (out / "summary.md").read_text()
    assert re.search(r"RMS error, reference − measured output \| 0\.\d{4} \|", summary)
    assert "true state: not available" in summary  # no vehicle log beside it
    for link in ("SC", "CA"):
        row = next(line for line in summary.splitlines() if line.startswith(f"| {link} |"))
        assert re.search(r"\d+\.\d %", row) and " smp (" in row and " ms)" in row
    assert "| ACTIVE |" in summary and "| SYNCING |" in summary
    assert "processing median" in summary
    for name in FIGURES:
        assert f"]({name})" in summary


def test_numbers_match_the_log(run_log: Path) -> None:
    run = load_run(str(run_log))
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
    states = time_in_states(v, run.span_s)
    assert states["ACTIVE"] > 1.5
    assert sum(states.values()) == pytest.approx(run.span_s - v.states[0][0], abs=1e-6)


def test_compare_and_unfinished_log(run_log: Path, tmp_path: Path) -> None:
    other = _log(tmp_path / "other.mcap", 2.0, seed=5)
    # a killed run: cut the file in the middle; the finished chunks are still reported
    cut = tmp_path / "cut.mcap"
    data = other.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    summary, figures = make_report(str(run_log), str(tmp_path / "cmp"), compare=[str(cut)], dpi=40)
    assert "compare.png" in figures
    text = summary.read_text()
    assert "## Compared runs" in text and "cut (ftc, device)" in text
    summary2, _ = make_report(str(cut), str(tmp_path / "cut-report"), dpi=40)
    assert "UNFINISHED" in summary2.read_text()


def test_bad_input_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "none.mcap"
    assert main(["report", str(missing), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "none.mcap" in err and "no such file" in err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    assert main(["report", str(junk), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "junk.mcap" in err and "not a readable MCAP" in err
    # a vehicle's own log is valid MCAP but not a ground-station run
    other = tmp_path / "run.vehicle.mcap"
    with McapLog(other) as log:
        log.write("/vehicle/info", 1, {"scenario": "device"})
        log.write("/truth/state", 2, {"sample": 0})
    assert main(["report", str(other), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no ground-station topics" in err


def test_missing_matplotlib_is_one_line(
    run_log: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import now raises ImportError
    assert main(["report", str(run_log), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "matplotlib" in err and "[report]" in err


def test_foxglove_layout_paths_exist_in_the_schemas() -> None:
    """Every message path of docs/foxglove-layout.json names a logged topic and field."""
    import json

    from gcs.log.mcaplog import SCHEMAS, TOPIC_SCHEMAS

    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    truth_fields = {"angle1_rad", "rate1_rad_s", "angle2_rad", "rate2_rad_s", "y"}
    paths = []
    for panel_id, config in layout["configById"].items():
        paths += [p["value"] for p in config.get("paths", [])]
        if "topicPath" in config:
            paths.append(config["topicPath"] + ".at_s")
        assert panel_id in json.dumps(layout["layout"]), panel_id
    assert len(paths) > 15
    for path in paths:
        topic, _, field_path = path.rpartition(".")
        name = re.sub(r"\[\d+\]$", "", field_path)
        if topic == "/truth/state":
            assert name in truth_fields
            continue
        suffix = topic.removeprefix("/v1/")
        schema = SCHEMAS[TOPIC_SCHEMAS[suffix]]
        assert name in schema["properties"], path


def test_two_vehicles_get_their_own_figures(tmp_path: Path) -> None:
    from gcs.station.core import StationConfig
    from tests.standin import StandInController

    scenario, _ = lqr_schedule(str(ROOT / "scenarios" / "device.toml"))
    path = tmp_path / "two.mcap"
    with McapLog(path, metadata={"scenario": scenario.name, "controller": "fake"}) as log:
        for name, seed in (("v1", 1), ("v2", 2)):
            setup = Setup(seed=seed, station=StationConfig(name=name))
            VirtualLoop(scenario, StandInController(), setup, log=log).run(1.5)
    summary, figures = make_report(str(path), str(tmp_path / "rep"), dpi=40)
    assert "network.png" in figures and "v2-network.png" in figures
    text = summary.read_text()
    assert "## Vehicle v1" in text and "## Vehicle v2" in text
