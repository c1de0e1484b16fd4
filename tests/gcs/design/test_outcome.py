"""What a design came to, in words."""

from __future__ import annotations

from dataclasses import replace

from gcs.design.designer import Attempt, DesignReport, nominal_schedule
from gcs.design.outcome import NOTHING_CERTIFIED, attempt_lines, certified_lines, failure_reason
from gcs.model.faultbox import requested_box
from gcs.model.markov import any_chain
from gcs.model.scenario import load_scenario
from tests.helpers import PROJECT_ROOT

DEVICE = PROJECT_ROOT / "scenarios" / "device.toml"


def test_failure_is_said_with_the_last_attempt() -> None:
    report = DesignReport(
        schedule=None,
        attempts=[
            Attempt((1.0, 1.0), False, "loop", "radius 1.0300"),
            Attempt((1.0, 0.5), True, "all", "loop radius 0.9900"),
            Attempt((1.0 / 64, 0.0), False, "synthesis", "infeasible"),
        ],
    )
    assert attempt_lines(report) == [
        "fault x1.000 sectors x1.000: failed at loop (radius 1.0300)",
        "fault x0.016 sectors x0.000: failed at synthesis (infeasible)",
    ]
    assert failure_reason(report) == (
        "the design certifies no gain schedule (fault x0.016 sectors x0.000: failed at "
        "synthesis (infeasible))"
    )
    assert failure_reason(DesignReport(schedule=None)) == "the design certifies no gain schedule"
    assert "scaled to 1/64 without nonlinearities" in NOTHING_CERTIFIED


def test_certified_set_against_the_requested_one() -> None:
    scenario = load_scenario(DEVICE)
    schedule = nominal_schedule(scenario)
    every_chain = any_chain(4).entries
    whole = replace(
        schedule.certified,
        box=requested_box(scenario),
        sc_chains=every_chain,
        ca_chains=every_chain,
    )
    lines = certified_lines(replace(schedule, certified=whole), scenario)
    assert lines[0] == "certified: the whole requested set"
    assert lines[-4:-2] == [
        "  S/C: delays 0..3 samples in any Markov pattern, arrival 0.7..1",
        "  C/A: delays 0..3 samples in any Markov pattern, arrival 0.7..1",
    ]
    assert lines[1].startswith(
        "  theta in [0.500, 1.000] x [0.500, 1.000], omega in [0.500, 1.000]"
    )
    assert lines[1].endswith("(fault box x1.000)")
    assert "(sectors x1.000)" in lines[2]
    assert lines[3].startswith("  the certified sectors hold for |u| <= ")
    assert lines[-2].startswith("  loop radius at the box vertices: nan")  # no loop check
    assert lines[-1].startswith("  (run gcs verify for the exact test at every vertex")
    assert len(lines) == 9
    # the scenario's own matrices are narrower than every chain: not the whole set
    narrow = replace(whole, ca_chains=None)
    lines = certified_lines(replace(schedule, certified=narrow), scenario)
    assert lines[0] == "certified: NOT the whole requested set, only this part of it"
    assert "(requested: delays 0..3 samples in any Markov pattern" in lines[-3]
    half = replace(schedule.certified, box=requested_box(scenario, 0.5, 0.0))
    lines = certified_lines(replace(schedule, certified=half), scenario)
    assert lines[0] == "certified: NOT the whole requested set, only this part of it"
    assert "theta in [0.750, 1.000] x [0.750, 1.000]" in lines[1]
    # sectors of zero width do not hold for the scenario's nonlinearities
    assert lines[3].startswith("  the certified sectors are narrower than the nonlinearities'")


def test_a_box_narrowed_for_the_delay_patterns_is_not_the_whole_set_and_says_why() -> None:
    scenario = load_scenario(DEVICE)
    schedule = nominal_schedule(scenario)
    every_chain = any_chain(4).entries
    box = requested_box(scenario)
    narrowed = replace(box, theta_max=(1.0, 0.828))
    why = "theta2 at most 0.828 (of 1; net actuator gain at most 1.428): loop radius 1.0352"
    loop = {
        "radius_max": 0.9945,
        "patterns": {"links": ["a", "b", "c"], "radius_max": 0.9954, "narrowed": [why]},
    }
    certified = replace(
        schedule.certified, box=narrowed, sc_chains=every_chain, ca_chains=every_chain
    )
    lines = certified_lines(
        replace(schedule, certified=certified, certificate={"loop": loop}), scenario
    )
    assert lines[0] == "certified: NOT the whole requested set, only this part of it"
    assert "theta in [0.500, 1.000] x [0.500, 0.828]" in lines[1]
    assert "net actuator gain [0.500, 1.600] x [0.500, 1.428]" in lines[4]
    assert lines[-3] == (
        "  loop radius on 3 delay patterns without loss (cycles through every delay, held at "
        "the bound): 0.9954"
    )
    assert lines[-2] == f"  fault box narrowed to hold them: {why}"
