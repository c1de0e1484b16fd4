"""Whether the faults have left the box the gains are certified for (sans-IO).

The active controller estimates the faults (:class:`gcs.control.faultstate.ActiveState`); a
value whose interval ``estimate +- sigmas * std`` lies wholly outside the certified box is
a fault the gains were not certified for: the station says which, by how much (``omega
0.42, below the certified 0.5``), and the supervisor goes DEGRADED while it lasts. An
estimate not known well enough to tell (wide interval) raises nothing: at rest nothing is
identifiable, and an alarm must not come from not knowing.
"""

from __future__ import annotations

from dataclasses import dataclass

from gcs.control.faultstate import ActiveState

#: Standard deviations the interval spans on each side.
ALARM_SIGMAS = 2.0
#: Consecutive assessments outside before the alarm (and inside before it ends).
PERSIST = 3


@dataclass(frozen=True)
class FaultVerdict:
    """The alarms now (empty: every estimate inside the box, or not known well enough)."""

    reasons: tuple[str, ...]
    names: tuple[str, ...] = ()  #: the values outside (``omega``, ``theta2``)

    @property
    def outside(self) -> bool:
        return bool(self.reasons)


def _outside(
    name: str, value: float, std: float, lo: float, hi: float, sigmas: float
) -> str | None:
    if value + sigmas * std < lo:
        return f"{name} {value:.2f}, below the certified {lo:g}"
    if value - sigmas * std > hi:
        return f"{name} {value:.2f}, above the certified {hi:g}"
    return None


def assess_faults(active: ActiveState | None, sigmas: float = ALARM_SIGMAS) -> FaultVerdict:
    """The alarms for the controller's fault estimate against its certified box."""
    if active is None or active.estimate is None:
        return FaultVerdict(())
    e, box = active.estimate, active.certified
    found = []
    if e.omega_estimated:
        found.append(
            ("omega", _outside("omega", e.omega, e.omega_std, box.omega_min, box.omega_max, sigmas))
        )
    for i, (t, s) in enumerate(zip(e.theta, e.theta_std, strict=True)):
        lo, hi = box.theta_min[i], box.theta_max[i]
        name = f"theta{i + 1}"
        found.append((name, _outside(name, t, s, lo, hi, sigmas)))
    outside = [(n, r) for n, r in found if r is not None]
    return FaultVerdict(tuple(r for _, r in outside), tuple(n for n, _ in outside))


class FaultWatch:
    """The alarm over time: raised (and cleared) once :func:`assess_faults` has said the
    same ``persist`` times in a row (sans-IO: one call per assessment)."""

    def __init__(self, persist: int = PERSIST, sigmas: float = ALARM_SIGMAS) -> None:
        self.persist = persist
        self.sigmas = sigmas
        self.verdict = FaultVerdict(())
        self._pending: tuple[str, ...] = ()
        self._count = 0

    def assess(self, active: ActiveState | None) -> FaultVerdict:
        """The alarm in force after this assessment (its reasons carry the newest values)."""
        now = assess_faults(active, self.sigmas)
        if now.names == self.verdict.names:
            self._count = 0
            self.verdict = now  # same values outside: the newest numbers
            return self.verdict
        if now.names != self._pending:
            self._pending, self._count = now.names, 0
        self._count += 1
        if self._count >= self.persist:
            self.verdict, self._count = now, 0
        return self.verdict
