"""Mean-square stability of the full linear closed loop at the vertices of a gain box."""

from __future__ import annotations

import itertools
import multiprocessing
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from gcs.control.gains import GainSchedule
from gcs.model.agechain import AgeChain
from gcs.model.faultbox import NetGainBox
from gcs.model.scenario import Scenario
from gcs.verify.closedloop import ClosedLoop
from gcs.verify.mss import Radius, moment_radius


@dataclass(frozen=True)
class VertexResult:
    actuator_gain: tuple[float, ...]
    sensor_gain: float
    completion: int  #: index of the chain (the C/A link) it ran on
    radius: float
    sc_arrival: float = 1.0
    bound: bool = False  #: ``radius`` is an upper bound (:attr:`gcs.verify.mss.Radius.bound`)


@dataclass(frozen=True)
class ChainJob:
    """The cases of one chain: every gain vertex at every S/C arrival, taken in turn."""

    schedule: GainSchedule
    scenario: Scenario
    vertices: tuple[tuple[tuple[float, ...], float], ...]
    chain: AgeChain
    index: int
    aggregated: bool
    sc_arrivals: tuple[float, ...]


def gain_vertices(box: NetGainBox) -> list[tuple[tuple[float, ...], float]]:
    axes = [sorted({lo, hi}) for lo, hi in zip(box.actuator_min, box.actuator_max, strict=True)]
    sensors = sorted({box.sensor_min, box.sensor_max})
    return [(tuple(a), s) for a in itertools.product(*axes) for s in sensors]


def closed_loop_at(
    schedule: GainSchedule, scenario: Scenario, actuator_gain: tuple[float, ...], sensor_gain: float
) -> ClosedLoop:
    ad, bd = scenario.plant.discrete()
    c_true = scenario.plant.c.copy()
    c_true[scenario.plant.camera_output_index] *= sensor_gain
    return ClosedLoop(schedule, ad, bd @ np.diag(actuator_gain), c_true)


def _moments(
    chain: AgeChain, aggregated: bool
) -> tuple[NDArray[np.float64] | sp.spmatrix, NDArray[np.int64]]:
    if aggregated:
        return chain.aggregated(), np.arange(chain.n_ages + 1)
    return chain.transition, chain.ages


def loop_radius(
    loop: ClosedLoop,
    chain: AgeChain,
    sc_arrival: float,
    aggregated: bool,
    start: NDArray[np.float64] | None = None,
) -> Radius:
    """Second-moment spectral radius of the loop over the age chain and S/C arrivals (from
    ``start``, the Perron vector of a neighbouring case on the same chain, if given)."""
    weights = np.array([1.0 - sc_arrival, sc_arrival])
    transition, modes = _moments(chain, aggregated)
    return moment_radius(loop.matrices, weights, transition, modes, start=start)


def check_vertices(
    schedule: GainSchedule,
    scenario: Scenario,
    box: NetGainBox,
    chains: list[AgeChain],
    aggregated: bool,
    progress: Callable[[int, int], None] | None = None,
    stop_above: float | None = None,
    workers: int = 1,
) -> list[VertexResult]:
    """Radius at every (gain vertex, completion) pair; stops early past ``stop_above``.

    The vertices of one chain are taken in turn, each starting from the previous one's
    Perron vector (a neighbouring loop has a nearby one). With ``workers > 1`` the chains
    are spread over that many forked processes (no early stop).
    """
    vertices = tuple(gain_vertices(box))
    arrivals = (scenario.sc.settings.arrival,)
    jobs = [
        ChainJob(schedule, scenario, vertices, chains[i], i, aggregated, arrivals)
        for i in range(len(chains))
    ]
    total = len(vertices) * len(chains)
    results: list[VertexResult] = []

    def collect(batch: list[VertexResult]) -> None:
        results.extend(batch)
        if progress is not None:
            progress(len(results), total)

    if workers > 1 and len(jobs) > 1:
        ctx = multiprocessing.get_context("fork")
        with ctx.Pool(min(workers, len(jobs))) as pool:
            for batch in pool.imap(chain_radii, jobs):
                collect(batch)
    else:
        for job in jobs:
            collect(chain_radii(job, stop_above))
            if stop_above is not None and max(r.radius for r in results) >= stop_above:
                break
    return results


def chain_radii(job: ChainJob, stop_above: float | None = None) -> list[VertexResult]:
    """Radii of one chain's cases, each started from the previous one's Perron vector."""
    out: list[VertexResult] = []
    start = None
    for arrival in job.sc_arrivals:
        for act, sen in job.vertices:
            loop = closed_loop_at(job.schedule, job.scenario, act, sen)
            r = loop_radius(loop, job.chain, arrival, job.aggregated, start)
            start = r.vector
            out.append(VertexResult(act, sen, job.index, r.value, arrival, r.bound))
            if stop_above is not None and r.value >= stop_above:
                return out
    return out
