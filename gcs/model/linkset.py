"""The set of links a design certifies, in the terms a network engineer measures and
promises: a delay bound, the delay-mode chains allowed within it, and an arrival range.

One side of the loop (S/C or C/A) is certified for every link whose delay, in whole
samples, stays within ``0..tau_max``, whose delay-mode chain has a transition matrix in
``chains`` (a partly known matrix: points, intervals, unknowns; every entry unknown is
every Markov chain), and whose packets arrive independently with a probability of at least
``arrival_min``. A link that loses less, or whose delays are shorter, is inside.
"""

from __future__ import annotations

from dataclasses import dataclass

from gcs.model.linkmodel import LinkConfig
from gcs.model.markov import PartialTransitionMatrix, any_chain, entry_text


@dataclass(frozen=True)
class LinkSet:
    tau_max: int
    chains: PartialTransitionMatrix
    arrival_min: float

    @classmethod
    def requested(cls, link: LinkConfig, links: str) -> LinkSet:
        """What ``[design] links`` asks for one link of a scenario: ``"any"`` chain within
        its bound, or its own ``"scenario"`` matrix; every arrival from its own up to 1."""
        settings = link.settings
        chains = settings.delay_modes
        if links == "any":
            chains = any_chain(settings.tau_max + 1)
        return cls(settings.tau_max, chains, settings.arrival)

    def describe(self) -> str:
        """One line: ``delays 0..3 samples in any Markov pattern, arrival 0.7..1``."""
        if self.chains.any_chain:
            pattern = "in any Markov pattern"
        else:
            rows = "; ".join(" ".join(entry_text(v) for v in row) for row in self.chains.entries)
            pattern = f"with transitions [{rows}]"
        top = "1" if self.arrival_min < 1.0 else "1 (no loss)"
        arrival = f"{self.arrival_min:g}..{top}" if self.arrival_min < 1.0 else top
        return f"delays 0..{self.tau_max} samples {pattern}, arrival {arrival}"
