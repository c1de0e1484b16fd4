"""What real sensors add to a measurement: white noise per channel, and a rate-gyro bias that
drifts.

The sensor vector of the scenario's sensor set (:attr:`gcs.model.plant.PlantModel.sensor_rows`)
reports, per output channel ``i``,

    y_i(k) = y*_i(k) + b_i(k) + v_i(k),     v_i ~ N(0, sigma_i^2) i.i.d.,
    b_i(k + 1) = b_i(k) + w_i(k),           w_i ~ N(0, q_i^2 dt)

where ``y*`` is the faulted output (``Omega C x + f(C x)``), ``sigma_i`` the channel's noise,
``b_i`` its bias (rate channels only: an angle channel reads an encoder, a rate channel a
MEMS gyro whose zero-rate offset is never exactly calibrated away) starting at the
scenario's value, and ``q_i`` its drift (a random walk, rad/s per sqrt(s)). This is the
usual first-order gyro error model (white rate noise plus bias random walk; IEEE Std 952's
angle random walk and rate random walk terms without the slower ones).

:class:`SensorErrors` is the scenario's description; :class:`SensorErrorModel` the seeded
draws, owned by :class:`gcs.model.physics.GimbalPhysics` so that the vehicle and the
virtual-clock Monte Carlo corrupt measurements the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

#: State indices that are angular rates (the rest are angles): (angle 1, rate 1, angle 2,
#: rate 2), see :data:`gcs.model.plant.STATE_NAMES`.
RATE_STATES: tuple[int, ...] = (1, 3)


@dataclass(frozen=True)
class SensorErrors:
    """Noise, bias and bias drift per output channel of the sensor set (all zero: exact)."""

    noise: tuple[float, ...]  #: standard deviation per channel (rad, or rad/s for rates)
    bias: tuple[float, ...]  #: initial bias per channel (rad/s; 0 on angle channels)
    drift: tuple[float, ...]  #: bias random walk per channel, rad/s per sqrt(s)

    @property
    def active(self) -> bool:
        """False when every term is zero: the measurement is the faulted output exactly."""
        return any(v != 0.0 for v in (*self.noise, *self.bias, *self.drift))

    @classmethod
    def exact(cls, n_outputs: int) -> SensorErrors:
        zeros = tuple([0.0] * n_outputs)
        return cls(zeros, zeros, zeros)

    @classmethod
    def for_sensor_rows(
        cls,
        sensor_rows: tuple[int, ...],
        angle_noise_rad: tuple[float, float],
        rate_noise_rad_s: tuple[float, float],
        gyro_bias_rad_s: tuple[float, float],
        gyro_drift_rad_s_per_sqrt_s: tuple[float, float],
    ) -> SensorErrors:
        """Per-axis figures (axis 1, axis 2) mapped onto the channels the sensor set reports."""
        noise, bias, drift = [], [], []
        for state in sensor_rows:
            axis = 0 if state < 2 else 1
            if state in RATE_STATES:
                noise.append(rate_noise_rad_s[axis])
                bias.append(gyro_bias_rad_s[axis])
                drift.append(gyro_drift_rad_s_per_sqrt_s[axis])
            else:
                noise.append(angle_noise_rad[axis])
                bias.append(0.0)
                drift.append(0.0)
        return cls(tuple(noise), tuple(bias), tuple(drift))


class SensorErrorModel:
    """The seeded draws of :class:`SensorErrors`, one sample at a time (sans-IO)."""

    def __init__(
        self, errors: SensorErrors, dt_s: float, seed: int | np.random.SeedSequence
    ) -> None:
        self.errors = errors
        self._rng = np.random.default_rng(seed)
        self._noise = np.asarray(errors.noise, dtype=float)
        self._drift = np.asarray(errors.drift, dtype=float) * math.sqrt(dt_s)
        self._drifts = bool(np.any(self._drift))
        self.bias = np.asarray(errors.bias, dtype=float).copy()
        self._sample: int | None = None

    def draws(self, n_samples: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The bias and the noise a fresh model adds to samples ``0 .. n_samples - 1``, as
        arrays ``(n_samples, channels)``: :meth:`corrupt` of sample ``k`` is
        ``y + bias[k] + noise[k]``, the same draws in the same order (the batched Monte
        Carlo corrupts all samples of a run at once)."""
        m = self.bias.size
        if n_samples <= 0:
            return np.zeros((0, m)), np.zeros((0, m))
        if not self._drifts:
            z = self._rng.standard_normal((n_samples, m))
            return np.tile(self.bias, (n_samples, 1)), self._noise * z
        # per sample after the first: the bias's step, then the noise
        first = self._rng.standard_normal(m)
        rest = self._rng.standard_normal((n_samples - 1, 2, m))
        steps = np.vstack([self.bias[None, :], self._drift * rest[:, 0]])
        bias: NDArray[np.float64] = np.cumsum(steps, axis=0)
        noise = self._noise * np.vstack([first[None, :], rest[:, 1]])
        self.bias = bias[-1].copy()
        self._sample = n_samples - 1
        return bias, noise

    def corrupt(self, y: NDArray[np.float64], sample: int) -> NDArray[np.float64]:
        """The reading of sample ``sample`` for the faulted output ``y`` (samples in order;
        asking twice for one sample gives the same bias, fresh noise)."""
        if self._drifts and self._sample is not None:
            steps = sample - self._sample
            for _ in range(max(0, steps)):
                self.bias += self._drift * self._rng.standard_normal(self.bias.size)
        self._sample = sample
        noisy: NDArray[np.float64] = y + self.bias + self._noise * self._rng.standard_normal(y.size)
        return noisy
