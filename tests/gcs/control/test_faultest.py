"""The fault estimator on the virtual-clock loop (device.toml's network, faults and
sensors): it finds omega, theta and the gyro biases once the loop moves, stays put and
says it does not know at rest, and follows a change of the faults, widening only what the
change can have touched."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np

from gcs.control.active import ActiveController, design_box, estimator_config
from gcs.control.bank import ScheduleBank
from gcs.control.faultest import FaultEstimator
from gcs.control.faultstate import FaultEstimate
from gcs.model.scenario import Reference, Scenario, load_scenario
from gcs.verify.campaign import loop_setup
from gcs.verify.simloop import run_loop
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")
CHANGE = str(PROJECT_ROOT / "scenarios" / "device-fault-change.toml")


@cache
def _schedule(path: str) -> object:
    return lqr_schedule(path)[1]


def fly(scenario: Scenario, duration_s: float, seed: int) -> list[tuple[int, FaultEstimate]]:
    """Each tick's estimate of the active controller (the LQR schedule, no LMIs)."""
    schedule = _schedule(scenario.path)
    controller = ActiveController(
        scenario,
        ScheduleBank.single(schedule, design_box(scenario)),  # type: ignore[arg-type]
    )
    seen: list[tuple[int, FaultEstimate]] = []
    step = controller.step

    def recording(sample: int, reference: float) -> object:
        command = step(sample, reference)
        if controller.estimator.estimate is not None:
            seen.append((sample, controller.estimator.estimate))
        return command

    controller.step = recording  # type: ignore[method-assign]
    result = run_loop(loop_setup(scenario), controller, duration_s, seed)
    assert not result.diverged
    return seen


def test_it_finds_the_faults_and_the_gyro_biases_once_the_loop_moves() -> None:
    scenario = load_scenario(DEVICE)
    e = fly(scenario, 6.0, seed=3)[-1][1]
    assert abs(e.omega - 0.6) < 0.03, e
    assert abs(e.theta[1] - 0.7) < 0.03, e
    assert abs(e.theta[0] - 1.0) < 0.1, e
    assert np.allclose(e.gyro_bias_rad_s, (0.004, -0.004), atol=0.001), e
    assert e.omega_std < 0.02 and e.theta_std[1] < 0.02
    assert e.changes == 0


def test_at_rest_it_does_not_drift_and_says_it_does_not_know() -> None:
    """With the reference at 0 only the sensors' noise moves the loop: what it learns from
    that is consistent with the truth (within 3 sigma at every tick), and it says the
    values are not identified."""
    scenario = dataclasses.replace(load_scenario(DEVICE), reference=Reference())
    seen = fly(scenario, 8.0, seed=4)
    for _, e in seen[100:]:
        assert abs(e.omega - 0.6) < 3 * e.omega_std + 1e-3, e
        assert abs(e.theta[1] - 0.7) < 3 * e.theta_std[1] + 1e-3, e
        assert abs(e.theta[0] - 1.0) < 3 * e.theta_std[0] + 1e-3, e
    last = seen[-1][1]
    assert not last.identified
    assert last.theta_std[0] > 0.05  # motor 1 barely moved
    assert last.changes == 0


def test_a_change_at_rest_is_found_and_followed_within_a_second() -> None:
    scenario = load_scenario(CHANGE)
    seen = fly(scenario, 9.5, seed=5)
    after = {s: e for s, e in seen if s >= 900}  # from 9 s, a second after the change
    first = after[min(after)]
    assert abs(first.omega - 0.8) < 0.05, first
    assert abs(first.theta[1] - 0.5) < 0.05, first
    assert first.changes >= 1
    # the camera channel found it: omega and motor 2 were widened, motor 1 was not
    assert first.theta_std[0] < 0.05, first


def test_reset_keeps_what_it_learnt_of_the_faults() -> None:
    scenario = load_scenario(DEVICE)
    estimator = FaultEstimator(estimator_config(scenario))
    estimator.z[estimator.i_omega] = 0.61
    estimator.reset()
    assert estimator.z[estimator.i_omega] == 0.61
    assert estimator.estimate is None  # until a measurement starts the state again
