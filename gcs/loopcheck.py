"""Mean-square stability of the full linear closed loop at the vertices of a gain box."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gcs.agechain import AgeChain
from gcs.closedloop import ClosedLoop
from gcs.faultbox import NetGainBox
from gcs.gains import GainSchedule
from gcs.mss import second_moment_radius
from gcs.scenario import Scenario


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


def closed_loop_at(schedule: GainSchedule, scenario: Scenario, actuator_gain: tuple[float, ...],
                   sensor_gain: float) -> ClosedLoop:
    ad, bd = scenario.plant.discrete()
    c_true = scenario.plant.c.copy()
    c_true[scenario.plant.camera_output_index] *= sensor_gain
    return ClosedLoop(schedule, ad, bd @ np.diag(actuator_gain), c_true)


def loop_radius(loop: ClosedLoop, chain: AgeChain, sc_arrival: float, aggregated: bool,
                warmup: int = 300, window: int = 1200) -> float:
    """Second-moment spectral radius of the loop over the age chain and S/C arrivals."""
    weights = np.array([1.0 - sc_arrival, sc_arrival])
    if aggregated:
        return second_moment_radius(loop.matrices, weights, chain.aggregated(),
                                    np.arange(chain.n_ages + 1), warmup, window)
    return second_moment_radius(loop.matrices, weights, chain.transition, chain.ages, warmup,
                                window)


def check_vertices(schedule: GainSchedule, scenario: Scenario, box: NetGainBox,
                   chains: list[AgeChain], aggregated: bool,
                   progress: Callable[[int, int], None] | None = None,
                   stop_above: float | None = None, warmup: int = 300, window: int = 1200
                   ) -> list[VertexResult]:
    """Radius at every (gain vertex, completion) pair; stops early past ``stop_above``."""
    results: list[VertexResult] = []
    cases = [(v, i) for v in gain_vertices(box) for i in range(len(chains))]
    for n, ((act, sen), i) in enumerate(cases):
        loop = closed_loop_at(schedule, scenario, act, sen)
        r = loop_radius(loop, chains[i], scenario.sc.settings.arrival, aggregated, warmup, window)
        results.append(VertexResult(act, sen, i, r))
        if progress is not None:
            progress(n + 1, len(cases))
        if stop_above is not None and r >= stop_above:
            break
    return results


