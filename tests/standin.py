"""The stand-in controller of the tests and benchmarks: the controller interface
(:class:`gcs.control.interface.Controller`) with zero torque, or with another controller's
law, and a record of every call the station made."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from gcs.control.interface import CommandSet, Controller, ControllerState

Vector = NDArray[np.float64]


class StandInController:
    """A :class:`gcs.control.interface.Controller` for tests and benchmarks.

    Without ``law`` it commands zero torque for every age, with the gain modes
    ``gain_for(sample)`` (default ``0..n_ages-1``), and reports ``estimate`` (default
    zeros) as its estimate: a constant one lets a test place the camera angle where it
    wants the station to see it. With ``law`` every call goes on to that controller, whose
    commands and state it reports; ``forward_reset=False`` then keeps its estimate across
    a reset, to show what the reset is for.

    Either way it records what the station told it: ``measurements``, ``echoes``,
    ``steps`` (sample, reference) and the number of ``resets``.
    """

    def __init__(
        self,
        n_states: int = 4,
        n_ages: int = 4,
        n_inputs: int = 2,
        *,
        gain_for: Callable[[int], tuple[int, ...]] | None = None,
        estimate: Sequence[float] | None = None,
        law: Controller | None = None,
        forward_reset: bool = True,
    ) -> None:
        self.n_ages = n_ages
        self.n_inputs = n_inputs
        self.law = law
        self.forward_reset = forward_reset
        self.measurements: list[tuple[int, Vector]] = []
        self.echoes: list[tuple[int, int | None, Vector | None]] = []
        self.steps: list[tuple[int, float]] = []
        self.resets = 0
        self._fused: int | None = None
        self._gain_for = gain_for
        self._estimate = (
            np.zeros(n_states) if estimate is None else np.asarray(estimate, dtype=float)
        )
        self._state = ControllerState(
            sample=-1,
            estimate=self._estimate.copy(),
            fused_stamp=None,
            sc_age=None,
            integral=0.0,
            reference_rad=0.0,
        )

    def on_measurement(self, stamp_sample: int, y: Vector) -> None:
        self.measurements.append((stamp_sample, np.asarray(y, dtype=float)))
        if self._fused is None or stamp_sample > self._fused:
            self._fused = stamp_sample
        if self.law is not None:
            self.law.on_measurement(stamp_sample, y)

    def on_echo(self, sample: int, age: int | None, u: Vector | None) -> None:
        self.echoes.append((sample, age, None if u is None else np.asarray(u, dtype=float)))
        if self.law is not None:
            self.law.on_echo(sample, age, u)

    def step(self, sample: int, reference_rad: float) -> CommandSet:
        self.steps.append((sample, reference_rad))
        if self.law is not None:
            return self.law.step(sample, reference_rad)
        fused = self._fused
        self._state = ControllerState(
            sample=sample,
            estimate=self._estimate.copy(),
            fused_stamp=fused,
            sc_age=None if fused is None else sample - fused,
            integral=0.0,
            reference_rad=reference_rad,
        )
        gains = tuple(range(self.n_ages)) if self._gain_for is None else self._gain_for(sample)
        return CommandSet(sample + 1, np.zeros((self.n_ages, self.n_inputs)), gains)

    def reset(self) -> None:
        self.resets += 1
        if self.law is not None and self.forward_reset:
            self.law.reset()

    @property
    def state(self) -> ControllerState:
        return self._state if self.law is None else self.law.state
