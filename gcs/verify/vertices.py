"""The links at which the exact test is run: the vertices of a certified link set.

A set (:class:`gcs.model.linkset.LinkSet`) is a polytope of delay-mode matrices (the product
of its rows' polytopes) times an arrival range. Its vertex matrices put each row on one of
its row's vertices; with every entry unknown those are the 4^4 = 256 deterministic delay
laws on delays 0..3. Many give the same exact age chain once reduced to the classes that
carry the moments (:func:`gcs.verify.mss.reduced_chains`): a deterministic law only matters
through the cycle of delays it falls into. The exact test runs once per distinct reduced
chain, at both ends of the arrival range; the scenario's own completions are added (they
are what the emulator draws from), so the set's test includes the old one.

The second-moment radius is not convex in the transition probabilities, so these vertices
are a check, not a proof, of the set: the proof is the design's certificate over the whole
polytope (:mod:`gcs.design.robust`); this checks the full loop as implemented, estimator
included, at the corners of what was certified.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from gcs.model.agechain import AgeChain, build_age_chain
from gcs.model.linkset import LinkSet
from gcs.model.markov import PartialTransitionMatrix
from gcs.verify.mss import reduced_chains


@dataclass(frozen=True)
class VertexLink:
    """One C/A link at which the exact test runs."""

    label: str  #: e.g. "delays 3 3 3 3 arrival 0.7" or "scenario completion 2"
    chain: AgeChain


def chain_key(chain: AgeChain) -> tuple[object, ...]:
    return tuple(
        (c.size, c.modes.tobytes(), np.round(c.transition.toarray(), 12).tobytes())
        for c in reduced_chains(chain.transition, chain.ages)
    )


def matrix_label(p: np.ndarray) -> str:
    if np.all((p == 0.0) | (p == 1.0)):  # a deterministic law: the mode after each mode
        return "delay modes " + " ".join(f"{i}->{int(np.argmax(row))}" for i, row in enumerate(p))
    return "delay rows " + "; ".join(" ".join(f"{v:.2f}" for v in row) for row in p)


def vertex_links(
    links: LinkSet,
    n_ages: int,
    scenario_modes: PartialTransitionMatrix | None = None,
    scenario_arrival: float | None = None,
) -> list[VertexLink]:
    """The distinct C/A links of the set's vertices (and of the scenario's completions)."""
    out: list[VertexLink] = []
    seen: set[tuple[object, ...]] = set()

    def add(label: str, chain: AgeChain) -> None:
        key = chain_key(chain)
        if key not in seen:
            seen.add(key)
            out.append(VertexLink(label, chain))

    if scenario_modes is not None and scenario_arrival is not None:
        for i, p in enumerate(scenario_modes.vertices()):
            add(
                f"scenario completion {i}, arrival {scenario_arrival:g}",
                build_age_chain(p, scenario_arrival, n_ages),
            )
    per_row = [links.chains.row_vertices(i) for i in range(links.chains.size)]
    for arrival in sorted({links.arrival_min, 1.0}):
        for rows in itertools.product(*per_row):
            p = np.vstack(rows)
            add(f"{matrix_label(p)}, arrival {arrival:g}", build_age_chain(p, arrival, n_ages))
    return out
