"""Exact mean-square stability of a Markov jump linear system with i.i.d. sub-modes.

For ``xi(k+1) = M[a(k), g(k)] xi(k)`` where ``a(k)`` is a function of a Markov chain state
``s(k)`` (transition matrix ``P``) and ``g(k)`` is drawn independently each sample with
probabilities ``w``, the second moments ``Q_s(k) = E[xi xi^T 1{s(k) = s}]`` evolve by the
linear operator

    Q_{s'}(k+1) = sum_s P[s, s'] sum_g w[g] M[a(s), g] Q_s(k) M[a(s), g]^T

(Costa, Fragoso & Marques, *Discrete-Time Markov Jump Linear Systems*, 2005, ch. 3). The
system is mean-square stable iff the spectral radius of this operator is below 1.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

Matrix = NDArray[np.float64]


def second_moment_radius(
    matrices: list[list[Matrix]],
    sub_weights: NDArray[np.float64],
    transition: sp.spmatrix | NDArray[np.float64],
    state_modes: NDArray[np.int64],
    warmup: int = 500,
    window: int = 2000,
) -> float:
    """Spectral radius of the second-moment operator (see the module docstring).

    Parameters
    ----------
    matrices
        ``matrices[a][g]``: the system matrix in mode ``a`` with sub-mode ``g``.
    sub_weights
        Probabilities of the sub-modes ``g`` (i.i.d. each sample).
    transition
        Chain transition matrix ``P[s, s']`` (dense or sparse).
    state_modes
        ``a(s)`` for each chain state.
    warmup, window
        Iterations before and while the growth rate is averaged (large operators).
    """
    p = sp.csr_matrix(transition)
    n_states = p.shape[0]
    dim = matrices[0][0].shape[0]
    modes = np.asarray(state_modes)
    pt = p.T.tocsr()
    weights = np.asarray(sub_weights, dtype=float)
    # sqrt(w) M, so that sum_g (sqrt(w) M) Q (sqrt(w) M)^T needs no extra scaling
    scaled = [
        [np.sqrt(w) * np.asarray(matrices[a][g]) for g, w in enumerate(weights) if w > 0]
        for a in range(len(matrices))
    ]
    by_mode = [(a, np.flatnonzero(modes == a)) for a in range(len(matrices))]
    by_mode = [(a, idx) for a, idx in by_mode if idx.size]

    def apply(vec: NDArray[np.float64]) -> NDArray[np.float64]:
        q = vec.reshape(n_states, dim, dim)
        out = np.empty_like(q)
        for a, idx in by_mode:
            qa = q[idx]
            acc = np.zeros_like(qa)
            for mg in scaled[a]:
                acc += np.matmul(np.matmul(mg, qa), mg.T)
            out[idx] = acc
        flat = out.reshape(n_states, dim * dim)
        return np.asarray(pt @ flat).reshape(-1)

    size = n_states * dim * dim
    if size <= 600:
        dense = np.column_stack([apply(e) for e in np.eye(size)])
        return float(np.max(np.abs(np.linalg.eigvals(dense))))
    return _growth_rate(apply, n_states, dim, warmup, window)


def _growth_rate(
    apply: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    n_states: int,
    dim: int,
    warmup: int,
    window: int,
) -> float:
    """Spectral radius of a cone-preserving operator as the growth rate of its iterates.

    Starting inside the cone (identity second moments), ``||T^k Q||^(1/k)`` tends to the
    spectral radius; the rate is averaged over ``window`` steps after ``warmup``, which also
    handles the periodic (complex) peripheral eigenvalues that stall plain power iteration.
    """
    q = np.tile(np.eye(dim).reshape(-1), n_states) / n_states
    for _ in range(warmup):
        q = apply(q)
        q /= _trace(q, n_states, dim)
    log_growth = 0.0
    for _ in range(window):
        q = apply(q)
        tr = _trace(q, n_states, dim)
        if not np.isfinite(tr) or tr <= 0.0:
            return float("inf")
        log_growth += float(np.log(tr))
        q /= tr
    return float(np.exp(log_growth / window))


def _trace(vec: NDArray[np.float64], n_states: int, dim: int) -> float:
    q = vec.reshape(n_states, dim, dim)
    return float(np.trace(q, axis1=1, axis2=2).sum())
