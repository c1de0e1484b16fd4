"""The expected response settles on the reference, and integrating against it leaves the
integral at rest while the loop does what its model says."""

from __future__ import annotations

import numpy as np

from gcs.control.refmodel import ReferenceModel
from gcs.control.switching import SwitchableController
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")


def test_the_expected_angle_settles_on_the_reference() -> None:
    _, schedule = lqr_schedule(DEVICE)
    model = ReferenceModel(schedule)
    trace = []
    for _ in range(600):
        trace.append(model.expected())
        model.step(0.1)
    assert trace[0] == 0.0
    assert abs(trace[-1] - 0.1) < 1e-4
    assert max(trace) < 0.1 * 1.05  # no overshoot to speak of


def test_following_the_expected_response_moves_the_integral_by_the_difference() -> None:
    _, schedule = lqr_schedule(DEVICE)
    a = SwitchableController(schedule)
    b = SwitchableController(schedule)
    for c in (a, b):
        c.on_measurement(0, np.array([0.0, 0.0, 0.02, 0.0]))
    a.step(0, 0.1)
    b.step_following(0, 0.1, 0.04)
    assert np.isclose(a.state.integral, schedule.dt_s * (0.1 - a.state.estimate[2]))
    assert np.isclose(b.state.integral, schedule.dt_s * (0.04 - b.state.estimate[2]))
