"""Actuator and sensor faults: effectiveness factors, sector-bounded nonlinearities, timeline.

The paper's fault model (eqs. 2, 14, 16): the plant receives ``u* = Theta u + g(u)`` and the
controller sees ``y* = Omega y + f(y)``. Both nonlinearities used here have the form
``gain * v * cos(v)``, so ``g(v)/v`` lies in ``[gain cos(v_max), gain]`` for ``|v| <= v_max``
(up to ``pi/2``) and in ``[-gain, gain]`` globally.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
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

    @property
    def active(self) -> bool:
        """False when it is identically zero."""
        return not (self.kind == "none" or self.gain == 0.0)

    def on_channel(self, channel: int) -> Nonlinearity:
        """What acts on ``channel`` alone: this nonlinearity, or none there."""
        if self.channels is None or channel in self.channels:
            return Nonlinearity(self.kind, self.gain)
        return Nonlinearity()

    def apply(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        if not self.active:
            return np.zeros_like(v)
        out = self.gain * v * np.cos(v)
        if self.channels is not None:
            out = np.where(self._mask(v.shape), out, 0.0)
        return out

    def _mask(self, shape: tuple[int, ...]) -> NDArray[np.bool_]:
        """Channels it acts on, as a mask (built once per shape: this runs every sample)."""
        masks = self._masks
        mask = masks.get(shape)
        if mask is None:
            mask = np.zeros(shape, dtype=bool)
            mask[list(self.channels or ())] = True
            masks[shape] = mask
        return mask

    @cached_property
    def _masks(self) -> dict[tuple[int, ...], NDArray[np.bool_]]:
        return {}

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

    def sector_amplitude(self, lo: float, hi: float) -> float | None:
        """Largest ``A`` with ``n(v)/v`` in ``[lo, hi]`` for every ``|v| <= A``.

        For ``gain * v * cos(v)`` the ratio is ``gain * cos(v)``, which falls from ``gain``
        at 0 to ``-gain`` at ``pi``: the sector holds up to ``arccos(lo / gain)`` (``inf``
        when ``lo <= -gain``). None when it fails even for small ``v`` (``hi`` below the
        small-signal gain), as a scaled-down sector does.
        """
        if self.kind == "none" or self.gain == 0.0:
            return math.inf if lo <= 0.0 <= hi else None
        g = self.gain
        top, bottom = (g, -g) if g > 0 else (-g, g)  # the ratio's range over all v
        if g > 0:
            if hi < g:
                return None
            return math.inf if lo <= bottom else math.acos(max(-1.0, min(1.0, lo / g)))
        if lo > g:
            return None
        return math.inf if hi >= top else math.acos(max(-1.0, min(1.0, hi / g)))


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
        theta = self._arrays(now_s)[0]
        g = self.actuator_nonlinearity
        # ``+ 0.0`` where g is zero: the same numbers as adding ``g(u)`` (zeros), cheaper
        return theta * u + (g.apply(u) if g.active else 0.0)

    def sensor_output(self, y: NDArray[np.float64], now_s: float) -> NDArray[np.float64]:
        """Measurement the sensor reports for true output ``y``: ``Omega y + f(y)``."""
        omega = self._arrays(now_s)[1]
        f = self.sensor_nonlinearity
        return omega * y + (f.apply(y) if f.active else 0.0)

    def _arrays(self, now_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(theta, omega)`` in force at ``now_s`` as arrays (built once per state)."""
        states = self._state_arrays
        if not self.timeline:
            return states[0]
        index = 0
        for i, event in enumerate(self.timeline):
            if event.at_s <= now_s:
                index = i + 1
            else:
                break
        return states[index]

    @cached_property
    def _state_arrays(self) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """Index 0: the initial state; index i + 1: the state of timeline event i."""
        states = [self.initial, *(e.state for e in self.timeline)]
        return [(np.asarray(s.theta), np.asarray(s.omega)) for s in states]
