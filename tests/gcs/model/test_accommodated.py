"""The accommodated loop's net gains: for any truth and estimate in the fault box and any
command and angle within the design's amplitudes, the gain the loop sees is in the box
:func:`accommodated_box` says; the whole box of device.toml lies inside its gains'
certified box."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.control.correction import forward, invert
from gcs.model.accommodated import Bounds, accommodated_box, within
from gcs.model.faultbox import requested_box
from gcs.model.faults import Nonlinearity
from gcs.model.scenario import load_scenario
from tests.helpers import PROJECT_ROOT

G = Nonlinearity("v_cos_v", 0.6)
F = Nonlinearity("v_cos_v", 0.7)
BOX = accommodated_box((0.5, 0.5), (1.0, 1.0), 0.5, 1.0, G, F, Bounds(0.5, 0.3), (0.9, 0.9), 0.92)
unit = st.floats(0.5, 1.0)


@settings(derandomize=True, max_examples=300)
@given(theta=unit, theta_hat=unit, command=st.floats(-0.45, 0.45).filter(lambda v: abs(v) > 1e-6))
def test_actuator_gain_stays_in_the_box(theta: float, theta_hat: float, command: float) -> None:
    """The motor gives theta u + g(u) for the u sent to give 0.9 * command at theta_hat."""
    u = invert(0.9 * command, theta_hat, G)
    assert abs(u) <= 0.5
    gain = forward(u, theta, G) / command
    assert BOX.actuator_min[0] - 1e-12 <= gain <= BOX.actuator_max[0] + 1e-12


@settings(derandomize=True, max_examples=300)
@given(omega=unit, omega_hat=unit, angle=st.floats(-0.2, 0.2).filter(lambda v: abs(v) > 1e-6))
def test_sensor_gain_stays_in_the_box(omega: float, omega_hat: float, angle: float) -> None:
    reading = forward(angle, omega, F)
    corrected = 0.92 * invert(reading, omega_hat, F)
    assert abs(corrected / 0.92) <= 0.3
    gain = corrected / angle
    assert BOX.sensor_min - 1e-12 <= gain <= BOX.sensor_max + 1e-12


def test_the_box_is_centred_on_the_model_gains() -> None:
    assert math.isclose(BOX.actuator_center[0], 0.9)
    assert math.isclose(BOX.sensor_center, 0.92)


def test_device_whole_box_accommodated_lies_in_the_passive_certificate() -> None:
    scenario = load_scenario(PROJECT_ROOT / "scenarios" / "device.toml")
    passive = requested_box(scenario)
    d = scenario.design
    accommodated = accommodated_box(
        d.theta_min,
        d.theta_max,
        d.omega_min,
        d.omega_max,
        scenario.faults.actuator_nonlinearity,
        scenario.faults.sensor_nonlinearity,
        Bounds(d.input_bound, d.output_bound_rad),
        passive.actuator_center,
        passive.sensor_center,
    )
    assert within(accommodated, passive)
    assert not within(passive, accommodated)
