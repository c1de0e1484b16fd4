"""The design model: a Markov jump linear system over the age of the applied command.

Design state ``z = [x (4), u_prev (m), q]``: plant state, the command applied at the previous
sample, and the integral of the camera-channel tracking error (rad s). At each sample the
actuator is in one age mode ``a``: for ``a < n_ages`` it applies ``u = K_a z`` (the row of a
command packet of that age, computed for that age), for ``a = n_ages`` it holds ``u_prev``.
``Theta_eff`` is the net actuator gain per input (effectiveness plus the sector gain of g).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gcs.model.plant import CAMERA_STATE_INDEX

Matrix = NDArray[np.float64]


class DesignModel:
    """Matrices of the age-mode jump system for a discrete plant ``(Ad, Bd)``."""

    def __init__(self, ad: Matrix, bd: Matrix, dt_s: float, n_ages: int) -> None:
        self.ad = ad
        self.bd = bd
        self.dt_s = dt_s
        self.n_ages = n_ages
        self.n_x = ad.shape[0]
        self.n_u = bd.shape[1]
        self.n_z = self.n_x + self.n_u + 1

    @property
    def n_modes(self) -> int:
        return self.n_ages + 1

    def _base(self) -> Matrix:
        n, m = self.n_x, self.n_u
        a = np.zeros((self.n_z, self.n_z))
        a[:n, :n] = self.ad
        a[n + m, CAMERA_STATE_INDEX] = -self.dt_s
        a[n + m, n + m] = 1.0
        return a

    def a_mode(self, mode: int, theta_eff: NDArray[np.float64]) -> Matrix:
        """Open-loop matrix of a mode: the fed-back modes use ``a_mode + b_mode K``."""
        a = self._base()
        if mode == self.n_ages:
            n, m = self.n_x, self.n_u
            a[:n, n : n + m] = self.bd @ np.diag(theta_eff)
            a[n : n + m, n : n + m] = np.eye(m)
        return a

    def b_mode(self, mode: int, theta_eff: NDArray[np.float64]) -> Matrix:
        if mode == self.n_ages:
            return np.zeros((self.n_z, self.n_u))
        n, m = self.n_x, self.n_u
        b = np.zeros((self.n_z, m))
        b[:n] = self.bd @ np.diag(theta_eff)
        b[n : n + m] = np.eye(m)
        return b

    def closed_loop(self, mode: int, gains: list[Matrix], theta_eff: NDArray[np.float64]) -> Matrix:
        a = self.a_mode(mode, theta_eff)
        if mode == self.n_ages:
            return a
        return a + self.b_mode(mode, theta_eff) @ gains[mode]
