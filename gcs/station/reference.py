"""The loop's reference for the camera channel (sans-IO): the scenario's script, or an
operator's setpoint shaped into the range and the pace the gains are certified for.

Where the reference comes from is a :class:`ReferenceSource`: the scenario's script, the
operator's keys on the screen, or a MAVLink component (a ground station on ``--out``). The
script drives at the start, exactly as written (its steps are already smoothed by the
scenario's ``reference.smoothing_s``). An operator's target is never passed on as it is:

1. a target outside the certified range (:attr:`PointingLimits.range_rad`) is refused, or
   clamped to its edge when the caller asks for that (the keys do; see
   :meth:`CameraReference.point`);
2. the setpoint moves toward the target at no more than :attr:`PointingLimits.rate_rad_s`;
3. the reference follows the setpoint through a first-order lag of
   :attr:`PointingLimits.smoothing_s`.

A rate request (:meth:`CameraReference.move`) moves the target itself, at no more than the
rate limit, and stops it at the range's edge. Handing control back to the script
(:meth:`CameraReference.release`) does not jump either: the offset between the reference and
the script decays through the same shaper, then the script drives exactly again.

Both shaped and scripted references are written ``base(t) + r``: the script is the base
while it drives (``r`` shaped toward 0), nothing is the base for an operator (``r`` shaped
toward the target). A change of source moves the offset so that the reference is continuous.

Every decision is given to ``log`` (the station writes it to ``/V/pointing``).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from gcs.control.gains import CertifiedSet
from gcs.model.faultbox import camera_bound_rad
from gcs.model.scenario import Scenario

SourceKind = Literal["script", "key", "mavlink"]
Outcome = Literal["accepted", "clamped", "refused"]
#: What was asked: an angle, a rate, the script back, or (made by the shaper itself) the
#: edge of the range reached by a rate.
Request = Literal["angle", "rate", "release", "limit"]

#: Share of the certified camera amplitude a target may ask for: the rest is room for the
#: loop's overshoot on a full-range move (measured in docs/pointing.md).
TARGET_SHARE = 0.5
#: Pace of an operator's setpoint, and its smoothing when the scenario states none.
RATE_LIMIT_RAD_S = 0.2
DEFAULT_SMOOTHING_S = 0.3
#: Samples of the reference kept for the tracking error of late measurements.
HISTORY_SAMPLES = 256
#: The offset from the script below which the script drives exactly again (rad).
SETTLED_RAD = 1e-6
#: Samples run at most when ticks come after a long gap (the rest of the gap is skipped).
MAX_CATCH_UP = 1000


@dataclass(frozen=True)
class ReferenceSource:
    """Who sets the reference: the scenario's script, the keys, or a MAVLink component."""

    kind: SourceKind
    system: int | None = None
    component: int | None = None

    @property
    def label(self) -> str:
        """``script``, ``key`` or ``mavlink 1/190`` (for the screen and the log)."""
        if self.kind == "mavlink":
            return f"mavlink {self.system}/{self.component}"
        return self.kind


SCRIPT = ReferenceSource("script")
KEYS = ReferenceSource("key")


@dataclass(frozen=True)
class PointingLimits:
    """How far and how fast an operator may move the camera channel's reference."""

    certified_rad: float  #: the camera amplitude the gains are certified for
    range_rad: float  #: a target may ask for at most this (a share of the certified)
    rate_rad_s: float  #: pace of the setpoint
    smoothing_s: float  #: time constant of the lag after the rate limit

    @classmethod
    def of(cls, scenario: Scenario, certified: CertifiedSet | None = None) -> PointingLimits:
        """The limits the design states: the smallest of the camera amplitude the sensor's
        sector holds for (:func:`gcs.model.faultbox.camera_bound_rad`), the output bound
        the gains were certified over (``certified.output_bound_rad``, else the scenario's
        ``design.output_bound_rad``) and the gimbal's quarter turn; the scenario's
        ``reference.smoothing_s`` as the lag."""
        bounds = [math.pi / 2]
        sector = camera_bound_rad(scenario)
        if sector is not None:
            bounds.append(sector)
        output = (
            scenario.design.output_bound_rad if certified is None else certified.output_bound_rad
        )
        if output is not None:
            bounds.append(output)
        amplitude = min(bounds)
        smoothing = scenario.reference.smoothing_s or DEFAULT_SMOOTHING_S
        return cls(amplitude, TARGET_SHARE * amplitude, RATE_LIMIT_RAD_S, smoothing)


@dataclass(frozen=True)
class PointingDecision:
    """What became of one request: the target in force after it, and why."""

    source: ReferenceSource
    via: str  #: what asked: a MAVLink message or command name, or a key
    request: Request
    requested_rad: float | None  #: the angle asked for (angle, step: the resulting target)
    rate_rad_s: float | None  #: the rate asked for
    outcome: Outcome
    target_rad: float | None  #: the operator's target after it (None: the script drives)
    reason: str

    def describe(self) -> str:
        """One line for the screen and STATUSTEXT (``refused 0.500 rad: beyond ...``)."""
        what = (
            f"{self.requested_rad:+.3f} rad"
            if self.requested_rad is not None
            else f"{self.rate_rad_s:+.3f} rad/s"
            if self.rate_rad_s is not None
            else self.request
        )
        return f"{self.outcome} {what}: {self.reason}" if self.reason else f"{self.outcome} {what}"


DecisionLog = Callable[[int, PointingDecision], None]


class CameraReference:
    """The reference of each tick, and the operator's requests that shape it (see the
    module docstring). ``script(t)`` is the scenario's reference at vehicle time ``t``."""

    def __init__(
        self,
        script: Callable[[float], float],
        dt_s: float,
        limits: PointingLimits,
        log: DecisionLog | None = None,
    ) -> None:
        self._script = script
        self.dt_s = dt_s
        self.limits = limits
        self._log = log
        self._alpha = -math.expm1(-dt_s / limits.smoothing_s) if limits.smoothing_s > 0 else 1.0
        self.source: ReferenceSource = SCRIPT
        #: The operator's target (None: the script drives).
        self.target_rad: float | None = None
        self.rate_rad_s = 0.0  #: the target's own motion (a rate request)
        self._rate_via = ""
        self._setpoint = 0.0  #: rate-limited, relative to the base
        self._offset = 0.0  #: smoothed, relative to the base
        self._last_sample: int | None = None
        self._history: deque[tuple[int, float]] = deque(maxlen=HISTORY_SAMPLES)
        self.value_rad: float | None = None  #: the reference of the newest tick
        self.last_decision: PointingDecision | None = None

    # ------------------------------------------------------------------ the ticks

    def on_tick(self, sample: int, now_ns: int) -> float:
        """The reference for the tick of ``sample`` (ticks come in order; samples passed
        over are shaped too; a sample before the last starts the history anew)."""
        last = self._last_sample
        if last is None or sample <= last:
            if last is not None:
                self._history.clear()  # a new vehicle clock: samples count from 0 again
            steps = 1
        else:
            steps = min(sample - last, MAX_CATCH_UP)
        for _ in range(steps):
            self._advance(now_ns)
        self._last_sample = sample
        value = self._base(sample) + self._offset
        self.value_rad = value
        self._history.append((sample, value))
        return value

    def at(self, sample: int) -> float:
        """The reference at a recent tick's sample (NaN for one not kept: too old, or never
        ticked); the script's own value while it drives exactly."""
        for s, value in reversed(self._history):
            if s == sample:
                return value
            if s < sample:
                break
        return self._script(sample * self.dt_s) if self._exact_script() else math.nan

    def _base(self, sample: int) -> float:
        return self._script(sample * self.dt_s) if self.target_rad is None else 0.0

    def _exact_script(self) -> bool:
        return self.target_rad is None and self._setpoint == 0.0 and self._offset == 0.0

    def _advance(self, now_ns: int) -> None:
        lim = self.limits
        if self.target_rad is not None and self.rate_rad_s != 0.0:
            moved = self.target_rad + self.rate_rad_s * self.dt_s
            edge = math.copysign(lim.range_rad, moved)
            if abs(moved) >= lim.range_rad:
                rate, self.rate_rad_s, self.target_rad = self.rate_rad_s, 0.0, edge
                self._decide(
                    self.source, self._rate_via, "limit", None, rate, "clamped",
                    f"stopped at the edge of the certified range ±{lim.range_rad:.3f} rad",
                    now_ns,
                )  # fmt: skip
            else:
                self.target_rad = moved
        goal = 0.0 if self.target_rad is None else self.target_rad
        step = lim.rate_rad_s * self.dt_s
        self._setpoint += max(-step, min(step, goal - self._setpoint))
        self._offset += self._alpha * (self._setpoint - self._offset)
        if (
            self.target_rad is None
            and abs(self._setpoint) < SETTLED_RAD
            and abs(self._offset) < SETTLED_RAD
        ):
            self._setpoint = self._offset = 0.0  # the script drives exactly again

    # ------------------------------------------------------------------ requests

    def point(
        self,
        target_rad: float,
        source: ReferenceSource,
        via: str,
        now_ns: int,
        *,
        clamp: bool = False,
    ) -> PointingDecision:
        """Point at ``target_rad``: refused when outside the certified range (clamped to
        its edge with ``clamp``); accepted, it stops any rate and takes control."""
        lim = self.limits
        if not math.isfinite(target_rad):
            return self._decide(source, via, "angle", None, None, "refused", "not a number", now_ns)
        outcome: Outcome = "accepted"
        reason = ""
        if abs(target_rad) > lim.range_rad:
            beyond = (
                f"{target_rad:+.3f} rad is beyond the certified range ±{lim.range_rad:.3f} rad "
                f"({math.degrees(lim.range_rad):.1f}°)"
            )
            if not clamp:
                return self._decide(
                    source, via, "angle", target_rad, None, "refused", beyond, now_ns
                )
            outcome, reason = "clamped", f"{beyond}: held at its edge"
        goal = max(-lim.range_rad, min(lim.range_rad, target_rad))
        self._take(source)
        self.target_rad, self.rate_rad_s = goal, 0.0
        return self._decide(source, via, "angle", target_rad, None, outcome, reason, now_ns)

    def step(
        self, delta_rad: float, source: ReferenceSource, via: str, now_ns: int
    ) -> PointingDecision:
        """Move the target by ``delta_rad`` from where it is (from the reference, while the
        script drives), clamped to the certified range."""
        start = self.target_rad
        if start is None:
            start = self.value_rad if self.value_rad is not None else 0.0
        return self.point(start + delta_rad, source, via, now_ns, clamp=True)

    def move(
        self, rate_rad_s: float, source: ReferenceSource, via: str, now_ns: int
    ) -> PointingDecision:
        """Move the target at ``rate_rad_s`` (clamped to the rate limit) until the edge of
        the range, another request, or a rate of 0."""
        lim = self.limits
        if not math.isfinite(rate_rad_s):
            return self._decide(source, via, "rate", None, None, "refused", "not a number", now_ns)
        outcome: Outcome = "accepted"
        reason = ""
        rate = max(-lim.rate_rad_s, min(lim.rate_rad_s, rate_rad_s))
        if rate != rate_rad_s:
            outcome = "clamped"
            reason = f"{rate_rad_s:+.3f} rad/s is faster than the limit {lim.rate_rad_s:.3f} rad/s"
        if self.target_rad is None:
            self._take(source)
            self.target_rad = self.value_rad if self.value_rad is not None else 0.0
        else:
            self.source = source
        self.rate_rad_s = rate
        self._rate_via = via
        return self._decide(source, via, "rate", None, rate_rad_s, outcome, reason, now_ns)

    def release(self, source: ReferenceSource, via: str, now_ns: int) -> PointingDecision:
        """Hand the reference back to the scenario's script (without a jump)."""
        if self.target_rad is not None:
            self._rebase(to_script=True)
        self.target_rad, self.rate_rad_s, self.source = None, 0.0, SCRIPT
        return self._decide(source, via, "release", None, None, "accepted", "", now_ns)

    def refused(
        self,
        source: ReferenceSource,
        via: str,
        requested_rad: float | None,
        rate_rad_s: float | None,
        reason: str,
        now_ns: int,
    ) -> PointingDecision:
        """Log a request refused before it reached the reference (by the gimbal manager:
        not in control, an axis this loop does not track), so that one log holds them all."""
        request: Request = "rate" if requested_rad is None and rate_rad_s is not None else "angle"
        return self._decide(
            source, via, request, requested_rad, rate_rad_s, "refused", reason, now_ns
        )

    def _take(self, source: ReferenceSource) -> None:
        if self.target_rad is None:
            self._rebase(to_script=False)
        self.source = source

    def _rebase(self, to_script: bool) -> None:
        """Move the shaper's state between bases (script or none) at the last tick, so that
        the reference is continuous."""
        last = self._last_sample
        script = 0.0 if last is None else self._script(last * self.dt_s)
        shift = -script if to_script else script
        self._setpoint += shift
        self._offset += shift

    def _decide(
        self,
        source: ReferenceSource,
        via: str,
        request: Request,
        requested_rad: float | None,
        rate_rad_s: float | None,
        outcome: Outcome,
        reason: str,
        now_ns: int,
    ) -> PointingDecision:
        decision = PointingDecision(
            source, via, request, requested_rad, rate_rad_s, outcome, self.target_rad, reason
        )
        self.last_decision = decision
        if self._log is not None:
            self._log(now_ns, decision)
        return decision
