"""A remote controller whose gain schedule can be exchanged while it runs.

The schedules of a bank (:mod:`gcs.control.bank`) share the controller's model (``Ad``, the
nominal ``Bd`` and ``C``), its estimator lag and its ages; they differ in the feedback gains
per age and the estimator gain. So a switch keeps everything the controller carries (the
filtered estimate, the integral, the packets sent, the record of what was applied) and
changes only the two gains: the closed loop's state is the same vector before and after,
which is what the dwell-time certificate of :mod:`gcs.verify.switching` assumes.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

from gcs.control.gains import GainSchedule
from gcs.control.interface import CommandSet
from gcs.control.remote import RemoteController, Vector


def same_model(a: GainSchedule, b: GainSchedule) -> str | None:
    """Why two schedules cannot be exchanged in one controller (None: they can)."""
    if a.n_ages != b.n_ages or a.sc_lag_samples != b.sc_lag_samples or a.dt_s != b.dt_s:
        return "ages, estimator lag or sample period differ"
    for name in ("ad", "bd_nominal", "c_nominal"):
        if not np.allclose(getattr(a, name), getattr(b, name), rtol=1e-12, atol=1e-15):
            return f"{name} differs (the schedules model the plant differently)"
    return None


#: What a switch exchanges: the schedule, its gains per age, its estimator gain, and the
#: law's maps built from them.
_Flown = tuple[
    GainSchedule,
    list[NDArray[np.float64]],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
]


class SwitchableController(RemoteController):
    """:class:`RemoteController` with :meth:`switch_to` (see the module docstring)."""

    def __init__(self, schedule: GainSchedule, history: int = 32) -> None:
        super().__init__(schedule, history)
        self._prepared: dict[int, _Flown] = {id(schedule): self._flown()}

    def _flown(self) -> _Flown:
        return (self.schedule, self.k, self.gain_l, self._rows_map, self._offset_map)

    def prepare(self, schedules: Iterable[GainSchedule]) -> None:
        """Build the law's maps of each of ``schedules`` now (a few milliseconds each), so
        that switching to one later costs the 100 Hz path nothing."""
        flying = self.schedule
        for schedule in schedules:
            if id(schedule) not in self._prepared:
                self.switch_to(schedule)
        self.switch_to(flying)

    def switch_to(self, schedule: GainSchedule) -> None:
        """Fly ``schedule`` from the next step on."""
        prepared = self._prepared.get(id(schedule))
        if prepared is not None:  # its model was checked when it was prepared
            self.schedule, self.k, self.gain_l, self._rows_map, self._offset_map = prepared
            return
        why = same_model(self.schedule, schedule)
        if why is not None:
            raise ValueError(f"cannot switch to this schedule: {why}")
        self.schedule = schedule
        self.k = schedule.gain_matrices()
        self.gain_l = schedule.estimator_matrix
        self._precompute()
        self._prepared[id(schedule)] = self._flown()

    def step_tracking(
        self, sample: int, reference_rad: float, expected_rad: float, offset: Vector
    ) -> CommandSet:
        """:meth:`step` toward a planned trajectory (:mod:`gcs.control.moves`): ``offset``
        from the reference's equilibrium as :meth:`RemoteController.step` takes it, and the
        integral taken of ``expected_rad - x_3`` (the plan's camera angle now) rather than
        of ``reference_rad - x_3``: with the model right it stays at rest while the loop
        follows the plan, and it still removes any steady error."""
        self._q += self.dt_s * (expected_rad - reference_rad)
        return self.step(sample, reference_rad, offset)
