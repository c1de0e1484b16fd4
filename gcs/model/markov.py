"""Transition matrices with partly unknown entries, as in the paper's eq. (8).

A row's unknown entries share the mass its known entries leave. The set of completions of
a row is a simplex whose vertices put all the remaining mass on one unknown entry; a
design that holds at every vertex of every row holds for every completion (the conditions
are affine in each row of probabilities).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

#: Known entries may exceed what remains by this much (rounding in printed matrices).
ROW_SUM_TOLERANCE = 1e-9


class TransitionMatrixError(ValueError):
    """A partly known transition matrix that no completion can make stochastic."""

    def __init__(self, row: int, message: str) -> None:
        super().__init__(message)
        self.row = row


@dataclass(frozen=True)
class PartialTransitionMatrix:
    """Square matrix of probabilities; ``None`` marks an unknown entry."""

    entries: tuple[tuple[float | None, ...], ...]

    def __post_init__(self) -> None:
        n = len(self.entries)
        if n == 0:
            raise TransitionMatrixError(0, "matrix is empty")
        for i, row in enumerate(self.entries):
            if len(row) != n:
                raise TransitionMatrixError(
                    i, f"row {i + 1} has {len(row)} entries, expected {n} (square matrix)"
                )
            for value in row:
                if value is not None and not (0.0 <= value <= 1.0):
                    raise TransitionMatrixError(
                        i, f"row {i + 1} has probability {value:g} outside [0, 1]"
                    )
            known = self.known_sum(i)
            n_unknown = sum(v is None for v in row)
            if known > 1.0 + ROW_SUM_TOLERANCE:
                raise TransitionMatrixError(i, f"row {i + 1} known entries sum to {known:g} > 1")
            if n_unknown == 0 and abs(known - 1.0) > 1e-6:
                raise TransitionMatrixError(
                    i, f"row {i + 1} sums to {known:g}, not 1, and has no unknown entry"
                )

    @property
    def size(self) -> int:
        return len(self.entries)

    def known_sum(self, row: int) -> float:
        return float(sum(v for v in self.entries[row] if v is not None))

    def unknown_columns(self, row: int) -> tuple[int, ...]:
        return tuple(j for j, v in enumerate(self.entries[row]) if v is None)

    def remaining_mass(self, row: int) -> float:
        return max(0.0, 1.0 - self.known_sum(row))

    def row_vertices(self, row: int) -> list[NDArray[np.float64]]:
        """Extreme completions of one row: all remaining mass on one unknown entry."""
        base = np.array([0.0 if v is None else v for v in self.entries[row]])
        unknown = self.unknown_columns(row)
        if not unknown:
            return [base]
        rest = self.remaining_mass(row)
        out = []
        for j in unknown:
            v = base.copy()
            v[j] = rest
            out.append(v)
        return out

    def vertices(self) -> Iterator[NDArray[np.float64]]:
        """Every matrix whose rows are row vertices (product of the row simplices' vertices)."""
        per_row = [self.row_vertices(i) for i in range(self.size)]
        for rows in itertools.product(*per_row):
            yield np.vstack(rows)

    def n_vertices(self) -> int:
        count = 1
        for i in range(self.size):
            count *= max(1, len(self.unknown_columns(i)))
        return count

    def uniform_completion(self) -> NDArray[np.float64]:
        """The completion that spreads each row's remaining mass evenly over its unknowns."""
        return np.vstack(list(self._row_means()))

    def _row_means(self) -> Iterator[NDArray[np.float64]]:
        for i in range(self.size):
            yield np.mean(np.vstack(self.row_vertices(i)), axis=0)

    def draw_completion(self, rng: np.random.Generator) -> NDArray[np.float64]:
        """A completion drawn at random: each row's remaining mass split by a flat Dirichlet."""
        out = np.zeros((self.size, self.size))
        for i, row in enumerate(self.entries):
            out[i] = [0.0 if v is None else v for v in row]
            unknown = self.unknown_columns(i)
            if unknown:
                share = rng.dirichlet(np.ones(len(unknown)))
                out[i, list(unknown)] = share * self.remaining_mass(i)
        return out


def parse_entries(rows: Sequence[Sequence[object]]) -> tuple[tuple[float | None, ...], ...]:
    """Convert rows of numbers and ``"?"`` markers into entries (``None`` for unknown)."""
    parsed: list[tuple[float | None, ...]] = []
    for i, row in enumerate(rows):
        cells: list[float | None] = []
        for value in row:
            if value == "?":
                cells.append(None)
            elif isinstance(value, int | float) and not isinstance(value, bool):
                cells.append(float(value))
            else:
                raise TransitionMatrixError(
                    i, f'row {i + 1} has entry {value!r}; expected a number or "?"'
                )
        parsed.append(tuple(cells))
    return tuple(parsed)


def is_stochastic(matrix: NDArray[np.float64], tol: float = 1e-9) -> bool:
    """True when every entry is in [0, 1] and every row sums to 1."""
    return bool(
        np.all(matrix >= -tol)
        and np.all(matrix <= 1 + tol)
        and np.allclose(matrix.sum(axis=1), 1.0, atol=1e-6)
    )


def stationary_distribution(matrix: NDArray[np.float64]) -> NDArray[np.float64]:
    """Left eigenvector of ``matrix`` for eigenvalue 1, normalised to sum to 1."""
    w, v = np.linalg.eig(matrix.T)
    k = int(np.argmin(np.abs(w - 1.0)))
    pi = np.real(v[:, k])
    return np.asarray(np.abs(pi) / np.abs(pi).sum(), dtype=float)
