"""Mean-square stability of the full linear closed loop at the vertices of a gain box."""

from __future__ import annotations

import itertools
import multiprocessing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.control.gains import GainSchedule
from gcs.model.agechain import AgeChain
from gcs.model.faultbox import NetGainBox
from gcs.model.scenario import Scenario
from gcs.verify.closedloop import ClosedLoop
from gcs.verify.mss import second_moment_radius


@dataclass(frozen=True)
class VertexResult:
    actuator_gain: tuple[float, ...]
    sensor_gain: float
    completion: int
    radius: float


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


def loop_radius(
    loop: ClosedLoop,
    chain: AgeChain,
    sc_arrival: float,
    aggregated: bool,
    warmup: int = 300,
    window: int = 1200,
) -> float:
    """Second-moment spectral radius of the loop over the age chain and S/C arrivals."""
    weights = np.array([1.0 - sc_arrival, sc_arrival])
    if aggregated:
        return second_moment_radius(
            loop.matrices, weights, chain.aggregated(), np.arange(chain.n_ages + 1), warmup, window
        )
    return second_moment_radius(
        loop.matrices, weights, chain.transition, chain.ages, warmup, window
    )


def check_vertices(
    schedule: GainSchedule,
    scenario: Scenario,
    box: NetGainBox,
    chains: list[AgeChain],
    aggregated: bool,
    progress: Callable[[int, int], None] | None = None,
    stop_above: float | None = None,
    warmup: int = 300,
    window: int = 1200,
    workers: int = 1,
) -> list[VertexResult]:
    """Radius at every (gain vertex, completion) pair; stops early past ``stop_above``.

    With ``workers > 1`` the cases run in that many forked processes (no early stop).
    """
    cases = [(v, i) for v in gain_vertices(box) for i in range(len(chains))]
    args = [
        (schedule, scenario, act, sen, chains[i], aggregated, warmup, window)
        for (act, sen), i in cases
    ]
    radii: list[float] = []
    if workers > 1 and len(cases) > 1:
        ctx = multiprocessing.get_context("fork")
        with ctx.Pool(workers) as pool:
            for n, r in enumerate(pool.imap(_case_radius, args)):
                radii.append(r)
                if progress is not None:
                    progress(n + 1, len(cases))
    else:
        for n, a in enumerate(args):
            radii.append(_case_radius(a))
            if progress is not None:
                progress(n + 1, len(cases))
            if stop_above is not None and radii[-1] >= stop_above:
                break
    return [VertexResult(act, sen, i, r) for ((act, sen), i), r in zip(cases, radii, strict=False)]


def _case_radius(args: tuple[Any, ...]) -> float:
    schedule, scenario, act, sen, chain, aggregated, warmup, window = args
    loop = closed_loop_at(schedule, scenario, act, sen)
    return loop_radius(loop, chain, scenario.sc.settings.arrival, aggregated, warmup, window)
