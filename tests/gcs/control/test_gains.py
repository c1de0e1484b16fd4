"""What a gain schedule says about the model it was designed on."""

from __future__ import annotations

from dataclasses import replace

import pytest

from gcs.design.designer import nominal_schedule
from gcs.model.scenario import load_scenario
from tests.helpers import PROJECT_ROOT

DEVICE = PROJECT_ROOT / "scenarios" / "device.toml"


def test_the_model_gains_are_read_back_from_the_model_and_not_from_the_box() -> None:
    scenario = load_scenario(DEVICE)
    plant = scenario.plant
    bd, c, cam = plant.discrete()[1], plant.c, plant.camera_output_index
    schedule = nominal_schedule(scenario, actuator_gain=(0.7, 1.3), sensor_gain=0.8)
    theta, sensor = schedule.model_gains(bd, c, cam)
    assert theta == pytest.approx((0.7, 1.3), rel=1e-9)
    assert sensor == pytest.approx(0.8, rel=1e-9)
    # a certified box narrowed after the design leaves the model as it was
    box = replace(schedule.certified.box, theta_max=(1.0, 0.5))
    narrowed = replace(schedule, certified=replace(schedule.certified, box=box))
    assert narrowed.model_gains(bd, c, cam) == (theta, sensor)
