"""The active controller: accommodation puts the true camera angle where it is asked (the
passive loop settles a fifth short), its maps are consistent, and the selector flies the
narrowest box holding the estimate, changes only at dwell epochs, and leaves a box the
estimate left at once."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gcs.control.active import (
    ActiveController,
    ScheduleSelector,
    SelectionPolicy,
    design_box,
    intervals,
)
from gcs.control.bank import BankMember, ScheduleBank
from gcs.control.faultstate import FaultBox, FaultEstimate
from gcs.control.remote import RemoteController
from gcs.verify.campaign import loop_setup
from gcs.verify.pointing import step_pointing, step_windows
from gcs.verify.simloop import run_loop
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")
WHOLE = FaultBox((0.5, 0.5), (1.0, 1.0), 0.5, 1.0)
LOW = FaultBox((0.7, 0.5), (1.0, 0.8), 0.5, 0.8)
HIGH = FaultBox((0.7, 0.7), (1.0, 1.0), 0.7, 1.0)


def _bank(scenario, *members: BankMember) -> ScheduleBank:
    """A bank of ``members`` for ``scenario`` (the first the fallback), dwell 10 samples."""
    return ScheduleBank(scenario.name, scenario.fingerprint, members, 10)


def _model_gain(scenario, schedule) -> tuple[float, ...]:
    plant = scenario.plant
    return schedule.model_gains(plant.discrete()[1], plant.c, plant.camera_output_index)[0]


def estimate(omega: float, theta: tuple[float, float], std: float = 0.01) -> FaultEstimate:
    return FaultEstimate(
        stamp=0,
        omega=omega,
        omega_std=std,
        omega_estimated=True,
        theta=theta,
        theta_std=(std, std),
        gyro_bias_rad_s=(),
        gyro_bias_std_rad_s=(),
        identified=True,
        changes=0,
        last_change=None,
        unknown_commands=0,
    )


def test_accommodation_points_the_true_angle_where_asked() -> None:
    """device.toml, exact sensors, the LQR schedule: passive settles about a fifth short of
    the first step; active, on planned moves, within 1 % of every step (the last second
    before the next change), the return to 0 at 10 s too, held only 2 s, and with less
    torque than the passive loop asks for."""
    scenario, schedule = lqr_schedule(DEVICE)
    scenario = dataclasses.replace(scenario, sensor_errors=None)
    setup = loop_setup(scenario)
    windows = step_windows(scenario.reference, 12.0)
    assert [w.at_s for w in windows] == [1.0, 6.0, 10.0]
    passive = run_loop(setup, RemoteController(schedule), 12.0, 2, keep_trace=True)
    active = run_loop(
        setup,
        ActiveController(scenario, ScheduleBank.single(schedule, design_box(scenario))),
        12.0,
        2,
        keep_trace=True,
    )
    assert passive.camera_rad is not None and active.camera_rad is not None
    p = step_pointing(passive.camera_rad, scenario.dt_s, windows)
    a = step_pointing(active.camera_rad, scenario.dt_s, windows)
    assert p[0].error_share > 0.1, p
    assert all(abs(step.error_share) < 0.01 for step in a), a
    assert max(active.max_abs_input) < max(passive.max_abs_input)


def test_predistortion_and_the_echo_map_are_inverse() -> None:
    scenario, schedule = lqr_schedule(DEVICE)
    c = ActiveController(scenario, ScheduleBank.single(schedule, design_box(scenario)))
    c._theta_used = (0.8, 0.6)
    rows = np.array([[0.2, -0.1], [0.05, 0.3], [-0.4, 0.0], [0.1, 0.1]])
    sent = c.predistort(rows)
    assert not np.allclose(sent, rows)
    back = np.array([c._to_controller(r) for r in sent])
    assert np.allclose(back, rows, atol=1e-10)


def test_the_camera_reading_is_turned_back_into_the_angle() -> None:
    scenario, schedule = lqr_schedule(DEVICE)
    c = ActiveController(scenario, ScheduleBank.single(schedule, design_box(scenario)))
    c._omega_used = 0.6
    c._bias_used = np.array([0.004, -0.004])
    angle = 0.1
    y = np.array([0.0, 0.004, 0.6 * angle + 0.7 * angle * np.cos(angle), -0.004])
    assert np.allclose(c.correct(y), [0.0, 0.0, angle, 0.0], atol=1e-12)


def test_intervals_are_cut_to_what_an_effectiveness_can_be() -> None:
    theta, omega = intervals(estimate(0.99, (1.0, 0.5)), 3.0)
    assert theta[0] == (0.97, 1.0) and omega is not None and omega[1] == 1.0


def test_the_selector_waits_for_an_epoch_then_flies_the_narrowest_box() -> None:
    sel = ScheduleSelector((WHOLE, LOW, HIGH), SelectionPolicy(dwell_samples=100))
    assert not sel.update(0, None)  # the first epoch starts; nothing known yet
    assert not sel.update(50, estimate(0.6, (1.0, 0.7)))  # mid-epoch: no change
    assert sel.update(100, estimate(0.6, (1.0, 0.7)))
    assert sel.index == 1 and sel.switches == 1
    # still inside at the next epoch: no switch
    assert not sel.update(200, estimate(0.62, (0.98, 0.7)))


def test_an_estimate_leaving_the_box_sends_it_back_at_once() -> None:
    sel = ScheduleSelector((WHOLE, LOW, HIGH), SelectionPolicy(dwell_samples=100))
    sel.update(0, None)
    sel.update(100, estimate(0.6, (1.0, 0.7)))
    assert sel.index == 1
    assert sel.update(137, estimate(0.85, (1.0, 0.7)))  # omega left [0.5, 0.8]
    assert sel.index == 0 and "left the box" in sel.reason
    assert not sel.update(150, estimate(0.85, (1.0, 0.85)))  # not an epoch
    assert sel.update(237, estimate(0.85, (1.0, 0.85)))  # epochs restart at the exit
    assert sel.index == 2


def test_an_estimate_at_the_whole_boxes_edge_does_not_keep_a_member_out() -> None:
    sel = ScheduleSelector((WHOLE, LOW), SelectionPolicy(dwell_samples=10))
    sel.update(0, None)
    assert sel.update(10, estimate(0.6, (1.0, 0.5)))  # theta2 at 0.5, as LOW's edge
    assert sel.index == 1


def test_a_bank_member_with_another_model_cannot_be_flown() -> None:
    scenario, schedule = lqr_schedule(DEVICE)
    other = dataclasses.replace(
        schedule, bd_nominal=tuple(tuple(2 * v for v in r) for r in schedule.bd_nominal)
    )
    bank = _bank(scenario, BankMember(WHOLE, schedule), BankMember(LOW, other))
    # refused when the controller is built (it prepares every member's law then) ...
    with pytest.raises(ValueError, match="bd_nominal differs"):
        ActiveController(scenario, bank)
    # ... or, left to the first switch, at the switch
    c = ActiveController(scenario, bank, prepare=False)
    with pytest.raises(ValueError, match="bd_nominal differs"):
        c.inner.switch_to(other)


def test_an_estimate_outside_the_whole_box_flies_no_member() -> None:
    """omega 0.4 is below every member's box and the whole box's: the fallback stays."""
    sel = ScheduleSelector((WHOLE, LOW), SelectionPolicy(dwell_samples=10))
    sel.update(0, None)
    assert not sel.update(10, estimate(0.4, (1.0, 0.7)))
    assert sel.index == 0
    sel.update(20, estimate(0.6, (1.0, 0.7)))
    assert sel.index == 1
    assert sel.update(25, estimate(0.4, (1.0, 0.7)))  # left it: back at once
    assert sel.index == 0


def test_the_feedforward_budget_is_what_the_weakest_motor_gives() -> None:
    """At theta 0.5, ``0.5 u + 0.6 u cos u`` stops increasing at u = 1.23 N m, where it
    gives 0.86; over the model gain that is the most the planned moves may ask for. Without
    the nonlinearity the motor gives theta_min times its full scale, and a nonlinearity on
    one channel leaves the other linear."""
    from gcs.control.active import feedforward_budget
    from gcs.model.faults import Nonlinearity

    scenario, schedule = lqr_schedule(DEVICE)
    gain = _model_gain(scenario, schedule)
    budget = feedforward_budget(scenario, WHOLE, gain)
    reach = [b * g for b, g in zip(budget, gain, strict=True)]
    assert np.allclose(reach, 0.86, atol=0.01), reach
    # a narrower box's weakest motor is stronger
    assert all(n > b for n, b in zip(feedforward_budget(scenario, HIGH, gain), budget, strict=True))

    def with_g(g: Nonlinearity):
        return dataclasses.replace(
            scenario, faults=dataclasses.replace(scenario.faults, actuator_nonlinearity=g)
        )

    full_scale = scenario.vehicle.input_full_scale
    expect = [0.5 * f / g for f, g in zip(full_scale, gain, strict=True)]
    linear = feedforward_budget(with_g(Nonlinearity("none", 0.0)), WHOLE, gain)
    assert np.allclose(linear, expect, rtol=1e-9)
    second_only = feedforward_budget(with_g(Nonlinearity("v_cos_v", 0.6, (1,))), WHOLE, gain)
    assert np.isclose(second_only[0], linear[0], rtol=1e-9)
    assert np.isclose(second_only[1], budget[1], rtol=1e-9)


def test_the_budget_follows_the_schedule_flown() -> None:
    """A member's box has stronger weakest motors than the whole box: its moves may ask
    for more, and back on the fallback for the whole box's again."""
    from gcs.control.active import feedforward_budget

    scenario, schedule = lqr_schedule(DEVICE)
    c = ActiveController(
        scenario, _bank(scenario, BankMember(WHOLE, schedule), BankMember(HIGH, schedule))
    )
    gain = _model_gain(scenario, schedule)
    whole, high = (np.asarray(feedforward_budget(scenario, b, gain)) for b in (WHOLE, HIGH))
    assert np.array_equal(c.planner.budget, whole)
    for sample, index in ((0, 1), (1, 0)):
        c.selector.update = lambda _s, _e, i=index: bool(setattr(c.selector, "index", i)) or True
        c.step(sample, 0.0)
        assert np.array_equal(c.planner.budget, high if index else whole)


def test_predistortion_inverts_g_only_where_it_acts() -> None:
    """g on motor 2 alone: motor 1's command is the torque over theta, motor 2's inverts g."""
    from gcs.control.correction import forward
    from gcs.model.faults import Nonlinearity

    scenario, schedule = lqr_schedule(DEVICE)
    g = Nonlinearity("v_cos_v", 0.6, (1,))
    scenario = dataclasses.replace(
        scenario, faults=dataclasses.replace(scenario.faults, actuator_nonlinearity=g)
    )
    c = ActiveController(scenario, ScheduleBank.single(schedule, design_box(scenario)))
    c._theta_used = (0.8, 0.6)
    gain = _model_gain(scenario, schedule)
    sent = c.predistort(np.array([[0.3, 0.3]]))[0]
    assert np.isclose(sent[0], gain[0] * 0.3 / 0.8, rtol=1e-12)
    assert np.isclose(forward(sent[1], 0.6, g.on_channel(1)), gain[1] * 0.3, rtol=1e-9)
    assert not np.isclose(sent[1], gain[1] * 0.3 / 0.6)
