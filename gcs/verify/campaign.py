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
from gcs.model.faults import FaultModel, FaultState
from gcs.model.linkmodel import LinkConfig, LinkSettings
from gcs.model.markov import PartialTransitionMatrix
from gcs.model.scenario import Scenario
from gcs.verify.batchloop import run_many
from gcs.verify.executor import Executor, LocalPool
from gcs.verify.faulttrack import fault_events, time_to_truth, tracking_summary
from gcs.verify.loopcheck import ChainJob, VertexResult, chain_radii, closed_loop_at, gain_vertices
from gcs.verify.pointing import pointing_summary, step_pointing, step_windows
from gcs.verify.simloop import LoopSetup, RunResult, run_loop
from gcs.verify.switching import contraction_at, dwell_cases
from gcs.verify.vertices import vertex_links

CONTROLLERS = ("ftc", "active", "conventional", "ideal")
#: The controllers that fly the gains alone, every one batched (what ``gcs sweep`` runs).
PASSIVE_CONTROLLERS = ("ftc", "conventional", "ideal")
Progress = Callable[[str, int, int], None]


def exact_mss(
    schedule: GainSchedule,
    scenario: Scenario,
    progress: Progress | None = None,
    workers: int | None = None,
    executor: Executor | None = None,
) -> dict[str, Any]:
    """The exact test at the vertices of what was certified: every distinct C/A link of the
    certified set's vertices (and the scenario's completions), every vertex of the gain
    box, both ends of the S/C arrival range (:mod:`gcs.verify.vertices`). The chains run on
    ``executor`` when given (e.g. a Dask cluster), else on ``workers`` local processes."""
    sc_links, ca_links = schedule.certified.link_sets(scenario)
    links = vertex_links(
        ca_links, schedule.n_ages, scenario.ca.settings.delay_modes, scenario.ca.settings.arrival
    )
    vertices = tuple(gain_vertices(schedule.certified.box))
    arrivals = tuple(sorted({sc_links.arrival_min, 1.0}))
    total = len(links) * len(vertices) * len(arrivals)
    executor = executor or LocalPool(workers or min(2, os.cpu_count() or 1))
    shared = (schedule, scenario, [v.chain for v in links], vertices, arrivals)
    results: list[VertexResult] = []
    # the largest chains first: they take the longest, and the rest fill in around them
    order = sorted(range(len(links)), key=lambda i: -links[i].chain.size)
    stopped = False
    try:
        for _, batch in executor.run(exact_chain, shared, order):
            results.extend(batch)
            if progress is not None:
                progress("mss", len(results), total)
    except KeyboardInterrupt:
        stopped = True  # what is finished is said, as for the Monte Carlo
    out: dict[str, Any] = {
        "cases": len(results),
        "cases_total": total,
        "upper_bounds": sum(r.bound for r in results),
        "links": {"sc": sc_links.describe(), "ca": ca_links.describe()},
        "ca_links_tested": len({r.completion for r in results}),
        "chain_states_max": max(v.chain.size for v in links),
    }
    if stopped:
        out["stopped"] = True
    if not results:
        return {**out, "radius_max": None, "stable": None, "worst": None}
    worst = max(results, key=lambda r: r.radius)
    failing = sorted((r for r in results if r.radius >= 1.0), key=lambda r: -r.radius)
    return {
        **out,
        "radius_max": worst.radius,
        "not_stable": [_case(r, links[r.completion].label) for r in failing],
        # stopped half-way, a radius below 1 so far says nothing of the cases not run
        "stable": worst.radius < 1.0 if not stopped else (False if worst.radius >= 1.0 else None),
        "worst": _case(worst, links[worst.completion].label),
    }


def _case(result: VertexResult, ca_link: str) -> dict[str, Any]:
    return {
        "actuator_gain": list(result.actuator_gain),
        "sensor_gain": result.sensor_gain,
        "ca_link": ca_link,
        "sc_arrival": result.sc_arrival,
        "radius": result.radius,
        "upper_bound": result.bound,
    }


def exact_chain(shared: tuple[Any, ...], index: int) -> list[VertexResult]:
    """The exact test's cases on one C/A link's chain: every gain vertex at every S/C
    arrival, in turn, each started from its neighbour's Perron vector."""
    schedule, scenario, chains, vertices, arrivals = shared
    return chain_radii(
        ChainJob(schedule, scenario, vertices, chains[index], index, False, arrivals)
    )


def bank_dwell(
    bank: ScheduleBank,
    scenario: Scenario,
    progress: Progress | None = None,
    executor: Executor | None = None,
) -> dict[str, Any]:
    """The bank's dwell time re-checked on the lumped age chain of every vertex completion
    of the scenario's C/A matrix (the links the emulator draws), at both ends of the
    certified S/C arrival range: every member's loop at every vertex of its accommodated
    net gains must contract over one dwell (:func:`gcs.verify.switching.contraction_at`).

    Not at every vertex link of the certified set as the exact test is: on ``device.toml``
    those are 40 lumped chains, and a case costs about 40 s (72 loops over one dwell). Like
    the exact test, it is a check at these links, not a proof for the links between them.
    """
    fallback = bank.fallback.schedule
    loops = [
        closed_loop_at(m.schedule, scenario, act, sen)
        for m in bank.members
        for act, sen in gain_vertices(accommodated_net_box(scenario, fallback, m.box))
    ]
    cases = dwell_cases(scenario, fallback)
    executor = executor or LocalPool(min(2, os.cpu_count() or 1))
    shared = (loops, cases, bank.dwell_samples)
    gammas: list[tuple[float, int]] = []
    for index, gamma in executor.run(dwell_case, shared, list(range(len(cases)))):
        gammas.append((gamma, index))
        if progress is not None:
            progress("bank dwell", len(gammas), len(cases))
    worst, at = max(gammas)
    return {
        "dwell_samples": bank.dwell_samples,
        "loops": len(loops),
        "cases": [c.name for c in cases],
        "gamma_max": worst,
        "holds": worst < 1.0,
        "worst": cases[at].name,
        "chain": "lumped ages of each vertex completion of the scenario's C/A matrix",
    }


def dwell_case(shared: tuple[Any, ...], index: int) -> float:
    """The bank's contraction over one dwell on one case's lumped chain."""
    loops, cases, dwell = shared
    case = cases[index]
    return contraction_at(loops, case.chain, case.sc_arrival, dwell)


def _perfect(link: LinkConfig) -> LinkConfig:
    return replace(
        link,
        settings=LinkSettings(1.0, PartialTransitionMatrix(((1.0,),))),
        timeline=(),
        blackouts=(),
        initial_mode=0,
    )


#: Links of the certified set, besides the scenario's own, on which the Monte Carlo runs
#: the designed controller: no loss and no delay; delays drawn i.i.d. over 0..tau_max;
#: every packet delayed by tau_max. Both lossy ones at the lowest certified arrival.
LINK_CASES = ("perfect", "iid", "at_bound")


def link_case(scenario: Scenario, case: str, schedule: GainSchedule) -> Scenario:
    """``scenario`` with both links replaced by a member of the certified set (no timeline,
    no blackouts: the set's links, not the scenario's script)."""
    sc_links, ca_links = schedule.certified.link_sets(scenario)
    links = []
    for link, certified in ((scenario.sc, sc_links), (scenario.ca, ca_links)):
        n = certified.tau_max + 1
        if case == "perfect":
            settings = LinkSettings(1.0, PartialTransitionMatrix(((1.0,),)))
        elif case == "iid":
            row = tuple([1.0 / n] * n)
            settings = LinkSettings(certified.arrival_min, PartialTransitionMatrix((row,) * n))
        elif case == "at_bound":
            row = tuple(1.0 if j == n - 1 else 0.0 for j in range(n))
            settings = LinkSettings(certified.arrival_min, PartialTransitionMatrix((row,) * n))
        else:
            raise ValueError(f"unknown link case {case!r}")
        initial = n - 1 if case == "at_bound" else 0
        links.append(
            replace(link, settings=settings, timeline=(), blackouts=(), initial_mode=initial)
        )
    return replace(scenario, sc=links[0], ca=links[1])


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


#: One run's row: (controller, seed, diverged, RMS, max |u|, max |camera angle|, extras:
#: ``pointing`` per step when it did not diverge; for ``active``, ``to_truth_s`` and
#: ``switches``).
RunRow = tuple[str, int, bool, float | None, float, float, dict[str, Any]]
#: Runs per piece of work: enough for the batched loop to pay (its step costs about as much
#: for 100 runs as for 10), few enough that 2 workers share a 200-run campaign evenly.
CHUNK_RUNS = 50


@dataclass(frozen=True)
class McChunk:
    """A piece of a Monte Carlo: these seeds of one controller."""

    controller: str
    seeds: tuple[int, ...]
    duration_s: float


class CampaignStopped(Exception):
    """The campaign was stopped (Ctrl-C) before the end: what it had finished."""

    def __init__(self, partial: dict[str, Any], done: int, total: int) -> None:
        super().__init__(f"stopped after {done} of {total} runs")
        self.partial = partial
        self.done = done
        self.total = total


def make_controller(
    kind: str, scenario: Scenario, schedule: GainSchedule, bank: ScheduleBank | None = None
) -> Any:
    """A fresh controller of the Monte Carlo's ``kind`` (``ideal`` flies the ftc gains;
    ``active`` flies ``bank``, None: the gains alone, accommodation without switching)."""
    if kind == "conventional":
        return ConventionalController(scenario.plant, schedule.n_ages)
    if kind == "active":
        flown = bank or ScheduleBank.single(schedule, design_box(scenario))
        return ActiveController(scenario, flown, trace=True, prepare=False)
    return RemoteController(schedule)


McShared = tuple[Scenario, GainSchedule, ScheduleBank | None]


def run_chunk(shared: McShared, chunk: McChunk) -> list[RunRow]:
    """The rows of one :class:`McChunk`: batched where the controller has a batched form;
    the active controller one run at a time, its fault estimate traced."""
    scenario, schedule, bank = shared
    setup = loop_setup(scenario, schedule.n_ages, chunk.controller == "ideal")
    windows = step_windows(scenario.reference, chunk.duration_s)
    rows: list[RunRow] = []
    if chunk.controller == "active":
        for seed in chunk.seeds:
            controller = make_controller("active", scenario, schedule, bank)
            res = run_loop(setup, controller, chunk.duration_s, seed, keep_trace=True)
            extra = _pointing(res, scenario, windows)
            extra.update(_fault_tracking(controller, setup, scenario, chunk.duration_s))
            rows.append(_row(chunk.controller, seed, res, extra))
        return rows
    results = run_many(
        setup,
        lambda: make_controller(chunk.controller, scenario, schedule),
        chunk.duration_s,
        chunk.seeds,
        keep_trace=True,
    )
    for seed, res in zip(chunk.seeds, results, strict=True):
        rows.append(_row(chunk.controller, seed, res, _pointing(res, scenario, windows)))
    return rows


def _row(controller: str, seed: int, res: RunResult, extra: dict[str, Any]) -> RunRow:
    return (
        controller,
        seed,
        res.diverged,
        res.rms_error_rad,
        float(max(res.max_abs_input)),
        res.max_abs_output_rad,
        extra,
    )


def _pointing(res: RunResult, scenario: Scenario, windows: Any) -> dict[str, Any]:
    if res.diverged or res.camera_rad is None:
        return {}
    return {"pointing": step_pointing(res.camera_rad, scenario.dt_s, windows)}


def _fault_tracking(
    controller: ActiveController, setup: LoopSetup, scenario: Scenario, duration_s: float
) -> dict[str, Any]:
    trace = controller.trace
    if trace is None:
        return {}
    events = fault_events(setup.faults, scenario.reference, duration_s)
    estimated = (controller.estimator.config.estimate_omega, *([True] * scenario.plant.n_inputs))
    return {
        "to_truth_s": time_to_truth(
            trace.samples,
            trace.values,
            scenario.dt_s,
            setup.faults,
            events,
            duration_s,
            scenario.plant.camera_output_index,
            estimated,
        ),
        "switches": controller.selector.switches,
    }


def chunks(
    controllers: tuple[str, ...], runs: int, seed: int, duration_s: float, size: int = CHUNK_RUNS
) -> list[McChunk]:
    """The Monte Carlo's pieces: seeds ``seed .. seed + runs - 1`` of every controller."""
    out = []
    for start in range(0, runs, size):
        seeds = tuple(range(seed + start, seed + min(runs, start + size)))
        out += [McChunk(c, seeds, duration_s) for c in controllers]
    return out


def summarise(
    rows: list[RunRow],
    controllers: tuple[str, ...],
    scenario: Scenario,
    duration_s: float,
    bank: ScheduleBank | None = None,
) -> dict[str, Any]:
    """Per controller: runs, diverged, RMS over the runs that did not diverge, largest
    input and camera angle, the pointing per step; for ``active`` how fast the fault
    estimate found the truth and the switches. Taken in seed order, so equal rows give
    equal numbers however the runs were shared out."""
    summary: dict[str, Any] = {}
    windows = step_windows(scenario.reference, duration_s)
    for c in controllers:
        mine = sorted((r for r in rows if r[0] == c), key=lambda r: r[1])
        ok = [r[3] for r in mine if not r[2] and r[3] is not None]
        summary[c] = {
            "runs": len(mine),
            "diverged": sum(1 for r in mine if r[2]),
            "rms": math.sqrt(float(np.mean(np.square(ok)))) if ok else None,
            "max_abs_input": max((r[4] for r in mine if not r[2]), default=None),
            "max_abs_output_rad": max((r[5] for r in mine if not r[2]), default=None),
            "pointing": pointing_summary(
                windows, [r[6]["pointing"] for r in mine if "pointing" in r[6]]
            ),
        }
        if c == "active":
            summary[c]["faults"] = {
                "to_truth_s": tracking_summary(
                    fault_events(scenario.faults, scenario.reference, duration_s),
                    [r[6]["to_truth_s"] for r in mine if "to_truth_s" in r[6]],
                ),
                "switches": sum(r[6].get("switches", 0) for r in mine),
                "runs_switching": sum(1 for r in mine if r[6].get("switches", 0) > 0),
                "bank_members": 1 if bank is None else len(bank.members),
            }
    return summary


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
    executor: Executor | None = None,
    chunk_runs: int = CHUNK_RUNS,
) -> dict[str, Any]:
    """``runs`` seeded runs per controller; RMS over the runs that did not diverge.

    ``active`` flies ``bank`` (None: the gains alone, accommodation without switching). The
    runs go out in pieces of ``chunk_runs`` seeds to ``executor`` (default: ``workers``
    local processes); results do not depend on where they ran (:func:`summarise`).

    Raises
    ------
    CampaignStopped
        On Ctrl-C, with the summary of the runs finished by then.
    """
    pieces = chunks(controllers, runs, seed, duration_s, chunk_runs)
    executor = executor or LocalPool(workers)
    total = runs * len(controllers)
    rows: list[RunRow] = []

    def summary() -> dict[str, Any]:
        return summarise(rows, controllers, scenario, duration_s, bank)

    try:
        for _, got in executor.run(run_chunk, (scenario, schedule, bank), pieces):
            rows += got
            if progress is not None:
                progress("monte carlo", len(rows), total)
    except KeyboardInterrupt:
        raise CampaignStopped(summary(), len(rows), total) from None
    return summary()
