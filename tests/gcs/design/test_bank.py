"""The bank: sub-boxes that overlap; a member certified with the fallback's model, a dwell
time for switching, and a file that loads back; gains that cannot be the fallback refused."""

from __future__ import annotations

from pathlib import Path

from gcs.control.bank import ScheduleBank
from gcs.control.faultstate import FaultBox
from gcs.control.gains import GainSchedule
from gcs.control.switching import same_model
from gcs.design.bank import design_bank, fault_box, sub_boxes
from gcs.design.cache import gains_for
from gcs.design.choice import SCENARIO_DIR
from gcs.model.scenario import load_scenario
from tests.helpers import lqr_schedule


def test_sub_boxes_cover_the_box_with_overlaps() -> None:
    boxes = sub_boxes(FaultBox((0.5, 0.5), (1.0, 1.0), 0.5, 1.0))
    assert len(boxes) == 8
    omegas = sorted({(b.omega_min, b.omega_max) for b in boxes})
    assert omegas == [(0.5, 0.8), (0.7, 1.0)]
    assert all(0.5 <= b.theta_min[0] < b.theta_max[0] <= 1.0 for b in boxes)


def test_a_member_is_certified_with_the_fallbacks_model(tmp_path: Path) -> None:
    scenario = load_scenario(SCENARIO_DIR / "device.toml")
    path, reason = gains_for(scenario)
    assert path is not None, reason
    fallback = GainSchedule.load(path, fingerprint=scenario.fingerprint)
    box = FaultBox((0.7, 0.5), (1.0, 0.8), 0.5, 0.8)
    report = design_bank(scenario, fallback, boxes=[box])
    assert report.bank is not None, report.problem
    bank = report.bank
    assert [m.box for m in bank.members] == [fault_box(scenario), box]
    member = bank.members[1].schedule
    assert same_model(fallback, member) is None
    assert member.certificate["loop"]["radius_max"] < 0.998
    # and on the delay patterns that reorder the most, as the fallback's design is
    assert len(member.certificate["loop"]["patterns"]["links"]) == 5
    assert member.certificate["loop"]["patterns"]["radius_max"] < 0.998
    # certified over the same link set as the fallback, by the same certificate
    for name in ("ca_arrival", "sc_arrival", "ca_completions", "sc_chains", "ca_chains"):
        assert getattr(member.certified, name) == getattr(fallback.certified, name), name
    assert member.certified.ca_chains is not None
    analysis = member.certificate["analysis"]
    assert analysis["status"] == fallback.certificate["analysis"]["status"]
    assert analysis["lyapunov_matrices"] == fallback.certificate["analysis"]["lyapunov_matrices"]
    assert member.certificate["estimator"]["arrival"] == [fallback.certified.sc_arrival, 1.0]
    # narrower than the whole box's net gains: the certificate the member rests on
    assert member.certified.box.actuator_max[0] < fallback.certified.box.actuator_max[0]
    assert bank.dwell_samples > 0 and report.dwell is not None
    assert report.dwell.gamma_max is not None and report.dwell.gamma_max < 1.0
    out = tmp_path / "g.bank.json"
    bank.save(out)
    back = ScheduleBank.load(out, fallback, scenario.bank)
    assert back.dwell_samples == bank.dwell_samples and len(back.members) == 2


def test_gains_whose_box_misses_the_accommodated_loop_are_no_fallback() -> None:
    scenario, nominal = lqr_schedule(str(SCENARIO_DIR / "device.toml"))
    report = design_bank(scenario, nominal, boxes=[])
    assert report.bank is None
    assert report.problem is not None and "cannot be the fallback" in report.problem
