"""The fleet screen: every vehicle on a line, the selected one in view and in detail."""

from __future__ import annotations

import io
import re
from dataclasses import replace

import pytest
from rich.console import Console

from gcs.model.scenario import load_scenario
from gcs.station.snapshot import StationSnapshot
from gcs.ui.tui import render
from tests.harness import Setup, VirtualLoop
from tests.helpers import PROJECT_ROOT
from tests.standin import StandInController


@pytest.fixture(scope="module")
def fleet() -> StationSnapshot:
    scenario = load_scenario(PROJECT_ROOT / "scenarios" / "device.toml")
    station = VirtualLoop(scenario, StandInController(), Setup(seed=3)).run(3.0).station
    one = station.snapshot(3 * 1_000_000_000)
    vehicles = []
    for i in range(40):
        state = "LINK_LOST" if i == 17 else one.supervisor.state
        v = replace(one, name=f"v{i + 1}", supervisor=replace(one.supervisor, state=state))
        vehicles.append(replace(v, gimbal=replace(v.gimbal, rms_error_rad=0.001 * (i + 1))))
    return StationSnapshot(3.0, scenario.name, scenario.rate_hz, tuple(vehicles))


def _screen(snapshot: StationSnapshot, width: int, height: int, selected: int) -> str:
    console = Console(
        record=True, width=width, height=height, file=io.StringIO(), color_system=None
    )
    console.print(render(snapshot, width, height, selected=selected))
    return console.export_text()


@pytest.mark.parametrize(("width", "height"), [(100, 40), (160, 60)])
def test_the_fleet_table_shows_the_selected_vehicle_and_its_detail(
    fleet: StationSnapshot, width: int, height: int
) -> None:
    text = _screen(fleet, width, height, selected=17)
    lines = text.splitlines()
    assert "40 vehicles:" in text and "1 LINK_LOST" in text
    selected = [ln for ln in lines if re.search(r">\s+v18\s", ln)]
    assert len(selected) == 1 and "LINK_LOST" in selected[0]
    if width >= 120:  # on a narrow screen the last columns are cut
        assert "0.018" in selected[0]
    # the table is scrolled: not every vehicle fits, the ones around v18 do
    assert any(" v17 " in ln for ln in lines) and not any(" v40 " in ln for ln in lines)
    # below it, the station screen of v18 alone
    header = next(ln for ln in lines if ln.startswith("q quits"))
    assert "│ v18 LINK_LOST" in header and "S/C link" in text


def test_the_end_of_the_fleet_scrolls_into_view(fleet: StationSnapshot) -> None:
    text = _screen(fleet, 120, 40, selected=39)
    assert any(re.search(r">\s+v40\s", ln) for ln in text.splitlines())


def test_a_few_vehicles_keep_the_station_screen(fleet: StationSnapshot) -> None:
    few = replace(fleet, vehicles=fleet.vehicles[:2])
    assert "vehicles:" not in _screen(few, 120, 40, selected=0)
