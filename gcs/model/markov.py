"""Transition matrices with partly unknown entries, as in the paper's eq. (8), and entries
known only to lie in an interval.

An entry is a number (known), ``None`` (unknown: anything the row's mass allows) or an
interval ``(lo, hi)``. The completions of a row are the probability vectors within those
bounds: a polytope. With points and unknowns only it is a simplex whose vertices put all
the remaining mass on one unknown entry; with intervals its vertices have every entry but
one at a bound. A design that holds at every vertex of every row holds for every completion
(the conditions are affine in each row of probabilities). The matrix with every entry
unknown is every Markov chain on its modes (:func:`any_chain`).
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


#: One entry: a known probability, None (unknown) or an interval ``(lo, hi)``.
Entry = float | tuple[float, float] | None


def entry_bounds(value: Entry) -> tuple[float, float]:
    """The interval an entry allows."""
    if value is None:
        return 0.0, 1.0
    if isinstance(value, tuple):
        return value
    return value, value


def entry_text(value: Entry) -> str:
    """An entry as people read it: ``0.30``, ``?``, ``0.20-0.50``."""
    if value is None:
        return "?"
    if isinstance(value, tuple):
        return f"{value[0]:.2f}-{value[1]:.2f}"
    return f"{value:.2f}"


@dataclass(frozen=True)
class PartialTransitionMatrix:
    """Square matrix of probabilities; ``None`` marks an unknown entry, ``(lo, hi)`` an
    entry known to lie in that interval."""

    entries: tuple[tuple[Entry, ...], ...]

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
                lo, hi = entry_bounds(value)
                if not (0.0 <= lo <= hi <= 1.0):
                    shown = f"[{lo:g}, {hi:g}]" if isinstance(value, tuple) else f"{lo:g}"
                    raise TransitionMatrixError(
                        i, f"row {i + 1} has probability {shown} outside [0, 1]"
                    )
            if not any(isinstance(v, tuple) for v in row):
                known = self.known_sum(i)
                n_unknown = sum(v is None for v in row)
                if known > 1.0 + ROW_SUM_TOLERANCE:
                    raise TransitionMatrixError(
                        i, f"row {i + 1} known entries sum to {known:g} > 1"
                    )
                if n_unknown == 0 and abs(known - 1.0) > 1e-6:
                    raise TransitionMatrixError(
                        i, f"row {i + 1} sums to {known:g}, not 1, and has no unknown entry"
                    )
                continue
            low = sum(entry_bounds(v)[0] for v in row)
            high = sum(entry_bounds(v)[1] for v in row)
            if low > 1.0 + ROW_SUM_TOLERANCE:
                raise TransitionMatrixError(i, f"row {i + 1} lower bounds sum to {low:g} > 1")
            if high < 1.0 - ROW_SUM_TOLERANCE:
                raise TransitionMatrixError(i, f"row {i + 1} upper bounds sum to {high:g} < 1")

    @property
    def size(self) -> int:
        return len(self.entries)

    @property
    def any_chain(self) -> bool:
        """Every entry unknown: every Markov chain on the modes."""
        return all(v is None for row in self.entries for v in row)

    def bounds(self, row: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Lower and upper bounds of every entry of a row."""
        pairs = [entry_bounds(v) for v in self.entries[row]]
        return np.array([a for a, _ in pairs]), np.array([b for _, b in pairs])

    def known_sum(self, row: int) -> float:
        """Mass of the known entries (the lower bounds of intervals count as known)."""
        return float(sum(entry_bounds(v)[0] for v in self.entries[row] if v is not None))

    def unknown_columns(self, row: int) -> tuple[int, ...]:
        return tuple(j for j, v in enumerate(self.entries[row]) if v is None)

    def remaining_mass(self, row: int) -> float:
        return max(0.0, 1.0 - self.known_sum(row))

    def row_vertices(self, row: int) -> list[NDArray[np.float64]]:
        """Extreme completions of one row (see the module docstring)."""
        if any(isinstance(v, tuple) for v in self.entries[row]):
            return _capped_simplex_vertices(*self.bounds(row))
        base = np.array([entry_bounds(v)[0] if v is not None else 0.0 for v in self.entries[row]])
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
        """A completion drawn at random: each row's remaining mass split by a flat Dirichlet
        (a row with intervals: a flat Dirichlet mixture of its vertices)."""
        out = np.zeros((self.size, self.size))
        for i, row in enumerate(self.entries):
            if any(isinstance(v, tuple) for v in row):
                corners = np.vstack(self.row_vertices(i))
                out[i] = rng.dirichlet(np.ones(len(corners))) @ corners
                continue
            out[i] = [0.0 if v is None else entry_bounds(v)[0] for v in row]
            unknown = self.unknown_columns(i)
            if unknown:
                share = rng.dirichlet(np.ones(len(unknown)))
                out[i, list(unknown)] = share * self.remaining_mass(i)
        return out


def any_chain(n_modes: int) -> PartialTransitionMatrix:
    """Every Markov chain on ``n_modes`` modes: the matrix with every entry unknown."""
    return PartialTransitionMatrix(tuple((None,) * n_modes for _ in range(n_modes)))


def _capped_simplex_vertices(
    lo: NDArray[np.float64], hi: NDArray[np.float64]
) -> list[NDArray[np.float64]]:
    """Vertices of ``{p : lo <= p <= hi, sum p = 1}``: every entry but one at a bound, the
    one left over taking the rest if its bounds allow it."""
    n = len(lo)
    out: list[NDArray[np.float64]] = []
    for free in range(n):
        others = [j for j in range(n) if j != free]
        for corner in itertools.product(*[(lo[j], hi[j]) for j in others]):
            p = np.zeros(n)
            p[others] = corner
            rest = 1.0 - float(np.sum(corner))
            if lo[free] - ROW_SUM_TOLERANCE <= rest <= hi[free] + ROW_SUM_TOLERANCE:
                p[free] = min(max(rest, lo[free]), hi[free])
                if not any(np.allclose(p, q, atol=1e-12) for q in out):
                    out.append(p)
    return sorted(out, key=lambda v: tuple(-v))


def _cell(i: int, value: object) -> Entry:
    if value == "?":
        return None
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if (
        isinstance(value, list | tuple)
        and len(value) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        return (float(value[0]), float(value[1]))
    raise TransitionMatrixError(
        i, f'row {i + 1} has entry {value!r}; expected a number, "?" or [lo, hi]'
    )


def parse_entries(rows: Sequence[Sequence[object]]) -> tuple[tuple[Entry, ...], ...]:
    """Convert rows of numbers, ``"?"`` markers and ``[lo, hi]`` intervals into entries."""
    return tuple(tuple(_cell(i, value) for value in row) for i, row in enumerate(rows))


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
