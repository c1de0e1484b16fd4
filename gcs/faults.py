"""Actuator and sensor faults: effectiveness factors, sector-bounded nonlinearities, timeline.

The paper's fault model (eqs. 2, 14, 16): the plant receives ``u* = Theta u + g(u)`` and the
controller sees ``y* = Omega y + f(y)``. Both nonlinearities used here have the form
``gain * v * cos(v)``, so ``g(v)/v`` lies in ``[gain cos(v_max), gain]`` for ``|v| <= v_max``
(up to ``pi/2``) and in ``[-gain, gain]`` globally.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

NonlinearityKind = Literal["none", "v_cos_v"]


@dataclass(frozen=True)
class Nonlinearity:
    """A memoryless nonlinearity applied element-wise: ``gain * v * cos(v)`` or nothing."""

    kind: NonlinearityKind = "none"
    gain: float = 0.0
    #: Indices of the channels it acts on; None means every channel.
    channels: tuple[int, ...] | None = None

    def apply(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.kind == "none" or self.gain == 0.0:
            return np.zeros_like(v)
        out = self.gain * v * np.cos(v)
        if self.channels is not None:
            mask = np.zeros(v.shape, dtype=bool)
            mask[list(self.channels)] = True
            out = np.where(mask, out, 0.0)
        return out

    def sector(self, amplitude_bound: float | None) -> tuple[float, float]:
        """Bounds ``(lo, hi)`` of ``n(v)/v`` for ``|v| <= amplitude_bound`` (None: for all v)."""
        if self.kind == "none" or self.gain == 0.0:
            return (0.0, 0.0)
        g = abs(self.gain)
        if amplitude_bound is None or amplitude_bound >= math.pi:
            return (-g, g)
        c = math.cos(amplitude_bound)
        lo, hi = sorted((self.gain * c, self.gain))
        return (lo, hi)


@dataclass(frozen=True)
class FaultState:
    """Effectiveness of each actuator (``theta``) and of each sensor channel (``omega``)."""

    theta: tuple[float, ...]
    omega: tuple[float, ...]


@dataclass(frozen=True)
class FaultEvent:
    """From ``at_s`` on, the faults are ``state``."""

    at_s: float
    state: FaultState


@dataclass(frozen=True)
class FaultModel:
    """Faults of the true plant: initial state, a timeline of changes and the nonlinearities."""

    initial: FaultState
    timeline: tuple[FaultEvent, ...] = ()
    actuator_nonlinearity: Nonlinearity = Nonlinearity()
    sensor_nonlinearity: Nonlinearity = Nonlinearity()

    def at(self, now_s: float) -> FaultState:
        """Fault state in force at ``now_s`` (events are sorted by time at validation)."""
        state = self.initial
        for event in self.timeline:
            if event.at_s <= now_s:
                state = event.state
            else:
                break
        return state

    def actuator_output(self, u: NDArray[np.float64], now_s: float) -> NDArray[np.float64]:
        """Torque the plant receives for the applied command ``u``: ``Theta u + g(u)``."""
        theta = np.asarray(self.at(now_s).theta)
        return theta * u + self.actuator_nonlinearity.apply(u)

    def sensor_output(self, y: NDArray[np.float64], now_s: float) -> NDArray[np.float64]:
        """Measurement the sensor reports for true output ``y``: ``Omega y + f(y)``."""
        omega = np.asarray(self.at(now_s).omega)
        return omega * y + self.sensor_nonlinearity.apply(y)
