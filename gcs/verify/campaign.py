"""``gcs verify``: checks of a gain schedule that do not trust the synthesis.

(a) Exact mean-square stability of the full linear closed loop (:mod:`gcs.verify.closedloop`) on
    the exact age chain of every vertex completion of the C/A matrix and at every vertex
    of the certified net gain box (:mod:`gcs.verify.mss`).
(b) Monte Carlo of the true nonlinear, faulted plant over the random network
    (:mod:`gcs.verify.simloop`) for three controllers with common random numbers: ``ftc`` (ours),
    ``conventional`` (:mod:`gcs.control.conventional`), ``ideal`` (ours, no network, no faults).
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gcs.control.conventional import ConventionalController
from gcs.control.gains import GainSchedule
from gcs.control.remote import RemoteController
from gcs.model.agechain import build_age_chain
from gcs.model.faults import FaultModel, FaultState
from gcs.model.linkmodel import LinkConfig, LinkSettings
from gcs.model.markov import PartialTransitionMatrix
from gcs.model.scenario import Scenario
from gcs.verify.loopcheck import check_vertices
from gcs.verify.simloop import LoopSetup, run_loop

CONTROLLERS = ("ftc", "conventional", "ideal")
Progress = Callable[[str, int, int], None]


def exact_mss(
    schedule: GainSchedule,
    scenario: Scenario,
    progress: Progress | None = None,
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


def _perfect(link: LinkConfig) -> LinkConfig:
    return replace(
        link,
        settings=LinkSettings(1.0, PartialTransitionMatrix(((1.0,),))),
        timeline=(),
        blackouts=(),
        initial_mode=0,
    )


def loop_setup(scenario: Scenario, n_ages: int = 4, ideal: bool = False) -> LoopSetup:
    """The virtual-clock loop of ``scenario`` (``ideal``: no faults, perfect links)."""
    faults = scenario.faults
    sc, ca = scenario.sc, scenario.ca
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
    )


@dataclass(frozen=True)
class _Job:
    controller: str
    seed: int
    duration_s: float


_WORKER: dict[str, Any] = {}


def _init_worker(scenario: Scenario, schedule: GainSchedule) -> None:
    _WORKER["scenario"] = scenario
    _WORKER["schedule"] = schedule


def _run_job(job: _Job) -> tuple[str, int, bool, float | None, float, float]:
    scenario: Scenario = _WORKER["scenario"]
    schedule: GainSchedule = _WORKER["schedule"]
    ideal = job.controller == "ideal"
    setup = loop_setup(scenario, schedule.n_ages, ideal)
    if job.controller == "conventional":
        controller: Any = ConventionalController(scenario.plant, schedule.n_ages)
    else:
        controller = RemoteController(schedule)
    res = run_loop(setup, controller, job.duration_s, job.seed)
    return (
        job.controller,
        job.seed,
        res.diverged,
        res.rms_error_rad,
        float(max(res.max_abs_input)),
        res.max_abs_output_rad,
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
) -> dict[str, Any]:
    """``runs`` seeded runs per controller; RMS over the runs that did not diverge."""
    jobs = [_Job(c, seed + i, duration_s) for i in range(runs) for c in controllers]
    workers = workers or min(2, os.cpu_count() or 1)
    out: list[tuple[str, int, bool, float | None, float, float]] = []
    if workers > 1 and len(jobs) > 4:
        ctx = multiprocessing.get_context("fork")
        with ctx.Pool(workers, initializer=_init_worker, initargs=(scenario, schedule)) as pool:
            for i, row in enumerate(pool.imap_unordered(_run_job, jobs, chunksize=4)):
                out.append(row)
                if progress is not None:
                    progress("monte carlo", i + 1, len(jobs))
    else:
        _init_worker(scenario, schedule)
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
        }
    return summary
