"""The gimbal plant: the paper's continuous model (eq. 33) and its ZOH discretisation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

Matrix = NDArray[np.float64]

#: State order implied by the structure of A in eq. (33): (angle 1, rate 1, angle 2, rate 2).
STATE_NAMES: tuple[str, ...] = ("angle1_rad", "rate1_rad_s", "angle2_rad", "rate2_rad_s")

#: The camera channel's measured output is the third state (C = [0 0 1 0]).
CAMERA_STATE_INDEX = 2


def zoh_discretize(a_cont: Matrix, b_cont: Matrix, dt_s: float) -> tuple[Matrix, Matrix]:
    """Zero-order-hold discretisation of ``x' = A x + B u``.

    Computes ``Ad = exp(A dt)`` and ``Bd = int_0^dt exp(A s) ds B`` from the matrix
    exponential of the block matrix ``[[A, B], [0, 0]] dt`` (Van Loan's method).

    Parameters
    ----------
    a_cont, b_cont
        Continuous-time matrices, shapes (n, n) and (n, m).
    dt_s
        Sample period in seconds.

    Returns
    -------
    (Ad, Bd)
        The discrete-time matrices.
    """
    n = a_cont.shape[0]
    m = b_cont.shape[1]
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a_cont
    block[:n, n:] = b_cont
    phi = scipy.linalg.expm(block * dt_s)
    return phi[:n, :n].copy(), phi[:n, n:].copy()


@dataclass(frozen=True)
class PlantModel:
    """Linear gimbal model: continuous matrices, sensor selection and sample period.

    ``sensor_rows`` picks which states the sensors measure (row indices of the identity):
    ``(2,)`` for the paper's one camera-channel sensor, ``(0, 1, 2, 3)`` for the device's
    full report of both angles and rates.
    """

    a_cont: tuple[tuple[float, ...], ...]
    b_cont: tuple[tuple[float, ...], ...]
    sensor_rows: tuple[int, ...]
    dt_s: float

    @property
    def n_states(self) -> int:
        return len(self.a_cont)

    @property
    def n_inputs(self) -> int:
        return len(self.b_cont[0])

    @property
    def n_outputs(self) -> int:
        return len(self.sensor_rows)

    @property
    def a(self) -> Matrix:
        return np.array(self.a_cont, dtype=float)

    @property
    def b(self) -> Matrix:
        return np.array(self.b_cont, dtype=float)

    @property
    def c(self) -> Matrix:
        """Sensor matrix: the rows of the identity chosen by ``sensor_rows``."""
        return np.eye(self.n_states)[list(self.sensor_rows)]

    @property
    def camera_output_index(self) -> int:
        """Index of the camera-channel measurement within the sensor vector."""
        return self.sensor_rows.index(CAMERA_STATE_INDEX)

    def discrete(self) -> tuple[Matrix, Matrix]:
        """``(Ad, Bd)`` at ``dt_s`` by zero-order hold."""
        return zoh_discretize(self.a, self.b, self.dt_s)


def camera_row(c: Matrix) -> int | None:
    """Index of the output (row of ``C``) that measures the camera angle alone, if one does."""
    for i, row in enumerate(c):
        if row[CAMERA_STATE_INDEX] != 0.0 and not np.any(np.delete(row, CAMERA_STATE_INDEX)):
            return i
    return None


def continuous_poles(model: PlantModel) -> NDArray[np.complex128]:
    """Eigenvalues of the continuous A, sorted by real part, largest first."""
    poles = np.linalg.eigvals(model.a)
    return np.asarray(poles[np.argsort(-poles.real)], dtype=np.complex128)
