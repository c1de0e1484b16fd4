"""The age process of the commands the actuator applies, derived exactly from a link model.

Command packets are stamped with the sample they are first meant for; packet ``s`` takes
delay mode ``d(s)`` (a Markov chain over packets) and arrives with probability ``b``. It is
usable from sample ``s + d(s)``. At sample ``t`` the actuator uses the newest usable packet;
its age is ``a(t) = t - s``, and ``a = n_ages`` stands for "older than the table" (hold).

The age alone is not Markov: packets still in flight matter. The exact chain's state is
``(d of the newest packet sent, age, packets in flight newer than the one in use)``; this
module enumerates its reachable states and transition matrix for one completion of the
delay matrix, and aggregates it to the ages (the design model's mode chain).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from gcs.model.markov import PartialTransitionMatrix, stationary_distribution

# (delay mode of newest sent packet, age (n_ages = hold), in-flight packets as
# (age of the packet now, samples until usable))
State = tuple[int, int, tuple[tuple[int, int], ...]]


@dataclass(frozen=True)
class AgeChain:
    """Exact chain of the applied-command age, with the age of each state."""

    states: tuple[State, ...]
    transition: sp.csr_matrix
    ages: NDArray[np.int64]
    n_ages: int

    @property
    def size(self) -> int:
        return len(self.states)

    def stationary(self) -> NDArray[np.float64]:
        return _stationary_sparse(self.transition)

    def aggregated(self) -> NDArray[np.float64]:
        """Transition matrix over ages ``0..n_ages`` (last = hold), weighted by stationarity.

        ``P[i, j] = Pr(a(t+1) = j | a(t) = i)`` in steady state. Rows of ages that never occur
        are left as a self-loop.
        """
        pi = self.stationary()
        m = self.n_ages + 1
        agg = np.zeros((m, m))
        t = self.transition.tocoo()
        np.add.at(agg, (self.ages[t.row], self.ages[t.col]), pi[t.row] * t.data)
        for i in range(m):
            total = agg[i].sum()
            if total > 1e-15:
                agg[i] /= total
            else:
                agg[i] = 0.0
                agg[i, i] = 1.0
        return agg

    def age_distribution(self) -> NDArray[np.float64]:
        pi = self.stationary()
        out = np.zeros(self.n_ages + 1)
        np.add.at(out, self.ages, pi)
        return out


def _stationary_sparse(p: sp.csr_matrix) -> NDArray[np.float64]:
    n = p.shape[0]
    if n <= 2000:
        return stationary_distribution(p.toarray())
    x = np.full(n, 1.0 / n)
    for _ in range(20000):
        y = p.T @ x
        if np.abs(y - x).sum() < 1e-13:
            break
        x = y
    return np.asarray(x / x.sum())


def build_age_chain(delay_matrix: NDArray[np.float64], arrival: float, n_ages: int) -> AgeChain:
    """Enumerate the exact age chain for one (complete) delay transition matrix.

    Parameters
    ----------
    delay_matrix
        Row-stochastic matrix over delay modes ``0..tau_max`` (one completion).
    arrival
        Probability that a packet is delivered.
    n_ages
        Rows in a command packet's table; ages ``>= n_ages`` are the hold mode.
    """
    p = np.asarray(delay_matrix, dtype=float)
    tau_max = p.shape[0] - 1
    hold = n_ages
    start: State = (0, hold, ())
    index: dict[State, int] = {start: 0}
    states: list[State] = [start]
    rows: list[int] = []
    cols: list[int] = []
    vals: list[float] = []
    queue = [start]
    while queue:
        state = queue.pop()
        i = index[state]
        for nxt, prob in _successors(state, p, arrival, hold, tau_max):
            if prob <= 0.0:
                continue
            j = index.get(nxt)
            if j is None:
                j = len(states)
                index[nxt] = j
                states.append(nxt)
                queue.append(nxt)
            rows.append(i)
            cols.append(j)
            vals.append(prob)
    n = len(states)
    mat = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    mat.sum_duplicates()
    ages = np.array([s[1] for s in states], dtype=np.int64)
    return AgeChain(tuple(states), mat, ages, n_ages)


def _successors(
    state: State, p: NDArray[np.float64], arrival: float, hold: int, tau_max: int
) -> Iterable[tuple[State, float]]:
    d_prev, age, flight = state
    for d in range(tau_max + 1):
        pd = p[d_prev, d]
        if pd == 0.0:
            continue
        for delivered, pb in ((True, arrival), (False, 1.0 - arrival)):
            if pb == 0.0:
                continue
            # One sample on: every age grows by one; the new packet (age 0 at the next sample).
            new_age = min(age + 1, hold)
            moved = [(a + 1, wait - 1) for a, wait in flight]
            if delivered:
                moved.append((0, d))
            usable = [a for a, wait in moved if wait <= 0]
            if usable:
                new_age = min(new_age, min(usable))
            # Keep only packets still in flight that are newer than the one in use.
            kept = tuple(sorted((a, w) for a, w in moved if w > 0 and a < new_age))
            yield (d, new_age, kept), pd * pb


@dataclass(frozen=True)
class PolytopeAgeChain:
    """The exact age chain for a whole set of links: every delay-mode chain of a partly
    known matrix (its rows anywhere in their polytopes) and every arrival in
    ``[arrival_min, 1]``.

    The states are those reachable when every transition the set allows has positive
    probability. The transition out of a state depends on one row of the delay matrix (the
    row of its newest packet's mode) and on the arrival, affinely in each; ``rows[s]`` holds
    its successor distribution at every vertex of that row's polytope and both ends of the
    arrival range. A condition affine in the transition probabilities that holds at all of
    them holds for every link of the set, and for links whose delay law and arrival change
    from one packet to the next within the set.
    """

    states: tuple[State, ...]
    ages: NDArray[np.int64]
    n_ages: int
    #: per state: the distinct successor distributions, each ((next state, prob), ...)
    rows: tuple[tuple[tuple[tuple[int, float], ...], ...], ...]

    @property
    def size(self) -> int:
        return len(self.states)

    def lumped(self) -> tuple[PolytopeAgeChain, NDArray[np.int64]]:
        """The chain over classes of states that no condition on ages can tell apart, and the
        class of each state.

        The coarsest partition of the states by age such that the members of a class have
        the same successor laws once those are summed over the classes (a forward
        bisimulation, found by refining the partition by age until it is stable). A
        Lyapunov matrix per class is a Lyapunov matrix per state that is constant on
        classes, and its conditions are the same for every member, so a certificate on the
        lumped chain is one on this chain. Each class keeps its first member's state.
        """
        classes = self.ages.copy()
        while True:
            keys: dict[tuple[int, tuple[tuple[tuple[int, float], ...], ...]], int] = {}
            refined = np.array(
                [
                    keys.setdefault((int(classes[s]), _class_laws(rows, classes)), len(keys))
                    for s, rows in enumerate(self.rows)
                ],
                dtype=np.int64,
            )
            stable = len(keys) == len(np.unique(classes))
            classes = refined
            if stable:
                break
        first = [int(np.flatnonzero(classes == c)[0]) for c in range(len(keys))]
        lumped = PolytopeAgeChain(
            states=tuple(self.states[s] for s in first),
            ages=self.ages[first],
            n_ages=self.n_ages,
            rows=tuple(_class_laws(self.rows[s], classes) for s in first),
        )
        return lumped, classes


def _class_laws(
    rows: tuple[tuple[tuple[int, float], ...], ...], classes: NDArray[np.int64]
) -> tuple[tuple[tuple[int, float], ...], ...]:
    """The distinct successor laws of one state summed over classes, in a canonical order;
    probabilities are rounded to 12 digits so that sums in another order still match."""
    laws = set()
    for law in rows:
        summed: dict[int, float] = {}
        for j, q in law:
            c = int(classes[j])
            summed[c] = summed.get(c, 0.0) + q
        laws.add(tuple(sorted((c, round(q, 12)) for c, q in summed.items())))
    return tuple(sorted(laws))


def build_polytope_chain(
    chains: PartialTransitionMatrix, arrival_min: float, n_ages: int
) -> PolytopeAgeChain:
    """:class:`PolytopeAgeChain` of a set of links (see there)."""
    n = chains.size
    tau_max = n - 1
    hold = n_ages
    # every transition of the set with positive probability: the mean of the row vertices
    # puts mass on every delay a row allows, and the lowest arrival keeps both fates (only
    # delivery when it is 1)
    inner = chains.uniform_completion()
    everything = build_age_chain(inner, arrival_min, n_ages)
    states = everything.states
    index = {s: i for i, s in enumerate(states)}
    arrivals = sorted({arrival_min, 1.0})
    vertices = [chains.row_vertices(d) for d in range(n)]
    rows: list[tuple[tuple[tuple[int, float], ...], ...]] = []
    for state in states:
        d_prev = state[0]
        found: list[tuple[tuple[int, float], ...]] = []
        for row in vertices[d_prev]:
            p = inner.copy()
            p[d_prev] = row
            for arrival in arrivals:
                succ: dict[int, float] = {}
                for nxt, prob in _successors(state, p, arrival, hold, tau_max):
                    if prob > 0.0:
                        j = index[nxt]
                        succ[j] = succ.get(j, 0.0) + prob
                dist = tuple(sorted(succ.items()))
                if dist not in found:
                    found.append(dist)
        rows.append(tuple(found))
    ages = np.array([s[1] for s in states], dtype=np.int64)
    return PolytopeAgeChain(states, ages, n_ages, tuple(rows))
