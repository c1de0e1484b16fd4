"""How well the camera follows the reference, as the station sees it (sans-IO): the newest
measured camera angle against the reference at its stamp, and the RMS error over a window.

This is the measured output, faults included: with a faulted sensor it is not the true
angle (the vehicle's log has that).
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class TrackingSample:
    output_rad: float
    output_stamp: int
    error_rad: float


class TrackingMonitor:
    """The reference at each stamp, the newest camera measurement, the error's RMS."""

    def __init__(self, reference_at_sample: Callable[[int], float], window: int) -> None:
        self._reference_at = reference_at_sample
        self._errors: deque[float] = deque(maxlen=window)
        self.reference_rad: float | None = None  #: the reference of the newest tick

    def on_tick(self, sample: int) -> float:
        """The reference for the tick of ``sample``."""
        self.reference_rad = self._reference_at(sample)
        return self.reference_rad

    def error_of(self, output_rad: float, stamp: int) -> float:
        """Reference at ``stamp`` minus the camera angle measured then."""
        return self._reference_at(stamp) - output_rad

    def observe(self, output_rad: float, stamp: int) -> TrackingSample:
        """The newest measurement, counted in the RMS (once per tick)."""
        error = self.error_of(output_rad, stamp)
        if math.isfinite(error):
            self._errors.append(error)
        return TrackingSample(output_rad, stamp, error)

    @property
    def rms_error_rad(self) -> float | None:
        if not self._errors:
            return None
        return math.sqrt(statistics.fmean(e * e for e in self._errors))
