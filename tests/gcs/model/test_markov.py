"""Partly known transition matrices: validation, vertices, completions (properties)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.markov import (
    PartialTransitionMatrix,
    TransitionMatrixError,
    any_chain,
    is_stochastic,
    parse_entries,
)


@st.composite
def partial_matrices(draw: st.DrawFn) -> PartialTransitionMatrix:
    n = draw(st.integers(1, 5))
    rows = []
    for _ in range(n):
        weights = draw(st.lists(st.floats(0.01, 1.0), min_size=n, max_size=n))
        row = list(np.array(weights) / sum(weights))
        unknown = draw(st.lists(st.booleans(), min_size=n, max_size=n))
        rows.append(tuple(None if u else float(v) for u, v in zip(unknown, row, strict=True)))
    return PartialTransitionMatrix(tuple(rows))


@settings(max_examples=80, deadline=None)
@given(m=partial_matrices(), seed=st.integers(0, 2**32 - 1))
def test_every_completion_and_vertex_is_stochastic_and_keeps_known_entries(
    m: PartialTransitionMatrix, seed: int
) -> None:
    drawn = m.draw_completion(np.random.default_rng(seed))
    assert is_stochastic(drawn)
    assert is_stochastic(m.uniform_completion())
    for vertex in list(m.vertices())[:16]:
        assert is_stochastic(vertex)
        for i, row in enumerate(m.entries):
            for j, v in enumerate(row):
                if v is not None:
                    assert vertex[i, j] == pytest.approx(v)
                    assert drawn[i, j] == pytest.approx(v)


@settings(max_examples=50, deadline=None)
@given(m=partial_matrices(), seed=st.integers(0, 2**32 - 1))
def test_a_completion_is_a_convex_combination_of_row_vertices(
    m: PartialTransitionMatrix, seed: int
) -> None:
    drawn = m.draw_completion(np.random.default_rng(seed))
    for i in range(m.size):
        verts = np.vstack(m.row_vertices(i))
        weights, *_ = np.linalg.lstsq(verts.T, drawn[i], rcond=None)
        assert np.allclose(verts.T @ weights, drawn[i], atol=1e-8)
        assert weights.sum() == pytest.approx(1.0, abs=1e-6)


def test_row_over_one_names_row_and_sum() -> None:
    with pytest.raises(TransitionMatrixError, match=r"row 2 known entries sum to 1.6 > 1"):
        PartialTransitionMatrix(parse_entries([[0.3, 0.7, 0.0], ["?", 0.8, 0.8], [0.2, 0.3, 0.5]]))


def test_full_row_not_summing_to_one_has_no_completion() -> None:
    with pytest.raises(TransitionMatrixError, match="no unknown entry"):
        PartialTransitionMatrix(((0.5, 0.4), (0.5, 0.5)))


def test_bad_entry_type() -> None:
    with pytest.raises(TransitionMatrixError, match="expected a number"):
        parse_entries([[0.5, "x"]])


def test_vertex_count_is_product_of_unknowns() -> None:
    m = PartialTransitionMatrix(
        parse_entries(
            [[0.3, 0.4, "?", 0.3], ["?", 0.4, 0.4, "?"], [0.2, 0.6, "?", 0.1], [0.1, "?", 0.5, "?"]]
        )
    )
    assert m.n_vertices() == 4
    assert len(list(m.vertices())) == 4


@st.composite
def interval_rows(draw: st.DrawFn) -> tuple[float | tuple[float, float] | None, ...]:
    """A row of intervals, numbers and unknowns around a random distribution, so that it
    always has a completion."""
    n = draw(st.integers(2, 4))
    weights = np.array(draw(st.lists(st.floats(0.01, 1.0), min_size=n, max_size=n)))
    p = weights / weights.sum()
    row: list[float | tuple[float, float] | None] = []
    for v in p:
        kind = draw(st.sampled_from(("interval", "unknown", "interval")))
        if kind == "unknown":
            row.append(None)
        else:
            lo = float(v) * draw(st.floats(0.0, 1.0))
            hi = float(v) + (1.0 - float(v)) * draw(st.floats(0.0, 1.0))
            row.append((lo, hi))
    return tuple(row)


@settings(max_examples=80, deadline=None)
@given(row=interval_rows())
def test_interval_row_vertices_are_distributions_within_the_bounds(
    row: tuple[float | tuple[float, float] | None, ...],
) -> None:
    n = len(row)
    m = PartialTransitionMatrix(tuple(row if i == 0 else (None,) * n for i in range(n)))
    lo, hi = m.bounds(0)
    vertices = m.row_vertices(0)
    assert vertices
    for v in vertices:
        assert v.sum() == pytest.approx(1.0, abs=1e-9)
        assert np.all(v >= lo - 1e-9) and np.all(v <= hi + 1e-9)


def test_every_chain_has_the_unit_rows_as_vertices() -> None:
    m = any_chain(3)
    assert m.any_chain
    for i in range(3):
        assert sorted(map(tuple, m.row_vertices(i))) == sorted(map(tuple, np.eye(3)))


def test_interval_vertices_of_a_known_row() -> None:
    m = PartialTransitionMatrix(parse_entries([[[0.2, 0.5], "?", 0.3], ["?"] * 3, ["?"] * 3]))
    found = sorted(tuple(round(x, 12) for x in v) for v in m.row_vertices(0))
    assert found == [(0.2, 0.5, 0.3), (0.5, 0.2, 0.3)]


def test_intervals_that_cannot_sum_to_one_name_the_row() -> None:
    with pytest.raises(TransitionMatrixError, match=r"row 1 lower bounds sum to 1.2 > 1"):
        PartialTransitionMatrix(parse_entries([[[0.6, 0.9], [0.6, 1.0]], ["?", "?"]]))
    with pytest.raises(TransitionMatrixError, match=r"row 2 upper bounds sum to 0.5 < 1"):
        PartialTransitionMatrix(parse_entries([["?", "?"], [[0.1, 0.2], [0.2, 0.3]]]))
    with pytest.raises(TransitionMatrixError, match=r"row 1 has probability \[0.5, 0.4\]"):
        PartialTransitionMatrix(parse_entries([[[0.5, 0.4], "?"], ["?", "?"]]))
