"""The second-moment test against cases with known answers and against Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.verify.mss import moment_radius, reduced_chains, second_moment_radius


def test_scalar_bernoulli_has_closed_form() -> None:
    a0, a1, w = 1.2, 0.5, 0.3
    mats = [[np.array([[a0]]), np.array([[a1]])]]
    r = second_moment_radius(mats, np.array([w, 1 - w]), np.eye(1), np.array([0]))
    assert r == pytest.approx(w * a0**2 + (1 - w) * a1**2)


def test_scalar_markov_jump_is_radius_of_weighted_transition() -> None:
    a = np.array([1.1, 0.6])
    p = np.array([[0.7, 0.3], [0.4, 0.6]])
    mats = [[np.array([[a[0]]])], [np.array([[a[1]]])]]
    r = second_moment_radius(mats, np.array([1.0]), p, np.array([0, 1]))
    expected = np.max(np.abs(np.linalg.eigvals(p.T @ np.diag(a**2))))
    assert r == pytest.approx(expected)


def _dense_radius(mats: list[list[np.ndarray]], w: np.ndarray, p: np.ndarray) -> float:
    """The operator written out with Kronecker products (the definition, for checking)."""
    states, n = len(mats), mats[0][0].shape[0]
    big = np.zeros((states * n * n, states * n * n))
    for s in range(states):
        k = sum(w[g] * np.kron(mats[s][g], mats[s][g]) for g in range(len(w)))
        for t in range(states):
            big[t * n * n : (t + 1) * n * n, s * n * n : (s + 1) * n * n] = p[s, t] * k
    return float(np.max(np.abs(np.linalg.eigvals(big))))


@pytest.mark.parametrize("seed", range(6))
def test_arnoldi_agrees_with_the_dense_operator_to_1e_6(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, states = 8, 5  # 320 entries: small enough to write out, solved iteratively here
    mats = [
        [0.3 * rng.standard_normal((n, n)) + 0.6 * np.eye(n) for _ in range(2)]
        for _ in range(states)
    ]
    p = rng.dirichlet(np.ones(states), size=states)
    w = np.array([0.4, 0.6])
    r = moment_radius(mats, w, p, np.arange(states), dense_limit=0)
    assert r.applications > 0 and r.vector is not None
    assert r.value == pytest.approx(_dense_radius(mats, w, p), rel=1e-6)


def _shift_like(rng: np.random.Generator, n: int, copies: int) -> np.ndarray:
    """A random matrix whose last ``copies`` rows each copy one entry, scaled (the shape of
    the ground station's loop: shift registers and stored rows)."""
    m = 0.3 * rng.standard_normal((n, n)) + 0.6 * np.eye(n)
    for i in range(n - copies, n):
        m[i] = 0.0
        m[i, rng.integers(n)] = rng.choice([1.0, -0.7, 0.9])
    return m


@pytest.mark.parametrize("seed", range(4))
def test_rows_that_copy_an_entry_give_the_same_operator(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    n, states = 8, 4
    # the copying rows differ between modes: only those copying in every mode are taken
    mats = [[_shift_like(rng, n, copies=3 + s % 2) for _ in range(2)] for s in range(states)]
    p = rng.dirichlet(np.ones(states), size=states)
    w = np.array([0.3, 0.7])
    expected = _dense_radius(mats, w, p)
    assert moment_radius(mats, w, p, np.arange(states)).value == pytest.approx(expected, rel=1e-9)
    iterative = moment_radius(mats, w, p, np.arange(states), dense_limit=0)
    assert iterative.value == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("seed", range(4))
def test_a_chain_that_is_one_cycle_is_taken_once_around(seed: int) -> None:
    """A repeating pattern: the radius is the L-th root of the map once around the cycle
    (in one basis for every mode), equal to the operator's written out."""
    rng = np.random.default_rng(seed)
    n, states = 5, 4
    mats = [[_shift_like(rng, n, copies=2) for _ in range(2)] for _ in range(states)]
    order = rng.permutation(states)
    p = np.zeros((states, states))
    for a, b in zip(order, np.roll(order, -1), strict=True):
        p[a, b] = 1.0
    w = np.array([0.3, 0.7])
    scale = np.sqrt(0.9 / _dense_radius(mats, w, p))  # clear of the cone bound's band
    mats = [[scale * m for m in pair] for pair in mats]
    exact = _dense_radius(mats, w, p)
    arnoldi = moment_radius(mats, w, p, np.arange(states), dense_limit=0)
    dense = moment_radius(mats, w, p, np.arange(states))
    assert arnoldi.vector is not None and arnoldi.vector.shape == (n * (n + 1) // 2,)
    assert not arnoldi.bound
    assert arnoldi.value == pytest.approx(exact, rel=1e-6)
    assert dense.value == pytest.approx(exact, rel=1e-9)


def test_a_neighbour_s_vector_starts_the_next_case() -> None:
    rng = np.random.default_rng(11)
    n, states = 8, 5
    base = [[0.3 * rng.standard_normal((n, n)) + 0.6 * np.eye(n)] for _ in range(states)]
    near = [[m[0] + 0.01 * rng.standard_normal((n, n))] for m in base]
    p = rng.dirichlet(np.ones(states), size=states)
    w = np.array([1.0])
    first = moment_radius(base, w, p, np.arange(states), dense_limit=0)
    cold = moment_radius(near, w, p, np.arange(states), dense_limit=0)
    warm = moment_radius(near, w, p, np.arange(states), start=first.vector, dense_limit=0)
    assert warm.value == pytest.approx(cold.value, rel=1e-6)
    assert warm.applications < cold.applications


@settings(derandomize=True, max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 7))
def test_the_exact_reduction_keeps_the_radius(seed: int, states: int) -> None:
    """Lumping and splitting into classes change the chain, never the radius: a chain with
    copies of its states (same mode, same rows into the copies) and a transient state."""
    rng = np.random.default_rng(seed)
    n = 3
    modes = rng.integers(0, 2, size=states)
    mats = [[0.5 * rng.standard_normal((n, n)) + 0.5 * np.eye(n)] for _ in range(2)]
    p = rng.dirichlet(np.ones(states), size=states)
    # double every state: each copy sends half of its row's mass to each copy
    doubled = np.kron(p, np.full((2, 2), 0.5))
    big = np.zeros((2 * states + 1, 2 * states + 1))
    big[1:, 1:] = doubled
    big[0, 1:] = 1.0 / (2 * states)  # a transient entry state, never returned to
    big_modes = np.concatenate([[0], np.repeat(modes, 2)])
    chains = reduced_chains(big, big_modes)
    # the copies lump back together and the transient state is dropped
    assert sum(c.size for c in chains) <= states
    w = np.array([1.0])
    expected = _dense_radius([mats[m] for m in modes], w, p)
    got = moment_radius(mats, w, big, big_modes, dense_limit=0).value
    assert got == pytest.approx(expected, rel=1e-6)


def test_second_moments_agree_with_monte_carlo() -> None:
    """E|x_k|^2 from the operator equals the sample mean over simulated jump paths."""
    rng = np.random.default_rng(7)
    mats = [
        [np.array([[0.9, 0.3], [-0.2, 0.8]]), np.array([[1.05, 0.0], [0.3, 0.7]])],
        [np.array([[0.6, -0.4], [0.1, 1.1]]), np.array([[0.95, 0.2], [0.0, 0.5]])],
    ]
    p = np.array([[0.8, 0.2], [0.5, 0.5]])
    w = np.array([0.3, 0.7])
    x0 = np.array([1.0, -0.5])
    steps, runs = 15, 40_000
    # operator: Q_s(k) = E[x x^T 1{s(k) = s}], start in state 0
    q = np.zeros((2, 2, 2))
    q[0] = np.outer(x0, x0)
    for _ in range(steps):
        nq = np.zeros_like(q)
        for s in range(2):
            acc = sum(w[g] * mats[s][g] @ q[s] @ mats[s][g].T for g in range(2))
            for t in range(2):
                nq[t] += p[s, t] * acc
        q = nq
    predicted = sum(np.trace(q[s]) for s in range(2))
    x = np.tile(x0, (runs, 1))
    s = np.zeros(runs, dtype=int)
    for _ in range(steps):
        g = (rng.random(runs) < w[1]).astype(int)
        new = np.empty_like(x)
        for si in range(2):
            for gi in range(2):
                idx = (s == si) & (g == gi)
                new[idx] = x[idx] @ mats[si][gi].T
        x = new
        s = np.where(rng.random(runs) < p[s, 1], 1, 0)
    empirical = float(np.mean(np.sum(x**2, axis=1)))
    assert empirical == pytest.approx(predicted, rel=0.05)


def test_sparse_transition_matrix_is_accepted() -> None:
    mats = [[np.array([[0.5]])], [np.array([[1.5]])]]
    r = second_moment_radius(
        mats, np.array([1.0]), sp.csr_matrix([[0.5, 0.5], [0.5, 0.5]]), np.array([0, 1])
    )
    assert r == pytest.approx(1.25)


@pytest.mark.parametrize("seed", range(3))
def test_the_cone_bounds_hold_the_radius_between_them(seed: int) -> None:
    from gcs.verify.mss import cone_bounds, second_moment_operator

    rng = np.random.default_rng(200 + seed)
    n, states = 6, 3
    mats = [[_shift_like(rng, n, copies=2) for _ in range(2)] for _ in range(states)]
    scale = 0.97 / np.sqrt(_dense_radius(mats, np.array([0.4, 0.6]), np.eye(states)))
    mats = [[scale * m for m in pair] for pair in mats]
    p = rng.dirichlet(np.ones(states), size=states)
    w = np.array([0.4, 0.6])
    exact = _dense_radius(mats, w, p)
    apply, _ = second_moment_operator(mats, w, p, np.arange(states))
    lower, upper = cone_bounds(apply, n, states)
    assert lower <= exact * (1 + 1e-9) and exact <= upper * (1 + 1e-9)
    assert upper <= exact * (1 + 1e-2)


def test_a_repeating_delay_pattern_gets_the_radius_the_cone_bound_allows() -> None:
    """On a C/A link whose delay alternates 2, 3, 2, ... the operator has its top
    eigenvalues on a circle. Unshifted Arnoldi returned 1.0017 here, above the upper bound
    that holds for any cone-preserving map; power iteration gives 0.9937."""
    from gcs.control.gains import GainSchedule
    from gcs.model.agechain import build_age_chain
    from gcs.model.scenario import load_scenario
    from gcs.verify.loopcheck import closed_loop_at
    from gcs.verify.mss import cone_bounds, second_moment_operator
    from tests.helpers import PROJECT_ROOT, designed_gains

    path = PROJECT_ROOT / "scenarios" / "device.toml"
    scenario = load_scenario(path)
    schedule = GainSchedule.load(designed_gains(path), fingerprint=scenario.fingerprint)
    delays = np.zeros((4, 4))
    for mode, after in ((0, 1), (1, 2), (2, 3), (3, 2)):
        delays[mode, after] = 1.0
    chain = build_age_chain(delays, 1.0, schedule.n_ages)
    (cycle,) = reduced_chains(chain.transition, chain.ages)
    assert cycle.size == 2
    box = schedule.certified.box
    loop = closed_loop_at(schedule, scenario, box.actuator_min, box.sensor_max)
    w = np.array([0.0, 1.0])
    got = moment_radius(loop.matrices, w, cycle.transition, cycle.modes)
    apply, _ = second_moment_operator(loop.matrices, w, cycle.transition, cycle.modes)
    upper = cone_bounds(apply, loop.matrices[0][0].shape[0], cycle.size, got.value)[1]
    assert not got.bound
    assert got.value <= upper * (1 + 1e-9)
    assert got.value == pytest.approx(upper, rel=3e-3)
    assert got.value < 0.997


def test_a_radius_near_1_is_the_cone_bound_and_says_so() -> None:
    rng = np.random.default_rng(7)
    n, states = 6, 3
    mats = [[_shift_like(rng, n, copies=2) for _ in range(2)] for _ in range(states)]
    p = rng.dirichlet(np.ones(states), size=states)
    w = np.array([0.4, 0.6])
    scale = np.sqrt(0.999 / _dense_radius(mats, w, p))
    mats = [[scale * m for m in pair] for pair in mats]
    exact = _dense_radius(mats, w, p)
    got = moment_radius(mats, w, p, np.arange(states), dense_limit=0)
    assert got.bound
    assert exact <= got.value * (1 + 1e-9) and got.value <= exact * (1 + 3e-3)
