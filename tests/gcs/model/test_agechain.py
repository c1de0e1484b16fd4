"""The exact age chain agrees with simulating the link model into the actuator."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.actuator import AgeSelector, ApplyMode
from gcs.model.agechain import build_age_chain, build_polytope_chain
from gcs.model.linkmodel import LinkConfig, LinkModel, LinkSettings
from gcs.model.markov import PartialTransitionMatrix, any_chain
from gcs.model.scenario import load_scenario
from tests.helpers import PROJECT_ROOT

ROOT = PROJECT_ROOT


def simulated_ages(delay: np.ndarray, arrival: float, n: int, seed: int) -> np.ndarray:
    """Ages the actuator applies when stamped packets cross the link model (4 rows)."""
    pm = PartialTransitionMatrix(tuple(tuple(float(v) for v in row) for row in delay))
    config = LinkConfig("ca", 0.01, LinkSettings(arrival, pm))
    model = LinkModel(config, seed)
    model._completions[id(pm)] = delay  # use exactly this completion
    selector = AgeSelector(1, 4, 10**9)
    pending: dict[int, list[int]] = {}
    ages = np.zeros(n, dtype=int)
    for t in range(n):
        for stamp in pending.pop(t, []):
            selector.receive(stamp, np.zeros((4, 1)))
        applied = selector.apply(t)
        ages[t] = applied.age if applied.mode is ApplyMode.FRESH else 4
        fate = model.decide(t * 0.01 + 0.003)  # the tick for t sends stamp t + 1
        if not fate.dropped:
            pending.setdefault(t + 1 + fate.mode, []).append(t + 1)
    return ages[100:]


def test_chain_rows_are_stochastic_and_age_distribution_matches_simulation() -> None:
    s = load_scenario(ROOT / "scenarios" / "paper.toml")
    delay = next(iter(s.ca.settings.delay_modes.vertices()))
    chain = build_age_chain(delay, 0.7, 4)
    assert np.allclose(np.asarray(chain.transition.sum(axis=1)).ravel(), 1.0)
    ages = simulated_ages(delay, 0.7, 60_000, seed=3)
    empirical = np.bincount(ages, minlength=5) / len(ages)
    assert np.allclose(empirical, chain.age_distribution(), atol=0.01)
    agg = chain.aggregated()
    counts = np.zeros((5, 5))
    np.add.at(counts, (ages[:-1], ages[1:]), 1)
    emp_p = counts / counts.sum(axis=1, keepdims=True)
    assert np.allclose(emp_p, agg, atol=0.03)


@settings(max_examples=15, deadline=None)
@given(arrival=st.floats(0.3, 1.0), p=st.floats(0.05, 0.95), q=st.floats(0.05, 0.95))
def test_age_never_jumps_by_more_than_one_upward(arrival: float, p: float, q: float) -> None:
    delay = np.array([[p, 1 - p], [1 - q, q]])
    chain = build_age_chain(delay, arrival, 4)
    t = chain.transition.tocoo()
    assert np.all(chain.ages[t.col] <= np.minimum(chain.ages[t.row] + 1, 4))
    assert chain.stationary().sum() == pytest.approx(1.0)


def test_polytope_chain_of_one_known_link_has_its_exact_rows() -> None:
    delay = np.array([[0.6, 0.4], [0.3, 0.7]])
    known = PartialTransitionMatrix(tuple(tuple(float(v) for v in row) for row in delay))
    exact = build_age_chain(delay, 0.8, 4)
    polytope = build_polytope_chain(known, 0.8, 4)
    assert polytope.states == exact.states
    dense = exact.transition.toarray()
    for s, laws in enumerate(polytope.rows):
        # one law at arrival 0.8, and the one at arrival 1 where that differs
        assert 1 <= len(laws) <= 2
        assert any(
            np.allclose([dense[s, j] for j, _ in law], [q for _, q in law])
            and sum(q for _, q in law) == pytest.approx(1.0)
            for law in laws
        )


def test_every_chain_within_three_samples_lumps_to_42_classes() -> None:
    chain = build_polytope_chain(any_chain(4), 0.7, 4)
    lumped, classes = chain.lumped()
    assert (chain.size, sum(len(r) for r in chain.rows)) == (113, 904)
    assert lumped.size == 42
    for s, laws in enumerate(chain.rows):
        c = int(classes[s])
        assert chain.ages[s] == lumped.ages[c]
        for law in laws:
            summed: dict[int, float] = {}
            for j, q in law:
                summed[int(classes[j])] = summed.get(int(classes[j]), 0.0) + q
            assert any(
                dict(other).keys() == summed.keys()
                and all(dict(other)[k] == pytest.approx(v, abs=1e-12) for k, v in summed.items())
                for other in lumped.rows[c]
            )
        assert sum(q for law in lumped.rows[c] for _, q in law) == pytest.approx(
            len(lumped.rows[c])
        )
