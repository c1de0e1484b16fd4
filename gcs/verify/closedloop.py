"""The linear closed loop of :class:`gcs.control.remote.RemoteController` as a jump system.

For the linear plant with net gains (``Theta_eff`` on the inputs, ``Omega_eff`` on the
camera channel) and zero reference, the whole loop -- plant, the actuator's choice by age,
the fixed-lag estimator, the integral, and the stored command packets -- is linear in one
state vector, and one sample maps it through a matrix that depends only on

* the age mode ``a`` of the command the actuator applies (``a = n_ages`` = hold), and
* ``gamma``: whether the measurement of sample ``k - D`` arrived (S/C delay <= D always).

State at the start of sample ``k`` (before the actuator applies):

==================  ===============================================  =================
block               contents                                          size
==================  ===============================================  =================
plant history       x(k), x(k-1), ..., x(k-D)                          (D+1) n
applied commands    u(k-1), ..., u(k-D-1)                              (D+1) m
filter              estimator's filtered state at stamp k-D-1         n
integral            the controller's integral of the tracking error   1
packets             rows of the packets stamped k, k-1, ..., k-P+1    P n_ages m
older last rows     the last row of the packets stamped k-P, ...,     (D + n_ages - P) m
                    k-D-n_ages+1
==================  ===============================================  =================

with ``P = max(n_ages, D + 1)``. The matrices are built by pushing the identity through
one step of the law written on state vectors; the law mirrors the controller line by line
(and a test runs both side by side).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.control.gains import GainSchedule
from gcs.control.remote import LAST_ROW_MEMORY
from gcs.model.plant import CAMERA_STATE_INDEX

Matrix = NDArray[np.float64]


@dataclass(frozen=True)
class Layout:
    n: int
    m: int
    lag: int
    n_ages: int

    @property
    def n_plans(self) -> int:
        return max(self.n_ages, self.lag + 1)

    @property
    def plan_size(self) -> int:
        return self.n_ages * self.m

    @property
    def n_older(self) -> int:
        """Packets older than the ``P`` kept whole whose last row the law still reads."""
        return max(0, self.lag + self.n_ages - self.n_plans)

    @property
    def sizes(self) -> dict[str, int]:
        return {
            "x": (self.lag + 1) * self.n,
            "u": (self.lag + 1) * self.m,
            "xf": self.n,
            "q": 1,
            "plans": self.n_plans * self.plan_size,
            "older": self.n_older * self.m,
        }

    @property
    def offsets(self) -> dict[str, int]:
        out, pos = {}, 0
        for name, size in self.sizes.items():
            out[name] = pos
            pos += size
        return out

    @property
    def dim(self) -> int:
        return sum(self.sizes.values())


class ClosedLoop:
    """Jump matrices ``M[a][gamma]`` of the linear closed loop for one vertex of gains."""

    def __init__(self, schedule: GainSchedule, ad: Matrix, bd_true: Matrix, c_true: Matrix) -> None:
        self.s = schedule
        self.a_hat = schedule.a
        self.b_hat = schedule.b
        self.c_hat = schedule.c
        self.gain_l = schedule.estimator_matrix
        self.k = schedule.gain_matrices()
        self.ad = ad
        self.bd = bd_true
        self.c_true = c_true
        n, m = bd_true.shape
        self.layout = Layout(n, m, schedule.sc_lag_samples, schedule.n_ages)
        self.dt = schedule.dt_s
        lay = self.layout
        self.matrices = [[self._matrix(a, g) for g in (0, 1)] for a in range(lay.n_ages + 1)]

    def _matrix(self, age: int, gamma: int) -> Matrix:
        return self.step(np.eye(self.layout.dim), age, gamma)

    def step(self, z: Matrix, age: int, gamma: int) -> Matrix:
        """One sample of the law on state columns ``z`` (dim x k)."""
        lay = self.layout
        n, m, d, na = lay.n, lay.m, lay.lag, lay.n_ages
        off = lay.offsets
        cols = z.shape[1]

        def block(name: str) -> Matrix:
            return z[off[name] : off[name] + lay.sizes[name]]

        xh = block("x").reshape(d + 1, n, cols)  # xh[i] = x(k - i)
        uh = block("u").reshape(d + 1, m, cols)  # uh[i] = u(k - 1 - i)
        xf = block("xf")
        q = block("q")[0]
        plans = block("plans").reshape(lay.n_plans, na, m, cols)  # plans[j] = packet k - j
        older = block("older").reshape(lay.n_older, m, cols)  # older[i] = packet k - P - i
        last = na - 1

        def kept(j: int) -> Matrix:  # the last row of the packet stamped k - j
            row: Matrix = plans[j, last] if j < lay.n_plans else older[j - lay.n_plans]
            return row

        # The actuator at sample k.
        u_k = plans[age, age] if age < na else uh[0]
        # The ground station's tick k.
        xp = self.a_hat @ xf + self.b_hat @ uh[d]
        if gamma:
            y = self.c_true @ xh[d]
            xp = xp + self.gain_l @ (y - self.c_hat @ xp)
        xf_new = xp
        xhat = xf_new
        est = xhat
        for t_back in range(d, -1, -1):  # t = k - t_back, from k - D to k
            if t_back == 0:
                est = xhat
            xhat = self.a_hat @ xhat + self.b_hat @ plans[t_back, 0]
        q_new = q - self.dt * est[CAMERA_STATE_INDEX]
        z_x, z_u, z_q = xhat, plans[0, 0], q_new
        rows = []
        for j in range(last):
            u_j = self.k[j] @ np.vstack([z_x, z_u, z_q[None, :]])
            rows.append(u_j)
            z_q = z_q - self.dt * z_x[CAMERA_STATE_INDEX]
            z_x = self.a_hat @ z_x + self.b_hat @ u_j
            z_u = u_j
        # the last row: each assumed command blended with the last row in use at a constant
        # age (t = k - D + i; the packet stamped t - last)
        others = [plans[t_back, 0] for t_back in range(d, -1, -1)] + rows
        z_x, z_q = xf_new, q_new
        u_t = others[0]
        for i, other in enumerate(others):
            u_t = LAST_ROW_MEMORY * kept(d + last - i) + (1.0 - LAST_ROW_MEMORY) * other
            if i > d:
                z_q = z_q - self.dt * z_x[CAMERA_STATE_INDEX]
            z_x = self.a_hat @ z_x + self.b_hat @ u_t
        rows.append(self.k[last] @ np.vstack([z_x, u_t, z_q[None, :]]))
        new_plan = np.stack(rows)  # (na, m, cols)
        x_next = self.ad @ xh[0] + self.bd @ u_k

        out = np.empty_like(z)
        out[off["x"] : off["x"] + lay.sizes["x"]] = np.concatenate([x_next[None], xh[:d]]).reshape(
            -1, cols
        )
        out[off["u"] : off["u"] + lay.sizes["u"]] = np.concatenate([u_k[None], uh[:d]]).reshape(
            -1, cols
        )
        out[off["xf"] : off["xf"] + n] = xf_new
        out[off["q"]] = q_new
        out[off["plans"] : off["plans"] + lay.sizes["plans"]] = np.concatenate(
            [new_plan[None], plans[: lay.n_plans - 1]]
        ).reshape(-1, cols)
        if lay.n_older:
            shifted = np.concatenate([plans[lay.n_plans - 1, last][None], older[:-1]])
            out[off["older"] :] = shifted.reshape(-1, cols)
        return out
