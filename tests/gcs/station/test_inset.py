"""The station's in-set test on whole loops (virtual clock): links inside the certified set
never take it out of ACTIVE; links past it do, within 2 s, and it comes back.

``benchmarks/false_alarms.py`` runs the same for ten minutes per link with the designed
gains (docs/benchmarks.md has the table); here a minute per link, with the nominal LQR
schedule (the in-set test does not depend on the gains).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from gcs.control.remote import RemoteController
from gcs.model.linkmodel import LinkChange, LinkSettings
from gcs.model.markov import PartialTransitionMatrix
from gcs.verify.campaign import link_case
from tests.harness import Setup, VirtualLoop
from tests.helpers import PROJECT_ROOT, lqr_schedule, without_script

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")


@pytest.mark.parametrize(
    "case",
    [
        "clean",
        "designed",
        "iid",
        "at_bound",
    ],
)
def test_a_link_inside_the_set_stays_active(case: str) -> None:
    """Clean (arrival 1, no delay), the scenario's own links (arrival 0.7, the certified
    minimum), i.i.d. delays within the bound, and every packet at the bound: one virtual
    minute each, ACTIVE from the sync to the end and every assessment of both links
    inside."""
    scenario, schedule = lqr_schedule(DEVICE)
    base = without_script(scenario)
    if case == "designed":
        links = base
    else:
        links = link_case(base, "perfect" if case == "clean" else case, schedule)
    run = VirtualLoop(links, RemoteController(schedule), Setup(seed=5)).run(60.0)
    transitions = run.transitions()
    active = next((t for t in transitions if t[2] == "ACTIVE"), None)
    assert active is not None and active[0] < 3.0, transitions
    assert [t for t in transitions if t[0] > active[0]] == [], transitions
    for link in ("sc", "ca"):
        verdicts = [d["inside_certified_set"] for _, d in run.topic(f"link/{link}")]
        assert False not in verdicts and verdicts.count(True) > 500, (link, verdicts[:10])


@pytest.mark.parametrize(
    ("case", "reason"),
    [("late", "later than tau_max"), ("lossy", "loss")],
)
def test_a_link_past_the_set_degrades_within_two_seconds_and_recovers(
    case: str, reason: str
) -> None:
    """From 5 s to 10 s, S/C delays past the bound (30 % of the packets 4 or 5 samples
    late) or arrival 0.3 (certified: 0.7 and up, less the margin), then the designed link
    again."""
    scenario, schedule = lqr_schedule(DEVICE)
    base = without_script(scenario)
    designed = base.sc.settings
    if case == "late":
        row = (0.35, 0.2, 0.1, 0.05, 0.15, 0.15)
        bad = LinkSettings(1.0, PartialTransitionMatrix((row,) * 6))
    else:
        bad = LinkSettings(0.3, designed.delay_modes)
    sc = replace(base.sc, timeline=(LinkChange(5.0, bad), LinkChange(10.0, designed)))
    run = VirtualLoop(replace(base, sc=sc), RemoteController(schedule), Setup(seed=5)).run(30.0)
    transitions = run.transitions()
    # the vehicle's clock (the links' clock) reads offset_ns more than the station's
    offset_s = Setup().offset_ns / 1e9
    before = [t for t in transitions if t[0] + offset_s < 5.0]
    assert before and before[-1][2] == "ACTIVE", transitions
    degraded = next((t for t in transitions if t[2] == "DEGRADED" and t[0] + offset_s >= 5.0), None)
    assert degraded is not None and reason in degraded[3], transitions
    assert degraded[0] + offset_s < 7.0, transitions
    assert transitions[-1][2] == "ACTIVE" and transitions[-1][0] + offset_s > 10.0, transitions
