"""The station clock's state table, on its own (the whole clock runs in test_clock.py)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.station.clock import RULES, ClockInput, ClockState


def test_ticks_run_only_in_a_state_reached_by_measuring_or_checking() -> None:
    into_trusted = {inp for (_, inp), target in RULES.items() if target is ClockState.TRUSTED}
    assert into_trusted == {ClockInput.MEASURED, ClockInput.AGREED}
    # a moved clock is always measured anew, whatever it was
    assert {target for (_, inp), target in RULES.items() if inp is ClockInput.MOVED} == {
        ClockState.MEASURING
    }
    # nothing leads back to a trusted clock from measuring but a measurement
    assert RULES.get((ClockState.MEASURING, ClockInput.AGREED)) is None


@settings(derandomize=True, max_examples=200)
@given(st.lists(st.sampled_from(list(ClockInput)), max_size=40))
def test_a_silence_is_only_left_by_agreement_or_a_new_measurement(
    inputs: list[ClockInput],
) -> None:
    state = ClockState.MEASURING
    for event in inputs:
        target = RULES.get((state, event), state)
        if state is ClockState.CHECKING and target is not state:
            assert event in (ClockInput.AGREED, ClockInput.MOVED)
        if target is ClockState.CHECKING and state is not target:
            assert state is ClockState.TRUSTED and event is ClockInput.SILENCE
        state = target
