"""The whole loop on a virtual clock: true plant, both links, actuator, a controller.

Uses the same sans-IO objects as the live system (``GimbalPhysics``, ``LinkModel``,
``AgeSelector``, the controller) wired together sample by sample, with the timing of the
wire: the vehicle samples at ``k dt``, the ground station ticks a few milliseconds later and
stamps its packet ``k + 1``. A 20 s run takes a fraction of a second.
"""

from __future__ import annotations

import math
from collections import defaultdict, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from gcs.model.actuator import AgeSelector, ApplyMode
from gcs.model.faults import FaultModel
from gcs.model.linkmodel import LinkConfig, LinkModel
from gcs.model.physics import GimbalPhysics
from gcs.model.plant import CAMERA_STATE_INDEX, PlantModel
from gcs.model.sensors import SensorErrorModel, SensorErrors

#: Offsets inside a sample period (fraction of dt) of the vehicle's send and the GCS tick.
VEHICLE_SEND_FRACTION = 0.05
GCS_TICK_FRACTION = 0.3
#: Samples before its own whose applied command each echo repeats (as on the wire).
ECHO_HISTORY = 4
_UNKNOWN = object()
_HELD = object()


class Controller(Protocol):
    def on_measurement(self, stamp_sample: int, y: NDArray[np.float64]) -> None: ...
    def on_echo(self, sample: int, age: int | None, u: NDArray[np.float64] | None) -> None: ...
    def step(self, sample: int, reference_rad: float) -> object: ...


@dataclass(frozen=True)
class RunResult:
    diverged: bool
    rms_error_rad: float | None
    samples: int
    max_abs_input: tuple[float, ...]
    max_abs_output_rad: float
    hold_fraction: float
    safe_samples: int
    camera_rad: NDArray[np.float64] | None = None
    reference_rad: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class LoopSetup:
    plant: PlantModel
    faults: FaultModel
    sc: LinkConfig
    ca: LinkConfig
    reference: Callable[[float], float]
    input_limit: NDArray[np.float64] | None
    n_ages: int
    timeout_samples: int
    divergence_bound: float = 10.0
    #: Noise, gyro bias and drift of the sensors (None: exact measurements).
    sensor_errors: SensorErrors | None = None


def run_streams(
    seed: int,
) -> tuple[np.random.SeedSequence, np.random.SeedSequence, np.random.SeedSequence]:
    """The seed streams of one run: the S/C link, the C/A link, the sensor errors (a third
    stream after the links' two: seeded runs without sensor errors keep their draws)."""
    s_sc, s_ca, s_sensors = np.random.SeedSequence(seed).spawn(3)
    return s_sc, s_ca, s_sensors


def run_loop(
    setup: LoopSetup,
    controller: Controller,
    duration_s: float,
    seed: int,
    keep_trace: bool = False,
    x0: NDArray[np.float64] | None = None,
) -> RunResult:
    """Run one seeded closed loop for ``duration_s`` and report its tracking error."""
    dt = setup.plant.dt_s
    n_samples = round(duration_s / dt)
    s_sc, s_ca, s_sensors = run_streams(seed)
    sc = LinkModel(setup.sc, int(s_sc.generate_state(1)[0]))
    ca = LinkModel(setup.ca, int(s_ca.generate_state(1)[0]))
    errors = setup.sensor_errors
    sensors = (
        SensorErrorModel(errors, dt, s_sensors) if errors is not None and errors.active else None
    )
    physics = GimbalPhysics(setup.plant, setup.faults, setup.input_limit, x0, sensors)
    selector = AgeSelector(setup.plant.n_inputs, setup.n_ages, setup.timeout_samples)
    to_gcs: dict[int, list[tuple[str, int, Any]]] = defaultdict(list)
    to_vehicle: dict[int, list[tuple[int, NDArray[np.float64]]]] = defaultdict(list)
    err_sq = 0.0
    # running max of |u| per input; NaN, once seen, stays (as np.maximum would keep it)
    max_u = [0.0] * setup.plant.n_inputs
    max_y = 0.0
    holds = 0
    safe = 0
    recent_ages: deque[int | object] = deque([_UNKNOWN] * ECHO_HISTORY, ECHO_HISTORY)
    cam = np.zeros(n_samples) if keep_trace else None
    refs = np.zeros(n_samples) if keep_trace else None
    # Bound methods and constants out of the loop: this body runs 2000 times a run.
    sc_draw, ca_draw = sc.draw, ca.draw
    receive, choose = selector.receive, selector.choose
    measure, step, diverged = physics.measure, physics.step, physics.diverged
    on_measurement, on_echo = controller.on_measurement, controller.on_echo
    controller_step, reference = controller.step, setup.reference
    bound = setup.divergence_bound
    fresh, hold = ApplyMode.FRESH, ApplyMode.HOLD
    send_offset, tick_offset = VEHICLE_SEND_FRACTION * dt, GCS_TICK_FRACTION * dt
    for k in range(n_samples):
        now = k * dt
        for stamp, table in to_vehicle.pop(k, ()):
            receive(stamp, table)
        mode, age, u = choose(k)
        if mode is hold:
            holds += 1
        elif mode is not fresh:
            safe += 1
        y = measure()
        age_now = age if mode is fresh else None
        echo = (u, age_now, tuple(recent_ages))
        recent_ages.appendleft(
            age_now if age_now is not None else _HELD if mode is hold else _UNKNOWN
        )
        t_send = now + send_offset
        for kind, item in (("status", y), ("echo", echo)):
            delay, why, duplicate = sc_draw(t_send)
            if not why:
                to_gcs[k + delay].append((kind, k, item))
                if duplicate:
                    to_gcs[k + delay].append((kind, k, item))
        for kind, stamp, payload in to_gcs.pop(k, ()):
            if kind == "status":
                on_measurement(stamp, payload)
            else:
                u_now, age_then, history = payload
                on_echo(stamp, age_then, u_now)
                for back, old in enumerate(history, start=1):
                    if old is _HELD:
                        on_echo(stamp - back, None, None)
                    elif old is not _UNKNOWN:
                        on_echo(stamp - back, int(old), None)
        r = reference(now)
        cmd = controller_step(k, r)
        delay, why, _ = ca_draw(now + tick_offset)
        if not why:
            stamp = cmd.stamp  # type: ignore[attr-defined]
            to_vehicle[stamp + delay].append((stamp, cmd.u_by_age))  # type: ignore[attr-defined]
        cam_rad = float(physics.x[CAMERA_STATE_INDEX])
        err_sq += (cam_rad - r) ** 2
        if cam is not None and refs is not None:
            cam[k] = cam_rad
            refs[k] = r
        for i, v in enumerate(u.tolist()):
            v = abs(v)
            if v > max_u[i] or v != v:
                max_u[i] = v
        max_y = max(max_y, abs(cam_rad))
        step(u)
        if diverged(bound):
            return RunResult(
                True, None, k + 1, tuple(max_u), max_y, holds / (k + 1), safe, cam, refs
            )
    rms = math.sqrt(err_sq / max(1, n_samples))
    return RunResult(
        False, rms, n_samples, tuple(max_u), max_y, holds / max(1, n_samples), safe, cam, refs
    )
