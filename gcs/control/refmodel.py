"""What the loop is expected to do: the controller's own law on its model, driven by the
reference alone, without the integral.

The remote controller integrates the camera-angle tracking error ``r - x_3`` to remove what
its model gets wrong. With the faults accommodated the model is right, and the integral of
``r - x_3`` then only winds up while the angle rises (the lag's area must be paid back by an
overshoot of the same area, slowly, at the integral's pace). Integrating against the
expected response instead, ``x_m,3 - x_3``, leaves the integral at rest while the loop does
what its model says and still removes any steady error (``x_m,3`` settles on ``r``).

The expected response is the nominal loop of age 0: with ``z_m = [x_m, u_m]``,

    u_m(k + 1) = u_ss(r_k) + K_0 [x_m(k + 1) - x_ss(r_k); u_m(k) - u_ss(r_k); 0],
    x_m(k + 1) = Ad x_m(k) + Bd_hat u_m(k),

(``x_ss``, ``u_ss``: :func:`gcs.control.remote.steady_state`). It is a filter of the reference
only, outside the feedback loop: the loop's stability, which the exact test and the dwell
certificate judge with the reference at zero, is the same with it or without it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gcs.control.gains import GainSchedule
from gcs.control.remote import steady_state
from gcs.model.plant import CAMERA_STATE_INDEX


class ReferenceModel:
    """The expected camera angle for a reference sequence (see the module docstring)."""

    def __init__(self, schedule: GainSchedule) -> None:
        self.a = schedule.a
        self.b = schedule.b
        self.n_x, self.n_u = self.b.shape
        self._x_ss, self._u_ss = steady_state(self.a, self.b, 1.0)
        self.use(schedule)
        self.x = np.zeros(self.n_x)
        self.u = np.zeros(self.n_u)

    def use(self, schedule: GainSchedule) -> None:
        """Follow the age-0 gain of ``schedule`` (the same model) from now on."""
        self._k = schedule.gain_matrices()[0]

    def expected(self) -> float:
        """The camera angle the model expects now (before :meth:`step`)."""
        return float(self.x[CAMERA_STATE_INDEX])

    def step(self, reference_rad: float) -> None:
        """One sample: the model's command for the next sample, and its state there."""
        x_next = self.a @ self.x + self.b @ self.u
        x_ss, u_ss = reference_rad * self._x_ss, reference_rad * self._u_ss
        dz = np.concatenate([x_next - x_ss, self.u - u_ss, [0.0]])
        self.u = u_ss + self._k @ dz
        self.x = x_next

    def reset(self, x: NDArray[np.float64], u: NDArray[np.float64]) -> None:
        """Start from the loop's own state (after the estimator restarts)."""
        self.x = np.asarray(x, dtype=float).copy()
        self.u = np.asarray(u, dtype=float).copy()
