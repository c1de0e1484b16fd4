"""Scenario files: the shipped ones load, every invalid field is one named error."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.scenario import ScenarioError, load_scenario, parse_scenario
from tests.helpers import PROJECT_ROOT

ROOT = PROJECT_ROOT
PAPER = ROOT / "scenarios" / "paper.toml"


def paper_data() -> dict[str, Any]:
    return tomllib.loads(PAPER.read_text())


def test_paper_scenario_matches_the_paper() -> None:
    s = load_scenario(PAPER)
    assert s.plant.a_cont[1] == (8.96, 0.0, 0.0, 2.43)
    assert s.plant.b_cont[3] == (0.0, 11.3)
    assert s.plant.c.tolist() == [[0.0, 0.0, 1.0, 0.0]]
    assert s.faults.at(0.0).theta == (1.0, 0.7)
    assert s.faults.at(0.0).omega == (0.6,)
    assert s.sc.settings.arrival == pytest.approx(0.7)
    assert s.sc.settings.tau_max == 3
    assert s.dt_s == pytest.approx(0.01)


def test_device_scenario_reports_every_state_with_fault_on_camera() -> None:
    s = load_scenario(ROOT / "scenarios" / "device.toml")
    assert s.plant.sensor_rows == (0, 1, 2, 3)
    assert s.faults.at(0.0).omega == (1.0, 1.0, 0.6, 1.0)
    assert s.faults.sensor_nonlinearity.channels == (2,)


def test_printed_paper_matrix_is_refused_naming_matrix_row_and_sum() -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario(ROOT / "scenarios" / "paper-as-printed.toml")
    msg = str(info.value)
    assert "paper-as-printed.toml" in msg
    assert "links.sc.delay_modes" in msg
    assert "row 2" in msg and "1.6" in msg


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d["links"]["sc"].__setitem__("arrival", 1.5), "links.sc.arrival"),
        (lambda d: d["links"]["ca"].__setitem__("arrival", -0.1), "links.ca.arrival"),
        (lambda d: d["links"]["sc"]["delay_modes"][0].__setitem__(0, -0.2), "links.sc.delay_modes"),
        (lambda d: d["links"]["sc"]["delay_modes"].pop(), "links.sc.delay_modes"),
        (
            lambda d: d["links"]["sc"].__setitem__("delay_modes", [[0.5, 0.4]] * 2),
            "links.sc.delay_modes",
        ),
        (lambda d: d.__setitem__("colour", "red"), "colour"),
        (lambda d: d["plant"].__setitem__("dt_s", "fast"), "plant.dt_s"),
        (lambda d: d["plant"].__setitem__("b", [[0.0]] * 4), "plant.b"),
        (lambda d: d["plant"].__setitem__("sensors", "lidar"), "plant.sensors"),
        (lambda d: d["faults"].__setitem__("theta", [1.0]), "faults.theta"),
        (lambda d: d["design"].__setitem__("omega_min", 2.0), "design.omega_min"),
        (lambda d: d["links"]["sc"].__setitem__("bogus", 1), "links.sc.bogus"),
        (lambda d: d.pop("links"), "links"),
    ],
)
def test_each_invalid_field_is_named(mutate: Any, field: str) -> None:
    data = paper_data()
    mutate(data)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "x.toml")
    assert info.value.field.startswith(field), str(info.value)
    assert str(info.value).startswith("x.toml: ")
    assert "\n" not in str(info.value)


def test_missing_file_and_bad_toml(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match=r"bad\.toml: toml"):
        load_scenario(bad)


KEYS = st.sampled_from(["arrival", "duplicate_probability", "initial_mode"])
VALUES = st.one_of(
    st.floats(allow_nan=True),
    st.text(max_size=3),
    st.booleans(),
    st.lists(st.integers(), max_size=2),
)


@settings(max_examples=60, deadline=None)
@given(link=st.sampled_from(["sc", "ca"]), key=KEYS, value=VALUES)
def test_random_bad_values_never_escape_as_other_errors(link: str, key: str, value: Any) -> None:
    data = copy.deepcopy(paper_data())
    data["links"][link][key] = value
    try:
        parse_scenario(data, "p.toml")
    except ScenarioError as exc:
        assert exc.field.startswith(f"links.{link}.")


def test_fingerprint_tracks_design_inputs_only() -> None:
    a = parse_scenario(paper_data(), "a.toml")
    data = paper_data()
    data["reference"]["steps"][0]["value_rad"] = 0.05
    assert parse_scenario(data, "b.toml").fingerprint == a.fingerprint
    data["links"]["ca"]["arrival"] = 0.8
    assert parse_scenario(data, "c.toml").fingerprint != a.fingerprint
