"""The certificate of a gain schedule over a whole set of links (the exact age chain of
:class:`gcs.model.agechain.PolytopeAgeChain`).

For the design model (:mod:`gcs.design.jumpmodel`) in closed loop, ``z+ = M_a(theta) z`` in
age mode ``a``, find one ``P_s >= I`` per state ``s`` of the exact age chain with

    sum_j q(j) M_a(s)^T P_j M_a(s) - P_s <= -margin I

for every successor distribution ``q`` the set allows out of ``s`` (each vertex of its
delay row's polytope, at both ends of the arrival range) and every vertex ``theta`` of the
net actuator gain box. The left side is affine in ``q`` and in ``theta`` (the sector of the
actuator's nonlinearity enters as a gain that may vary in time inside the box), so the
inequality then holds for every link of the set and every gain in the box, also when they
change from one sample to the next: ``V = z^T P_s z`` falls in expectation at every step
whatever the link does within the set, which is mean-square stability (Costa, Fragoso &
Marques 2005, ch. 3; the polytopic transition form follows Zhang & Boukas 2009 for partly
unknown rates).

A Lyapunov matrix per exact state, not per age: from "hold" the next ages depend on the
packets still in flight, and only the exact state knows them. (A certificate with ``P`` by
age alone cannot exist for an unstable plant: the set allows a deterministic hold step.)
Coordinates are scaled by the nominal LQR Riccati matrix, as for the synthesis.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from gcs.design.jumpmodel import DesignModel
from gcs.design.synthesis import CertificateResult, Weights, scaling, solve
from gcs.model.agechain import PolytopeAgeChain

Matrix = NDArray[np.float64]


def certify_links(
    model: DesignModel,
    gains: Sequence[Matrix],
    chain: PolytopeAgeChain,
    theta_vertices: Sequence[NDArray[np.float64]],
    weights: Weights,
    margin: float = 1e-4,
) -> CertificateResult:
    """Analysis LMI in ``P_s`` for fixed gains over every link of a set (module docstring)."""
    nz = model.n_z
    center = np.mean(np.stack(theta_vertices), axis=0)
    t_mat = scaling(model, center, weights)
    t_inv = np.linalg.inv(t_mat)
    ps = [cp.Variable((nz, nz), symmetric=True) for _ in range(chain.size)]
    constraints = [p >> np.eye(nz) for p in ps]
    loops = {
        (a, i): t_inv @ model.closed_loop(a, list(gains), theta) @ t_mat
        for a in range(model.n_modes)
        for i, theta in enumerate(theta_vertices)
    }
    n_lmis = 0
    bound = -margin * np.eye(nz)
    for s, rows in enumerate(chain.rows):
        age = int(chain.ages[s])
        for i in range(len(theta_vertices)):
            m = loops[(age, i)]
            for row in rows:
                expected = sum(q * ps[j] for j, q in row)
                lhs = m.T @ expected @ m - ps[s]
                constraints.append((lhs + lhs.T) / 2 << bound)
                n_lmis += 1
    problem = cp.Problem(cp.Minimize(0), constraints)
    start = time.perf_counter()
    status = solve(problem)
    elapsed = time.perf_counter() - start
    feasible = status == "optimal"
    if status == "optimal_inaccurate" and all(p.value is not None for p in ps):
        found = [t_inv.T @ p.value @ t_inv for p in ps]
        feasible = holds(model, gains, chain, theta_vertices, found)
    return CertificateResult(feasible, status, elapsed, n_lmis, margin)


def holds(
    model: DesignModel,
    gains: Sequence[Matrix],
    chain: PolytopeAgeChain,
    theta_vertices: Sequence[NDArray[np.float64]],
    ps: Sequence[Matrix],
) -> bool:
    """Whether given Lyapunov matrices (original coordinates) satisfy every condition, to
    check a solver's 'inaccurate' answer."""
    if any(np.min(np.linalg.eigvalsh((p + p.T) / 2)) <= 0 for p in ps):
        return False
    for s, rows in enumerate(chain.rows):
        age = int(chain.ages[s])
        for theta in theta_vertices:
            m = model.closed_loop(age, list(gains), theta)
            for row in rows:
                expected = sum(q * ps[j] for j, q in row)
                lhs = m.T @ expected @ m - ps[s]
                if np.max(np.linalg.eigvalsh((lhs + lhs.T) / 2)) >= 0:
                    return False
    return True
