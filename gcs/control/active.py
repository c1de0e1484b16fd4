"""The active fault-tolerant controller: estimate the faults, correct for them, and fly the
narrowest certified schedule whose box holds the estimate.

Around the remote controller (:class:`gcs.control.switching.SwitchableController`) it adds

1. **Fault estimation** (:class:`gcs.control.faultest.FaultEstimator`): fed the raw sensor
   packets and echoes, as the controller is.
2. **Accommodation** with the estimate clamped to the box of the schedule in use:

   - the camera reading is turned back into the angle (``f`` inverted at the estimated
     ``omega``, :mod:`gcs.control.correction`) and the rate channels lose their estimated
     gyro bias, before the controller's estimator fuses them;
   - each command row is pre-distorted so that the faulted motor gives the torque the
     controller asks for (``theta u + g(u)`` inverted at the estimated ``theta``), and the
     echoes of applied commands are mapped back the same way.

   Both are scaled to the schedules' own model gains (the centre of the fallback's box), so
   that with a right estimate the controller's model is exact, and with any estimate in the
   box the loop's net gains stay inside the box the schedule is certified for
   (:func:`gcs.model.accommodated.accommodated_box`).
3. **Switching** (:class:`ScheduleSelector`): at multiples of the bank's dwell time the
   narrowest member whose box holds the estimate, widened by ``enter_sigmas`` standard
   deviations, is flown; it is left for the fallback as soon as the estimate, widened by
   ``stay_sigmas``, leaves its box (a fault that changed makes the narrow certificate void).
4. **Planned moves** (:mod:`gcs.control.moves`): with the model made exact by the
   accommodation, the loop follows a planned trajectory toward the target rather than
   steering to the reference's equilibrium, within the torque the weakest motor of the
   flown schedule's box gives (:func:`feedforward_budget`); the integral runs against the
   plan.

With a bank of one schedule (the gains file alone) it is accommodation without switching.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from gcs.control.bank import ScheduleBank
from gcs.control.correction import forward, invert, monotone_limit
from gcs.control.faultest import FaultEstimator, FaultEstimatorConfig
from gcs.control.faultstate import ActiveState, FaultBox, FaultEstimate, ScheduleInUse
from gcs.control.interface import CommandSet, ControllerState
from gcs.control.moves import MovePlanner, RiseInverse, move_family
from gcs.control.remote import steady_state
from gcs.control.switching import SwitchableController
from gcs.model.plant import CAMERA_STATE_INDEX
from gcs.model.scenario import Scenario
from gcs.model.sensors import RATE_STATES

Vector = NDArray[np.float64]
#: Samples before its own whose applied command each echo repeats (as
#: :data:`gcs.wire.protocol.ECHO_HISTORY`): the fault estimator waits for them.
ECHO_SAMPLES = 4
#: Floors of the measurement noise the estimator assumes (angle rad, rate rad/s): with exact
#: sensors a zero would make it trust the model beyond its rounding.
NOISE_FLOOR = (2e-4, 5e-4)


def design_box(scenario: Scenario) -> FaultBox:
    """The scenario's fault box (``[design]`` theta and omega ranges)."""
    d = scenario.design
    return FaultBox(d.theta_min, d.theta_max, d.omega_min, d.omega_max)


def estimator_config(scenario: Scenario, **changes: object) -> FaultEstimatorConfig:
    """The fault estimator for ``scenario``: its plant and nonlinearities, its sensors'
    noise (with floors), the fault box as prior, and a lag that lets every measurement
    within the S/C delay bound and every echo that can tell an applied command arrive."""
    plant = scenario.plant
    ad, bd = plant.discrete()
    d = scenario.design
    rows = plant.sensor_rows
    noise = tuple(
        max(sigma, NOISE_FLOOR[1] if s in RATE_STATES else NOISE_FLOOR[0])
        for sigma, s in zip(scenario.errors.noise, rows, strict=True)
    )
    drift = max((v for v in scenario.errors.drift), default=0.0)
    config = FaultEstimatorConfig(
        ad=tuple(tuple(float(v) for v in row) for row in ad),
        bd=tuple(tuple(float(v) for v in row) for row in bd),
        sensor_rows=rows,
        actuator_nonlinearity=scenario.faults.actuator_nonlinearity,
        sensor_nonlinearity=scenario.faults.sensor_nonlinearity,
        input_limit=scenario.vehicle.input_full_scale,
        lag_samples=scenario.sc.settings.tau_max + ECHO_SAMPLES,
        dt_s=scenario.dt_s,
        noise=noise,
        # the box's centre, a standard deviation of half its width: a value anywhere in the
        # box is within 1 sigma, and one a little outside it is not ruled out
        omega_prior=((d.omega_min + d.omega_max) / 2, max(0.05, (d.omega_max - d.omega_min) / 2)),
        theta_prior=tuple(
            ((lo + hi) / 2, max(0.05, (hi - lo) / 2))
            for lo, hi in zip(d.theta_min, d.theta_max, strict=True)
        ),
        bias_walk=max(1e-5, 2 * drift),
        estimate_omega=CAMERA_STATE_INDEX in rows and len(rows) > 1,
    )
    return replace(config, **changes)  # type: ignore[arg-type]


#: The share of the torque each motor can give (at the box's weakest) that the planned
#: moves may ask for: the rest is the feedback's.
FEEDFORWARD_SHARE = 1.0


def feedforward_budget(
    scenario: Scenario, box: FaultBox, model_gain: Sequence[float]
) -> tuple[float, ...]:
    """The most torque, per input and in the controller's terms, the planned moves ask for.

    A motor of effectiveness ``theta`` gives ``theta u + g(u)``, increasing only up to the end
    of its branch (:func:`gcs.control.correction.monotone_limit`) or its full scale; the
    weakest ``theta`` of ``box`` gives the least there. :data:`FEEDFORWARD_SHARE` of it,
    over the model gain that accommodation aims at (``GainSchedule.model_gains``)."""
    g = scenario.faults.actuator_nonlinearity
    out = []
    for i, (theta, limit, gain) in enumerate(
        zip(box.theta_min, scenario.vehicle.input_full_scale, model_gain, strict=True)
    ):
        n = g.on_channel(i)
        end = min(monotone_limit(theta, n), float(limit))
        out.append(FEEDFORWARD_SHARE * forward(end, theta, n) / gain)
    return tuple(out)


@dataclass(frozen=True)
class SelectionPolicy:
    """When the selector changes schedule (see the module docstring)."""

    dwell_samples: int
    enter_sigmas: float = 3.0
    stay_sigmas: float = 2.0


#: Effectiveness lies in [0, 1] (1: healthy): an interval is cut to it, so that a healthy
#: motor's estimate fits a box that ends at 1.
EFFECTIVENESS = (0.0, 1.0)


def _interval(value: float, std: float, sigmas: float) -> tuple[float, float]:
    lo, hi = EFFECTIVENESS
    return (max(lo, value - sigmas * std), min(hi, value + sigmas * std))


def intervals(
    estimate: FaultEstimate, sigmas: float
) -> tuple[tuple[tuple[float, float], ...], tuple[float, float] | None]:
    """Each theta's and omega's ``estimate +- sigmas * std``, cut to ``[0, 1]`` (omega None:
    not estimated)."""
    theta = tuple(
        _interval(t, s, sigmas) for t, s in zip(estimate.theta, estimate.theta_std, strict=True)
    )
    omega = (
        _interval(estimate.omega, estimate.omega_std, sigmas) if estimate.omega_estimated else None
    )
    return theta, omega


class ScheduleSelector:
    """Which member of a bank to fly (sans-IO: told the sample and the estimate)."""

    def __init__(self, boxes: tuple[FaultBox, ...], policy: SelectionPolicy) -> None:
        self.boxes = boxes
        self.policy = policy
        self.index = 0
        self.since = 0
        self.reason = "start: the whole-box schedule"
        self.switches = 0
        self._epoch_start: int | None = None

    def _intervals(
        self, estimate: FaultEstimate, sigmas: float
    ) -> tuple[tuple[tuple[float, float], ...], tuple[float, float] | None] | None:
        """The estimate's intervals cut to the whole box: where a member's box ends where the
        whole box does, the fallback is certified no further than the member, so an
        estimate at that edge is no reason to prefer it (leaving the whole box is the
        alarm's business, not the selector's). None when an interval lies wholly outside
        the whole box: then no member is certified for it, and neither is the fallback."""
        theta, omega = intervals(estimate, sigmas)
        whole = self.boxes[0]
        cut = tuple(
            (max(lo, w_lo), min(hi, w_hi))
            for (lo, hi), w_lo, w_hi in zip(theta, whole.theta_min, whole.theta_max, strict=True)
        )
        if omega is not None:
            omega = (max(omega[0], whole.omega_min), min(omega[1], whole.omega_max))
        if any(lo > hi for lo, hi in (*cut, *([omega] if omega is not None else []))):
            return None
        return cut, omega

    def update(self, sample: int, estimate: FaultEstimate | None) -> bool:
        """Decide for ``sample``; True when the schedule changed."""
        if self._epoch_start is None:
            self._epoch_start = sample
            self.since = sample
        if estimate is None or len(self.boxes) == 1:
            return False
        if self.index != 0:
            stay = self._intervals(estimate, self.policy.stay_sigmas)
            if stay is None or not self.boxes[self.index].contains(*stay):
                self._epoch_start = sample
                return self._switch(0, sample, "estimate left the box: back to the whole box")
        dwell = self.policy.dwell_samples
        if dwell <= 0 or (sample - self._epoch_start) % dwell != 0:
            return False
        enter = self._intervals(estimate, self.policy.enter_sigmas)
        if enter is None:
            return False
        fits = [i for i, box in enumerate(self.boxes) if box.contains(*enter)]
        if not fits:
            return False
        best = min(fits, key=lambda i: (self.boxes[i].volume, i))
        if best == self.index:
            return False
        return self._switch(best, sample, "narrowest certified box holding the estimate")

    def _switch(self, index: int, sample: int, reason: str) -> bool:
        self.index = index
        self.since = sample
        self.reason = reason
        self.switches += 1
        return True

    def in_use(self) -> ScheduleInUse:
        return ScheduleInUse(
            self.index, self.boxes[self.index], self.since, self.reason, self.switches
        )


class EstimateTrace:
    """Every tick's fault estimate and schedule, kept for the Monte Carlo's figures."""

    def __init__(self) -> None:
        self.samples: list[int] = []
        self.values: list[tuple[float, ...]] = []  #: omega, theta_1 .. theta_m
        self.schedules: list[int] = []

    def add(self, sample: int, estimate: FaultEstimate | None, schedule: int) -> None:
        if estimate is None:
            return
        self.samples.append(sample)
        self.values.append((estimate.omega, *estimate.theta))
        self.schedules.append(schedule)


class ActiveController:
    """Fault estimation, accommodation and schedule switching (the module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        bank: ScheduleBank,
        config: FaultEstimatorConfig | None = None,
        policy: SelectionPolicy | None = None,
        trace: bool = False,
        prepare: bool = True,
    ) -> None:
        """``prepare``: build every member's law now (a few milliseconds each), so that a
        switch costs the 100 Hz path nothing; a run on the virtual clock, which has no
        deadline, can leave it to the first switch to each."""
        self.bank = bank
        #: Each tick's estimate (only when asked for: the live loop does not keep it).
        self.trace = EstimateTrace() if trace else None
        fallback = bank.fallback
        self.inner = SwitchableController(fallback.schedule)
        if prepare:
            self.inner.prepare(m.schedule for m in bank.members)
        schedule = fallback.schedule
        plant = scenario.plant
        # the model gains the schedules predict with: accommodation aims at them
        self._torque_gain, self._sensor_gain = schedule.model_gains(
            plant.discrete()[1], plant.c, plant.camera_output_index
        )
        # each member's: its box's weakest motors give more than the whole box's
        self._budgets = tuple(
            feedforward_budget(scenario, m.box, self._torque_gain) for m in bank.members
        )
        self.planner = MovePlanner(
            move_family(schedule.a, schedule.b, schedule.dt_s), self._budgets[0]
        )
        self._rise = RiseInverse(scenario.reference.smoothing_s, scenario.dt_s)
        self._x_ss, self._u_ss = steady_state(schedule.a, schedule.b, 1.0)
        self._last_sample: int | None = None
        self.estimator = FaultEstimator(config or estimator_config(scenario))
        self.selector = ScheduleSelector(
            tuple(m.box for m in bank.members), policy or SelectionPolicy(bank.dwell_samples)
        )
        # g as each motor has it: a nonlinearity on some channels leaves the others linear
        g = scenario.faults.actuator_nonlinearity
        self._g = tuple(g.on_channel(i) for i in range(plant.n_inputs))
        self._f = scenario.faults.sensor_nonlinearity
        self._limit = tuple(float(v) for v in scenario.vehicle.input_full_scale)
        self._cam = plant.camera_output_index if CAMERA_STATE_INDEX in plant.sensor_rows else None
        self._rates = [i for i, s in enumerate(plant.sensor_rows) if s in RATE_STATES]
        self.n_ages = fallback.schedule.n_ages
        self._theta_used, self._omega_used = self._clamped(None)
        self._bias_used = np.zeros(len(self._rates))

    # -- inputs ------------------------------------------------------------------------
    def on_measurement(self, stamp_sample: int, y: Vector) -> None:
        y = np.asarray(y, dtype=float)
        self.estimator.on_measurement(stamp_sample, y)
        self.inner.on_measurement(stamp_sample, self.correct(y))

    def correct(self, y: Vector) -> Vector:
        """The reading as the schedules' model expects it: the camera angle from the faulted
        sensor (scaled by the model's sensor gain), the rates without their bias."""
        out = np.array(y, dtype=float)
        if self._cam is not None and np.isfinite(out[self._cam]):
            angle = invert(float(out[self._cam]), self._omega_used, self._f)
            out[self._cam] = self._sensor_gain * angle
        for j, i in enumerate(self._rates):
            out[i] -= self._bias_used[j]
        return out

    def on_echo(self, sample: int, age: int | None, u: Vector | None) -> None:
        self.estimator.on_echo(sample, age, u)
        if u is not None and age is not None and 0 <= age < self.n_ages:
            # a row of a packet: the controller knows that row in its own terms
            self.inner.on_echo(sample, age, None)
        elif u is not None:
            self.inner.on_echo(sample, age, self._to_controller(np.asarray(u, dtype=float)))
        else:
            self.inner.on_echo(sample, age, u)

    def _to_controller(self, u: Vector) -> Vector:
        """A torque command as sent, in the controller's terms (what it asked for)."""
        out = np.empty_like(u)
        for i, v in enumerate(u.tolist()):
            v = max(-self._limit[i], min(self._limit[i], v))
            out[i] = forward(v, self._theta_used[i], self._g[i]) / self._torque_gain[i]
        return out

    def predistort(self, rows: NDArray[np.float64]) -> NDArray[np.float64]:
        """The command rows to send for the controller's rows (see the module docstring)."""
        out = np.empty_like(rows)
        for (a, i), v in np.ndenumerate(rows):
            out[a, i] = invert(
                self._torque_gain[i] * float(v), self._theta_used[i], self._g[i], self._limit[i]
            )
        return out

    # -- the law -----------------------------------------------------------------------
    def step(self, sample: int, reference_rad: float) -> CommandSet:
        estimator = self.estimator
        estimator.step(sample)
        estimate = estimator.estimate
        if self.selector.update(sample, estimate):
            self.inner.switch_to(self.bank.members[self.selector.index].schedule)
            self.planner.budget = np.asarray(self._budgets[self.selector.index])
        self._theta_used, self._omega_used = self._clamped(estimate)
        if estimate is not None and estimate.gyro_bias_rad_s:
            self._bias_used = np.asarray(estimate.gyro_bias_rad_s, dtype=float)
        planner = self.planner
        gap = 1 if self._last_sample is None else sample - self._last_sample
        self._last_sample = sample
        planner.advance(self._rise.target(sample, reference_rad), gap)
        ages = self.n_ages
        offset = np.concatenate(
            [
                (planner.states(1, ages) - reference_rad * self._x_ss).reshape(-1),
                (planner.inputs(0, ages + 1) - reference_rad * self._u_ss).reshape(-1),
            ]
        )
        command = self.inner.step_tracking(
            sample, reference_rad, planner.expected_camera_rad(), offset
        )
        rows = self.predistort(np.asarray(command.u_by_age, dtype=float))
        estimator.on_command(command.stamp, rows)
        if self.trace is not None:
            self.trace.add(sample, estimate, self.selector.index)
        return CommandSet(command.stamp, rows, command.gain_modes)

    def _clamped(self, estimate: FaultEstimate | None) -> tuple[tuple[float, ...], float]:
        """The estimate held inside the box of the schedule in use (its centre before any)."""
        box = self.selector.boxes[self.selector.index]
        if estimate is None:
            theta = tuple(
                (lo + hi) / 2 for lo, hi in zip(box.theta_min, box.theta_max, strict=True)
            )
            return theta, (box.omega_min + box.omega_max) / 2
        theta = tuple(
            min(max(t, lo), hi)
            for t, lo, hi in zip(estimate.theta, box.theta_min, box.theta_max, strict=True)
        )
        omega = min(max(estimate.omega, box.omega_min), box.omega_max)
        return theta, omega

    def reset(self) -> None:
        self.inner.reset()
        self.estimator.reset()

    @property
    def state(self) -> ControllerState:
        return replace(
            self.inner.state,
            active=ActiveState(
                estimate=self.estimator.estimate,
                schedule=self.selector.in_use(),
                theta_used=self._theta_used,
                omega_used=self._omega_used,
                certified=self.bank.fallback.box,
                bank_size=len(self.bank.members),
                planned_rad=self.planner.expected_camera_rad(),
            ),
        )
