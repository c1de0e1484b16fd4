"""``gcs design --bank``: gain schedules for sub-boxes of the fault box, for the active
controller, each certified, and the dwell time that makes switching among them safe.

With the faults accommodated (:mod:`gcs.control.active`) at an estimate held inside a fault
box ``B``, the loop sees net gains in :func:`gcs.model.accommodated.accommodated_box` of
``B``: for the whole box these lie inside the passive schedule's certified box (checked
here), so the passive schedule is the bank's fallback; for a sub-box they lie in a much
narrower box around the model's gain, and a schedule designed for that narrower box
(``design_member``) may track faster.

Every member keeps the fallback's model (the same ``Bd`` and ``C`` centres, the estimator
lag): only its feedback gains and its estimator gain differ, so a switch leaves the loop's
state as it is. Each is certified as the whole-box design is, by the designer's own steps
(:func:`gcs.design.designer.certify_box`, :func:`~gcs.design.designer.loop_check` and the
pattern check of :mod:`gcs.design.patterns`, which leaves out a member that fails it): the
synthesis LMI over its box's vertices on the centre completion's age rows, the certificate
LMI over every link of the scenario's certified link set (``[design] links``, the same set
as the fallback's), the estimator's Bernoulli LMI at both ends of the S/C arrival range and
the full linear loop's second-moment radius at its box's vertices. Its certified set names
those links as the fallback's does. The dwell time then comes from
:func:`gcs.verify.switching.dwell_certificate` over every member's vertex loops, on the
lumped chain of every vertex completion of the scenario's C/A matrix at both ends of the
certified S/C arrival range (:func:`gcs.verify.switching.dwell_cases`, the chains
``gcs verify`` re-checks it on).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from gcs.control.bank import BankMember, ScheduleBank, accommodated_net_box
from gcs.control.faultstate import FaultBox
from gcs.control.gains import GainSchedule, matrix_tuple
from gcs.design.designer import (
    LOOP_RADIUS_LIMIT,
    SOLVER,
    BoxFailure,
    DesignLinks,
    certify_box,
    design_links,
    design_weights,
    loop_check,
)
from gcs.design.patterns import first_failure, pattern_record
from gcs.design.synthesis import Weights
from gcs.model.accommodated import within
from gcs.model.faultbox import NetGainBox
from gcs.model.scenario import Scenario
from gcs.verify.loopcheck import closed_loop_at, gain_vertices
from gcs.verify.switching import DwellResult, dwell_cases, dwell_certificate

Progress = Callable[[str], None]
#: Each parameter's range is split into these overlapping parts (as shares of the range):
#: neighbours overlap, so an estimate near a border still fits one member.
SPLITS: tuple[tuple[float, float], ...] = ((0.0, 0.6), (0.4, 1.0))


@dataclass(frozen=True)
class MemberAttempt:
    box: FaultBox
    passed: bool
    detail: str


@dataclass
class BankReport:
    bank: ScheduleBank | None
    attempts: list[MemberAttempt]
    fallback_box: NetGainBox | None = None
    dwell: DwellResult | None = None
    problem: str | None = None


def bank_weights(scenario: Scenario) -> Weights:
    """The members' guaranteed-cost weights: the scenario's ``[bank]``, else ``[design]``'s.

    A member's box is far narrower than the whole box, so the same certificate holds for a
    faster loop; ``device.toml`` weighs the camera angle more there (see its ``[bank]``).
    """
    base = design_weights(scenario)
    b = scenario.bank
    return Weights(state=b.state_weights or base.state, input=b.input_weights or base.input)


def fault_box(scenario: Scenario) -> FaultBox:
    d = scenario.design
    return FaultBox(d.theta_min, d.theta_max, d.omega_min, d.omega_max)


def sub_boxes(box: FaultBox, splits: Sequence[tuple[float, float]] = SPLITS) -> list[FaultBox]:
    """Every combination of each parameter's parts (``splits`` as shares of its range)."""
    ranges = [
        *zip(box.theta_min, box.theta_max, strict=True),
        (box.omega_min, box.omega_max),
    ]
    parts = [
        sorted({(lo + a * (hi - lo), lo + b * (hi - lo)) for a, b in splits})
        if hi > lo
        else [(lo, hi)]
        for lo, hi in ranges
    ]
    out = []
    for combo in itertools.product(*parts):
        *theta, omega = combo
        out.append(
            FaultBox(tuple(lo for lo, _ in theta), tuple(hi for _, hi in theta), omega[0], omega[1])
        )
    return out


def design_member(
    scenario: Scenario,
    fallback: GainSchedule,
    box: FaultBox,
    links: DesignLinks,
    weights: Weights,
    say: Progress,
) -> tuple[GainSchedule | None, str]:
    """A schedule certified for the accommodated loop on ``box`` (module docstring)."""
    started = time.perf_counter()
    net = accommodated_net_box(scenario, fallback, box)
    note = f"accommodated loop, faults in {box.label()}"
    got = certify_box(scenario, links, net, fallback.c, weights, {}, lambda _msg: None, note)
    if isinstance(got, BoxFailure):
        return None, f"{got.stage}: {got.status}"
    schedule = replace(
        fallback,
        gains=tuple(matrix_tuple(k) for k in got.gains),
        estimator_gain=matrix_tuple(got.estimator_gain),
        certified=got.certified,
        formulation=(
            "bank member: the whole-box design's LMIs over the net gains of the accommodated "
            "loop for a sub-box of the faults (gcs.model.accommodated), with the fallback's model"
        ),
        solver=SOLVER,
        certificate=got.certificate,
        timings_s={},
    )
    loop = loop_check(schedule, scenario, links, net)
    worst = loop["radius_max"]
    if worst >= LOOP_RADIUS_LIMIT:
        return None, f"loop radius {worst:.4f} >= {LOOP_RADIUS_LIMIT}"
    if links.patterns:
        # a member is not narrowed: its box is the bank's choice, and it passes or it is left out
        failure, on_patterns = first_failure(
            schedule, scenario, net, links.patterns, LOOP_RADIUS_LIMIT
        )
        if failure is not None:
            return None, f"pattern check: {failure.describe()}"
        loop["patterns"] = pattern_record(links.patterns, on_patterns)
    elapsed = time.perf_counter() - started
    say(f"  {box.label()}: certified, loop radius {worst:.4f} ({elapsed:.1f} s)")
    return (
        replace(
            schedule,
            certificate={**schedule.certificate, "loop": loop},
            timings_s={"total": elapsed},
        ),
        f"radius {worst:.4f}",
    )


def design_bank(
    scenario: Scenario,
    fallback: GainSchedule,
    progress: Progress | None = None,
    weights: Weights | None = None,
    boxes: Sequence[FaultBox] | None = None,
) -> BankReport:
    """The bank for ``fallback`` (the whole-box schedule of ``gcs design``)."""
    say = progress or (lambda _msg: None)
    weights = weights or bank_weights(scenario)
    whole = fault_box(scenario)
    whole_net = accommodated_net_box(scenario, fallback, whole)
    report = BankReport(None, [], fallback_box=whole_net)
    if not within(whole_net, fallback.certified.box):
        report.problem = (
            "the accommodated loop's net gains over the whole fault box leave the gains' "
            "certified box: the gains cannot be the fallback"
        )
        return report
    links = design_links(scenario)
    members = [BankMember(whole, fallback)]
    for box in boxes if boxes is not None else sub_boxes(whole):
        schedule, detail = design_member(scenario, fallback, box, links, weights, say)
        report.attempts.append(MemberAttempt(box, schedule is not None, detail))
        if schedule is None:
            say(f"  {box.label()}: not certified ({detail})")
            continue
        members.append(BankMember(box, schedule))
    say("dwell time: every member's loop at its box's vertices ...")
    loops = [
        [
            closed_loop_at(m.schedule, scenario, act, sen)
            for act, sen in gain_vertices(accommodated_net_box(scenario, fallback, m.box))
        ]
        for m in members
    ]
    dwell = dwell_certificate(loops, dwell_cases(scenario, fallback))
    report.dwell = dwell
    if dwell.dwell_samples is None:
        report.problem = f"no dwell time up to {dwell.max_samples} samples: {dwell.detail}"
        return report
    say(f"  dwell time {dwell.dwell_samples} samples ({dwell.detail})")
    report.bank = ScheduleBank(
        scenario.name,
        scenario.fingerprint,
        tuple(members),
        dwell.dwell_samples,
        dwell.as_dict(),
        scenario.bank,
    )
    return report
