"""Which command the actuator applied at each sample, in the actuator's own units.

The same reconstruction as :class:`gcs.control.remote.RemoteController` makes for its own
prediction, but of the commands as sent (torques after accommodation) and saying whether
each is known: from the echo of that sample (its torques), from a later echo's record of
the age used (the row of the packet sent with that stamp), or held (the sample before).
What no echo told is guessed (row 0 of the packet stamped for that sample, else the last
known) with a spread, so that an estimator can widen its uncertainty there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]


@dataclass(frozen=True)
class AppliedCommand:
    """The command applied at a sample: exact when ``known``, else a guess with a spread
    (standard deviation per input)."""

    u: Vector
    known: bool
    spread: Vector


class AppliedRecord:
    """Packets sent and echoes received, turned into each sample's applied command."""

    def __init__(self, n_inputs: int, history: int = 64) -> None:
        self.n_inputs = n_inputs
        self.history = history
        self._rows: dict[int, NDArray[np.float64]] = {}
        self._u: dict[int, Vector] = {}
        self._age: dict[int, int] = {}
        self._held: set[int] = set()
        self._zero = np.zeros(n_inputs)

    def on_command(self, stamp: int, rows: NDArray[np.float64]) -> None:
        """A packet was sent: ``rows[a]`` is applied if it is used at age ``a``."""
        self._rows[stamp] = np.asarray(rows, dtype=float)

    def on_echo(self, sample: int, age: int | None, u: Vector | None) -> None:
        """As :meth:`gcs.control.interface.Controller.on_echo`."""
        if u is not None:
            self._u[sample] = np.asarray(u, dtype=float)
        elif age is None:
            self._held.add(sample)
        else:
            self._age.setdefault(sample, age)

    def applied(self, t: int) -> AppliedCommand:
        """The command applied at sample ``t``."""
        depth = 0
        while depth < self.history:
            u = self._u.get(t)
            if u is not None:
                return AppliedCommand(u, True, self._zero)
            age = self._age.get(t)
            if age is not None:
                rows = self._rows.get(t - age)
                if rows is not None and 0 <= age < len(rows):
                    return AppliedCommand(rows[age], True, self._zero)
                break
            if t not in self._held:
                break
            t -= 1  # held: what was applied the sample before
            depth += 1
        return self._guess(t)

    def _guess(self, t: int) -> AppliedCommand:
        """Row 0 of the packet stamped ``t`` (the most likely), spread over what else it could
        have been: another packet's row for that sample, or a hold."""
        candidates = [
            rows[a]
            for a in range(4)
            if (rows := self._rows.get(t - a)) is not None and a < len(rows)
        ]
        previous = self._u.get(t - 1)
        if previous is not None:
            candidates.append(previous)
        if not candidates:
            return AppliedCommand(self._zero, False, np.full(self.n_inputs, 0.1))
        stack = np.stack(candidates)
        spread = np.asarray(stack.std(axis=0) + 1e-3, dtype=float)
        return AppliedCommand(np.asarray(stack[0], dtype=float), False, spread)

    def prune(self, below: int) -> None:
        """Forget samples and stamps before ``below``."""
        for store in (self._rows, self._u, self._age):
            for key in [k for k in store if k < below]:
                del store[key]
        self._held = {t for t in self._held if t >= below}
