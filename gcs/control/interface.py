"""What every ground-station controller is: the interface the station, the virtual-clock
loop and the verifier drive, and the values it gives back.

A controller is sans-IO and sample-indexed: it is told of each measurement (by the sample
it was taken at), of each echo of what the actuator applied, and once per sample it
computes the next command packet. It never reads a clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from gcs.control.faultstate import ActiveState

Vector = NDArray[np.float64]


@dataclass(frozen=True)
class CommandSet:
    """One command packet: its stamp (the first sample it is meant for) and one torque row
    per age, each computed with the gain of ``gain_modes[age]``."""

    stamp: int
    u_by_age: NDArray[np.float64]
    gain_modes: tuple[int, ...]


@dataclass(frozen=True)
class ControllerState:
    """What the controller believes after its last step, for logs and screens."""

    sample: int  #: the step's sample (-1 before the first)
    estimate: Vector  #: the plant state estimated for ``sample``
    fused_stamp: int | None  #: newest measurement fused into the estimate
    sc_age: int | None  #: samples since the newest measurement it was given
    integral: float  #: integral of the camera-channel tracking error (rad s)
    reference_rad: float
    #: Camera-channel innovation of the newest fused measurement (measured minus
    #: predicted, rad): an estimator-health indicator. None before the first.
    innovation_rad: float | None = None
    filtered_stamp: int | None = None  #: the fixed-lag filter's stamp (None: no lag)
    echo_known_through: int | None = None  #: newest sample whose applied command is known
    #: The fault estimate and the schedule in use (active fault tolerance; None: passive).
    active: ActiveState | None = None


class Controller(Protocol):
    """The interface of :class:`gcs.control.remote.RemoteController` and
    :class:`gcs.control.conventional.ConventionalController`."""

    def on_measurement(self, stamp_sample: int, y: Vector) -> None:
        """A sensor packet taken at sample ``stamp_sample`` (any order, copies ignored)."""

    def on_echo(self, sample: int, age: int | None, u: Vector | None) -> None:
        """The actuator applied ``u`` at ``sample`` from a packet of age ``age``; ``u`` None:
        only the age is known; both None: it held its last command."""

    def step(self, sample: int, reference_rad: float) -> CommandSet:
        """The packet stamped ``sample + 1``; called once per sample, in order (a sample
        may be skipped when the loop runs late)."""
        ...

    def reset(self) -> None:
        """Start estimating again from the next measurements (after a silence of the link
        or a change of the vehicle's clock, the estimate is stale)."""

    @property
    def state(self) -> ControllerState:
        """What it believes now."""
        ...
