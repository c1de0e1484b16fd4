"""The dwell time: found for loops that are each mean-square stable, the contraction then
below 1 on every loop; none for a loop that is not."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.model.agechain import build_age_chain
from gcs.verify.switching import DwellCase, contraction_at, dwell_certificate


@dataclass
class _Layout:
    dim: int


class _Loop:
    """A stand-in for ClosedLoop: matrices[age][gamma] of a small jump system."""

    def __init__(self, a: np.ndarray) -> None:
        self.layout = _Layout(a.shape[0])
        self.matrices = [[a, a] for _ in range(5)]


CHAIN = build_age_chain(np.array([[0.5, 0.5], [0.4, 0.6]]), 0.7, 4)
CASES = [DwellCase(CHAIN, 0.7, "low arrival"), DwellCase(CHAIN, 1.0, "perfect S/C")]


def test_stable_loops_get_a_dwell_time_that_contracts() -> None:
    a = np.array([[0.9, 0.5], [0.0, 0.8]])
    b = np.array([[0.8, -0.6], [0.1, 0.9]])
    result = dwell_certificate([[_Loop(a)], [_Loop(b)]], CASES, max_samples=200)  # type: ignore[list-item]
    assert result.dwell_samples is not None and result.gamma_max is not None
    assert result.gamma_max < 1.0
    assert result.dwell_samples % 10 == 0
    for arrival in (0.7, 1.0):
        gamma = contraction_at([_Loop(a), _Loop(b)], CHAIN, arrival, result.dwell_samples)  # type: ignore[list-item]
        assert gamma < 1.0


def test_an_unstable_loop_gets_none() -> None:
    a = np.array([[1.01, 0.0], [0.0, 0.5]])
    result = dwell_certificate([[_Loop(a)]], CASES, max_samples=100)  # type: ignore[list-item]
    assert result.dwell_samples is None
