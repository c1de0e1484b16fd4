"""``gcs verify``: checks of a gain schedule that do not trust the synthesis.

(a) Exact mean-square stability of the full linear closed loop (:mod:`gcs.verify.closedloop`) on
    the exact age chain of every vertex completion of the C/A matrix and at every vertex
    of the certified net gain box (:mod:`gcs.verify.mss`).
(b) Monte Carlo of the true nonlinear, faulted plant over the random network
    (:mod:`gcs.verify.simloop`) for the controllers with common random numbers: ``ftc`` (ours,
    passive), ``active`` (ours, with fault estimation and accommodation,
    :mod:`gcs.control.active`, flying the bank when there is one), ``conventional``
    (:mod:`gcs.control.conventional`), ``ideal`` (ours, no network, no faults). Each row has
    the ``pointing`` of the true camera angle per reference step (:mod:`gcs.verify.pointing`);
    the active one also how fast its fault estimate found the truth after the faults
    appeared and after each change of the scenario's fault timeline
    (:mod:`gcs.verify.faulttrack`), and its schedule switches.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gcs.control.active import ActiveController, design_box
from gcs.control.bank import ScheduleBank, accommodated_net_box
from gcs.control.conventional import ConventionalController
from gcs.control.gains import GainSchedule
from gcs.control.remote import RemoteController
from gcs.model.agechain import build_age_chain
from gcs.model.faults import FaultModel, FaultState
from gcs.model.linkmodel import LinkConfig, LinkSettings
from gcs.model.markov import PartialTransitionMatrix
from gcs.model.scenario import Scenario
from gcs.verify.faulttrack import fault_events, time_to_truth, tracking_summary
from gcs.verify.loopcheck import check_vertices, closed_loop_at, gain_vertices
from gcs.verify.pointing import pointing_summary, step_pointing, step_windows
from gcs.verify.simloop import LoopSetup, run_loop
from gcs.verify.switching import contraction_at

CONTROLLERS = ("ftc", "active", "conventional", "ideal")
Progress = Callable[[str, int, int], None]


def exact_mss(
    schedule: GainSchedule,
    scenario: Scenario,
    progress: Progress | None = None,
    warmup: int = 300,
    window: int = 900,
    workers: int | None = None,
) -> dict[str, Any]:
    """Radius over (gain vertex, completion) pairs on the exact age chains."""
    completions = list(scenario.ca.settings.delay_modes.vertices())
    chains = [
        build_age_chain(p, scenario.ca.settings.arrival, schedule.n_ages) for p in completions
    ]
    results = check_vertices(
        schedule,
        scenario,
        schedule.certified.box,
        chains,
        aggregated=False,
        progress=None if progress is None else (lambda i, n: progress("mss", i, n)),
        warmup=warmup,
        window=window,
        workers=workers or min(2, os.cpu_count() or 1),
    )
    worst = max(results, key=lambda r: r.radius)
    return {
        "radius_max": worst.radius,
        "cases": len(results),
        "stable": worst.radius < 1.0,
        "worst": {
            "actuator_gain": list(worst.actuator_gain),
            "sensor_gain": worst.sensor_gain,
            "completion": worst.completion,
        },
        "chain_states_max": max(c.size for c in chains),
    }


def bank_dwell(
    bank: ScheduleBank, scenario: Scenario, progress: Progress | None = None
) -> dict[str, Any]:
    """The bank's dwell time checked on the lumped age chain of every vertex completion of
    the C/A matrix: every member's loop at every vertex of its accommodated net gains
    contracts over one dwell (:func:`gcs.verify.switching.contraction_at`)."""
    fallback = bank.fallback.schedule
    loops = [
        closed_loop_at(m.schedule, scenario, act, sen)
        for m in bank.members
        for act, sen in gain_vertices(accommodated_net_box(scenario, fallback, m.box))
    ]
    ca = scenario.ca.settings
    chains = [
        build_age_chain(p, ca.arrival, bank.fallback.schedule.n_ages)
        for p in ca.delay_modes.vertices()
    ]
    gammas = []
    for i, chain in enumerate(chains):
        gammas.append(
            contraction_at(loops, chain, scenario.sc.settings.arrival, bank.dwell_samples)
        )
        if progress is not None:
            progress("bank dwell", i + 1, len(chains))
    worst = max(gammas)
    return {
        "dwell_samples": bank.dwell_samples,
        "loops": len(loops),
        "completions": len(chains),
        "gamma_max": worst,
        "holds": worst < 1.0,
        "chain": "lumped ages of each vertex completion",
    }


def _perfect(link: LinkConfig) -> LinkConfig:
    return replace(
        link,
        settings=LinkSettings(1.0, PartialTransitionMatrix(((1.0,),))),
        timeline=(),
        blackouts=(),
        initial_mode=0,
    )


def loop_setup(scenario: Scenario, n_ages: int = 4, ideal: bool = False) -> LoopSetup:
    """The virtual-clock loop of ``scenario`` (``ideal``: no faults, perfect links, exact
    sensors)."""
    faults = scenario.faults
    sc, ca = scenario.sc, scenario.ca
    errors = None if ideal else scenario.errors
    if ideal:
        n_out = scenario.plant.n_outputs
        faults = FaultModel(
            FaultState(tuple([1.0] * scenario.plant.n_inputs), tuple([1.0] * n_out))
        )
        sc, ca = _perfect(sc), _perfect(ca)
    timeout = max(1, round(scenario.vehicle.command_timeout_s / scenario.dt_s))
    return LoopSetup(
        scenario.plant,
        faults,
        sc,
        ca,
        scenario.reference.at,
        np.array(scenario.vehicle.input_full_scale),
        n_ages,
        timeout,
        sensor_errors=errors,
    )


@dataclass(frozen=True)
class _Job:
    controller: str
    seed: int
    duration_s: float


_WORKER: dict[str, Any] = {}
Row = tuple[str, int, bool, float | None, float, float, dict[str, Any]]


def _init_worker(
    scenario: Scenario, schedule: GainSchedule, bank: ScheduleBank | None = None
) -> None:
    _WORKER["scenario"] = scenario
    _WORKER["schedule"] = schedule
    _WORKER["bank"] = bank or ScheduleBank.single(schedule, design_box(scenario))


def _run_job(job: _Job) -> Row:
    scenario: Scenario = _WORKER["scenario"]
    schedule: GainSchedule = _WORKER["schedule"]
    ideal = job.controller == "ideal"
    setup = loop_setup(scenario, schedule.n_ages, ideal)
    if job.controller == "conventional":
        controller: Any = ConventionalController(scenario.plant, schedule.n_ages)
    elif job.controller == "active":
        controller = ActiveController(scenario, _WORKER["bank"], trace=True)
    else:
        controller = RemoteController(schedule)
    res = run_loop(setup, controller, job.duration_s, job.seed, keep_trace=True)
    extra: dict[str, Any] = {}
    if not res.diverged and res.camera_rad is not None:
        windows = step_windows(scenario.reference, job.duration_s)
        extra["pointing"] = step_pointing(res.camera_rad, scenario.dt_s, windows)
    if isinstance(controller, ActiveController) and controller.trace is not None:
        trace = controller.trace
        events = fault_events(setup.faults, scenario.reference, job.duration_s)
        estimated = (
            controller.estimator.config.estimate_omega,
            *([True] * scenario.plant.n_inputs),
        )
        extra["to_truth_s"] = time_to_truth(
            trace.samples,
            trace.values,
            scenario.dt_s,
            setup.faults,
            events,
            job.duration_s,
            scenario.plant.camera_output_index,
            estimated,
        )
        extra["switches"] = controller.selector.switches
    return (
        job.controller,
        job.seed,
        res.diverged,
        res.rms_error_rad,
        float(max(res.max_abs_input)),
        res.max_abs_output_rad,
        extra,
    )


def monte_carlo(
    schedule: GainSchedule,
    scenario: Scenario,
    runs: int,
    seed: int,
    duration_s: float = 20.0,
    workers: int | None = None,
    progress: Progress | None = None,
    controllers: tuple[str, ...] = CONTROLLERS,
    bank: ScheduleBank | None = None,
) -> dict[str, Any]:
    """``runs`` seeded runs per controller; RMS over the runs that did not diverge.

    ``active`` flies ``bank`` (None: the gains alone, accommodation without switching)."""
    jobs = [_Job(c, seed + i, duration_s) for i in range(runs) for c in controllers]
    workers = workers or min(2, os.cpu_count() or 1)
    out: list[Row] = []
    if workers > 1 and len(jobs) > 4:
        ctx = multiprocessing.get_context("fork")
        init = (scenario, schedule, bank)
        with ctx.Pool(workers, initializer=_init_worker, initargs=init) as pool:
            for i, row in enumerate(pool.imap_unordered(_run_job, jobs, chunksize=4)):
                out.append(row)
                if progress is not None:
                    progress("monte carlo", i + 1, len(jobs))
    else:
        _init_worker(scenario, schedule, bank)
        for i, job in enumerate(jobs):
            out.append(_run_job(job))
            if progress is not None:
                progress("monte carlo", i + 1, len(jobs))
    summary: dict[str, Any] = {}
    for c in controllers:
        rows = [r for r in out if r[0] == c]
        ok = [r[3] for r in rows if not r[2] and r[3] is not None]
        summary[c] = {
            "runs": len(rows),
            "diverged": sum(1 for r in rows if r[2]),
            "rms": math.sqrt(float(np.mean(np.square(ok)))) if ok else None,
            "max_abs_input": max((r[4] for r in rows if not r[2]), default=None),
            "max_abs_output_rad": max((r[5] for r in rows if not r[2]), default=None),
            "pointing": pointing_summary(
                step_windows(scenario.reference, duration_s),
                [r[6]["pointing"] for r in rows if "pointing" in r[6]],
            ),
        }
        if c == "active":
            summary[c]["faults"] = {
                "to_truth_s": tracking_summary(
                    fault_events(scenario.faults, scenario.reference, duration_s),
                    [r[6]["to_truth_s"] for r in rows if "to_truth_s" in r[6]],
                ),
                "switches": sum(r[6].get("switches", 0) for r in rows),
                "runs_switching": sum(1 for r in rows if r[6].get("switches", 0) > 0),
                "bank_members": 1 if bank is None else len(bank.members),
            }
    return summary
