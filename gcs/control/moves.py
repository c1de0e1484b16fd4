"""Planned moves of the camera: the trajectory the loop is asked to follow when the
reference changes, within the torque the motors can give.

Why: on this gimbal the camera's rate pushes the base (``2.43 x_4`` in the base's
acceleration), and the base's motor is weak (``B_21 = 0.15``). Holding the base still
while the camera moves at ``x_4`` takes ``16 x_4`` N m of base torque, so how fast the
camera can move is set by the base motor, and the feedback law alone (designed for
robustness, not for speed) takes about 1.6 s to settle a step, after first moving the
camera the wrong way. A planned move asks the model for a whole trajectory instead.

**A unit move of duration T** (:func:`unit_move`) takes the model ``x(k + 1) = Ad x(k) +
Bd u(k)`` from rest at 0 to rest at the equilibrium of a camera angle of 1 rad in ``N = T /
dt`` samples, the command sequence minimising

    w sum_k (x_3(k) - p(k / N))^2 + sum_k |u(k)|^2 + s sum_k |u(k + 1) - u(k)|^2

with ``x(N) = x_ss`` and ``u(N - 1) = u_ss`` (:func:`gcs.control.remote.steady_state`);
``p(s) = 10 s^3 - 15 s^4 + 6 s^5`` is the minimum-jerk profile (Flash and Hogan, *J.
Neurosci.* 5(7), 1985), which the camera follows closely for ``w`` large. It is an
equality-constrained least-squares problem, solved by its KKT system. Peak torque per
radian falls steeply with ``T``: on ``device.toml``'s plant 51 N m/rad at 0.4 s, 17 at 1 s,
2.7 at 3 s (base motor).

**The planner** (:class:`MovePlanner`) superposes scaled unit moves: each change ``d`` of
the target starts a move ``d * unit_move(T)`` at the next sample, with the shortest ``T``
for which the feedforward torque over the whole horizon, the moves under way included,
stays within the budget (the longest ``T`` when none does). A sum of model trajectories is
a model trajectory, so ``x_ff(k + 1) = Ad x_ff(k) + Bd u_ff(k)`` holds however the moves
overlap, and a ramp or a sine is a stream of small moves. The loop follows ``(x_ff, u_ff)``
(:meth:`gcs.control.switching.SwitchableController.step_tracking`): its error ``x - x_ff``
obeys the same dynamics as the state did under the plain law, so the loop's stability,
judged with the reference at zero, is unchanged; the plan is outside the feedback loop.

**The target** (:class:`RiseInverse`): the scenario's script and the station's pointing
shaper smooth each change through a first-order lag, which protected the plain law's
torques. The planner limits torque itself, so it moves toward the value the lag was rising
to, recovered exactly from the lag's output: ``v(k) = (r(k) - p r(k - 1)) / (1 - p)``,
``p = exp(-dt / tau)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from gcs.control.remote import steady_state
from gcs.model.plant import CAMERA_STATE_INDEX

Matrix = NDArray[np.float64]

#: Durations (s) of the unit moves the planner chooses from, shortest first.
DURATIONS_S = (0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4, 1.7, 2.0, 2.5, 3.0, 4.0)
#: Weight of the camera's distance from the minimum-jerk profile (per rad^2, against 1 per
#: (N m)^2 of torque and :data:`SMOOTHNESS_WEIGHT` per (N m)^2 of change per sample).
PROFILE_WEIGHT = 5e3
SMOOTHNESS_WEIGHT = 30.0
#: A change of the target below this is rounding (a rise undone in floating point): it
#: waits until the changes add up to more.
MIN_CHANGE_RAD = 1e-12


@dataclass(frozen=True)
class UnitMove:
    """A rest-to-rest move of the model to a camera angle of 1 rad."""

    duration_s: float
    states: Matrix  #: ``x(0) .. x(N)``, shape ``(N + 1, n)``; ``x(0) = 0``, ``x(N) = x_ss``
    inputs: Matrix  #: ``u(0) .. u(N - 1)``, shape ``(N, m)``; ``u(N - 1) = u_ss``

    @property
    def peak_input(self) -> Matrix:
        """The largest ``|u_i|`` over the move, per input (N m per rad of move)."""
        return np.asarray(np.max(np.abs(self.inputs), axis=0))


def unit_move(ad: Matrix, bd: Matrix, duration_s: float, dt_s: float) -> UnitMove:
    """The unit move of duration ``duration_s`` (the module docstring's problem).

    Parameters
    ----------
    ad, bd
        The discrete model, ``x(k + 1) = Ad x(k) + Bd u(k)``.
    duration_s
        ``T``: the move is at rest at its end after ``N = round(T / dt)`` samples.
    dt_s
        The sample period.

    Returns
    -------
    UnitMove
        States ``x(0..N)`` and commands ``u(0..N-1)``, which satisfy the model exactly (to
        rounding) and end at the unit equilibrium.
    """
    n, m = bd.shape
    steps = max(2, round(duration_s / dt_s))
    x_ss, u_ss = steady_state(ad, bd, 1.0)
    # x(k + 1) = sum_{j <= k} Ad^(k - j) Bd u(j): a block lower-triangular Toeplitz map
    markov = [bd]
    for _ in range(steps - 1):
        markov.append(ad @ markov[-1])
    blocks = np.zeros((steps, n, steps, m))
    for lag, block in enumerate(markov):
        rows = np.arange(lag, steps)
        blocks[rows, :, rows - lag, :] = block
    gamma = blocks.reshape(steps * n, steps * m)
    camera = gamma[CAMERA_STATE_INDEX::n]
    s = np.arange(1, steps + 1) / steps
    profile = 10 * s**3 - 15 * s**4 + 6 * s**5
    diff = np.zeros(((steps - 1) * m, steps * m))
    for k in range(steps - 1):
        diff[k * m : (k + 1) * m, k * m : (k + 1) * m] = -np.eye(m)
        diff[k * m : (k + 1) * m, (k + 1) * m : (k + 2) * m] = np.eye(m)
    hessian = (
        PROFILE_WEIGHT * camera.T @ camera + np.eye(steps * m) + SMOOTHNESS_WEIGHT * diff.T @ diff
    )
    linear = PROFILE_WEIGHT * camera.T @ profile
    end = np.vstack(
        [gamma[(steps - 1) * n :], np.hstack([np.zeros((m, (steps - 1) * m)), np.eye(m)])]
    )
    kkt = np.block([[hessian, end.T], [end, np.zeros((n + m, n + m))]])
    solution = np.linalg.solve(kkt, np.concatenate([linear, x_ss, u_ss]))
    u = solution[: steps * m]
    states = np.vstack([np.zeros(n), (gamma @ u).reshape(steps, n)])
    return UnitMove(duration_s, states, u.reshape(steps, m))


@lru_cache(maxsize=8)
def _family(key: tuple[bytes, bytes, tuple[int, int], float]) -> tuple[UnitMove, ...]:
    a_bytes, b_bytes, shape, dt_s = key
    n, m = shape
    ad = np.frombuffer(a_bytes, dtype=float).reshape(n, n)
    bd = np.frombuffer(b_bytes, dtype=float).reshape(n, m)
    return tuple(unit_move(ad, bd, t, dt_s) for t in DURATIONS_S)


def move_family(ad: Matrix, bd: Matrix, dt_s: float) -> tuple[UnitMove, ...]:
    """The unit moves of :data:`DURATIONS_S` for this model (built once per model and
    process: about half a second)."""
    a = np.ascontiguousarray(ad, dtype=float)
    b = np.ascontiguousarray(bd, dtype=float)
    return _family((a.tobytes(), b.tobytes(), b.shape, float(dt_s)))


class MovePlanner:
    """The feedforward trajectory toward a target (see the module docstring).

    Sans-IO: :meth:`advance` once per sample with the target; :meth:`states` and
    :meth:`inputs` read the plan from the current sample on.
    """

    def __init__(self, moves: tuple[UnitMove, ...], budget: tuple[float, ...]) -> None:
        if not moves:
            raise ValueError("the planner needs at least one unit move")
        self.moves = tuple(sorted(moves, key=lambda mv: mv.duration_s))
        self.budget = np.asarray(budget, dtype=float)
        self._x_unit = self.moves[0].states[-1]
        self._u_unit = self.moves[0].inputs[-1]
        n, m = self._x_unit.size, self._u_unit.size
        #: Samples ahead the plan is kept: the longest move, to its end state; past it
        #: every move holds, so the plan does too.
        self.horizon = max(mv.states.shape[0] for mv in self.moves)
        h = self.horizon
        # each unit move over the whole horizon, held at its end
        self._hx = np.tile(self._x_unit, (len(self.moves), h, 1))
        self._hu = np.tile(self._u_unit, (len(self.moves), h, 1))
        for i, mv in enumerate(self.moves):
            self._hx[i, : mv.states.shape[0]] = mv.states
            self._hu[i, : mv.inputs.shape[0]] = mv.inputs
        #: ``_x[o]``, ``_u[o]``: the plan at the current sample + ``o``.
        self._x = np.zeros((h + 1, n))
        self._u = np.zeros((h + 1, m))
        self.target_rad = 0.0
        #: Duration of the last move started (s), None before any.
        self.last_duration_s: float | None = None

    def advance(self, target_rad: float, samples: int = 1) -> None:
        """Move on ``samples`` samples; a new target starts a move at the next sample."""
        shift = max(0, min(samples, self.horizon))
        if shift:
            self._x[:-shift] = self._x[shift:]
            self._u[:-shift] = self._u[shift:]
            self._x[-shift:] = self._x[-shift - 1]
            self._u[-shift:] = self._u[-shift - 1]
        change = target_rad - self.target_rad
        if abs(change) < MIN_CHANGE_RAD or not math.isfinite(change):
            return  # kept: the next change is taken from the target moved to last
        chosen = self._shortest_fit(change)
        self._x[1:] += change * self._hx[chosen]
        self._u[1:] += change * self._hu[chosen]
        self.target_rad = target_rad
        self.last_duration_s = self.moves[chosen].duration_s

    def _shortest_fit(self, change: float) -> int:
        """The shortest move that keeps the plan within the budget (the longest if none)."""
        planned = self._u[1:]
        for i, hu in enumerate(self._hu):
            if np.all(np.abs(planned + change * hu) <= self.budget):
                return i
        return len(self.moves) - 1

    def states(self, first: int, count: int) -> Matrix:
        """``x_ff`` at the current sample + ``first`` .. + ``first + count - 1``."""
        return self._x[first : first + count]

    def inputs(self, first: int, count: int) -> Matrix:
        """``u_ff`` at the current sample + ``first`` .. + ``first + count - 1``."""
        return self._u[first : first + count]

    def expected_camera_rad(self) -> float:
        """The camera angle the plan has now."""
        return float(self._x[0, CAMERA_STATE_INDEX])


class RiseInverse:
    """The value a first-order rise of time constant ``smoothing_s`` is heading to (known
    from the rise's first sample off its start, one sample after the step).

    Across a gap of ``g`` samples ``p`` is ``p^g`` (exact when the target held through the
    gap); with nothing before (the first sample, or a clock that went back) the reference is
    taken as at rest, its own target.
    """

    def __init__(self, smoothing_s: float, dt_s: float) -> None:
        self._p = math.exp(-dt_s / smoothing_s) if smoothing_s > 0 else 0.0
        self._last: tuple[int, float] | None = None

    def target(self, sample: int, reference_rad: float) -> float:
        """``(r(k) - p^g r(k - g)) / (1 - p^g)`` for this sample's ``r(k)``."""
        last, self._last = self._last, (sample, reference_rad)
        if last is None or sample <= last[0] or self._p == 0.0:
            return reference_rad
        p = self._p ** (sample - last[0])
        return (reference_rad - p * last[1]) / (1.0 - p)
