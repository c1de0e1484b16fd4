"""Many seeded runs of the virtual-clock loop at once, advanced together as arrays.

:func:`gcs.verify.simloop.run_loop` runs one seed sample by sample through the live
system's objects; it stays the reference. Here the runs of a Monte Carlo advance together,
one numpy step per sample for all of them, in two phases:

1. Per run, the link fates: the same :class:`gcs.model.linkmodel.LinkModel` draws, in the
   same order, from the same seeds as :func:`run_loop`, so a run sees the very same network.
   Everything that follows from the fates alone is worked out here, as integers: the command
   the actuator applies at each sample (a fresh row and its age, hold, safe), the
   measurement each controller step fuses, and where the controller's record of an applied
   command comes from (the echo, the history a later echo repeats, or its own plan). None of
   it depends on the plant's state, which is what lets the runs share one step.
2. All runs together: plant, faults and controller as arrays of shape ``(runs, ...)``.

Products are sums of columns (``acc += x[:, j] * m[:, j]``), never a BLAS matrix product: a
BLAS kernel may block rows differently for different batch sizes, while elementwise
operations give each run the same numbers whichever runs share its batch. So a run's result
is bit for bit the same in any grouping, and equal to the one-run loop's to rounding (its
``@`` products sum in another order; tests hold the two to 1e-9 relative and the decisions
exactly).

The sensor errors (noise, gyro bias and its drift) are drawn per run in phase 1, from the
same stream :func:`run_loop` draws them from; with ``keep_trace`` the camera angle of each
run is kept, as there.

Batched forms exist for :class:`gcs.control.remote.RemoteController` and
:class:`gcs.control.conventional.ConventionalController` (:func:`batch_law`); any other
controller (or a subclass, which may change the law) runs on the one-run loop
(:func:`run_many` falls back).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.control.conventional import ConventionalController
from gcs.control.remote import RemoteController, steady_state
from gcs.model.faults import Nonlinearity
from gcs.model.linkmodel import LinkModel
from gcs.model.plant import CAMERA_STATE_INDEX
from gcs.model.sensors import SensorErrorModel
from gcs.verify.simloop import (
    ECHO_HISTORY,
    GCS_TICK_FRACTION,
    VEHICLE_SEND_FRACTION,
    Controller,
    LoopSetup,
    RunResult,
    run_loop,
    run_streams,
)

Array = NDArray[np.float64]
Ints = NDArray[np.int64]

#: Actuator modes of the plan (``ApplyMode`` FRESH, HOLD, SAFE).
FRESH, HOLD, SAFE = 0, 1, 2
#: Where the remote controller's record of the command applied at a sample comes from: the
#: value the actuator really applied (told by an echo, or by an echo's history of ages),
#: row 0 of its own packet for that sample (nothing known), or nothing (zero).
SRC_TRUE, SRC_PLAN, SRC_ZERO = 0, 1, 2
#: A packet that never arrives arrives at this sample.
NEVER = np.iinfo(np.int64).max // 4


@dataclass(frozen=True)
class RemoteLaw:
    """:class:`RemoteController`'s law as matrices (see its module docstring)."""

    a: Array
    b: Array
    c: Array
    gain_l: Array
    to_now_x: Array
    to_now_u: Array
    rows: Array
    lag: int
    n_ages: int
    history: int
    dt_s: float

    @classmethod
    def of(cls, controller: RemoteController) -> RemoteLaw:
        maps = controller.step_maps
        return cls(
            controller.a,
            controller.b,
            controller.c,
            controller.gain_l,
            maps.to_now_x,
            maps.to_now_u,
            maps.rows,
            controller.lag,
            controller.n_ages,
            controller.history,
            controller.dt_s,
        )


@dataclass(frozen=True)
class ConventionalLaw:
    """:class:`ConventionalController`'s law as matrices."""

    ad: Array
    bd: Array
    c: Array
    gain_l: Array
    k: Array
    x_ss_per_rad: Array
    u_ss_per_rad: Array
    n_ages: int
    dt_s: float

    @classmethod
    def of(cls, controller: ConventionalController) -> ConventionalLaw:
        x_ss, u_ss = steady_state(controller.ad, controller.bd, 1.0)
        return cls(
            controller.ad,
            controller.bd,
            controller.c,
            controller.gain_l,
            controller.k,
            x_ss,
            u_ss,
            controller.n_ages,
            controller.dt_s,
        )


BatchLaw = RemoteLaw | ConventionalLaw


def batch_law(controller: object) -> BatchLaw | None:
    """The batched form of ``controller``'s law, or None when there is none (the exact
    classes only: a subclass may change the law)."""
    if type(controller) is RemoteController:
        return RemoteLaw.of(controller)
    if type(controller) is ConventionalController:
        return ConventionalLaw.of(controller)
    return None


def run_many(
    setup: LoopSetup,
    make_controller: Callable[[], Controller],
    duration_s: float,
    seeds: Sequence[int],
    keep_trace: bool = False,
) -> list[RunResult]:
    """One :class:`RunResult` per seed, as :func:`run_loop` gives it: batched when the
    controller has a batched form, else one run at a time."""
    law = batch_law(make_controller())
    if law is None:
        return [
            run_loop(setup, make_controller(), duration_s, s, keep_trace=keep_trace) for s in seeds
        ]
    return run_batch(setup, law, duration_s, seeds, keep_trace)


# --------------------------------------------------------------------------- phase 1


@dataclass(frozen=True)
class RunPlan:
    """What follows from one run's link fates alone (arrays over samples)."""

    mode: Ints  #: FRESH / HOLD / SAFE at each sample
    stamp: Ints  #: FRESH: the stamp of the packet whose row is applied
    age: Ints  #: FRESH: its age
    #: Remote controller: step k fuses y(k - lag); the applied command at k - lag - 1 is
    #: ``src_kind`` of sample/stamp ``src_t``.
    fuse: NDArray[np.bool_]
    src_kind: Ints
    src_t: Ints
    #: Conventional controller: the stamp of the measurement pending at step k, or -1.
    pending: Ints


def _fates(setup: LoopSetup, seed: int, n: int) -> tuple[Ints, Ints, Ints]:
    """Arrival samples of each sample's sensor packet, echo, and command (stamped k + 1),
    drawn exactly as :func:`run_loop` draws them (:data:`NEVER`: dropped)."""
    dt = setup.plant.dt_s
    s_sc, s_ca, _ = run_streams(seed)
    sc = LinkModel(setup.sc, int(s_sc.generate_state(1)[0]))
    ca = LinkModel(setup.ca, int(s_ca.generate_state(1)[0]))
    k = np.arange(n)
    now = np.asarray(k * dt, dtype=np.float64)
    # the sensor packet and the echo of each sample, in that order, at its send time
    sent = np.asarray(now + VEHICLE_SEND_FRACTION * dt, dtype=np.float64)
    sc_modes, sc_codes, _ = sc.draw_many(np.repeat(sent, 2))
    ca_modes, ca_codes, _ = ca.draw_many(np.asarray(now + GCS_TICK_FRACTION * dt, dtype=np.float64))
    arrival = np.where(sc_codes == 0, np.repeat(k, 2) + sc_modes, NEVER)
    command = np.where(ca_codes == 0, k + 1 + ca_modes, NEVER)
    return arrival[0::2], arrival[1::2], command


def _newest_arriving(arrival: Ints, stamps: Ints, n: int) -> Ints:
    """Per sample, the newest stamp among the packets arriving then (-1: none)."""
    out = np.full(n, -1, dtype=np.int64)
    arrived = arrival < n
    np.maximum.at(out, arrival[arrived], stamps[arrived])
    return out


def plan_run(setup: LoopSetup, seed: int, n: int, law: BatchLaw) -> RunPlan:
    """Phase 1 for one run (see the module docstring)."""
    status, echo, command = _fates(setup, seed, n)
    t = np.arange(n)
    # the actuator (gcs.model.actuator.AgeSelector): the newest packet received so far, a
    # row of it while its age is inside the table, else hold until the timeout, else safe
    held = np.maximum.accumulate(_newest_arriving(command, t + 1, n))
    fresh = (held >= 0) & (t - held < setup.n_ages)
    last_fresh = np.maximum.accumulate(np.where(fresh, t, -1))
    hold = ~fresh & (last_fresh >= 0) & (t - last_fresh < setup.timeout_samples)
    mode = np.where(fresh, FRESH, np.where(hold, HOLD, SAFE))
    stamp = np.where(fresh, held, -1)
    age = np.where(fresh, t - held, 0)
    fuse = np.zeros(n, dtype=bool)
    src_kind = np.full(n, SRC_ZERO, dtype=np.int64)
    src_t = np.zeros(n, dtype=np.int64)
    pending = np.full(n, -1, dtype=np.int64)
    if isinstance(law, RemoteLaw):
        tau = t - law.lag
        # a packet later than the filter's lag is refused (older than its horizon)
        fuse[tau >= 0] = status[tau[tau >= 0]] <= t[tau >= 0]
        src_kind, src_t = _sources(t - law.lag - 1, mode, echo, law.history)
    else:
        arriving = _newest_arriving(status, t, n)
        before = np.concatenate([[-1], np.maximum.accumulate(arriving)[:-1]])
        pending = np.where(arriving > before, arriving, -1)
    return RunPlan(mode, stamp, age, fuse, src_kind, src_t, pending)


def _sources(t0: Ints, mode: Ints, echo: Ints, history: int) -> tuple[Ints, Ints]:
    """Where ``RemoteController._applied(t0[k])`` takes its value from at each step ``k``.

    The echo of ``t`` gives the applied command itself; an echo of a later sample repeats
    its age (the command is then the row of the packet it names: the value applied) or says
    it held (then it is the command of ``t - 1``, looked up the same way, at most
    ``history`` deep); a safe sample's history says nothing. Without any of it, row 0 of the
    controller's own packet for ``t`` (zero before the first).
    """
    n = mode.size
    k = np.arange(n)
    # the first arrival of an echo that repeats each sample's age (or hold) in its history
    padded = np.concatenate([echo, np.full(ECHO_HISTORY, NEVER)])
    repeated = np.min([padded[b : b + n] for b in range(1, ECHO_HISTORY + 1)], axis=0)
    kind = np.full(n, -1, dtype=np.int64)
    t = t0.copy()
    open_ = np.ones(n, dtype=bool)
    for depth in range(history + 1):
        valid = open_ & (t >= 0)
        at = np.where(valid, t, 0)
        told = valid & (echo[at] <= k)
        info = valid & ~told & (mode[at] != SAFE) & (repeated[at] <= k)
        true = told | (info & (mode[at] == FRESH))
        walk = info & (mode[at] == HOLD) & (depth < history)
        kind[true] = SRC_TRUE
        open_ &= ~true
        done = open_ & ~walk
        kind[done] = np.where(t[done] >= 1, SRC_PLAN, SRC_ZERO)
        open_ &= walk
        if not open_.any():
            break
        t = np.where(open_, t - 1, t)
    src = np.where(kind == SRC_ZERO, 0, t)
    return kind, src


# --------------------------------------------------------------------------- phase 2


def _nonlinear(nl: Nonlinearity, v: Array) -> Array:
    """:meth:`Nonlinearity.apply` on a batch (runs, channels): the same expression, its
    channels chosen along the last axis."""
    out = nl.gain * v * np.cos(v)
    if nl.channels is not None:
        mask = np.zeros(v.shape[-1], dtype=bool)
        mask[list(nl.channels)] = True
        out = np.where(mask, out, 0.0)
    return out


def _mv(m: Array, x: Array) -> Array:
    """``x @ m.T`` for a batch of row vectors ``x`` (runs, cols), column by column (see the
    module docstring: each run's sums in one fixed order)."""
    acc = x[:, 0:1] * m[:, 0]
    for j in range(1, m.shape[1]):
        acc += x[:, j : j + 1] * m[:, j]
    return acc


@dataclass
class _Runs:
    """The state of the runs still going (rows), with their plans."""

    index: Ints  #: position of each row in the caller's seeds
    plans: dict[str, NDArray[Any]]
    arrays: dict[str, NDArray[np.float64]]  #: per-run state, axis 0 = run (or 1 for rings)
    rings: dict[str, NDArray[np.float64]]  #: (ring slot, run, ...)

    def keep(self, rows: NDArray[np.bool_]) -> None:
        self.index = self.index[rows]
        self.plans = {k: v[rows] for k, v in self.plans.items()}
        self.arrays = {k: v[rows] for k, v in self.arrays.items()}
        self.rings = {k: v[:, rows] for k, v in self.rings.items()}


def run_batch(
    setup: LoopSetup,
    law: BatchLaw,
    duration_s: float,
    seeds: Sequence[int],
    keep_trace: bool = False,
) -> list[RunResult]:
    """What :func:`run_loop` returns for each seed, all runs at once."""
    plant = setup.plant
    dt = plant.dt_s
    n = round(duration_s / dt)
    if not seeds:
        return []
    plans = [plan_run(setup, s, n, law) for s in seeds]
    ad, bd = plant.discrete()
    c = plant.c
    n_x, n_u = bd.shape
    count = len(seeds)
    stacked = {
        name: np.stack([getattr(p, name) for p in plans])
        for name in ("mode", "stamp", "age", "fuse", "src_kind", "src_t", "pending")
    }
    errors = setup.sensor_errors
    corrupted = errors is not None and errors.active
    if errors is not None and corrupted:
        # the draws run_loop's SensorErrorModel makes, sample by sample, all at once
        drawn = [SensorErrorModel(errors, dt, run_streams(s)[2]).draws(n) for s in seeds]
        stacked["sensor_bias"] = np.stack([b for b, _ in drawn])
        stacked["sensor_noise"] = np.stack([v for _, v in drawn])
    if isinstance(law, RemoteLaw):
        lookback = int(np.max(np.arange(n)[None, :] - stacked["src_t"], initial=0))
        slots = max(lookback, law.lag, n_u) + setup.n_ages + 4
        arrays = {"x": np.zeros((count, n_x)), "xf": np.zeros((count, n_x)), "q": np.zeros(count)}
    else:
        slots = setup.sc.settings.tau_max + setup.n_ages + 4
        arrays = {
            "x": np.zeros((count, n_x)),
            "xc": np.zeros((count, n_x)),
            "q": np.zeros(count),
            "uc": np.zeros((count, n_u)),
        }
    arrays["u_prev"] = np.zeros((count, n_u))
    arrays["err_sq"] = np.zeros(count)
    arrays["max_u"] = np.zeros((count, n_u))
    arrays["max_y"] = np.zeros(count)
    n_y = c.shape[0]
    runs = _Runs(
        np.arange(count),
        stacked,
        arrays,
        {
            "plans": np.zeros((slots, count, setup.n_ages, n_u)),
            "u": np.zeros((slots, count, n_u)),
            "y": np.zeros((slots, count, n_y)),
        },
    )
    holds = np.cumsum(stacked["mode"] == HOLD, axis=1)
    safes = np.cumsum(stacked["mode"] == SAFE, axis=1)
    faults = setup.faults
    act_nl, sen_nl = faults.actuator_nonlinearity, faults.sensor_nonlinearity
    low = None if setup.input_limit is None else -np.asarray(setup.input_limit)
    high = setup.input_limit
    bound = setup.divergence_bound
    results: list[RunResult | None] = [None] * count
    cam = CAMERA_STATE_INDEX
    cams = np.zeros((count, n)) if keep_trace else None
    refs = np.zeros(n)
    with np.errstate(all="ignore"):  # a diverging run may overflow before it is dropped
        for k in range(n):
            now = k * dt
            state = faults.at(now)
            theta, omega = np.asarray(state.theta), np.asarray(state.omega)
            r = setup.reference(now)
            p, a, rings = runs.plans, runs.arrays, runs.rings
            rows = np.arange(runs.index.size)
            mode = p["mode"][:, k]
            fresh_u = rings["plans"][p["stamp"][:, k] % slots, rows, p["age"][:, k]]
            u = np.where(
                (mode == FRESH)[:, None],
                fresh_u,
                np.where((mode == HOLD)[:, None], a["u_prev"], 0.0),
            )
            x = a["x"]
            y_true = _mv(c, x)
            y = omega * y_true + (_nonlinear(sen_nl, y_true) if sen_nl.active else 0.0)
            if corrupted:
                y = y + p["sensor_bias"][:, k] + p["sensor_noise"][:, k]
            rings["u"][k % slots] = u
            rings["y"][k % slots] = y
            if isinstance(law, RemoteLaw):
                _remote_step(law, k, r, runs, slots, rows)
            else:
                _conventional_step(law, k, r, runs, slots)
            cam_rad = x[:, cam]
            refs[k] = r
            if cams is not None:
                cams[runs.index, k] = cam_rad
            a["err_sq"] += (cam_rad - r) ** 2
            a["max_u"] = np.maximum(a["max_u"], np.abs(u))
            a["max_y"] = np.fmax(a["max_y"], np.abs(cam_rad))
            a["u_prev"] = u
            clipped = u if low is None or high is None else np.minimum(np.maximum(u, low), high)
            torque = theta * clipped + (_nonlinear(act_nl, clipped) if act_nl.active else 0.0)
            a["x"] = x_next = _mv(ad, x) + _mv(bd, torque)
            inside = np.all((x_next >= -bound) & (x_next <= bound), axis=1)
            if not inside.all():
                for gone in np.flatnonzero(~inside).tolist():
                    row, i = gone, int(runs.index[gone])
                    results[i] = RunResult(
                        True,
                        None,
                        k + 1,
                        tuple(float(v) for v in a["max_u"][row]),
                        float(a["max_y"][row]),
                        int(holds[i, k]) / (k + 1),
                        int(safes[i, k]),
                        *_traces(cams, refs, i, k + 1),
                    )
                runs.keep(inside)
                if runs.index.size == 0:
                    break
    a = runs.arrays
    for row, i in enumerate(runs.index.tolist()):
        results[i] = RunResult(
            False,
            float(np.sqrt(a["err_sq"][row] / max(1, n))),
            n,
            tuple(float(v) for v in a["max_u"][row]),
            float(a["max_y"][row]),
            int(holds[i, n - 1]) / max(1, n) if n else 0.0,
            int(safes[i, n - 1]) if n else 0,
            *_traces(cams, refs, i, n),
        )
    return [r for r in results if r is not None]


def _traces(
    cams: Array | None, refs: Array, run: int, samples: int
) -> tuple[Array | None, Array | None]:
    """Run ``run``'s camera angle and reference as :func:`run_loop` keeps them (zero after
    the sample it diverged at); None without traces."""
    if cams is None:
        return None, None
    ref = refs.copy()
    ref[samples:] = 0.0
    return cams[run], ref


def _remote_step(law: RemoteLaw, k: int, r: float, runs: _Runs, slots: int, rows: Ints) -> None:
    """One :meth:`RemoteController.step` for every run (the same expressions, batched)."""
    p, a, rings = runs.plans, runs.arrays, runs.rings
    kind, src = p["src_kind"][:, k], p["src_t"][:, k]
    applied = np.where(
        (kind == SRC_TRUE)[:, None],
        rings["u"][src % slots, rows],
        np.where((kind == SRC_PLAN)[:, None], rings["plans"][src % slots, rows, 0], 0.0),
    )
    xp = _mv(law.a, a["xf"]) + _mv(law.b, applied)
    fuse = p["fuse"][:, k]
    if fuse.any():
        y = rings["y"][(k - law.lag) % slots]
        fused = xp + _mv(law.gain_l, y - _mv(law.c, xp))
        xp = np.where(fuse[:, None], fused, xp)
    a["xf"] = xp
    n_u = law.b.shape[1]
    zeros = np.zeros((rows.size, n_u))
    planned = np.concatenate(
        [rings["plans"][t % slots, :, 0] if t >= 1 else zeros for t in range(k - law.lag, k + 1)],
        axis=1,
    )
    last = law.n_ages - 1
    kept = np.concatenate(
        [
            rings["plans"][(t - last) % slots, :, last] if t - last >= 1 else zeros
            for t in range(k - law.lag, k + 1 + last)
        ],
        axis=1,
    )
    estimate = _mv(law.to_now_x, xp) + _mv(law.to_now_u, planned)
    a["q"] = q = a["q"] + law.dt_s * (r - estimate[:, CAMERA_STATE_INDEX])
    w = np.concatenate([xp, planned, kept, q[:, None], np.full((rows.size, 1), r)], axis=1)
    rings["plans"][(k + 1) % slots] = _mv(law.rows, w).reshape(rows.size, law.n_ages, n_u)


def _conventional_step(law: ConventionalLaw, k: int, r: float, runs: _Runs, slots: int) -> None:
    """One :meth:`ConventionalController.step` for every run, and its packet (the same
    command at every age)."""
    p, a, rings = runs.plans, runs.arrays, runs.rings
    x_now = a["xc"]
    xc = _mv(law.ad, x_now) + _mv(law.bd, a["uc"])
    pending = p["pending"][:, k]
    has = pending >= 0
    if has.any():
        y = rings["y"][pending % slots, np.arange(pending.size)]
        xc = np.where(has[:, None], xc + _mv(law.gain_l, y - _mv(law.c, x_now)), xc)
    a["q"] = q = a["q"] + law.dt_s * (r - x_now[:, CAMERA_STATE_INDEX])
    x_ss = r * law.x_ss_per_rad
    u_ss = r * law.u_ss_per_rad
    u = u_ss + _mv(law.k, np.concatenate([xc - x_ss, q[:, None]], axis=1))
    a["xc"] = xc
    a["uc"] = u
    rings["plans"][(k + 1) % slots] = np.repeat(u[:, None, :], law.n_ages, axis=1)
