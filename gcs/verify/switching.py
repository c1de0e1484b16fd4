"""Switching among gain schedules without losing mean-square stability: a dwell time.

Each schedule ``sigma`` of a bank, at each vertex ``v`` of the net gains it must hold for,
makes the full linear loop a Markov jump system ``xi(k+1) = M[a(k), g(k)] xi(k)`` (state of
:mod:`gcs.verify.closedloop`: the same vector for every schedule of one model). Its
second moments per chain state ``Q_s = E[xi xi^T 1{s(k) = s}]`` evolve by the operator
``T`` of :mod:`gcs.verify.mss`, whose adjoint is

    T*(W)_s = sum_g w_g M[a(s), g]^T (sum_s' P[s, s'] W_s') M[a(s), g].

For one common weight ``W = (W_s)`` (positive definite) take the energy
``V = sum_s tr(W_s Q_s)``; then ``n`` samples of one loop give ``V(k + n) <= gamma(n) V(k)``
with

    gamma_{sigma, v}(n) = max_s lambda_max(W_s^{-1/2} (T*^n W)_s W_s^{-1/2})

(duality: ``sum_s tr(W_s (T^n Q)_s) = sum_s tr((T*^n W)_s Q_s)``, and ``Q_s >= 0``). If
``gamma_{sigma, v}(tau) < 1`` for every schedule and vertex, a loop that changes schedule
only at multiples of ``tau`` samples, each time choosing from what it knows then, has
``E V(j tau) <= max gamma^j V(0)``: mean-square stable however it chooses (Costa, Fragoso &
Marques 2005, ch. 3, for the operator; the dwell-time argument is the usual one for
switched systems, e.g. Liberzon, *Switching in Systems and Control*, 2003, sec. 3.2, with
the common weight in place of a common Lyapunov function).

The weight is built from the loops themselves: ``W = sum_loops sum_{j < J} beta^{-j}
T*^j(I)``, normalised per loop, the finite-horizon Lyapunov matrices that make each loop
contract within a few samples; ``tau`` is the smallest dwell for which all contract.

Which chains it holds for: exactly the one it is run on, a Markov chain whose state is the
age mode (:meth:`gcs.model.agechain.AgeChain.aggregated`, the exact age chain lumped to
ages, as the designer's loop check uses), with the S/C arrival given, i.i.d. The argument
needs the mode process to be that Markov chain; it is not the design's certificate over the
whole link set (:mod:`gcs.design.robust`), and since ``gamma`` is a polynomial of degree
``tau`` in the transition probabilities, holding at some links does not make it hold
between them. ``gcs design --bank`` looks for one dwell that holds on the lumped chain of
every vertex completion of the scenario's C/A matrix at both ends of the certified S/C
arrival range, and ``gcs verify`` re-checks it there
(:func:`gcs.verify.campaign.bank_dwell`). Neither covers every link of the certified set:
there the dwell time is checked at those chains only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.control.gains import GainSchedule
from gcs.model.agechain import AgeChain, build_age_chain
from gcs.model.scenario import Scenario
from gcs.verify.closedloop import ClosedLoop

Matrix = NDArray[np.float64]
#: Longest dwell time looked for (samples).
MAX_DWELL = 2000
#: The dwell search checks the contraction at multiples of this many samples (each check
#: is an eigenvalue problem per loop and chain state; the dwell found is at most this much
#: longer than the shortest).
CHECK_EVERY = 10
#: Horizon of each loop's part of the weight, and the rate its terms are scaled by.
WEIGHT_HORIZON = 200
WEIGHT_RATE = 0.995


@dataclass(frozen=True)
class DwellResult:
    """The dwell time (None: none found up to ``max_samples``) and what it rests on."""

    dwell_samples: int | None
    gamma_max: float | None  #: the largest contraction over the loops at that dwell
    loops: int
    chain: str
    max_samples: int
    detail: str

    def as_dict(self) -> dict[str, Any]:
        return {
            "dwell_samples": self.dwell_samples,
            "gamma_max": self.gamma_max,
            "loops": self.loops,
            "chain": self.chain,
            "detail": self.detail,
            "method": "common weight from the loops' finite-horizon Lyapunov matrices; "
            "contraction of the second-moment energy over one dwell (gcs.verify.switching)",
        }


class _Adjoint:
    """``T*`` of one loop on the lumped chain (see the module docstring)."""

    def __init__(self, loop: ClosedLoop, transition: Matrix, weights: NDArray[np.float64]):
        self.p = np.asarray(transition, dtype=float)
        self.n_states = self.p.shape[0]
        self.scaled = [
            [np.sqrt(w) * np.asarray(loop.matrices[a][g]) for g, w in enumerate(weights) if w > 0]
            for a in range(len(loop.matrices))
        ]

    def __call__(self, w: NDArray[np.float64]) -> NDArray[np.float64]:
        # w: (n_states, dim, dim)
        mixed = np.einsum("st,tij->sij", self.p, w)
        out = np.empty_like(w)
        for s in range(self.n_states):
            acc = np.zeros_like(w[s])
            for m in self.scaled[s]:  # lumped: the chain's state is the age mode
                acc += m.T @ mixed[s] @ m
            out[s] = acc
        return out


def _lumped(chain: AgeChain) -> Matrix:
    return np.asarray(chain.aggregated(), dtype=float)


def common_weight(adjoints: Sequence[_Adjoint], dim: int) -> NDArray[np.float64]:
    """``sum_loops sum_{j < J} beta^{-j} T*^j(I)``, each loop's part scaled to unit trace."""
    n_states = adjoints[0].n_states
    total = np.zeros((n_states, dim, dim))
    for adj in adjoints:
        term = np.tile(np.eye(dim), (n_states, 1, 1))
        part = term.copy()
        for _ in range(1, WEIGHT_HORIZON):
            term = adj(term) / WEIGHT_RATE
            part += term
        total += part / np.trace(part, axis1=1, axis2=2).sum()
    return 0.5 * (total + np.transpose(total, (0, 2, 1)))


def _inverse_halves(w: NDArray[np.float64]) -> list[Matrix] | None:
    out = []
    for ws in w:
        vals, vecs = np.linalg.eigh(ws)
        if np.min(vals) <= 0:
            return None
        out.append(vecs @ np.diag(vals**-0.5) @ vecs.T)
    return out


def _gamma(iterate: NDArray[np.float64], inv_half: list[Matrix]) -> float:
    return max(
        float(np.max(np.linalg.eigvalsh(h @ iterate[s] @ h))) for s, h in enumerate(inv_half)
    )


def contraction_at(
    loops: Sequence[ClosedLoop], chain: AgeChain, sc_arrival: float, samples: int
) -> float:
    """The largest ``gamma(samples)`` over ``loops`` on ``chain``'s lumped ages, with the
    common weight built on that chain (inf: no positive weight)."""
    transition = _lumped(chain)
    weights = np.array([1.0 - sc_arrival, sc_arrival])
    adjoints = [_Adjoint(loop, transition, weights) for loop in loops]
    w = common_weight(adjoints, loops[0].layout.dim)
    inv_half = _inverse_halves(w)
    if inv_half is None:
        return float("inf")
    worst = 0.0
    for adj in adjoints:
        it = w.copy()
        for _ in range(samples):
            it = adj(it)
        worst = max(worst, _gamma(it, inv_half))
    return worst


@dataclass(frozen=True)
class DwellCase:
    """One chain the dwell time must hold on: a C/A link's age chain (lumped to ages) at
    one S/C arrival."""

    chain: AgeChain
    sc_arrival: float
    name: str


def dwell_cases(scenario: Scenario, fallback: GainSchedule) -> list[DwellCase]:
    """The chains a bank's dwell time must hold on: every vertex completion of the scenario's
    C/A matrix (distinct once lumped to ages), at both ends of the certified S/C arrival
    range."""
    sc_links, _ = fallback.certified.link_sets(scenario)
    ca = scenario.ca.settings
    chains: list[tuple[int, AgeChain]] = []
    seen: set[bytes] = set()
    for i, p in enumerate(ca.delay_modes.vertices()):
        chain = build_age_chain(p, ca.arrival, fallback.n_ages)
        key = np.round(_lumped(chain), 12).tobytes()
        if key not in seen:
            seen.add(key)
            chains.append((i, chain))
    return [
        DwellCase(chain, arrival, f"completion {i} at S/C arrival {arrival:g}")
        for i, chain in chains
        for arrival in sorted({sc_links.arrival_min, 1.0})
    ]


def dwell_certificate(
    loops_by_member: Sequence[Sequence[ClosedLoop]],
    cases: Sequence[DwellCase],
    max_samples: int = MAX_DWELL,
    check_every: int = CHECK_EVERY,
) -> DwellResult:
    """The smallest dwell ``tau`` (a multiple of ``check_every``) with every loop's
    ``gamma(tau) < 1`` on every case, each with its own common weight (module docstring:
    for those chains only)."""
    loops = [loop for member in loops_by_member for loop in member]
    dim = loops[0].layout.dim
    names = "; ".join(c.name for c in cases)
    runs = []
    for case in cases:
        transition = _lumped(case.chain)
        weights = np.array([1.0 - case.sc_arrival, case.sc_arrival])
        adjoints = [_Adjoint(loop, transition, weights) for loop in loops]
        w = common_weight(adjoints, dim)
        inv_half = _inverse_halves(w)
        if inv_half is None:
            return DwellResult(
                None, None, len(loops), names, max_samples, f"weight not positive on {case.name}"
            )
        runs.append((adjoints, inv_half, [w.copy() for _ in adjoints]))
    gamma_max = np.inf
    for n in range(1, max_samples + 1):
        for adjoints, _, iterates in runs:
            for i, adj in enumerate(adjoints):
                iterates[i] = adj(iterates[i])
        if n % check_every:
            continue
        gamma_max = max(_gamma(it, inv_half) for _, inv_half, iterates in runs for it in iterates)
        if gamma_max < 1.0:
            return DwellResult(
                n,
                gamma_max,
                len(loops),
                names,
                max_samples,
                f"energy contracts by {gamma_max:.4f} over {n} samples on all {len(loops)} "
                f"loops and {len(cases)} chains",
            )
    return DwellResult(
        None, None, len(loops), names, max_samples, f"gamma {gamma_max:.3f} at the limit"
    )
