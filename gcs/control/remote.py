"""The ground station's remote controller: fixed-lag estimator and commands by age.

Each tick ``k`` (sans-IO: the caller passes the vehicle sample index):

1. The estimator advances its filtered estimate to stamp ``k - D`` (D = the S/C delay
   bound): it predicts with the command the actuator really applied at ``k - D - 1``
   (known from the echoes) and fuses ``y(k - D)`` if that packet arrived. Any packet with
   delay <= D has arrived by then, so only drops matter and the estimator's randomness is
   exactly Bernoulli.
2. It predicts forward to ``k + 1`` assuming that each command packet ``t`` is applied at
   age 0 (row 0 of the packet stamped ``t``); the integral of the tracking error advances.
3. For the packet stamped ``k + 1`` it computes one row per age ``a``: the command to apply
   if the packet is used at sample ``k + 1 + a``, with the gain ``K_a`` designed for that age
   mode, acting on the state predicted for that sample under the packet's own plan.
4. The last row (the oldest age a packet is used at) predicts its sample differently: each
   command it assumes since ``k - D`` is a blend, :data:`LAST_ROW_MEMORY` of the last row
   of the packet that would be in use if the link stayed at that age, and the rest what
   steps 2 and 3 assume. With only the age-0 assumption, a C/A link that stays at the
   bound is wrong at every sample and the loop diverges (docs/design.md, "Old ages").

The closed loop of exactly this law is what :mod:`gcs.verify.closedloop` builds for the exact
mean-square test; ``tests/gcs/verify/test_closedloop.py`` checks the two agree sample by
sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs.control.gains import GainSchedule
from gcs.control.interface import CommandSet, ControllerState
from gcs.model.plant import CAMERA_STATE_INDEX, camera_row

Vector = NDArray[np.float64]
#: The estimator predicts across at most this many samples between two steps.
MAX_CATCH_UP = 10_000
#: The weight the last row gives its own earlier rows in what it assumes was applied (step
#: 4 of the module docstring). On device.toml's gains the full loop's radius at constant
#: delay 3 is 1.028 with 0 and 0.996 with 0.2; with 0.3 and more the fault box's high-gain
#: corners lose it again (1.006), and with 1 a last row that is never used grows by itself
#: (1.005 a sample on a perfect link). docs/design.md, "Old ages", has the table.
LAST_ROW_MEMORY = 0.2


def steady_state(
    ad: NDArray[np.float64], bd: NDArray[np.float64], reference_rad: float
) -> tuple[Vector, Vector]:
    """Equilibrium ``(x_ss, u_ss)`` with the camera angle at the reference, least input norm.

    Solves ``[Ad - I, Bd; e3^T, 0] [x; u] = [0; r]`` in the least-squares/least-norm sense.
    """
    n, m = bd.shape
    top = np.hstack([ad - np.eye(n), bd])
    row = np.zeros((1, n + m))
    row[0, CAMERA_STATE_INDEX] = 1.0
    lhs = np.vstack([top, row])
    rhs = np.zeros(n + 1)
    rhs[-1] = reference_rad
    sol = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    return sol[:n], sol[n:]


@dataclass(frozen=True)
class StepMaps:
    """The linear maps one :meth:`RemoteController.step` applies (built once per schedule):
    the estimate at ``k`` from the filtered state and the planned commands
    ``u(k - D) .. u(k)``, and the packet's rows from
    ``[x_f(k - D), u(k - D) .. u(k), v(k - D) .. v(k + L), q, r]``, where ``v(t)`` is the
    last row (``L = n_ages - 1``) of the packet stamped ``t - L``. A batched loop applies the
    same maps to many runs at once."""

    to_now_x: NDArray[np.float64]
    to_now_u: NDArray[np.float64]
    rows: NDArray[np.float64]


class RemoteController:
    """Fault-tolerant remote controller for one vehicle (see the module docstring)."""

    def __init__(self, schedule: GainSchedule, history: int = 32) -> None:
        self.schedule = schedule
        self.a = schedule.a
        self.b = schedule.b
        self.c = schedule.c
        self.gain_l = schedule.estimator_matrix
        self.k = schedule.gain_matrices()
        self.n_ages = schedule.n_ages
        self.lag = schedule.sc_lag_samples
        self.dt_s = schedule.dt_s
        self.n_x, self.n_u = self.b.shape
        self.history = max(history, self.lag + self.n_ages + 4)
        self._meas: dict[int, Vector] = {}
        self._applied_age: dict[int, int | None] = {}
        self._applied_u: dict[int, Vector] = {}
        self._held: set[int] = set()
        self._plans: dict[int, NDArray[np.float64]] = {}
        self._xf = np.zeros(self.n_x)
        self._xf_stamp: int | None = None
        self._q = 0.0
        self._fused_stamp: int | None = None
        self._newest_meas: int | None = None
        self._sample = -1
        self._estimate = np.zeros(self.n_x)
        self._reference = 0.0
        self._restarting = False  # see reset()
        self._last_fused_y: Vector | None = None
        self._innovation: Vector | None = None  #: residual of the newest fused measurement
        #: What the estimate added to the measurement before a reset (see _restart_filter).
        self._correction: Vector | None = None
        # the equilibrium is linear in the reference: solve it once for 1 rad
        self._x_ss_per_rad, self._u_ss_per_rad = steady_state(self.a, self.b, 1.0)
        self._precompute()
        self._pruned_below: int | None = None
        #: The output row that measures the camera angle (None: no sensor sees it alone).
        self._camera_row = camera_row(self.c)

    # -- inputs -------------------------------------------------------------------------
    def on_measurement(self, stamp_sample: int, y: Vector) -> None:
        """A sensor packet for sample ``stamp_sample`` (any order, duplicates ignored)."""
        if self._xf_stamp is not None and stamp_sample <= self._xf_stamp:
            return  # older than the filter's horizon: nothing left to correct
        self._meas.setdefault(stamp_sample, np.asarray(y, dtype=float))
        if self._newest_meas is None or stamp_sample > self._newest_meas:
            self._newest_meas = stamp_sample

    def on_echo(self, sample: int, age: int | None, u: Vector | None) -> None:
        """The actuator applied ``u`` at ``sample`` from a packet of age ``age``.

        ``u`` None means only the age is known (the echo's record of earlier samples) and
        the command is read from the plan; ``age`` and ``u`` both None mean it held.
        """
        if age is None and u is None:
            self._held.add(sample)
        else:
            self._applied_age.setdefault(sample, age)
        if u is not None:
            self._applied_u[sample] = np.asarray(u, dtype=float)

    # -- the law ------------------------------------------------------------------------
    def _assumed(self, t: int) -> Vector:
        return self._row(t, 0)

    def _applied(self, t: int, depth: int = 0) -> Vector:
        u = self._applied_u.get(t)
        if u is not None:
            return u
        if t in self._held and depth < self.history:
            return self._applied(t - 1, depth + 1)
        age = self._applied_age.get(t)
        if age is not None:
            plan = self._plans.get(t - age)
            if plan is not None and age < len(plan):
                return np.asarray(plan[age])
        return self._assumed(t)

    def step(self, sample: int, reference_rad: float, offset: Vector | None = None) -> CommandSet:
        """Compute the packet stamped ``sample + 1``; call once per sample, in order.

        ``offset``: steer toward a model trajectory rather than the reference's equilibrium
        (:meth:`_rows_law`; :attr:`offset_size` long)."""
        tau = sample - self.lag
        if self._xf_stamp is None:
            self._xf_stamp = tau - 1
            if self._restarting:
                self._restart_filter(tau)
        if tau - self._xf_stamp > MAX_CATCH_UP:
            # a jump of the tick sample this large is a moved clock, not a gap to predict
            # across (and predicting across it would stall the loop); reset() is the cure
            self._xf_stamp = tau - 1
        while self._xf_stamp < tau:
            t = self._xf_stamp + 1
            xp = self.a @ self._xf + self.b @ self._applied(t - 1)
            y = self._meas.pop(t, None)
            if y is not None:
                residual = y - self.c @ xp
                xp = xp + self.gain_l @ residual
                self._fused_stamp = t
                self._last_fused_y = y
                self._innovation = residual
            self._xf = xp
            self._xf_stamp = t
        planned = np.concatenate([self._assumed(t) for t in range(tau, sample + 1)])
        last = self.n_ages - 1
        kept = np.concatenate([self._row(t - last, last) for t in range(tau, sample + 1 + last)])
        self._estimate = self._to_now_x @ self._xf + self._to_now_u @ planned
        self._q += self.dt_s * (reference_rad - float(self._estimate[CAMERA_STATE_INDEX]))
        self._reference = reference_rad
        w = np.concatenate([self._xf, planned, kept, [self._q, reference_rad]])
        flat = self._rows_map @ w
        if offset is not None:
            flat = flat + self._offset_map @ offset
        rows = flat.reshape(self.n_ages, self.n_u)
        stamp = sample + 1
        self._plans[stamp] = rows
        self._sample = sample
        self._prune(sample)
        return CommandSet(stamp=stamp, u_by_age=rows, gain_modes=tuple(range(self.n_ages)))

    def _row(self, t: int, age: int) -> Vector:
        """Row ``age`` of the packet stamped ``t`` (zero before the first packet)."""
        plan = self._plans.get(t)
        return plan[age] if plan is not None and age < len(plan) else np.zeros(self.n_u)

    def _rows_law(
        self,
        xf: Vector,
        planned: Vector,
        kept: Vector,
        q: float,
        reference_rad: float,
        offset: Vector | None = None,
    ) -> NDArray[np.float64]:
        """The packet's rows (steps 3 and 4 of the module docstring), written out: ``xf`` the
        filtered state at ``tau = k - D``, ``planned`` row 0 of the packets stamped
        ``tau .. k``, ``kept`` the last row of the packets stamped ``tau - L .. k``, ``q``
        the integral after this step's advance.

        The law steers toward the equilibrium of the reference, ``(x_ss, u_ss)``; with
        ``offset`` (:meth:`_split_offset`), toward a model trajectory ``(x_t, u_t)`` that
        differs from it by ``offset``: row ``a`` is ``u_t(k + 1 + a) + K_a [x - x_t(k + 1 +
        a); u_prev - u_t(k + a); q]`` and the integral runs on ``x_t,3 - x_3``."""
        m, lag, last = self.n_u, self.lag, self.n_ages - 1
        r = reference_rad
        x_ss, u_ss = r * self._x_ss_per_rad, r * self._u_ss_per_rad
        dx, du = self._split_offset(offset)
        x_t = [x_ss + d for d in dx]  # samples k + 1 .. k + 1 + L
        u_t = [u_ss + d for d in du]  # samples k .. k + 1 + L

        def command(age: int, x: Vector, u_prev: Vector, q_now: float) -> Vector:
            dz = np.concatenate([x - x_t[age], u_prev - u_t[age], [q_now]])
            return np.asarray(u_t[age + 1] + self.k[age] @ dz)

        assumed = [planned[i * m : (i + 1) * m] for i in range(lag + 1)]
        x = xf
        for u in assumed:
            x = self.a @ x + self.b @ u
        rows = np.zeros((self.n_ages, m))
        z_x, z_u, z_q = x, assumed[-1], q
        for a in range(last):
            rows[a] = command(a, z_x, z_u, z_q)
            z_q = z_q + self.dt_s * float(x_t[a][CAMERA_STATE_INDEX] - z_x[CAMERA_STATE_INDEX])
            z_x = self.a @ z_x + self.b @ rows[a]
            z_u = rows[a]
        # the last row: the same assumptions, blended with its own rows (step 4)
        others = assumed + [rows[a] for a in range(last)]
        z_x, z_q = xf, q
        u = others[0]
        for i, other in enumerate(others):
            own = kept[i * m : (i + 1) * m]
            u = LAST_ROW_MEMORY * own + (1.0 - LAST_ROW_MEMORY) * other
            if i > lag:  # the integral has advanced to k + 1 already
                target = x_t[i - lag - 1][CAMERA_STATE_INDEX]
                z_q = z_q + self.dt_s * float(target - z_x[CAMERA_STATE_INDEX])
            z_x = self.a @ z_x + self.b @ u
        rows[last] = command(last, z_x, u, z_q)
        return rows

    @property
    def offset_size(self) -> int:
        """Length of a trajectory offset: ``x`` at ``k + 1 .. k + 1 + L``, then ``u`` at
        ``k .. k + 1 + L``."""
        return int(self.n_ages * self.n_x + (self.n_ages + 1) * self.n_u)

    def _split_offset(self, offset: Vector | None) -> tuple[list[Vector], list[Vector]]:
        n, m, ages = self.n_x, self.n_u, self.n_ages
        if offset is None:
            return [np.zeros(n)] * ages, [np.zeros(m)] * (ages + 1)
        xs = offset[: ages * n].reshape(ages, n)
        us = offset[ages * n :].reshape(ages + 1, m)
        return list(xs), list(us)

    def _precompute(self) -> None:
        """The law's linear maps, built once: the step is then a few products.

        Prediction from the filtered stamp ``k - D`` with the planned commands
        ``u(k - D) .. u(k)``: the state at ``k`` (the estimate). The rows: linear in
        ``[x_f, planned, kept, q, r]`` (:meth:`_rows_law`), found by running it on the basis
        vectors (it is affine-free: ``x_ss`` and ``u_ss`` are linear in ``r``); the rows'
        response to a trajectory offset the same way.
        """
        n, m, lag = self.n_x, self.n_u, self.lag
        powers = [np.eye(n)]
        for _ in range(lag):
            powers.append(self.a @ powers[-1])
        self._to_now_x = powers[lag]
        self._to_now_u = np.zeros((n, (lag + 1) * m))
        for j in range(lag):
            self._to_now_u[:, j * m : (j + 1) * m] = powers[lag - 1 - j] @ self.b
        n_planned = (lag + 1) * m
        n_kept = (lag + self.n_ages) * m
        d = n + n_planned + n_kept + 2
        self._rows_map = np.zeros((self.n_ages * m, d))
        for i, e in enumerate(np.eye(d)):
            parts = np.split(e, np.cumsum([n, n_planned, n_kept, 1]))
            rows = self._rows_law(
                parts[0], parts[1], parts[2], float(parts[3][0]), float(parts[4][0])
            )
            self._rows_map[:, i] = rows.reshape(-1)
        self._offset_map = np.zeros((self.n_ages * m, self.offset_size))
        zeros = (np.zeros(n), np.zeros(n_planned), np.zeros(n_kept))
        for i, e in enumerate(np.eye(self.offset_size)):
            self._offset_map[:, i] = self._rows_law(*zeros, 0.0, 0.0, e).reshape(-1)

    @property
    def step_maps(self) -> StepMaps:
        return StepMaps(self._to_now_x, self._to_now_u, self._rows_map)

    def reset(self) -> None:
        """Start the estimator again from the next measurements.

        After a silence of the link, or when the vehicle's clock changed, the estimate, the
        plans and the record of applied commands are stale (or stamped in a clock that no
        longer holds). The next :meth:`step` starts the filter at the oldest measurement it
        then has and filters forward with the applied commands the echoes report. The state
        is read from that measurement by least squares plus the correction the estimate
        made to the last measurement before the reset: a sensor fault biases a single
        measurement, and the filter had learnt by how much. The integral of the tracking
        error is kept: it holds the compensation of the faults, which a gap does not change.
        """
        y = self._last_fused_y
        finite = y is not None and bool(np.all(np.isfinite(y)) and np.all(np.isfinite(self._xf)))
        self._correction = (
            self._xf - np.linalg.lstsq(self.c, y, rcond=None)[0]
            if finite and y is not None
            else None
        )
        for store in (self._meas, self._applied_age, self._applied_u, self._plans):
            store.clear()
        self._held.clear()
        self._xf_stamp = None
        self._fused_stamp = None
        self._newest_meas = None
        self._innovation = None
        self._restarting = True

    def _restart_filter(self, tau: int) -> None:
        """Place the filter at the oldest measurement within the history (after reset)."""
        self._restarting = False
        stamps = [
            k
            for k in self._meas
            if tau - self.history < k <= tau and bool(np.all(np.isfinite(self._meas[k])))
        ]
        if not stamps:
            self._xf = np.zeros(self.n_x)
            return
        first = min(stamps)
        y = self._meas.pop(first)
        self._xf = np.asarray(np.linalg.lstsq(self.c, y, rcond=None)[0], dtype=float)
        if self._correction is not None:
            self._xf = self._xf + self._correction
        self._xf_stamp = first
        self._fused_stamp = first

    def _prune(self, sample: int) -> None:
        floor = sample - self.history
        stores = (self._plans, self._applied_age, self._applied_u, self._meas)
        last = self._pruned_below
        if last is not None and 0 <= floor - last <= 4:
            # steps come once per sample: only the keys that just fell out go (a record
            # older than the floor can still come late, and goes at the next full pass)
            for key in range(last, floor):
                for store in stores:
                    store.pop(key, None)
                self._held.discard(key)
            if floor % self.history:
                self._pruned_below = floor
                return
        for store in stores:
            for key in [k for k in store if k < floor]:
                del store[key]
        self._held = {t for t in self._held if t >= floor}
        self._pruned_below = floor

    @property
    def state(self) -> ControllerState:
        known = [t for t in self._applied_u if t <= self._sample]
        return ControllerState(
            sample=self._sample,
            estimate=self._estimate.copy(),
            filtered_stamp=self._xf_stamp,
            fused_stamp=self._fused_stamp,
            sc_age=None if self._newest_meas is None else self._sample - self._newest_meas,
            integral=self._q,
            reference_rad=self._reference,
            echo_known_through=max(known) if known else None,
            innovation_rad=self._camera_innovation(),
        )

    def _camera_innovation(self) -> float | None:
        residual = self._innovation
        if residual is None or self._camera_row is None:
            return None
        return float(residual[self._camera_row])
