"""The delay patterns the design's loop check adds, and the narrowing of one actuator's
fault range that makes the loop hold on them."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.control.gains import GainSchedule
from gcs.design.patterns import first_failure, narrow_box, pattern_links
from gcs.model.faultbox import requested_box
from gcs.model.linkset import LinkSet
from gcs.model.markov import any_chain
from gcs.model.scenario import load_scenario
from gcs.verify.mss import reduced_chains
from tests.helpers import PROJECT_ROOT, designed_gains

DEVICE = PROJECT_ROOT / "scenarios" / "device.toml"


def test_every_delay_chain_gives_the_cycles_through_every_delay_and_the_hold_at_the_bound() -> None:
    patterns = pattern_links(LinkSet(3, any_chain(4), 0.7), 4)
    labels = [p.label for p in patterns]
    # the delays falling one sample a step first, then held at the bound, then the other
    # cyclic orders of the four delays that give an age chain of their own
    assert labels[:2] == [
        "delay modes 0->3 1->0 2->1 3->2, arrival 1",
        "delay modes 0->3 1->3 2->3 3->3, arrival 1",
    ]
    assert len(patterns) == 5
    for p in patterns:  # short cycles: cheap to check in the design
        sizes = [c.size for c in reduced_chains(p.chain.transition, p.chain.ages)]
        assert sum(sizes) <= 4, (p.label, sizes)


def test_a_partly_known_matrix_has_no_pattern_in_it() -> None:
    scenario = load_scenario(DEVICE)
    assert pattern_links(LinkSet.requested(scenario.ca, "scenario"), 4) == []


@settings(max_examples=40, deadline=None)
@given(threshold=st.floats(1.11, 1.59))
def test_narrowing_lowers_only_the_failing_actuators_top_to_within_a_32nd(
    threshold: float,
) -> None:
    box = requested_box(load_scenario(DEVICE))  # net actuator gains [0.5, 1.6] each
    got = narrow_box(lambda b: b.actuator_max[1] <= threshold, box)
    assert got is not None
    smaller, index = got
    assert index == 1  # the first actuator's range, narrowed to its bottom, did not do it
    assert smaller.actuator_max[1] <= threshold
    step = (box.theta_max[1] - box.theta_min[1]) / 32
    assert smaller.actuator_max[1] > threshold - step - 1e-12
    assert smaller.theta_max[0] == box.theta_max[0]
    assert smaller.theta_min == box.theta_min and smaller.g_sector == box.g_sector


def test_narrowing_gives_up_when_no_single_range_does_it() -> None:
    box = requested_box(load_scenario(DEVICE))
    assert narrow_box(lambda b: max(b.actuator_max) <= 1.2, box) is None
    assert narrow_box(lambda b: False, box) is None


def test_the_device_design_holds_on_the_falling_delays_only_because_its_box_was_narrowed() -> None:
    scenario = load_scenario(DEVICE)
    gains = GainSchedule.load(designed_gains(DEVICE), fingerprint=scenario.fingerprint)
    patterns = gains.certificate["loop"]["patterns"]
    assert len(patterns["links"]) == 5 and patterns["radius_max"] < 0.998
    assert patterns["narrowed"], "the whole box was expected to fail on the falling delays"
    box = gains.certified.box
    assert box.theta_max[0] == 1.0 and 0.5 < box.theta_max[1] < 1.0
    falling = pattern_links(LinkSet.requested(scenario.ca, "any"), 4)[:1]
    failure, worst = first_failure(gains, scenario, box, falling, 0.998)
    assert failure is None and worst < 0.998
    failure, _ = first_failure(gains, scenario, requested_box(scenario), falling, 1.0)
    assert failure is not None and failure.radius > 1.01
    assert failure.actuator_gain[1] == pytest.approx(1.6)
