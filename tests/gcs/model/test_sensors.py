"""Sensor errors: the exact case adds nothing, the bias is the scenario's and drifts as a
random walk of the given density, noise has the given deviation, all seeded; the scenario
keys map per axis onto the channels of the sensor set."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.errors import UsageError
from gcs.model.scenario import load_scenario, parse_scenario
from gcs.model.sensors import SensorErrorModel, SensorErrors
from tests.helpers import PROJECT_ROOT

DEVICE = PROJECT_ROOT / "scenarios" / "device.toml"


def test_exact_errors_are_inactive_and_change_nothing() -> None:
    exact = SensorErrors.exact(4)
    assert not exact.active
    y = np.array([0.1, -0.2, 0.3, 0.4])
    assert np.array_equal(SensorErrorModel(exact, 0.01, 1).corrupt(y, 0), y)


def test_axis_figures_map_onto_the_channels_of_each_sensor_set() -> None:
    full = SensorErrors.for_sensor_rows(
        (0, 1, 2, 3), (1e-3, 2e-3), (3e-3, 4e-3), (5e-3, -6e-3), (7e-5, 8e-5)
    )
    assert full.noise == (1e-3, 3e-3, 2e-3, 4e-3)
    assert full.bias == (0.0, 5e-3, 0.0, -6e-3)
    assert full.drift == (0.0, 7e-5, 0.0, 8e-5)
    camera = SensorErrors.for_sensor_rows(
        (2,), (1e-3, 2e-3), (3e-3, 4e-3), (5e-3, 6e-3), (0.0, 0.0)
    )
    assert camera == SensorErrors((2e-3,), (0.0,), (0.0,))


def test_noise_bias_and_drift_have_their_sizes() -> None:
    """Over 20000 samples: mean = bias, deviation = noise (no drift); with drift only, the
    bias after t seconds spreads as q sqrt(t) over seeds."""
    errors = SensorErrors((0.002, 0.0), (0.0, 0.004), (0.0, 0.0))
    model = SensorErrorModel(errors, 0.01, 7)
    y = np.array([model.corrupt(np.zeros(2), k) for k in range(20000)])
    assert abs(y[:, 0].std() - 0.002) < 0.0001
    assert abs(y[:, 0].mean()) < 0.0001
    assert np.all(y[:, 1] == 0.004)
    drift = SensorErrors((0.0,), (0.0,), (1e-3,))
    ends = []
    for seed in range(300):
        m = SensorErrorModel(drift, 0.01, seed)
        m.corrupt(np.zeros(1), 0)
        ends.append(float(m.corrupt(np.zeros(1), 400)[0]))  # 4 s later
    assert abs(np.std(ends) - 1e-3 * np.sqrt(4.0)) < 0.15 * 1e-3 * np.sqrt(4.0)


def test_the_same_seed_draws_the_same() -> None:
    errors = load_scenario(DEVICE).errors
    a = SensorErrorModel(errors, 0.01, 3)
    b = SensorErrorModel(errors, 0.01, 3)
    ya = [a.corrupt(np.zeros(4), k) for k in range(50)]
    yb = [b.corrupt(np.zeros(4), k) for k in range(50)]
    assert np.array_equal(np.array(ya), np.array(yb))


def test_device_scenario_has_realistic_sensors() -> None:
    scenario = load_scenario(DEVICE)
    assert scenario.errors.active
    assert scenario.errors.bias == (0.0, 0.004, 0.0, -0.004)


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ({"angle_noise_rad": [0.001]}, "sensor_errors.angle_noise_rad"),
        ({"rate_noise_rad_s": [-1.0, 0.0]}, "sensor_errors.rate_noise_rad_s[0]"),
        ({"gyro_bias": [0.0, 0.0]}, "sensor_errors.gyro_bias"),
    ],
)
def test_bad_sensor_errors_name_the_field(table: dict[str, object], field: str) -> None:
    import tomllib

    data = tomllib.loads(DEVICE.read_text())
    data["sensor_errors"] = table
    with pytest.raises(UsageError) as err:
        parse_scenario(data, "x.toml")
    assert str(err.value).startswith(f"x.toml: {field}:"), str(err.value)
    assert "\n" not in str(err.value)
