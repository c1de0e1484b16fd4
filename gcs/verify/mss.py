"""Exact mean-square stability of a Markov jump linear system with i.i.d. sub-modes.

For ``xi(k+1) = M[a(k), g(k)] xi(k)`` where ``a(k)`` is a function of a Markov chain state
``s(k)`` (transition matrix ``P``) and ``g(k)`` is drawn independently each sample with
probabilities ``w``, the second moments ``Q_s(k) = E[xi xi^T 1{s(k) = s}]`` evolve by the
linear operator

    Q_{s'}(k+1) = sum_s P[s, s'] sum_g w[g] M[a(s), g] Q_s(k) M[a(s), g]^T

(Costa, Fragoso & Marques, *Discrete-Time Markov Jump Linear Systems*, 2005, ch. 3). The
system is mean-square stable iff the spectral radius of this operator is below 1.

Computing the radius. The operator of the ground station's loop over the exact age chain
has ~10^5 to 10^6 entries and the eigenvalues at its top come in a tight cluster (products
of the loop's slow poles: 0.99458 +- 0.0023j, 0.99459, 0.99459 on device.toml), so
power iteration does not converge (its growth rate beats with the cluster's phases to
+-5e-4 after thousands of steps). The radius is found instead by Arnoldi iteration
(ARPACK) on the operator, which needs only its application:

- the chain is first reduced exactly: to its strongly connected classes (the operator is
  block-triangular over them, so its radius is the largest of theirs; classes without an
  internal transition contribute nothing), and within each class to the coarsest
  partition by mode that is strongly lumpable (the sums ``Q_B = sum_{s in B} Q_s`` then
  evolve by the same law on the blocks, with the same radius);
- Arnoldi runs on ``T + cI`` (``c`` the growth of the start vector), whose only
  eigenvalue of largest modulus is ``rho + c``: a chain that cycles through its states
  (a delay pattern that repeats) gives ``T`` several eigenvalues of modulus ``rho``, on a
  circle, and on such a chain unshifted Arnoldi took 5-10 times longer and once returned
  1.0017 for a loop whose radius is 0.9937;
- a chain that is one deterministic cycle of ``L`` states (a delay pattern that repeats,
  without loss) is taken once around instead (:func:`cycle_operator`): the radius is the
  ``L``-th root of that map's, which has no circle of eigenvalues;
- a cold start takes ~1000-2000 applications; a start from the Perron vector of a
  neighbouring case (another vertex of the same gain box on the same chain) takes fewer:
  :class:`Radius` carries the vector for that;
- where Arnoldi does not converge within its budget, or its value is within
  :data:`VERDICT_BAND` of 1, an upper bound from one positive definite weight takes its
  place (:func:`cone_bounds`, flagged ``bound``): it holds however badly conditioned the
  eigenvalue is, which decides "stable" where it matters, and is within about 0.15 % of
  the radius on device.toml.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

Matrix = NDArray[np.float64]
Vector = NDArray[np.float64]

#: Operators up to this many entries are formed and their eigenvalues computed densely.
DENSE_LIMIT = 600
#: ARPACK's relative residual tolerance for the Perron eigenvalue.
EIGEN_TOL = 1e-7
#: Arnoldi gives up after about this many operator applications: from a neighbour's
#: vector (it converges in a few hundred when the neighbour is close) and from scratch.
WARM_APPLICATIONS = 2_000
MAX_APPLICATIONS = 8_000
#: A radius Arnoldi puts this close to 1 is replaced by the upper bound of
#: :func:`cone_bounds`, which holds whatever the eigenvalue's conditioning: the loop's
#: operators are far from normal and their top eigenvalues come in tight clusters, and
#: Arnoldi's value was seen up to 7e-4 from the power iteration's on device.toml's loop.
VERDICT_BAND = 3e-3
#: Power iterations before a cold Arnoldi start (they put the start vector in the cone's
#: dominant directions, which halves the Arnoldi work).
COLD_POWER_STEPS = 200
#: Where Arnoldi does not converge, the bounds of :func:`cone_bounds`: power steps for the
#: growth rate, the most terms of the weighted sum, and how far above the growth rate the
#: sum is weighted.
BOUND_GROWTH_STEPS = 3_000
BOUND_MAX_TERMS = 40_000
BOUND_MARGIN = 1e-3


class RadiusNotConverged(RuntimeError):
    """The eigenvalue iteration found no radius within its budget."""


@dataclass(frozen=True)
class Radius:
    """The spectral radius of a second-moment operator, with what produced it."""

    value: float
    #: The Perron vector found (stacked moments over the reduced chain; on a chain that is
    #: one deterministic cycle, the moment of its first state under :func:`cycle_operator`),
    #: to start a neighbouring case from; None from the dense path.
    vector: Vector | None
    applications: int  #: operator applications it took
    reduced_states: int  #: chain states after the exact reduction
    #: True when ``value`` is an upper bound on the radius, not the radius: the eigenvalue
    #: iteration did not converge, and a Lyapunov-type bound was computed instead
    #: (:func:`cone_bounds`).
    bound: bool = False


@dataclass(frozen=True)
class ReducedChain:
    """An exact reduction of a mode-labelled chain (see the module docstring)."""

    transition: sp.csr_matrix
    modes: NDArray[np.int64]

    @property
    def size(self) -> int:
        return int(self.transition.shape[0])


def classes_with_cycles(transition: sp.spmatrix | Matrix) -> list[NDArray[np.int64]]:
    """States of each strongly connected class with a transition inside it (the classes
    whose diagonal block of the operator is not zero)."""
    p = sp.csr_matrix(transition)
    n_classes, labels = csgraph.connected_components(p, directed=True, connection="strong")
    out = []
    rows, cols = p.nonzero()
    inside = labels[rows] == labels[cols]
    with_loop = set(labels[rows[inside]].tolist())
    for c in range(n_classes):
        if c in with_loop:
            out.append(np.flatnonzero(labels == c))
    return out


def lump(transition: sp.spmatrix | Matrix, modes: NDArray[np.int64]) -> ReducedChain:
    """The coarsest strongly lumpable partition of a chain that keeps its modes apart.

    Blocks start as the modes; a block splits while its states differ in their transition
    mass into some block (partition refinement). On the result, ``Q_B`` of every block
    evolves exactly by the second-moment law with the block's mode and the block-to-block
    transitions (Kemeny & Snell's lumpability), so the operator's radius is unchanged.
    """
    p = sp.csr_matrix(transition)
    labels = np.asarray(modes, dtype=np.int64).copy()
    _, labels = np.unique(labels, return_inverse=True)
    while True:
        n_blocks = int(labels.max()) + 1
        member = sp.csr_matrix(
            (np.ones(len(labels)), (np.arange(len(labels)), labels)), shape=(len(labels), n_blocks)
        )
        mass = np.asarray((p @ member).todense())
        keys = np.column_stack([labels, np.round(mass, 12)])
        _, new = np.unique(keys, axis=0, return_inverse=True)
        new = np.asarray(new).reshape(-1)
        if int(new.max()) + 1 == n_blocks:
            break
        labels = new
    n_blocks = int(labels.max()) + 1
    first = np.array([np.flatnonzero(labels == b)[0] for b in range(n_blocks)])
    member = sp.csr_matrix(
        (np.ones(len(labels)), (np.arange(len(labels)), labels)), shape=(len(labels), n_blocks)
    )
    lumped = sp.csr_matrix((p @ member)[first])
    return ReducedChain(lumped, np.asarray(modes, dtype=np.int64)[first])


def reduced_chains(
    transition: sp.spmatrix | Matrix, modes: NDArray[np.int64]
) -> list[ReducedChain]:
    """The chain's recurrent classes, each lumped (what the radius is computed on)."""
    p = sp.csr_matrix(transition)
    modes = np.asarray(modes, dtype=np.int64)
    out = []
    for states in classes_with_cycles(p):
        sub = p[states][:, states]
        out.append(lump(sub, modes[states]))
    return out


def _copy_rows(m: Matrix) -> NDArray[np.bool_]:
    """The rows of ``m`` with a single nonzero entry (they copy one state entry)."""
    return np.asarray(np.count_nonzero(m, axis=1) == 1)


@dataclass(frozen=True)
class _Congruence:
    """``Q -> M Q M^T`` for a matrix most of whose rows copy one state entry (the loop's
    shift registers and the actuator's choice of a stored row), in a basis that puts the
    other rows first: the copied entries of the product are entries of ``Q``, and only the
    ``n_dense`` other rows ``R`` need products, ``R Q`` and ``R Q R^T``. Exact: the same
    sums as the dense product, with a few times fewer operations on the ground station's
    loop (17 of 67 rows need them on device.toml)."""

    n_dense: int
    r: Matrix  #: the first ``n_dense`` rows of M
    source: NDArray[np.int64]  #: the entry each later row copies
    scale: NDArray[np.float64]  #: and by how much

    @classmethod
    def of(cls, m: Matrix, n_dense: int) -> _Congruence:
        """``m`` in a basis whose rows from ``n_dense`` on each copy one entry."""
        copies = m[n_dense:]
        source = np.argmax(copies != 0.0, axis=1)
        return cls(n_dense, m[:n_dense], source, copies[np.arange(len(copies)), source])

    def add_to(self, out: Matrix, q: Matrix) -> None:
        """``out += M Q M^T`` for a stack ``q`` of symmetric matrices (states, dim, dim):
        the copied rows' block with the other rows is the transpose of theirs with them."""
        nd, src, sc = self.n_dense, self.source, self.scale
        rq = np.matmul(self.r, q)  # (states, n_dense, dim)
        out[:, :nd, :nd] += np.matmul(rq, self.r.T)
        cross = rq[:, :, src] * sc
        out[:, :nd, nd:] += cross
        out[:, nd:, :nd] += np.transpose(cross, (0, 2, 1))
        out[:, nd:, nd:] += q[:, src][:, :, src] * (sc[:, None] * sc[None, :])


def second_moment_operator(
    matrices: list[list[Matrix]],
    sub_weights: NDArray[np.float64],
    transition: sp.spmatrix | NDArray[np.float64],
    state_modes: NDArray[np.int64],
) -> tuple[Callable[[Vector], Vector], int]:
    """The second-moment operator of the module docstring as a function on the stacked
    moments ``[Q_0, Q_1, ...]``, each symmetric and packed (its upper triangle, the entries
    off the diagonal times sqrt(2)), and its size. The radius is attained on symmetric
    moments (on the cone of positive semidefinite ones: Krein-Rutman), so the operator on
    them has the same radius as on all matrices, at half the size.

    Each application costs one congruence per chain state and sub-mode: the states of one
    mode are stacked and multiplied together (:class:`_Congruence`, in a basis that puts
    first the rows that copy no single entry in some matrix: the operator's spectrum does
    not depend on the basis), and the transition is one sparse product.
    """
    modes = np.asarray(state_modes)
    # the states of one mode side by side: each mode's moments are then one slice
    by_state = np.argsort(modes, kind="stable")
    p = sp.csr_matrix(transition)[by_state][:, by_state]
    modes = modes[by_state]
    n_states = p.shape[0]
    dim = matrices[0][0].shape[0]
    pt = p.T.tocsr()
    scaled = _mode_congruences(matrices, sub_weights)
    bounds = np.searchsorted(modes, np.arange(len(matrices) + 1))
    by_mode = [
        (a, slice(int(lo), int(hi)))
        for a, (lo, hi) in enumerate(itertools.pairwise(bounds))
        if hi > lo
    ]
    packing = _Packing.of(dim)

    def apply(vec: Vector) -> Vector:
        q = packing.unpack(vec, n_states)
        out = np.zeros_like(q)
        for a, states in by_mode:
            for congruence in scaled[a]:
                congruence.add_to(out[states], q[states])
        return np.asarray(pt @ packing.pack(out)).reshape(-1)

    return apply, n_states * packing.size


def _mode_congruences(
    matrices: list[list[Matrix]], sub_weights: NDArray[np.float64]
) -> list[list[_Congruence]]:
    """``sqrt(w_g) M[a, g]`` for every mode ``a`` and sub-mode ``g`` of positive weight, as
    congruences in one basis for every mode (the rows that copy no single entry in any of
    the matrices first), so that the maps of different modes can follow one another."""
    dim = matrices[0][0].shape[0]
    weights = np.asarray(sub_weights, dtype=float)
    copying = np.ones(dim, dtype=bool)
    for per_mode in matrices:
        for m in per_mode:
            copying &= _copy_rows(np.asarray(m, dtype=float))
    order = np.concatenate([np.flatnonzero(~copying), np.flatnonzero(copying)])
    n_dense = int(np.count_nonzero(~copying))
    # sqrt(w) M, so that sum_g (sqrt(w) M) Q (sqrt(w) M)^T needs no extra scaling
    return [
        [
            _Congruence.of(np.sqrt(w) * np.asarray(matrices[a][g])[np.ix_(order, order)], n_dense)
            for g, w in enumerate(weights)
            if w > 0
        ]
        for a in range(len(matrices))
    ]


def cycle_operator(
    matrices: list[list[Matrix]], sub_weights: NDArray[np.float64], cycle_modes: list[int]
) -> tuple[Callable[[Vector], Vector], int]:
    """The second-moment map once around a chain that is one deterministic cycle, through
    states of modes ``cycle_modes`` in turn, on one packed moment, and its size:

        C(Q) = F[a_{L-1}](... F[a_0](Q)),   F[a](Q) = sum_g w[g] M[a, g] Q M[a, g]^T.

    On such a chain the operator ``T`` of the module docstring moves each state's moment to
    the next, so ``T^L`` is block diagonal with blocks that are rotations of ``C`` (the
    same nonzero spectrum): ``rho(T) = rho(C)^(1/L)``. ``T`` has its top eigenvalues on a
    circle, ``C`` has not, and Arnoldi on ``C`` needs a fraction of the applications (each
    as costly as one of ``T``): from a cold start on device.toml's loop with the delays
    falling 3, 2, 1, 0, 262 against 1,342, the 200 power steps before Arnoldi included.
    """
    scaled = _mode_congruences(matrices, sub_weights)
    packing = _Packing.of(matrices[0][0].shape[0])

    def apply(vec: Vector) -> Vector:
        q = packing.unpack(vec, 1)
        for a in cycle_modes:
            out = np.zeros_like(q)
            for congruence in scaled[a]:
                congruence.add_to(out, q)
            q = out
        return np.asarray(packing.pack(q)).reshape(-1)

    return apply, packing.size


def _cycle_modes(chain: ReducedChain) -> list[int] | None:
    """The modes in turn around ``chain`` if it is one deterministic cycle (every state
    has one successor, with probability 1), else None."""
    p = sp.csr_matrix(chain.transition)
    if p.nnz != chain.size or np.any(np.diff(p.indptr) != 1) or np.any(p.data != 1.0):
        return None
    out, state = [], 0
    for _ in range(chain.size):
        out.append(int(chain.modes[state]))
        state = int(p.indices[p.indptr[state]])
    return out if state == 0 else None


@dataclass(frozen=True)
class _Packing:
    """Symmetric ``dim x dim`` matrices as their upper triangle, the entries off the
    diagonal times sqrt(2) (an isometry of the symmetric matrices)."""

    dim: int
    flat_upper: NDArray[np.int64]  #: the upper triangle's entries in a flattened matrix
    flat_lower: NDArray[np.int64]  #: and their mirror images
    factor: NDArray[np.float64]

    @classmethod
    def of(cls, dim: int) -> _Packing:
        rows, cols = np.triu_indices(dim)
        factor = np.where(rows == cols, 1.0, np.sqrt(2.0))
        return cls(dim, rows * dim + cols, cols * dim + rows, factor)

    @property
    def size(self) -> int:
        return len(self.factor)

    def pack(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """A stack of matrices (states, dim, dim) as rows of packed entries."""
        return np.asarray(q.reshape(len(q), -1)[:, self.flat_upper] * self.factor)

    def unpack(self, vec: Vector, n_states: int) -> NDArray[np.float64]:
        packed = np.asarray(vec, dtype=float).reshape(n_states, -1) / self.factor
        flat = np.empty((n_states, self.dim * self.dim))
        flat[:, self.flat_upper] = packed
        flat[:, self.flat_lower] = packed
        return flat.reshape(n_states, self.dim, self.dim)


def identity_moments(dim: int, n_states: int) -> Vector:
    """Every chain state's moment the identity, packed as the operator takes it."""
    return np.tile(_Packing.of(dim).pack(np.eye(dim)[None])[0], n_states)


def second_moment_radius(
    matrices: list[list[Matrix]],
    sub_weights: NDArray[np.float64],
    transition: sp.spmatrix | NDArray[np.float64],
    state_modes: NDArray[np.int64],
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
    """
    return moment_radius(matrices, sub_weights, transition, state_modes).value


def moment_radius(
    matrices: list[list[Matrix]],
    sub_weights: NDArray[np.float64],
    transition: sp.spmatrix | NDArray[np.float64],
    state_modes: NDArray[np.int64],
    start: Vector | None = None,
    dense_limit: int = DENSE_LIMIT,
) -> Radius:
    """:func:`second_moment_radius` with the Perron vector, from ``start`` if given (the
    vector of a neighbouring case on the same chain, see the module docstring).

    The radius is the largest over the chain's classes; ``start`` and the
    returned vector belong to the largest class (the one that takes the work).
    """
    classes = sorted(reduced_chains(transition, state_modes), key=lambda c: c.size)
    if not classes:  # every state transient: the moments vanish after finitely many steps
        return Radius(0.0, None, 0, 0)
    best = Radius(0.0, None, 0, 0)
    applications = 0
    for i, chain in enumerate(classes):
        largest = i == len(classes) - 1
        r = _class_radius(matrices, sub_weights, chain, start if largest else None, dense_limit)
        applications += r.applications
        if largest:
            vector = r.vector
        best = r if r.value > best.value else best
    total_states = sum(c.size for c in classes)
    return Radius(best.value, vector, applications, total_states, best.bound)


def _class_radius(
    matrices: list[list[Matrix]],
    sub_weights: NDArray[np.float64],
    chain: ReducedChain,
    start: Vector | None,
    dense_limit: int,
) -> Radius:
    cycle = _cycle_modes(chain)
    if cycle is not None and len(cycle) > 1:
        apply, size = cycle_operator(matrices, sub_weights, cycle)
        blocks, steps = 1, len(cycle)
    else:
        apply, size = second_moment_operator(matrices, sub_weights, chain.transition, chain.modes)
        blocks, steps = chain.size, 1

    def per_sample(value: float) -> float:
        return float(max(value, 0.0) ** (1.0 / steps))

    dim = matrices[0][0].shape[0]
    if size <= dense_limit:
        dense = np.column_stack([apply(e) for e in np.eye(size)])
        top = float(np.max(np.abs(np.linalg.eigvals(dense))))
        return Radius(per_sample(top), None, size, chain.size)
    count = [0]

    def counted(vec: Vector) -> Vector:
        count[0] += 1
        return apply(vec)

    warm = start is not None and start.shape == (size,)
    if start is None or not warm:
        v = identity_moments(dim, blocks) / blocks
        for _ in range(COLD_POWER_STEPS):
            v = counted(v)
            v /= np.linalg.norm(v)
        start = v
    try:
        top, vector = _perron(counted, size, start, warm)
    except RadiusNotConverged:
        top, vector = 1.0, None
    if abs(per_sample(top) - 1.0) < VERDICT_BAND:
        upper = cone_bounds(counted, dim, blocks, None if vector is None else top)[1]
        if not np.isfinite(upper):
            raise RadiusNotConverged("no eigenvalue and no finite bound on the radius")
        return Radius(per_sample(upper), vector, count[0], chain.size, bound=True)
    return Radius(per_sample(top), vector, count[0], chain.size)


def cone_bounds(
    apply: Callable[[Vector], Vector], dim: int, n_states: int, growth: float | None = None
) -> tuple[float, float]:
    """Lower and upper bounds on the radius of a second-moment operator ``T`` from one
    positive definite weight, where the eigenvalue iteration fails.

    For ``X = (X_s)`` with every ``X_s`` positive definite, ``T(X) <= c X`` blockwise (in
    the Loewner order) gives ``rho(T) <= c``, and ``T(X) >= c' X`` gives ``rho(T) >= c'``:
    ``T`` maps positive semidefinite moments to positive semidefinite ones, so ``T^k(X) <=
    c^k X`` (the Collatz-Wielandt bounds on a cone; Krause, *Positive Dynamical Systems in
    Discrete Time*, 2015, ch. 2). The weight is ``X = sum_k (T / beta)^k (I)`` with
    ``beta`` just above ``growth`` (an estimate of the radius; by default the growth rate
    power iteration finds: a few thousand steps, which the top eigenvalues' beats can leave
    off by half a percent), summed until its terms are a
    hundredth of the first (the bound holds for any partial sum: ``c`` is computed from
    ``T(X)`` itself), so that ``T(X)`` is nearly ``beta (X - I)`` and ``c`` comes out near
    ``beta``: within about :data:`BOUND_MARGIN` (relative) of the radius; if the terms grow
    (``beta`` below the radius), the margin is widened twice, tenfold each time, and the
    upper bound is ``inf`` if they still do not die away within :data:`BOUND_MAX_TERMS` terms.
    """
    identity = identity_moments(dim, n_states)
    if growth is None:
        v = identity / np.linalg.norm(identity)
        logs = []
        for _ in range(BOUND_GROWTH_STEPS):
            v = apply(v)
            norm = float(np.linalg.norm(v))
            if norm == 0.0:
                return 0.0, 0.0
            logs.append(np.log(norm))
            v /= norm
        # the mean over the last half: the top eigenvalues' phases make single steps beat
        growth = float(np.exp(np.mean(logs[len(logs) // 2 :])))
    start = float(np.linalg.norm(identity))
    for margin in (BOUND_MARGIN, 10 * BOUND_MARGIN, 100 * BOUND_MARGIN):
        beta = growth * (1.0 + margin)
        total = identity.copy()
        term = identity.copy()
        for _ in range(BOUND_MAX_TERMS):
            term = apply(term) / beta
            total += term
            size = float(np.linalg.norm(term))
            if size < 1e-2 * start or size > 1e6 * start:
                break
        if size < 1e-2 * start:
            break  # the terms have died away: beta is above the radius
    else:
        return growth, float("inf")
    packing = _Packing.of(dim)
    x = packing.unpack(total, n_states)
    tx = packing.unpack(apply(total), n_states)
    lower, upper = np.inf, 0.0
    for xs, txs in zip(x, tx, strict=True):
        ratios = scipy.linalg.eigh(txs, xs, eigvals_only=True)
        lower, upper = min(lower, float(ratios[0])), max(upper, float(ratios[-1]))
    return lower, upper


def _perron(
    apply: Callable[[Vector], Vector], size: int, start: Vector, warm: bool
) -> tuple[float, Vector]:
    """The largest eigenvalue in modulus of a cone-preserving map and its eigenvector.

    The map's spectral radius is one of its eigenvalues (Krein-Rutman); ARPACK finds it
    from ``start``. The tight cluster at the top needs a few eigenvalues at once (one alone
    from a neighbour's vector converged to the wrong member of the cluster, 0.9923 for
    0.9941): from a neighbour's vector (``warm``) in a smaller space and budget, from a
    cold start in a larger one, which is also the warm start's fallback.
    """
    # Krein-Rutman: the radius rho is itself an eigenvalue, so T + cI (c > 0) has
    # rho + c as its only eigenvalue of largest modulus, where T can have several of modulus
    # rho (a chain that cycles through its states puts them on a circle). c is the
    # growth the start vector shows.
    shift = float(np.linalg.norm(apply(start)) / np.linalg.norm(start))
    op = spla.LinearOperator((size, size), matvec=lambda v: apply(v) + shift * v, dtype=float)
    cold = (4, 60, MAX_APPLICATIONS)
    tries = ((4, 40, WARM_APPLICATIONS), cold) if warm else (cold,)
    last: spla.ArpackNoConvergence | None = None
    for k, ncv, budget in tries:
        ncv = min(ncv, size - 1)
        try:
            values, vectors = spla.eigs(
                op,
                k=min(k, ncv - 2),
                which="LM",
                tol=EIGEN_TOL,
                v0=start,
                ncv=ncv,
                maxiter=budget // ncv,
            )
        except spla.ArpackNoConvergence as exc:
            last = exc
            continue
        i = int(np.argmax(np.abs(values)))
        vector = np.real(vectors[:, i])
        return float(np.abs(values[i])) - shift, vector if vector.sum() >= 0 else -vector
    raise RadiusNotConverged(f"the mean-square radius did not converge ({last})")
