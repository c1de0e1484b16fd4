"""The ground station's supervisor: one table-driven state machine per vehicle (sans-IO).

States
------
``WAITING``   nothing heard from the vehicle yet (or it went silent before sync)
``SYNCING``   telemetry arrives; the TIMESYNC clock offset is being measured
``ACTIVE``    synchronised, the loop is closed, the link is inside the certified set
``DEGRADED``  the loop is closed but the measured link has left the set the gains were
              certified for (loss, delay or transitions), or the loop's amplitude or the
              estimated faults have: the operator must see it
``LINK_LOST`` no telemetry for ``telemetry_timeout_s`` (or no sync in ``sync_timeout_s``)

Inputs are frozen event dataclasses (:class:`Telemetry`, :class:`Synced`,
:class:`ClockLost`, :class:`LinkAssessed`, :class:`Clock`), each carrying its time;
:meth:`Supervisor.handle`
returns the :class:`Transition` values it caused. The rules are the table
:data:`RULES`: the first rule matching (state, event type) whose guard holds fires.
Leaving DEGRADED needs the link inside for ``recover_s`` without a break (hysteresis), so a
link at the edge of the set does not make the state flicker.

The clock is trusted again only after it was checked: entering LINK_LOST clears the sync
flag, so telemetry that resumes leads to SYNCING, and ACTIVE needs a new :class:`Synced`
(the station sends it once the vehicle's stamps agree with the clock, or after a new
TIMESYNC when they do not). :class:`ClockLost` (the vehicle's clock jumped or restarted)
takes a closed loop back to SYNCING with the reason.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum


class State(Enum):
    WAITING = "WAITING"
    SYNCING = "SYNCING"
    ACTIVE = "ACTIVE"
    DEGRADED = "DEGRADED"
    LINK_LOST = "LINK_LOST"


@dataclass(frozen=True)
class SupervisorConfig:
    telemetry_timeout_s: float = 0.3
    sync_timeout_s: float = 2.0
    #: The link must test inside for this long before DEGRADED returns to ACTIVE.
    recover_s: float = 1.0


@dataclass(frozen=True)
class Telemetry:
    """A packet from the vehicle arrived (sensor packet, echo or heartbeat)."""

    now_s: float


@dataclass(frozen=True)
class Synced:
    """The clock offset became trustworthy."""

    now_s: float


@dataclass(frozen=True)
class ClockLost:
    """The vehicle's clock no longer agrees with ours (it jumped, or the vehicle restarted):
    the offset must be measured again."""

    now_s: float
    reason: str = "vehicle clock changed"


@dataclass(frozen=True)
class LinkAssessed:
    """Result of the certified-set test of both links (None: not enough data yet)."""

    now_s: float
    inside: bool | None
    reasons: tuple[str, ...] = ()


@dataclass(frozen=True)
class Clock:
    """Time passes (checked every tick): timeouts fire on this."""

    now_s: float


Event = Telemetry | Synced | ClockLost | LinkAssessed | Clock


@dataclass(frozen=True)
class Transition:
    """A change of state, with the reason shown to the operator and logged."""

    at_s: float
    source: State
    target: State
    reason: str


Guard = Callable[["Supervisor", Event], bool]
Reason = Callable[["Supervisor", Event], str]


@dataclass(frozen=True)
class Rule:
    state: State
    event: type
    guard: Guard
    target: State
    reason: Reason


def _always(_s: Supervisor, _e: Event) -> bool:
    return True


def _is_synced(s: Supervisor, _e: Event) -> bool:
    return s.synced


def _not_synced(s: Supervisor, _e: Event) -> bool:
    return not s.synced


def _telemetry_fresh(s: Supervisor, e: Event) -> bool:
    return not s.telemetry_stale(e.now_s)


def _telemetry_stale(s: Supervisor, e: Event) -> bool:
    return s.telemetry_stale(e.now_s)


def _sync_overdue(s: Supervisor, e: Event) -> bool:
    return e.now_s - s.since_s > s.config.sync_timeout_s


def _outside(_s: Supervisor, e: Event) -> bool:
    return isinstance(e, LinkAssessed) and e.inside is False


def _recovered(s: Supervisor, e: Event) -> bool:
    return (
        isinstance(e, LinkAssessed)
        and e.inside is True
        and s.inside_since_s is not None
        and e.now_s - s.inside_since_s >= s.config.recover_s
    )


def _text(message: str) -> Reason:
    return lambda _s, _e: message


def _no_telemetry(s: Supervisor, _e: Event) -> str:
    return f"no telemetry for {s.config.telemetry_timeout_s:g} s"


def _no_sync(s: Supervisor, _e: Event) -> str:
    return f"no clock sync within {s.config.sync_timeout_s:g} s"


def _link_reasons(_s: Supervisor, e: Event) -> str:
    reasons = e.reasons if isinstance(e, LinkAssessed) else ()
    # the reasons say what left the set: a link (SC:, CA:), the loop (LOOP:), a fault (FAULT:)
    return "outside the certified set: " + ("; ".join(reasons) or "unspecified")


def _clock_lost_text(_s: Supervisor, e: Event) -> str:
    return e.reason if isinstance(e, ClockLost) else "vehicle clock changed"


def _recovered_text(s: Supervisor, _e: Event) -> str:
    return f"inside the certified set for {s.config.recover_s:g} s"


S = State
#: The transition table: first matching rule wins. Bookkeeping (last telemetry time, sync
#: flag, inside-since time) is updated before the table is consulted.
RULES: tuple[Rule, ...] = (
    Rule(S.WAITING, Telemetry, _is_synced, S.ACTIVE, _text("telemetry received, clock synced")),
    Rule(S.WAITING, Telemetry, _always, S.SYNCING, _text("telemetry received")),
    Rule(S.SYNCING, Synced, _telemetry_fresh, S.ACTIVE, _text("clock synchronised")),
    Rule(S.SYNCING, Telemetry, _is_synced, S.ACTIVE, _text("clock synchronised")),
    Rule(S.SYNCING, Clock, _telemetry_stale, S.WAITING, _no_telemetry),
    Rule(S.SYNCING, Clock, _sync_overdue, S.LINK_LOST, _no_sync),
    Rule(S.ACTIVE, ClockLost, _always, S.SYNCING, _clock_lost_text),
    Rule(S.ACTIVE, LinkAssessed, _outside, S.DEGRADED, _link_reasons),
    Rule(S.ACTIVE, Clock, _telemetry_stale, S.LINK_LOST, _no_telemetry),
    Rule(S.DEGRADED, ClockLost, _always, S.SYNCING, _clock_lost_text),
    Rule(S.DEGRADED, LinkAssessed, _recovered, S.ACTIVE, _recovered_text),
    Rule(S.DEGRADED, Clock, _telemetry_stale, S.LINK_LOST, _no_telemetry),
    Rule(S.LINK_LOST, Telemetry, _is_synced, S.ACTIVE, _text("telemetry resumed")),
    Rule(S.LINK_LOST, Telemetry, _not_synced, S.SYNCING, _text("telemetry resumed, syncing")),
    Rule(S.LINK_LOST, Synced, _telemetry_fresh, S.ACTIVE, _text("clock synchronised")),
)


class Supervisor:
    """Feeds events through :data:`RULES`; keeps the state and its recent history."""

    def __init__(
        self,
        config: SupervisorConfig | None = None,
        now_s: float = 0.0,
        rules: tuple[Rule, ...] = RULES,
    ) -> None:
        self.config = config or SupervisorConfig()
        self.rules = rules
        #: The rules that can fire in a state for an event type, in table order: each
        #: packet is an event (hundreds a second per vehicle), most match no rule.
        self._candidates: dict[tuple[State, type], tuple[Rule, ...]] = {}
        self.state = State.WAITING
        self.since_s = now_s
        self.synced = False
        self.last_telemetry_s: float | None = None
        self.inside_since_s: float | None = None

    def telemetry_stale(self, now_s: float) -> bool:
        if self.last_telemetry_s is None:
            return True
        return now_s - self.last_telemetry_s > self.config.telemetry_timeout_s

    @property
    def loop_closed(self) -> bool:
        """Whether commands should be sent (ACTIVE or DEGRADED)."""
        return self.state in (State.ACTIVE, State.DEGRADED)

    def _bookkeep(self, event: Event) -> None:
        if isinstance(event, Telemetry):
            self.last_telemetry_s = event.now_s
        elif isinstance(event, Synced):
            self.synced = True
        elif isinstance(event, ClockLost):
            self.synced = False
        elif isinstance(event, LinkAssessed):
            if event.inside is True:
                if self.inside_since_s is None:
                    self.inside_since_s = event.now_s
            elif event.inside is False:
                self.inside_since_s = None

    def handle(self, event: Event) -> list[Transition]:
        """Apply one event; returns the transitions it caused (zero or one)."""
        self._bookkeep(event)
        key = (self.state, type(event))
        candidates = self._candidates.get(key)
        if candidates is None:
            candidates = self._candidates[key] = tuple(
                r for r in self.rules if r.state is self.state and isinstance(event, r.event)
            )
        for rule in candidates:
            if rule.guard(self, event):
                transition = Transition(
                    event.now_s, self.state, rule.target, rule.reason(self, event)
                )
                self.state = rule.target
                self.since_s = event.now_s
                if rule.target is State.LINK_LOST:
                    # after a silence the clock is checked again before the loop closes
                    self.synced = False
                return [transition]
        return []
