"""``gcs sweep``: a table, a JSON object and a figure of the margins; exit 2 on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs.cli.main import main
from gcs.model.overrides import parse_axis
from gcs.model.scenario import read_scenario_data
from gcs.verify.executor import InProcess
from gcs.verify.sweep import sweep
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")


@pytest.fixture(scope="module")
def gains(tmp_path_factory: pytest.TempPathFactory) -> str:
    _, schedule = lqr_schedule(DEVICE)
    path = tmp_path_factory.mktemp("sweep") / "gains.json"
    schedule.save(path)
    return str(path)


def test_sweep_prints_one_object_per_point_and_draws(
    gains: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    figure = tmp_path / "margin.png"
    args = ["sweep", DEVICE, "--gains", gains, "--over", "faults.omega=0.6,0.9"]
    args += ["--runs", "2", "--duration", "1", "--json", "-q", "--figure", str(figure)]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert [p["values"] for p in out["points"]] == [{"faults.omega": 0.6}, {"faults.omega": 0.9}]
    for point in out["points"]:
        assert point["radius"] is None  # the exact test covers the box, not the faults
        assert {c: r["runs"] for c, r in point["controllers"].items()} == {
            "ftc": 2,
            "conventional": 2,
            "ideal": 2,
        }
    # the ideal loop has no faults: omega moves nothing of it
    ideal = [p["controllers"]["ideal"]["rms"] for p in out["points"]]
    assert ideal[0] == ideal[1]
    assert out["lowest_held"]["ideal"] == 0.6
    assert figure.stat().st_size > 10_000


def test_the_exact_test_runs_where_the_network_moves() -> None:
    _, schedule = lqr_schedule(DEVICE)
    data = read_scenario_data(DEVICE)
    result = sweep(
        schedule,
        data,
        DEVICE,
        [parse_axis("links.sc.arrival=0.7")],
        1,
        1,
        0.5,
        InProcess(),
        controllers=("ftc",),
    )
    (point,) = result.points
    assert point.radius is not None and 0.5 < point.radius < 1.5


def test_bad_over_is_one_line(gains: str, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["sweep", DEVICE, "--gains", gains, "--over", "links.sc.arrival=0.5:1.5:0.5"]
    assert main([*args, "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "gcs sweep: --over links.sc.arrival: links.sc.arrival: must be <= 1, got 1.5"
