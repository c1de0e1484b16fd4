from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from gcs.station.supervisor import (
    RULES,
    Clock,
    ClockLost,
    LinkAssessed,
    State,
    Supervisor,
    SupervisorConfig,
    Synced,
    Telemetry,
)

CFG = SupervisorConfig(telemetry_timeout_s=0.3, sync_timeout_s=2.0, recover_s=1.0)


def active(now: float = 0.0) -> Supervisor:
    sup = Supervisor(CFG, now)
    sup.handle(Telemetry(now))
    sup.handle(Synced(now))
    assert sup.state is State.ACTIVE
    return sup


def test_startup_sequence() -> None:
    sup = Supervisor(CFG)
    assert sup.state is State.WAITING and not sup.loop_closed
    [t] = sup.handle(Telemetry(0.1))
    assert (t.source, t.target) == (State.WAITING, State.SYNCING)
    assert sup.handle(Clock(0.2)) == []
    [t] = sup.handle(Synced(0.3))
    assert t.target is State.ACTIVE and sup.loop_closed and t.reason == "clock synchronised"
    assert sup.since_s == 0.3


def test_sync_timeout_goes_link_lost_then_recovers_on_sync() -> None:
    sup = Supervisor(CFG)
    sup.handle(Telemetry(0.0))
    for i in range(1, 22):
        sup.handle(Telemetry(i * 0.1))
        sup.handle(Clock(i * 0.1))
    assert sup.state is State.LINK_LOST
    sup.handle(Telemetry(2.2))
    [t] = sup.handle(Synced(2.25))
    assert t.target is State.ACTIVE


def test_silence_during_sync_returns_to_waiting() -> None:
    sup = Supervisor(CFG)
    sup.handle(Telemetry(0.0))
    [t] = sup.handle(Clock(0.5))
    assert t.target is State.WAITING


def test_telemetry_timeout_and_resume() -> None:
    sup = active()
    assert sup.handle(Clock(0.29)) == []
    [t] = sup.handle(Clock(0.31))
    assert t.target is State.LINK_LOST and "0.3 s" in t.reason
    assert not sup.synced and not sup.loop_closed
    # the clock is checked again before the loop closes
    [t] = sup.handle(Telemetry(1.0))
    assert t.target is State.SYNCING and "resumed" in t.reason
    [t] = sup.handle(Synced(1.05))
    assert t.target is State.ACTIVE and sup.loop_closed


def test_link_lost_within_one_clock_event_of_the_timeout() -> None:
    """Timeouts fire on the first Clock event past the timeout, whatever else stopped: with
    Clock every 20 ms (the runtime's poll period) the lag is under 20 ms."""
    sup = active()
    sup.handle(Telemetry(5.0))
    now = 5.0
    while sup.state is State.ACTIVE:
        now = round(now + 0.02, 9)
        sup.handle(Clock(now))
    assert sup.state is State.LINK_LOST
    assert 0.3 < now - 5.0 <= 0.3 + 0.02 + 1e-9


def test_clock_lost_takes_a_closed_loop_back_to_syncing() -> None:
    for degraded in (False, True):
        sup = active()
        if degraded:
            sup.handle(LinkAssessed(0.1, False))
        sup.handle(Telemetry(0.2))
        [t] = sup.handle(ClockLost(0.25, "vehicle clock jumped by +500 ms"))
        assert t.target is State.SYNCING and t.reason == "vehicle clock jumped by +500 ms"
        assert not sup.synced and not sup.loop_closed
        assert sup.handle(Telemetry(0.3)) == []
        [t] = sup.handle(Synced(0.4))
        assert t.target is State.ACTIVE
    # outside a closed loop it only clears the sync flag
    sup = Supervisor(CFG)
    sup.handle(Telemetry(0.0))
    assert sup.handle(ClockLost(0.1)) == [] and sup.state is State.SYNCING


def test_degraded_and_back_with_hysteresis() -> None:
    sup = active()
    [t] = sup.handle(LinkAssessed(1.0, False, ("loss 40% above certified 30% + margin 5%",)))
    assert t.target is State.DEGRADED and "loss 40%" in t.reason
    assert sup.loop_closed
    assert sup.handle(LinkAssessed(1.1, True)) == []
    assert sup.handle(LinkAssessed(1.5, None)) == []  # unknown neither breaks nor counts
    assert sup.handle(LinkAssessed(1.8, False)) == []  # break: the clock restarts
    assert sup.handle(LinkAssessed(2.0, True)) == []
    assert sup.handle(LinkAssessed(2.9, True)) == []
    [t] = sup.handle(LinkAssessed(3.0, True))
    assert t.target is State.ACTIVE


def test_unknown_assessment_never_degrades() -> None:
    sup = active()
    assert sup.handle(LinkAssessed(1.0, None)) == []
    assert sup.state is State.ACTIVE


def test_link_lost_from_degraded() -> None:
    sup = active()
    sup.handle(LinkAssessed(0.1, False))
    sup.handle(Telemetry(0.2))
    [t] = sup.handle(Clock(0.6))
    assert (t.source, t.target) == (State.DEGRADED, State.LINK_LOST)


def test_resume_without_sync_goes_syncing() -> None:
    sup = Supervisor(CFG)
    sup.handle(Telemetry(0.0))
    sup.handle(Clock(0.5))
    assert sup.state is State.WAITING
    sup.handle(Telemetry(0.6))
    assert sup.state is State.SYNCING


def test_every_state_has_rules_and_targets_are_states() -> None:
    assert {r.state for r in RULES} == set(State)
    assert all(isinstance(r.target, State) for r in RULES)


events = st.one_of(
    st.builds(Telemetry, st.just(0.0)),
    st.builds(Synced, st.just(0.0)),
    st.builds(ClockLost, st.just(0.0)),
    st.builds(Clock, st.just(0.0)),
    st.builds(LinkAssessed, st.just(0.0), st.sampled_from([True, False, None])),
)


@given(st.lists(st.tuples(st.floats(0.0, 0.5), events), max_size=60))
def test_transitions_are_consistent(steps: list[tuple[float, object]]) -> None:
    sup = Supervisor(CFG)
    now = 0.0
    state = sup.state
    for dt, template in steps:
        now += dt
        event = type(template)(
            now, *[getattr(template, f) for f in template.__dataclass_fields__ if f != "now_s"]
        )
        out = sup.handle(event)
        assert len(out) <= 1
        if out:
            assert out[0].source is state and out[0].target is sup.state
            assert out[0].source is not out[0].target
            assert out[0].at_s == now
        else:
            assert sup.state is state
        # the loop is never closed without a synchronised clock
        assert not sup.loop_closed or sup.synced
        state = sup.state
