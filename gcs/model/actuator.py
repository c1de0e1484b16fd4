"""What the actuator applies at each sample, from command packets that carry one torque pair
per packet age (see docs/protocol.md, "Commands by age").

A packet stamped at sample ``s`` holds ``u_by_age[a]``, the command to apply if it is
used at sample ``s + a``. At sample ``t`` the actuator uses the newest packet it has; with
age ``a = t - s`` inside the table it applies that row, past it it holds the last applied
command, and when no usable packet has come for ``timeout_samples`` it goes safe (zero).
Sans-IO: the caller passes sample indices.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray


class ApplyMode(StrEnum):
    FRESH = "fresh"  # a row of the newest packet, chosen by its age
    HOLD = "hold"  # newest packet older than its table: last applied command held
    SAFE = "safe"  # no usable command within the timeout: zero torque
    #: The vehicle's own pointing loop in place of the safe state (chosen by the vehicle's
    #: failsafe, never by :class:`AgeSelector`).
    ONBOARD = "onboard"


@dataclass(frozen=True)
class Applied:
    """The command applied at ``sample``: the packet's stamp and age (None without one)."""

    sample: int
    stamp: int | None
    age: int | None
    mode: ApplyMode
    u: NDArray[np.float64]


class AgeSelector:
    """Chooses the applied command from received packets by their age."""

    def __init__(self, n_inputs: int, n_ages: int, timeout_samples: int) -> None:
        self.n_inputs = n_inputs
        self.n_ages = n_ages
        self.timeout_samples = timeout_samples
        self._stamp: int | None = None
        self._table: NDArray[np.float64] | None = None
        self._last_u = np.zeros(n_inputs)
        self._last_fresh_sample: int | None = None

    @property
    def newest_stamp(self) -> int | None:
        return self._stamp

    def receive(self, stamp: int, u_by_age: NDArray[np.float64]) -> bool:
        """Take a packet; returns False (and ignores it) when it is not newer than the one held."""
        if self._stamp is not None and stamp <= self._stamp:
            return False
        self._stamp = stamp
        self._table = np.asarray(u_by_age, dtype=float).reshape(-1, self.n_inputs)
        return True

    def apply(self, sample: int) -> Applied:
        """The command for ``sample``; call once per sample, in order."""
        mode, age, u = self.choose(sample)
        return Applied(sample, self._stamp, age, mode, u)

    def choose(self, sample: int) -> tuple[ApplyMode, int | None, NDArray[np.float64]]:
        """What :meth:`apply` returns, as ``(mode, age, u)`` (``stamp`` is
        :attr:`newest_stamp`): the same step without building the record."""
        stamp = self._stamp
        table = self._table
        if stamp is not None and table is not None and stamp <= sample:
            age = sample - stamp
            if age < min(self.n_ages, len(table)):
                u = table[age].copy()
                self._last_u = u
                self._last_fresh_sample = sample
                return ApplyMode.FRESH, age, u
        age_now = None if stamp is None else sample - stamp
        if (
            self._last_fresh_sample is not None
            and sample - self._last_fresh_sample < self.timeout_samples
        ):
            return ApplyMode.HOLD, age_now, self._last_u.copy()
        self._last_u = np.zeros(self.n_inputs)
        return ApplyMode.SAFE, age_now, self._last_u.copy()
