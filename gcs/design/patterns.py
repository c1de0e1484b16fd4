"""The delay patterns the design's loop check adds, and the fault box they leave certified.

The certificate (:mod:`gcs.design.robust`) holds for the design model, in which each age's
command acts on the true state. The controller predicts that state, across the commands it
has no echo of yet, with the nominal actuator gains; on the links that reorder the most
that prediction's error is what the gains may not take (docs/design.md, "Old ages": on
``device.toml`` the full loop grows at 1.037 a sample on delays repeating 3, 2, 1, 0 with the
camera motor's net gain at 1.6). The full loop's exact test at every vertex of the link set
is ``gcs verify``'s (875 chain states for delay bound 3: tens of minutes of CPU). The design
screens the vertices found worst, which without loss are short cycles and cheap:

- every delay law of the set that cycles through all the delays, without loss;
- the law that holds the delay at the bound, without loss.

Only laws inside the certified set are taken (none for a set of partly known matrices with
no deterministic law in it). Where the loop fails on one of them at the box's vertices, the
gains are kept and the box is narrowed instead (:func:`narrow_box`): the top of one
actuator's fault range is lowered, by bisection, until the loop holds there on every
pattern that failed. The certificate over the larger box covers the smaller one; the
pattern check and the centre chain's loop check are then run again on the smaller box.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from gcs.control.gains import GainSchedule
from gcs.model.agechain import build_age_chain
from gcs.model.faultbox import NetGainBox
from gcs.model.linkset import LinkSet
from gcs.model.markov import PartialTransitionMatrix
from gcs.model.scenario import Scenario
from gcs.verify.loopcheck import check_vertices
from gcs.verify.vertices import VertexLink, chain_key, matrix_label

#: Steps of the bisection of one actuator's fault-range top (resolution 1/32 of the range).
NARROWING_STEPS = 5


def _inside(chains: PartialTransitionMatrix, p: np.ndarray) -> bool:
    for i in range(chains.size):
        lo, hi = chains.bounds(i)
        if np.any(p[i] < lo - 1e-12) or np.any(p[i] > hi + 1e-12):
            return False
    return True


def _law(order: Sequence[int], n_modes: int) -> np.ndarray:
    p = np.zeros((n_modes, n_modes))
    for a, b in zip(order, (*order[1:], order[0]), strict=True):
        p[a, b] = 1.0
    return p


def _cycle_laws(n_modes: int) -> list[np.ndarray]:
    """The delay laws of the module docstring, the most demanding first (so that a check
    that stops at the first failure stops soon): the delays falling by one sample a step
    (3, 2, 1, 0, 3, ...: the packets of four stamps arrive together every fourth sample, and
    the command in use ages from 0 to 3 in between), the delay held at the bound, then
    every other cyclic order."""
    falling = (0, *range(n_modes - 1, 0, -1))
    hold = np.zeros((n_modes, n_modes))
    hold[:, n_modes - 1] = 1.0
    laws = [_law(falling, n_modes), hold]
    for rest in itertools.permutations(range(n_modes - 1, 0, -1)):
        if (0, *rest) != falling:
            laws.append(_law((0, *rest), n_modes))
    return laws


def pattern_links(links: LinkSet, n_ages: int) -> list[VertexLink]:
    """The module docstring's patterns that lie in ``links``, one per distinct age chain."""
    out: list[VertexLink] = []
    seen: set[tuple[object, ...]] = set()
    for p in _cycle_laws(links.chains.size):
        if not _inside(links.chains, p):
            continue
        chain = build_age_chain(p, 1.0, n_ages)
        key = chain_key(chain)
        if key not in seen:
            seen.add(key)
            out.append(VertexLink(f"{matrix_label(p)}, arrival 1", chain))
    return out


@dataclass(frozen=True)
class PatternFailure:
    """The loop's radius on one pattern at one vertex of a box, at or past the limit."""

    link: VertexLink
    radius: float
    actuator_gain: tuple[float, ...]
    sensor_gain: float

    def describe(self) -> str:
        gains = ", ".join(f"{g:.2f}" for g in self.actuator_gain)
        return (
            f"loop radius {self.radius:.4f} on {self.link.label} at net actuator gains "
            f"({gains}), sensor {self.sensor_gain:.2f}"
        )


def first_failure(
    schedule: GainSchedule,
    scenario: Scenario,
    box: NetGainBox,
    patterns: Sequence[VertexLink],
    limit: float,
) -> tuple[PatternFailure | None, float]:
    """The first pattern and vertex of ``box`` where the loop's radius reaches ``limit``
    (None: none), and the largest radius seen."""
    results = check_vertices(
        schedule, scenario, box, [p.chain for p in patterns], aggregated=False, stop_above=limit
    )
    worst = max(results, key=lambda r: r.radius)
    if worst.radius < limit:
        return None, worst.radius
    failure = PatternFailure(
        patterns[worst.completion], worst.radius, worst.actuator_gain, worst.sensor_gain
    )
    return failure, worst.radius


def pattern_record(
    patterns: Sequence[VertexLink], radius_max: float, narrowed: Sequence[str] = ()
) -> dict[str, object]:
    """What a schedule's certificate says of the pattern check (``certificate["loop"]
    ["patterns"]``): the patterns, the largest radius on them, and what was narrowed."""
    return {
        "links": [p.label for p in patterns],
        "radius_max": radius_max,
        "narrowed": list(narrowed),
    }


def _with_top(box: NetGainBox, i: int, theta_top: float) -> NetGainBox:
    top = list(box.theta_max)
    top[i] = theta_top
    return replace(box, theta_max=tuple(top))


def narrow_box(
    passes: Callable[[NetGainBox], bool], box: NetGainBox, steps: int = NARROWING_STEPS
) -> tuple[NetGainBox, int] | None:
    """The box with one actuator's fault-range top lowered as little as bisection finds
    for ``passes`` to hold, and that actuator's index; actuators are tried in order, each
    first at the bottom of its range. None when no single actuator's range does it."""
    for i, (lo, hi) in enumerate(zip(box.theta_min, box.theta_max, strict=True)):
        if hi <= lo:
            continue
        best = _with_top(box, i, lo)
        if not passes(best):
            continue
        for _ in range(steps):
            mid = (lo + hi) / 2
            trial = _with_top(box, i, mid)
            if passes(trial):
                best, lo = trial, mid
            else:
                hi = mid
        return best, i
    return None
