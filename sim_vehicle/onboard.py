"""The gimbal's own pointing loop, used when a standard gimbal manager sends setpoints.

GIMBAL_DEVICE_SET_ATTITUDE carries angles (a quaternion) and/or angular rates, NaN meaning
"ignore". The device then holds the requested (roll, pitch) with a local LQR state feedback
around the equilibrium of that attitude, on its internal encoders (the true state); the
actuator faults still act on its torques. Sans-IO: the caller passes the sample index.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from gcs.model.plant import PlantModel


@dataclass(frozen=True)
class Setpoint:
    """Requested attitude: angles (None = keep) and rates (None = none), per axis."""

    roll_rad: float | None
    pitch_rad: float | None
    roll_rate_rad_s: float | None = None
    pitch_rate_rad_s: float | None = None


@functools.lru_cache(maxsize=8)
def lqr_gain(
    plant: PlantModel,
    q_diag: tuple[float, ...] = (100.0, 1.0, 100.0, 1.0),
    r_diag: tuple[float, ...] = (0.01, 1.0),
) -> NDArray[np.float64]:
    """Discrete LQR gain ``K`` (``u = -K x``) for the delay-free plant at its sample period.

    Parameters
    ----------
    plant
        The gimbal model.
    q_diag, r_diag
        Diagonals of the state and input weights.

    Returns
    -------
    ndarray
        Gain of shape (n_inputs, n_states); cached per plant, so do not modify it.
    """
    ad, bd = plant.discrete()
    q = np.diag(q_diag)
    r = np.diag(r_diag)
    p = scipy.linalg.solve_discrete_are(ad, bd, q, r)
    return np.asarray(np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad), dtype=float)


class OnboardLoop:
    """Holds a (roll, pitch) setpoint with local state feedback."""

    def __init__(self, plant: PlantModel, input_limit: NDArray[np.float64]) -> None:
        self.plant = plant
        self._k: NDArray[np.float64] | None = None  # computed when first needed
        self.input_limit = input_limit
        self.dt_s = plant.dt_s
        self._a = plant.a
        self._b = plant.b
        self.roll_rad = 0.0
        self.pitch_rad = 0.0
        self.roll_rate_rad_s = 0.0
        self.pitch_rate_rad_s = 0.0
        self.engaged = False

    @property
    def k(self) -> NDArray[np.float64]:
        """The LQR gain (solved on first use: most runs never engage the onboard loop)."""
        if self._k is None:
            self._k = lqr_gain(self.plant)
        return self._k

    def set(self, setpoint: Setpoint) -> None:
        """Take a new setpoint; fields that are None keep the current value."""
        if setpoint.roll_rad is not None:
            self.roll_rad = setpoint.roll_rad
        if setpoint.pitch_rad is not None:
            self.pitch_rad = setpoint.pitch_rad
        self.roll_rate_rad_s = setpoint.roll_rate_rad_s or 0.0
        self.pitch_rate_rad_s = setpoint.pitch_rate_rad_s or 0.0
        self.engaged = True

    def equilibrium(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """State and input at rest at the set angles: ``A x + B u = 0`` with zero rates."""
        x = np.array([self.roll_rad, 0.0, self.pitch_rad, 0.0])
        rhs = -(self._a @ x)
        # Rate rows (1 and 3) carry the inputs; angle rows are satisfied by zero rates.
        u, *_ = np.linalg.lstsq(self._b[[1, 3]], rhs[[1, 3]], rcond=None)
        return x, np.asarray(u, dtype=float)

    def command(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Torque for the current true state; advances rate setpoints by one sample."""
        x_ref, u_ref = self.equilibrium()
        u = u_ref - self.k @ (np.asarray(x, dtype=float) - x_ref)
        limit = math.pi / 2 - 1e-3
        self.roll_rad = max(-limit, min(limit, self.roll_rad + self.roll_rate_rad_s * self.dt_s))
        self.pitch_rad = max(-limit, min(limit, self.pitch_rad + self.pitch_rate_rad_s * self.dt_s))
        return np.asarray(np.clip(u, -self.input_limit, self.input_limit), dtype=float)
