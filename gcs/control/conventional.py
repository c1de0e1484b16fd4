"""A conventional baseline: LQR with integral action plus a Luenberger observer, designed
for the nominal plant as if there were no network, sending one command per packet.

It fuses whatever measurement is newest as if it were current, takes the command it sent
as the one applied, and repeats its command in every age row (so the actuator holds it on
drops). This is what one gets by closing the loop over a network without modelling it.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from gcs.control.interface import CommandSet, ControllerState
from gcs.control.remote import steady_state
from gcs.model.plant import CAMERA_STATE_INDEX, PlantModel, camera_row

Vector = NDArray[np.float64]


class ConventionalController:
    """Same interface as :class:`gcs.control.remote.RemoteController`."""

    def __init__(
        self,
        plant: PlantModel,
        n_ages: int = 4,
        state_weights: tuple[float, ...] = (1.0, 0.1, 10.0, 0.1, 100.0),
        input_weights: tuple[float, ...] = (10.0, 1.0),
    ) -> None:
        self.ad, self.bd = plant.discrete()
        self.c = plant.c
        self.dt_s = plant.dt_s
        self.n_ages = n_ages
        n, m = self.bd.shape
        a_aug = np.zeros((n + 1, n + 1))
        a_aug[:n, :n] = self.ad
        a_aug[n, CAMERA_STATE_INDEX] = -self.dt_s
        a_aug[n, n] = 1.0
        b_aug = np.vstack([self.bd, np.zeros((1, m))])
        q, r = np.diag(state_weights), np.diag(input_weights)
        p = scipy.linalg.solve_discrete_are(a_aug, b_aug, q, r)
        self.k = -np.linalg.solve(r + b_aug.T @ p @ b_aug, b_aug.T @ p @ a_aug)
        w = np.diag([1e-6, 1e-4, 1e-6, 1e-4])
        v = np.eye(self.c.shape[0]) * 1e-4
        pf = scipy.linalg.solve_discrete_are(self.ad.T, self.c.T, w, v)
        self.gain_l = self.ad @ pf @ self.c.T @ np.linalg.inv(self.c @ pf @ self.c.T + v)
        self._x_ss_per_rad, self._u_ss_per_rad = steady_state(self.ad, self.bd, 1.0)
        self._x = np.zeros(n)
        self._q = 0.0
        self._u = np.zeros(m)
        self._newest: int | None = None
        self._pending: Vector | None = None
        self._sample = -1
        self._reference = 0.0
        self._innovation: float | None = None
        self._camera_row = camera_row(self.c)

    def on_measurement(self, stamp_sample: int, y: Vector) -> None:
        if self._newest is None or stamp_sample > self._newest:
            self._newest = stamp_sample
            self._pending = np.asarray(y, dtype=float)

    def on_echo(self, sample: int, age: int | None, u: Vector | None) -> None:
        """Ignored: the conventional loop assumes its command was applied."""

    def step(self, sample: int, reference_rad: float) -> CommandSet:
        x_now = self._x
        self._x = self.ad @ self._x + self.bd @ self._u
        if self._pending is not None:
            residual = self._pending - self.c @ x_now
            self._x = self._x + self.gain_l @ residual
            row = self._camera_row
            self._innovation = None if row is None else float(residual[row])
        self._pending = None
        self._sample = sample
        self._reference = reference_rad
        self._q += self.dt_s * (reference_rad - float(x_now[CAMERA_STATE_INDEX]))
        x_ss = reference_rad * self._x_ss_per_rad
        u_ss = reference_rad * self._u_ss_per_rad
        u = u_ss + self.k @ np.concatenate([self._x - x_ss, [self._q]])
        self._u = u
        rows = np.tile(u, (self.n_ages, 1))
        return CommandSet(stamp=sample + 1, u_by_age=rows, gain_modes=(0,) * self.n_ages)

    def reset(self) -> None:
        """Nothing is restarted: a loop that does not model the network carries its observer
        through a silence (which is part of what the comparison shows)."""

    @property
    def state(self) -> ControllerState:
        return ControllerState(
            sample=self._sample,
            estimate=self._x.copy(),
            fused_stamp=self._newest,
            sc_age=None if self._newest is None else self._sample - self._newest,
            integral=self._q,
            reference_rad=self._reference,
            innovation_rad=self._innovation,
        )
