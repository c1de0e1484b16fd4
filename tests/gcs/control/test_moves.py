"""Planned moves: each unit move is a model trajectory from rest to rest, the planner's sum
of moves is one too and keeps within its torque budget when a move fits, the rise's target
is recovered exactly, and the remote law on the plan gives the plan's own commands."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.control.moves import DURATIONS_S, MovePlanner, RiseInverse, move_family, unit_move
from gcs.control.remote import RemoteController, steady_state
from gcs.control.switching import SwitchableController
from gcs.model.plant import CAMERA_STATE_INDEX
from gcs.model.scenario import Reference, Step
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")


@pytest.fixture(scope="module")
def model() -> tuple[np.ndarray, np.ndarray, float]:
    _, schedule = lqr_schedule(DEVICE)
    return schedule.a, schedule.b, schedule.dt_s


def test_a_unit_move_is_a_model_trajectory_from_rest_to_rest(model) -> None:
    ad, bd, dt = model
    move = unit_move(ad, bd, 1.0, dt)
    x, u = move.states, move.inputs
    assert x.shape == (101, 4) and u.shape == (100, 2)
    np.testing.assert_allclose(x[1:], x[:-1] @ ad.T + u @ bd.T, rtol=1e-9, atol=1e-11)
    x_ss, u_ss = steady_state(ad, bd, 1.0)
    assert np.all(x[0] == 0.0)
    np.testing.assert_allclose(x[-1], x_ss, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(u[-1], u_ss, rtol=1e-9, atol=1e-9)
    camera = x[:, CAMERA_STATE_INDEX]
    # close to the minimum-jerk profile: the least-torque move would swing 57 % the wrong way
    assert camera.min() > -0.15 and camera.max() < 1.15


def test_longer_moves_ask_less_of_the_base_motor(model) -> None:
    ad, bd, dt = model
    peaks = [m.peak_input[0] for m in move_family(ad, bd, dt)]
    assert len(peaks) == len(DURATIONS_S)
    assert all(a > b for a, b in itertools.pairwise(peaks)), peaks
    # the physics the planner is for: a 0.4 s move needs over ten times a 3 s one
    assert peaks[0] > 10 * peaks[DURATIONS_S.index(3.0)]


def test_a_gap_moves_the_plan_on_as_many_samples(model) -> None:
    ad, bd, dt = model
    family = move_family(ad, bd, dt)
    stepwise, jumped = MovePlanner(family, (0.8, 0.8)), MovePlanner(family, (0.8, 0.8))
    for p in (stepwise, jumped):
        p.advance(0.05)
    for _ in range(7):
        stepwise.advance(0.05)
    jumped.advance(0.05, samples=7)
    np.testing.assert_array_equal(jumped.states(0, 50), stepwise.states(0, 50))
    np.testing.assert_array_equal(jumped.inputs(0, 50), stepwise.inputs(0, 50))


def _run(planner: MovePlanner, targets: list[float]) -> tuple[np.ndarray, np.ndarray]:
    xs, us = [], []
    for v in targets:
        planner.advance(v)
        xs.append(planner.states(0, 1)[0].copy())
        us.append(planner.inputs(0, 1)[0].copy())
    return np.array(xs), np.array(us)


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(1, 60), st.floats(-0.2, 0.2, allow_nan=False)),
        min_size=1,
        max_size=6,
    )
)
def test_the_sum_of_moves_is_a_model_trajectory_that_comes_to_rest(model, script) -> None:
    ad, bd, dt = model
    planner = MovePlanner(move_family(ad, bd, dt), (0.8, 0.8))
    targets = [v for hold, v in script for _ in range(hold)]
    targets += [targets[-1]] * (planner.horizon + 2)
    x, u = _run(planner, targets)
    np.testing.assert_allclose(x[1:], x[:-1] @ ad.T + u[:-1] @ bd.T, rtol=1e-9, atol=1e-11)
    x_ss, u_ss = steady_state(ad, bd, 1.0)
    np.testing.assert_allclose(x[-1], targets[-1] * x_ss, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(u[-1], targets[-1] * u_ss, rtol=1e-9, atol=1e-11)


def test_the_duration_is_the_shortest_within_the_budget(model) -> None:
    ad, bd, dt = model
    family = move_family(ad, bd, dt)
    budget = (0.8, 0.8)
    chosen = {}
    for step in (0.001, 0.05, 0.15, 5.0):
        planner = MovePlanner(family, budget)
        _, u = _run(planner, [step] * (planner.horizon + 2))
        fits = [m.duration_s for m in family if np.all(step * m.peak_input <= budget[0])]
        chosen[step] = planner.last_duration_s
        if fits:
            assert chosen[step] == fits[0]
            assert np.max(np.abs(u)) <= budget[0] * (1 + 1e-9)
        else:  # too far for any move: the longest, over the budget
            assert chosen[step] == DURATIONS_S[-1]
            assert np.max(np.abs(u)) > budget[0]
    assert chosen[0.001] == DURATIONS_S[0]
    assert chosen[0.001] < chosen[0.05] < chosen[0.15] < chosen[5.0]


def test_the_rise_is_undone_exactly() -> None:
    dt = 0.01
    reference = Reference(steps=(Step(0.5, 0.1), Step(1.2, -0.05)), smoothing_s=0.3)
    rise = RiseInverse(0.3, dt)
    targets = [rise.target(k, reference.at(k * dt)) for k in range(200)]
    # a step at sample k starts its rise at k + 1: that is where the target shows
    np.testing.assert_allclose(targets[:51], 0.0, atol=1e-12)
    np.testing.assert_allclose(targets[51:121], 0.1, rtol=1e-9)
    np.testing.assert_allclose(targets[121:], -0.05, rtol=1e-9)
    plain = RiseInverse(0.0, dt)
    assert [plain.target(k, v) for k, v in enumerate((0.1, 0.3, -0.2))] == [0.1, 0.3, -0.2]


def test_the_rise_is_undone_across_gaps_and_from_a_late_start() -> None:
    dt = 0.01
    reference = Reference(steps=(Step(0.5, 0.1),), smoothing_s=0.3)
    rise = RiseInverse(0.3, dt)
    # the first sample seen is mid-rise: taken as at rest (there is nothing to undo from)
    assert rise.target(60, reference.at(0.6)) == reference.at(0.6)
    for k in (61, 64, 70, 71, 90):  # gaps of 3, 6 and 19 samples
        assert np.isclose(rise.target(k, reference.at(k * dt)), 0.1, rtol=1e-9)
    # a clock that went back starts again
    assert rise.target(5, 0.02) == 0.02


def _offset(controller: RemoteController, x_t: np.ndarray, u_t: np.ndarray, r: float):
    x_ss, u_ss = steady_state(controller.a, controller.b, 1.0)
    return np.concatenate([(x_t - r * x_ss).reshape(-1), (u_t - r * u_ss).reshape(-1)])


def test_the_law_on_its_plan_gives_the_plans_commands(model) -> None:
    """With the filtered state, the commands planned and kept all on a planned trajectory
    and no integral, every row is the plan's command at the sample it is applied at."""
    ad, bd, dt = model
    _, schedule = lqr_schedule(DEVICE)
    c = RemoteController(schedule)
    planner = MovePlanner(move_family(ad, bd, dt), (0.8, 0.8))
    x, u = _run(planner, [0.1] * 40 + [-0.05] * 40)
    lag, last = c.lag, c.n_ages - 1
    k = 60  # mid-move
    tau = k - lag
    planned = u[tau : k + 1].reshape(-1)
    kept = u[tau : k + 1 + last].reshape(-1)  # by the sample each would be applied at
    r = 0.02  # any reference: the plan, not the reference, is what the rows steer to
    offset = _offset(c, x[k + 1 : k + 2 + last], u[k : k + 2 + last], r)
    rows = c._rows_law(x[tau], planned, kept, 0.0, r, offset)
    np.testing.assert_allclose(rows, u[k + 1 : k + 2 + last], rtol=1e-9, atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_the_precomputed_maps_are_the_law(seed) -> None:
    _, schedule = lqr_schedule(DEVICE)
    c = RemoteController(schedule)
    rng = np.random.default_rng(seed)
    m, lag, ages = c.n_u, c.lag, c.n_ages
    xf = rng.normal(size=c.n_x)
    planned = rng.normal(size=(lag + 1) * m)
    kept = rng.normal(size=(lag + ages) * m)
    q, r = float(rng.normal()), float(rng.normal())
    offset = rng.normal(size=c.offset_size)
    direct = c._rows_law(xf, planned, kept, q, r, offset).reshape(-1)
    w = np.concatenate([xf, planned, kept, [q, r]])
    mapped = c._rows_map @ w + c._offset_map @ offset
    np.testing.assert_allclose(mapped, direct, rtol=1e-9, atol=1e-9)
    plain = c._rows_law(xf, planned, kept, q, r).reshape(-1)
    np.testing.assert_allclose(c._rows_map @ w, plain, rtol=1e-9, atol=1e-9)


def test_tracking_takes_the_integral_against_the_plan() -> None:
    _, schedule = lqr_schedule(DEVICE)
    a = SwitchableController(schedule)
    b = SwitchableController(schedule)
    for c in (a, b):
        c.on_measurement(0, np.array([0.0, 0.0, 0.02, 0.0]))
    a.step(0, 0.1)
    b.step_tracking(0, 0.1, 0.04, np.zeros(b.offset_size))
    assert np.isclose(a.state.integral, schedule.dt_s * (0.1 - a.state.estimate[2]))
    assert np.isclose(b.state.integral, schedule.dt_s * (0.04 - b.state.estimate[2]))
