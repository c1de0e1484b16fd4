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

The conditions are posed on the lumped chain (:meth:`PolytopeAgeChain.lumped`: 113 exact
states make 42 classes for delays 0..3), which asks for the same ``P`` across a class and
is therefore a certificate for the exact chain too, and handed to Clarabel as a conic
program directly: thousands of 7x7 LMIs cost cvxpy more to compile than Clarabel to solve.
Whatever the solver says, the matrices it returns are checked against every condition of
the exact chain in the original coordinates (:func:`holds`) before the set is certified.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import clarabel
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from gcs.design.jumpmodel import DesignModel
from gcs.design.synthesis import CertificateResult, Weights, scaling
from gcs.model.agechain import PolytopeAgeChain

Matrix = NDArray[np.float64]

#: Clarabel's answers as cvxpy names them, the names the certificate records.
_STATUS = {
    "Solved": "optimal",
    "AlmostSolved": "optimal_inaccurate",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible_inaccurate",
}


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
    lumped, classes = chain.lumped()
    svec = _Svec(nz)
    congruences = [
        [
            svec.congruence(t_inv @ model.closed_loop(a, list(gains), theta) @ t_mat)
            for theta in theta_vertices
        ]
        for a in range(model.n_modes)
    ]
    program = _Program(svec, lumped.size)
    for c in range(lumped.size):
        program.add((), None, 1.0, minus=c)  # P_c >= I
    for c, laws in enumerate(lumped.rows):
        for congruence in congruences[int(lumped.ages[c])]:
            for law in laws:
                program.add(law, congruence, margin, minus=c)
    start = time.perf_counter()
    status, x = program.solve()
    elapsed = time.perf_counter() - start
    feasible = False
    if status in ("optimal", "optimal_inaccurate"):
        found = [t_inv.T @ p @ t_inv for p in svec.matrices(x, lumped.size)]
        feasible = holds(model, gains, chain, theta_vertices, [found[c] for c in classes])
    return CertificateResult(
        feasible, status, elapsed, program.n_cones - lumped.size, margin, lumped.size
    )


class _Svec:
    """Clarabel's packing of a symmetric ``n x n`` matrix: the upper triangle by columns,
    off-diagonal entries times sqrt(2) (the same order as numpy's lower triangle by rows).
    The unknowns of a symmetric matrix are its entries in that order, unscaled."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.rows, self.cols = np.tril_indices(n)
        self.size = len(self.rows)
        self.weight = np.where(self.rows == self.cols, 1.0, np.sqrt(2.0))
        self.identity = np.where(self.rows == self.cols, 1.0, 0.0)

    def congruence(self, m: Matrix) -> Matrix:
        """``G`` with ``svec(M^T X M) = G x`` for the unknowns ``x`` of a symmetric ``X``."""
        # outer[i, j] = M^T e_i e_j^T M; the unknown (i, j) stands for e_i e_j^T + e_j e_i^T
        outer = np.einsum("ia,jb->ijab", m, m)
        i, j = self.rows, self.cols
        basis = outer[i, j] + np.where((i != j)[:, None, None], outer[j, i], 0.0)
        packed: Matrix = (basis[:, i, j] * self.weight[None, :]).T
        return packed

    def matrices(self, x: NDArray[np.float64], count: int) -> list[Matrix]:
        out = []
        for c in range(count):
            p = np.zeros((self.n, self.n))
            p[self.rows, self.cols] = x[c * self.size : (c + 1) * self.size]
            p[self.cols, self.rows] = x[c * self.size : (c + 1) * self.size]
            out.append(p)
        return out


class _Program:
    """A feasibility problem in one symmetric matrix per class, conditions of the form
    ``M^T (sum_j q_j P_j) M - P_minus + offset I <= 0`` (``M`` given by its congruence, or
    none for ``M = I``), as Clarabel's ``A x + s = b``, ``s`` in a product of PSD cones."""

    def __init__(self, svec: _Svec, n_matrices: int) -> None:
        self.svec = svec
        self.n_matrices = n_matrices
        self.n_cones = 0
        self._rows: list[NDArray[np.int64]] = []
        self._cols: list[NDArray[np.int64]] = []
        self._vals: list[NDArray[np.float64]] = []
        self._b: list[NDArray[np.float64]] = []
        block = np.arange(svec.size)
        dense = np.meshgrid(block, block, indexing="ij")
        self._dense_rows, self._dense_cols = dense[0].ravel(), dense[1].ravel()

    def add(
        self,
        law: Sequence[tuple[int, float]],
        congruence: Matrix | None,
        offset: float,
        minus: int | None = None,
    ) -> None:
        # s = -(lhs) in svec form = b - A x, A = svec of the linear part, b = -offset svec(I)
        m = self.svec.size
        row0 = self.n_cones * m
        block = np.arange(m)
        for j, q in law:
            if congruence is None:
                self._rows.append(row0 + block)
                self._cols.append(j * m + block)
                self._vals.append(q * self.svec.weight)
            else:
                self._rows.append(row0 + self._dense_rows)
                self._cols.append(j * m + self._dense_cols)
                self._vals.append(q * congruence.ravel())
        if minus is not None:
            self._rows.append(row0 + block)
            self._cols.append(minus * m + block)
            self._vals.append(-self.svec.weight)
        self._b.append(-offset * self.svec.identity)
        self.n_cones += 1

    def solve(self) -> tuple[str, NDArray[np.float64]]:
        m = self.svec.size
        n = self.n_matrices * m
        a = sp.csc_matrix(
            (np.concatenate(self._vals), (np.concatenate(self._rows), np.concatenate(self._cols))),
            shape=(self.n_cones * m, n),
        )
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        solver = clarabel.DefaultSolver(
            sp.csc_matrix((n, n)),
            np.zeros(n),
            a,
            np.concatenate(self._b),
            [clarabel.PSDTriangleConeT(self.svec.n)] * self.n_cones,
            settings,
        )
        solution = solver.solve()
        name = str(solution.status)
        return _STATUS.get(name, name.lower()), np.asarray(solution.x)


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
