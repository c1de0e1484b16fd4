"""What the actuator applied, sample by sample, as the echoes tell it (sans-IO).

Each echo (ACTUATOR_CONTROL_TARGET from the vehicle) reports what was applied at its own
sample (torques, the age of the packet used, the mode) and the ages used at the few
samples before it, so that one lost echo loses no record. :class:`EchoLedger` turns the
echoes, in whatever order and with whatever copies the link delivers them, into each
sample's record once (:class:`Applied`), and remembers the gain table of every command
sent, so that it can say which gain the actuator used (the row chosen by the age).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.model.actuator import ApplyMode
from gcs.wire.protocol import HELD, Echo

#: Samples whose record is kept before the ledger forgets the oldest half.
KEEP_SAMPLES = 4000


@dataclass(frozen=True)
class Applied:
    """A sample's applied command, newly known: the age of the packet used (None: held),
    the torques when the echo of that very sample told them, and whether a fresh row of a
    packet was applied."""

    sample: int
    age: int | None
    u: NDArray[np.float64] | None
    fresh: bool


@dataclass(frozen=True)
class GainChange:
    """The gain the actuator used at the newest echoed sample changed."""

    echo: Echo
    gain: int | None
    previous: int | None


class EchoLedger:
    """Each sample's applied command, once; the gain each packet row was computed with."""

    def __init__(self) -> None:
        self._samples: set[int] = set()  #: samples whose own echo was taken
        self._age_known: set[int] = set()  #: samples known only from a later echo's history
        self._gain_tables: dict[int, tuple[int, ...]] = {}  #: command stamp -> gain per age
        self._floor = -1  #: older samples are forgotten
        self.newest: Echo | None = None
        self.gain_in_use: int | None = None

    def show(self, echo: Echo) -> None:
        """An echo taken before the clock is trusted: shown as the newest, recorded at the
        first tick."""
        if self.newest is None or echo.sample >= self.newest.sample:
            self.newest = echo

    def on_command(self, stamp: int, gain_modes: tuple[int, ...]) -> None:
        """A command packet was sent with these gains per age row."""
        self._gain_tables[stamp] = gain_modes

    def take(self, echo: Echo) -> tuple[list[Applied], GainChange | None]:
        """The records an echo adds, and the change of the gain in use if it is the newest."""
        known: list[Applied] = []
        change = None
        if echo.sample not in self._samples and echo.sample > self._floor:
            self._samples.add(echo.sample)
            known.append(Applied(echo.sample, echo.age, echo.u, echo.mode is ApplyMode.FRESH))
            if self.newest is None or echo.sample > self.newest.sample:
                self.newest = echo
                change = self._gain_change(echo)
        for back, age in enumerate(echo.history, start=1):
            t = echo.sample - back
            if age is None or t in self._samples or t in self._age_known or t <= self._floor:
                continue
            self._age_known.add(t)
            if age == HELD:  # held the last command: no packet in use
                known.append(Applied(t, None, None, False))
            else:
                known.append(Applied(t, age, None, True))
        return known, change

    def _gain_change(self, echo: Echo) -> GainChange | None:
        stamp = echo.stamp
        gain: int | None = None
        if echo.age is not None and stamp is not None and echo.mode is ApplyMode.FRESH:
            table = self._gain_tables.get(stamp)
            gain = table[echo.age] if table is not None and echo.age < len(table) else None
        if gain == self.gain_in_use:
            return None
        change = GainChange(echo, gain, self.gain_in_use)
        self.gain_in_use = gain
        return change

    def prune(self, sample: int) -> None:
        """Forget the older half once the records grow past :data:`KEEP_SAMPLES`."""
        if len(self._samples) <= KEEP_SAMPLES:
            return
        self._floor = sample - KEEP_SAMPLES // 2
        floor = self._floor
        self._samples = {s for s in self._samples if s > floor}
        self._age_known = {s for s in self._age_known if s > floor}
        self._gain_tables = {s: g for s, g in self._gain_tables.items() if s > floor}
