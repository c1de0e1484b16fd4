"""LMI synthesis and certificates for the age-mode jump system (see :mod:`gcs.design.jumpmodel`).

Synthesis (mode-dependent state feedback, guaranteed cost). With ``X_i = P_i^{-1}`` and
``Y_i = K_i X_i``, the closed loop ``z+ = (A_i + B_i K_i) z`` in age mode ``i`` satisfies
``sum_j p_ij (A_i + B_i K_i)^T P_j (A_i + B_i K_i) - P_i + Q + K_i^T R K_i < 0`` iff

    [ X_i            *                  *          *   ]
    [ sqrt(p_ij) (A_i X_i + B_i Y_i)    X_j (diag)  0   ]  > 0      (Schur complement)
    [ Q^{1/2} X_i    0                  I          0   ]
    [ R^{1/2} Y_i    0                  0          I   ]

(Costa, Fragoso & Marques 2005, ch. 4; the hold mode has no ``Y``). The condition is affine
in ``(A_i, B_i)`` and in the row ``p_i``, so holding at the vertices of the net actuator gain
box and of the row polytope makes it hold on their convex hulls -- also for gains that vary
in time inside the box, which is how the sector-bounded ``g`` enters: ``g(u) = kappa u`` with
``kappa(t)`` in the sector (this vertex form is the S-procedure's quadratic bound, without
its multiplier conservatism for these diagonal sectors).

The certificate of the synthesised gains over the links to certify is
:mod:`gcs.design.robust`. Coordinates are scaled by the LQR Riccati matrix of the nominal
design model before solving.
"""

from __future__ import annotations

import itertools
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from gcs.design.jumpmodel import DesignModel

Matrix = NDArray[np.float64]


@dataclass(frozen=True)
class Weights:
    """Guaranteed-cost weights on the design state ``[x, u_prev, q]`` and on the input."""

    state: tuple[float, ...] = (1.0, 0.1, 10.0, 0.1, 0.01, 0.01, 100.0)
    input: tuple[float, ...] = (10.0, 1.0)


@dataclass(frozen=True)
class SynthesisResult:
    gains: list[Matrix] | None
    status: str
    solve_time_s: float
    n_lmis: int
    max_lmi_size: int
    cost_bound: float | None


@dataclass(frozen=True)
class CertificateResult:
    feasible: bool
    status: str
    solve_time_s: float
    n_lmis: int
    margin: float
    #: how many Lyapunov matrices the conditions were posed in
    n_matrices: int = 1


def box_vertices(lo: Sequence[float], hi: Sequence[float]) -> list[NDArray[np.float64]]:
    """Corners of the box ``[lo, hi]`` (one corner when they coincide)."""
    axes = [sorted({float(a), float(b)}) for a, b in zip(lo, hi, strict=True)]
    return [np.array(v) for v in itertools.product(*axes)]


def unique_rows(rows: Sequence[NDArray[np.float64]]) -> list[NDArray[np.float64]]:
    out: list[NDArray[np.float64]] = []
    for r in rows:
        if not any(np.allclose(r, o, atol=1e-12) for o in out):
            out.append(np.asarray(r, dtype=float))
    return out


def scaling(model: DesignModel, theta: NDArray[np.float64], weights: Weights) -> Matrix:
    """``T`` with ``z = T z~``: the inverse square root of the nominal LQR Riccati matrix."""
    q = np.diag(weights.state)
    r = np.diag(weights.input)
    p = scipy.linalg.solve_discrete_are(model.a_mode(0, theta), model.b_mode(0, theta), q, r)
    w, v = np.linalg.eigh(p)
    return np.asarray(v @ np.diag(w**-0.5) @ v.T)


#: Clarabel settings tried in turn: interior-point runs on these LMIs sometimes end in a
#: numerical error close to the optimum, and a looser tolerance then finishes.
_CLARABEL_TRIES: tuple[dict[str, float], ...] = (
    {"tol_gap_rel": 1e-6, "tol_gap_abs": 1e-7, "tol_feas": 1e-7, "max_iter": 150},
    {
        "tol_gap_rel": 1e-5,
        "tol_gap_abs": 1e-6,
        "tol_feas": 1e-6,
        "max_iter": 200,
        "static_regularization_constant": 1e-7,
    },
)


def solve(problem: cp.Problem) -> str:
    status = "solver_error"
    for options in _CLARABEL_TRIES:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=cp.CLARABEL, **options)
        except cp.error.SolverError:
            continue
        status = str(problem.status)
        if status in ("optimal", "optimal_inaccurate", "infeasible"):
            return status
    return status


def synthesize(
    model: DesignModel,
    rows_by_mode: Sequence[Sequence[NDArray[np.float64]]],
    theta_vertices: Sequence[NDArray[np.float64]],
    weights: Weights,
    strictness: float = 1e-6,
) -> SynthesisResult:
    """Mode-dependent gains ``K_a`` by the guaranteed-cost LMI (module docstring)."""
    nz, nu, nm = model.n_z, model.n_u, model.n_modes
    center = np.mean(np.stack(theta_vertices), axis=0)
    t_mat = scaling(model, center, weights)
    t_inv = np.linalg.inv(t_mat)
    q_half = np.sqrt(np.diag(weights.state)) @ t_mat
    r_half = np.sqrt(np.diag(weights.input))
    xs = [cp.Variable((nz, nz), symmetric=True) for _ in range(nm)]
    ys = [cp.Variable((nu, nz)) for _ in range(model.n_ages)]
    bound = cp.Variable()
    constraints = []
    max_size = 0
    for i in range(nm):
        fed = i < model.n_ages
        for theta in theta_vertices:
            a_i = t_inv @ model.a_mode(i, theta) @ t_mat
            b_i = t_inv @ model.b_mode(i, theta)
            m_i = a_i @ xs[i] + (b_i @ ys[i] if fed else 0)
            extra = [q_half @ xs[i]] + ([r_half @ ys[i]] if fed else [])
            sizes = [nz] + ([nu] if fed else [])
            for p in rows_by_mode[i]:
                succ = [j for j in range(nm) if p[j] > 1e-12]
                k = len(succ)
                rows = [[xs[i]] + [np.sqrt(p[j]) * m_i.T for j in succ] + [e.T for e in extra]]
                for a, j in enumerate(succ):
                    rows.append(
                        [np.sqrt(p[j]) * m_i]
                        + [xs[j] if b == a else np.zeros((nz, nz)) for b in range(k)]
                        + [np.zeros((nz, s)) for s in sizes]
                    )
                for a, e in enumerate(extra):
                    rows.append(
                        [e]
                        + [np.zeros((sizes[a], nz))] * k
                        + [
                            np.eye(sizes[a]) if b == a else np.zeros((sizes[a], sizes[b]))
                            for b in range(len(extra))
                        ]
                    )
                block = cp.bmat(rows)
                size = block.shape[0]
                max_size = max(max_size, size)
                constraints.append((block + block.T) / 2 >> strictness * np.eye(size))
    n_lmis = len(constraints)
    for i in range(nm):
        constraints.append(cp.bmat([[bound * np.eye(nz), np.eye(nz)], [np.eye(nz), xs[i]]]) >> 0)
    problem = cp.Problem(cp.Minimize(bound), constraints)
    start = time.perf_counter()
    status = solve(problem)
    elapsed = time.perf_counter() - start
    gains = None
    if status in ("optimal", "optimal_inaccurate") and all(y.value is not None for y in ys):
        gains = [
            np.asarray(ys[i].value @ np.linalg.inv(xs[i].value) @ t_inv)
            for i in range(model.n_ages)
        ]
        if not all(np.all(np.isfinite(g)) for g in gains):
            gains = None
    cost = float(bound.value) if bound.value is not None else None
    return SynthesisResult(gains, status, elapsed, n_lmis, max_size, cost)


def kalman_gain(
    ad: Matrix, c: Matrix, process: Sequence[float], measurement: Sequence[float]
) -> Matrix:
    """Steady-state Kalman gain of the filter form ``x+ = x- + L (y - C x-)``.

    From the filtering Riccati equation ``P = A P A^T + W - A P C^T (C P C^T + V)^{-1} C P A^T``
    (``scipy.linalg.solve_discrete_are`` on the dual system), ``L = P C^T (C P C^T + V)^{-1}``.
    """
    w = np.diag(process)
    v = np.diag(measurement)
    p = scipy.linalg.solve_discrete_are(ad.T, c.T, w, v)
    return np.asarray(p @ c.T @ np.linalg.inv(c @ p @ c.T + v))


def certify_estimator(
    ad: Matrix, c: Matrix, gain: Matrix, arrivals: Sequence[float], margin: float = 1e-6
) -> CertificateResult:
    """LMI for mean-square stability of the filtered error under Bernoulli arrivals.

    The error at the filter's stamp obeys ``e+ = (I - gamma L C) A e`` with
    ``gamma ~ Bernoulli(arrival)``; it is mean-square stable iff some ``P >= I`` satisfies
    ``arrival F^T P F + (1 - arrival) A^T P A - P < 0`` with ``F = (I - L C) A``. The left
    side is affine in the arrival: one ``P`` for both ends of a range holds for all of it
    (and for an arrival that changes within it).
    """
    n = ad.shape[0]
    f = (np.eye(n) - gain @ c) @ ad
    p = cp.Variable((n, n), symmetric=True)
    constraints = [p >> np.eye(n)]
    for arrival in arrivals:
        lhs = arrival * f.T @ p @ f + (1 - arrival) * ad.T @ p @ ad - p
        constraints.append((lhs + lhs.T) / 2 << -margin * np.eye(n))
    problem = cp.Problem(cp.Minimize(0), constraints)
    start = time.perf_counter()
    status = solve(problem)
    return CertificateResult(
        status == "optimal", status, time.perf_counter() - start, len(arrivals), margin
    )
