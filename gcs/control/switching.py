"""A remote controller whose gain schedule can be exchanged while it runs.

The schedules of a bank (:mod:`gcs.control.bank`) share the controller's model (``Ad``, the
nominal ``Bd`` and ``C``), its estimator lag and its ages; they differ in the feedback gains
per age and the estimator gain. So a switch keeps everything the controller carries (the
filtered estimate, the integral, the packets sent, the record of what was applied) and
changes only the two gains: the closed loop's state is the same vector before and after,
which is what the dwell-time certificate of :mod:`gcs.verify.switching` assumes.
"""

from __future__ import annotations

import numpy as np

from gcs.control.gains import GainSchedule
from gcs.control.interface import CommandSet
from gcs.control.remote import RemoteController


def same_model(a: GainSchedule, b: GainSchedule) -> str | None:
    """Why two schedules cannot be exchanged in one controller (None: they can)."""
    if a.n_ages != b.n_ages or a.sc_lag_samples != b.sc_lag_samples or a.dt_s != b.dt_s:
        return "ages, estimator lag or sample period differ"
    for name in ("ad", "bd_nominal", "c_nominal"):
        if not np.allclose(getattr(a, name), getattr(b, name), rtol=1e-12, atol=1e-15):
            return f"{name} differs (the schedules model the plant differently)"
    return None


class SwitchableController(RemoteController):
    """:class:`RemoteController` with :meth:`switch_to` (see the module docstring)."""

    def switch_to(self, schedule: GainSchedule) -> None:
        """Fly ``schedule`` from the next step on."""
        why = same_model(self.schedule, schedule)
        if why is not None:
            raise ValueError(f"cannot switch to this schedule: {why}")
        self.schedule = schedule
        self.k = schedule.gain_matrices()
        self.gain_l = schedule.estimator_matrix
        self._precompute()

    def step_following(self, sample: int, reference_rad: float, expected_rad: float) -> CommandSet:
        """:meth:`step`, with the integral taken of ``expected_rad - x_3`` rather than of
        ``reference_rad - x_3`` (see :mod:`gcs.control.refmodel`)."""
        self._q += self.dt_s * (expected_rad - reference_rad)
        return self.step(sample, reference_rad)
