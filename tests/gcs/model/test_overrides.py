"""Scenario values set by key path: grids, and refusals as one line naming the key."""

from __future__ import annotations

import pytest

from gcs.errors import UsageError
from gcs.model.overrides import apply_overrides, grid_points, overridden, parse_axis
from gcs.model.scenario import read_scenario_data
from tests.helpers import PROJECT_ROOT

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")


def test_a_grid_includes_its_stop_and_prints_round() -> None:
    axis = parse_axis("links.sc.arrival=0.2:0.9:0.05")
    assert axis.keys == ("links.sc.arrival",)
    assert len(axis.values) == 15 and axis.values[0] == 0.2 and axis.values[-1] == 0.9
    assert axis.values[3] == 0.35
    assert parse_axis("faults.omega=0.5,0.7").values == (0.5, 0.7)
    both = parse_axis("links.sc.arrival,links.ca.arrival=0.5:0.6:0.1")
    assert grid_points([both]) == [
        {"links.sc.arrival": 0.5, "links.ca.arrival": 0.5},
        {"links.sc.arrival": 0.6, "links.ca.arrival": 0.6},
    ]
    two = grid_points([parse_axis("faults.omega=0.5,0.6"), parse_axis("faults.theta[1]=1,2,3")])
    assert len(two) == 6 and two[1] == {"faults.omega": 0.5, "faults.theta[1]": 2.0}


def test_overrides_reach_nested_keys_and_list_entries() -> None:
    data = read_scenario_data(DEVICE)
    scenario = overridden(
        data, DEVICE, {"links.ca.arrival": 0.55, "faults.theta[1]": 0.4, "faults.omega": 0.9}
    )
    assert scenario.ca.settings.arrival == 0.55
    assert scenario.faults.initial.theta == (1.0, 0.4)
    assert scenario.faults.initial.omega[scenario.plant.camera_output_index] == 0.9
    assert read_scenario_data(DEVICE) == data  # the document itself is left alone
    # a table the file leaves to its defaults is made
    assert apply_overrides({}, {"gcs.loss_margin": 0.1}) == {"gcs": {"loss_margin": 0.1}}


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ("links.sc.arrival", "--over: expected KEY=START:STOP:STEP, got 'links.sc.arrival'"),
        ("links.sc.arrival=0.9:0.2:0.1", "--over links.sc.arrival: STOP 0.2 is below START 0.9"),
        ("links.sc.arrival=0.2:0.9:0", "--over links.sc.arrival: STEP must be > 0, got 0"),
        ("links.sc.arrival=a:b:c", "--over links.sc.arrival: expected numbers START:STOP:STEP"),
        ("links..arrival=0.5", "--over links..arrival: not a key path"),
        (
            "links.sc.arrival=1.2",
            "--over links.sc.arrival: links.sc.arrival: must be <= 1, got 1.2",
        ),
        ("links.sc.arival=0.5", "--over links.sc.arival: links.sc.arival: unknown key"),
        ("faults.theta[5]=0.5", "--over faults.theta[5]: no element [5] in the scenario"),
        ("faults.theta[1]=1.5", "--over faults.theta[1]: faults.theta[1]: must be <= 1, got 1.5"),
    ],
)
def test_bad_overrides_are_one_line_naming_the_key(over: str, message: str) -> None:
    data = read_scenario_data(DEVICE)
    with pytest.raises(UsageError) as err:
        for point in grid_points([parse_axis(over)]):
            overridden(data, DEVICE, point)
    assert str(err.value).startswith(message), str(err.value)
    assert "\n" not in str(err.value)
