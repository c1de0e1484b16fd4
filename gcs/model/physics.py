"""The true gimbal: linear dynamics, actuator and sensor faults and nonlinearities.

The applied command is held over each sample period (zero-order hold), and the actuator
nonlinearity acts on that held value, so integrating ``x' = A x + B u*`` across a sample
is exact: ``x(k+1) = Ad x(k) + Bd u*(k)`` with ``u* = Theta u + g(u)``. Saturation at the
actuator's full scale comes first. What the sensors add to the faulted output (noise,
gyro bias and its drift) comes from a seeded :class:`gcs.model.sensors.SensorErrorModel`,
the one place both the vehicle and the Monte Carlo take it from. Sans-IO: the caller passes
the sample index.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gcs.model.faults import FaultModel
from gcs.model.plant import PlantModel
from gcs.model.sensors import SensorErrorModel


class GimbalPhysics:
    """State of the true plant, advanced one sample at a time."""

    def __init__(
        self,
        plant: PlantModel,
        faults: FaultModel,
        input_limit: NDArray[np.float64] | None = None,
        x0: NDArray[np.float64] | None = None,
        sensor_errors: SensorErrorModel | None = None,
    ) -> None:
        self.plant = plant
        self.faults = faults
        self.ad, self.bd = plant.discrete()
        self.c = plant.c
        self.input_limit = input_limit
        self._low = None if input_limit is None else -np.asarray(input_limit)
        self._dt_s = plant.dt_s
        self.x = np.zeros(plant.n_states) if x0 is None else np.asarray(x0, dtype=float).copy()
        self.sample = 0
        self.sensor_errors = sensor_errors

    def measure(self) -> NDArray[np.float64]:
        """What the sensors report now: ``Omega C x + f(C x)``, plus noise and bias."""
        y = self.faults.sensor_output(self.c @ self.x, self.sample * self._dt_s)
        if self.sensor_errors is None:
            return y
        return self.sensor_errors.corrupt(y, self.sample)

    def torque(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Torque the plant receives for command ``u`` now (after saturation and faults)."""
        if self.input_limit is not None and self._low is not None:
            # np.clip(u, -limit, limit), NaN included, without its Python-side overhead
            u = np.minimum(np.maximum(u, self._low), self.input_limit)
        return self.faults.actuator_output(u, self.sample * self._dt_s)

    def step(self, u: NDArray[np.float64]) -> None:
        """Apply ``u`` over one sample period."""
        self.x = self.ad @ self.x + self.bd @ self.torque(u)
        self.sample += 1

    def diverged(self, bound: float = 10.0) -> bool:
        """Any state not finite or beyond ``bound`` in magnitude (NaN fails the comparison)."""
        return not all(-bound <= v <= bound for v in self.x.tolist())
