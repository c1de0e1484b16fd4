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
state as it is. Each is certified as the whole-box design is (:mod:`gcs.design.designer`):
the synthesis LMI over its box's vertices on the centre completion's age rows, the
certificate LMI on every vertex completion, the estimator's Bernoulli LMI and the full
linear loop's second-moment radius at its box's vertices. The dwell time then comes from
:func:`gcs.verify.switching.dwell_certificate` over every member's vertex loops.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from gcs.control.bank import BankMember, ScheduleBank, accommodated_net_box
from gcs.control.faultstate import FaultBox
from gcs.control.gains import CertifiedSet, GainSchedule, matrix_tuple
from gcs.design.designer import LOOP_RADIUS_LIMIT, N_AGES, design_weights
from gcs.design.jumpmodel import DesignModel
from gcs.design.synthesis import (
    Weights,
    box_vertices,
    certify,
    certify_estimator,
    kalman_gain,
    synthesize,
    unique_rows,
)
from gcs.model.accommodated import within
from gcs.model.agechain import AgeChain, build_age_chain
from gcs.model.faultbox import NetGainBox
from gcs.model.scenario import Scenario
from gcs.verify.loopcheck import check_vertices, closed_loop_at, gain_vertices
from gcs.verify.switching import DwellResult, dwell_certificate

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


@dataclass(frozen=True)
class AgeRows:
    """The design model and the age chains' rows the members' LMIs are written on (built
    once for the bank)."""

    model: DesignModel
    rows_center: list[list[np.ndarray]]
    rows_all: list[list[np.ndarray]]
    center: AgeChain
    completions: list[AgeChain]


def age_rows(scenario: Scenario) -> AgeRows:
    ad, bd = scenario.plant.discrete()
    ca = scenario.ca.settings
    completions = [build_age_chain(p, ca.arrival, N_AGES) for p in ca.delay_modes.vertices()]
    center = build_age_chain(ca.delay_modes.uniform_completion(), ca.arrival, N_AGES)

    def rows(chains: list[AgeChain]) -> list[list[np.ndarray]]:
        agg = [c.aggregated() for c in chains]
        return [unique_rows([a[i] for a in agg]) for i in range(N_AGES + 1)]

    return AgeRows(
        DesignModel(ad, bd, scenario.dt_s, N_AGES),
        rows([center]),
        rows(completions),
        center,
        completions,
    )


def member_estimator(scenario: Scenario, c_hat: np.ndarray, box: NetGainBox) -> np.ndarray:
    """Steady-state Kalman gain for the model ``c_hat``, trusting the camera channel the less
    the wider the box's sensor gains (the whole-box design's rule)."""
    ad, _ = scenario.plant.discrete()
    n_out = c_hat.shape[0]
    cam = scenario.plant.camera_output_index
    measurement = [1e-4] * n_out
    if n_out > 1:
        rel = (box.sensor_max - box.sensor_min) / max(1e-9, 2 * box.sensor_center)
        measurement[cam] = 1e-4 * (1.0 + 400.0 * rel**2)
    return kalman_gain(ad, c_hat, [1e-6, 1e-4, 1e-6, 1e-4], measurement)


def design_member(
    scenario: Scenario,
    fallback: GainSchedule,
    box: FaultBox,
    chains: AgeRows,
    weights: Weights,
    say: Progress,
) -> tuple[GainSchedule | None, str]:
    """A schedule certified for the accommodated loop on ``box`` (module docstring)."""
    started = time.perf_counter()
    net = accommodated_net_box(scenario, fallback, box)
    vertices = box_vertices(net.actuator_min, net.actuator_max)
    syn = synthesize(chains.model, chains.rows_center, vertices, weights)
    if syn.gains is None:
        return None, f"synthesis: {syn.status}"
    cert = certify(chains.model, syn.gains, chains.rows_all, vertices, weights)
    if not cert.feasible:
        return None, f"certificate: {cert.status}"
    c_hat = fallback.c
    l_gain = member_estimator(scenario, c_hat, net)
    est = certify_estimator(
        scenario.plant.discrete()[0], c_hat, l_gain, scenario.sc.settings.arrival
    )
    if not est.feasible:
        return None, f"estimator: {est.status}"
    certified = CertifiedSet(
        box=net,
        input_bound=scenario.design.input_bound,
        output_bound_rad=scenario.design.output_bound_rad,
        ca_arrival=scenario.ca.settings.arrival,
        sc_arrival=scenario.sc.settings.arrival,
        ca_completions=len(chains.completions),
        note=f"accommodated loop, faults in {box.label()}",
    )
    schedule = replace(
        fallback,
        gains=tuple(matrix_tuple(k) for k in syn.gains),
        estimator_gain=matrix_tuple(l_gain),
        certified=certified,
        formulation=(
            "bank member: the whole-box design's LMIs over the net gains of the accommodated "
            "loop for a sub-box of the faults (gcs.model.accommodated), with the fallback's model"
        ),
        certificate={
            "synthesis": {"status": syn.status, "lmis": syn.n_lmis, "cost_bound": syn.cost_bound},
            "analysis": {"status": cert.status, "lmis": cert.n_lmis, "margin": cert.margin},
            "estimator": {"status": est.status, "arrival": scenario.sc.settings.arrival},
        },
        timings_s={},
    )
    results = check_vertices(
        schedule,
        scenario,
        net,
        [chains.center],
        aggregated=True,
        warmup=150,
        window=450,
        stop_above=LOOP_RADIUS_LIMIT,
    )
    worst = max(r.radius for r in results)
    if worst >= LOOP_RADIUS_LIMIT:
        return None, f"loop radius {worst:.4f} >= {LOOP_RADIUS_LIMIT}"
    info = dict(schedule.certificate)
    info["loop"] = {"radius_max": worst, "vertices": len(results), "chain": "lumped, centre"}
    elapsed = time.perf_counter() - started
    say(f"  {box.label()}: certified, loop radius {worst:.4f} ({elapsed:.1f} s)")
    return replace(schedule, certificate=info, timings_s={"total": elapsed}), f"radius {worst:.4f}"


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
    chains = age_rows(scenario)
    members = [BankMember(whole, fallback)]
    for box in boxes if boxes is not None else sub_boxes(whole):
        schedule, detail = design_member(scenario, fallback, box, chains, weights, say)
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
    dwell = dwell_certificate(loops, chains.center, scenario.sc.settings.arrival)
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
