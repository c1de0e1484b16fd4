"""Exchanging schedules keeps the controller's state and changes only its gains."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gcs.control.switching import SwitchableController, same_model
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")


def test_a_switch_keeps_the_state_and_takes_the_new_gains() -> None:
    _, schedule = lqr_schedule(DEVICE)
    faster = dataclasses.replace(
        schedule, gains=tuple(tuple(tuple(1.5 * v for v in r) for r in k) for k in schedule.gains)
    )
    assert same_model(schedule, faster) is None
    c = SwitchableController(schedule)
    for k in range(10):
        c.on_measurement(k, np.array([0.0, 0.0, 0.01 * k, 0.1]))
        c.step(k, 0.05)
    before = c.state
    c.switch_to(faster)
    after = c.state
    assert np.array_equal(before.estimate, after.estimate) and before.integral == after.integral
    assert np.allclose(c.k[0], 1.5 * np.array(schedule.gains[0]))


def test_a_schedule_of_another_model_is_refused() -> None:
    _, schedule = lqr_schedule(DEVICE)
    other = dataclasses.replace(schedule, sc_lag_samples=schedule.sc_lag_samples + 1)
    assert same_model(schedule, other) is not None
    with pytest.raises(ValueError, match="cannot switch"):
        SwitchableController(schedule).switch_to(other)


def test_a_prepared_schedule_flies_as_one_built_at_the_switch() -> None:
    _, schedule = lqr_schedule(DEVICE)
    faster = dataclasses.replace(
        schedule, gains=tuple(tuple(tuple(1.5 * v for v in r) for r in k) for k in schedule.gains)
    )
    prepared, built = SwitchableController(schedule), SwitchableController(schedule)
    prepared.prepare([schedule, faster])
    assert prepared.schedule is schedule  # preparing does not switch
    offset = np.linspace(-0.01, 0.01, prepared.offset_size)
    for k in range(12):
        for c in (prepared, built):
            if k == 5:
                c.switch_to(faster)
            c.on_measurement(k, np.array([0.0, 0.0, 0.01 * k, 0.1]))
        a = prepared.step_tracking(k, 0.05, 0.04, offset)
        b = built.step_tracking(k, 0.05, 0.04, offset)
        assert np.array_equal(a.u_by_age, b.u_by_age)
    prepared.switch_to(schedule)
    assert prepared.schedule is schedule and np.array_equal(prepared.k[0], schedule.gains[0])
