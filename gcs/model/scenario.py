"""Scenario files (TOML): plant, faults, links, reference, timeouts, design set.

``load_scenario(path)`` validates a file into frozen dataclasses. Every problem raises
:class:`ScenarioError` naming the file and the dotted field, so command-line tools print
one line and exit with status 2.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

from gcs.errors import UsageError, short_repr
from gcs.model.faults import FaultEvent, FaultModel, FaultState, Nonlinearity
from gcs.model.linkmodel import Blackout, GilbertElliott, LinkChange, LinkConfig, LinkSettings
from gcs.model.markov import PartialTransitionMatrix, TransitionMatrixError, parse_entries
from gcs.model.plant import CAMERA_STATE_INDEX, PlantModel
from gcs.model.sensors import SensorErrors

SensorSet = Literal["camera", "full"]
SENSOR_ROWS: dict[str, tuple[int, ...]] = {"camera": (CAMERA_STATE_INDEX,), "full": (0, 1, 2, 3)}


class ScenarioError(UsageError):
    """A scenario file that cannot be used; ``str()`` is the one line to print."""

    def __init__(self, path: str, field_name: str, message: str) -> None:
        self.path = path
        self.field = field_name
        self.message = message
        super().__init__(f"{path}: {field_name}: {message}")


@dataclass(frozen=True)
class Step:
    at_s: float
    value_rad: float


@dataclass(frozen=True)
class Sine:
    amplitude_rad: float
    frequency_hz: float
    start_s: float = 0.0


@dataclass(frozen=True)
class Reference:
    """Reference for the camera channel: steps, each smoothed, plus an optional sine.

    With ``smoothing_s`` = tau > 0 every step is a first-order rise,
    ``r(t) = sum_i (v_i - v_{i-1}) (1 - exp(-(t - t_i) / tau))``, so that the commands a
    step asks for stay inside the amplitude the design's sectors are taken over.
    """

    steps: tuple[Step, ...] = ()
    sine: Sine | None = None
    smoothing_s: float = 0.0

    def at(self, now_s: float) -> float:
        value = 0.0
        previous = 0.0
        for step in self.steps:
            if step.at_s <= now_s:
                rise = 1.0
                if self.smoothing_s > 0:
                    rise = -math.expm1(-(now_s - step.at_s) / self.smoothing_s)
                value += (step.value_rad - previous) * rise
            previous = step.value_rad
        if self.sine is not None and now_s >= self.sine.start_s:
            value += self.sine.amplitude_rad * math.sin(
                2 * math.pi * self.sine.frequency_hz * (now_s - self.sine.start_s)
            )
        return value


@dataclass(frozen=True)
class DesignSet:
    """The fault box and nonlinearity amplitudes the design is asked to certify."""

    theta_min: tuple[float, ...]
    theta_max: tuple[float, ...]
    omega_min: float
    omega_max: float
    #: Amplitude bounds (rad) within which the sectors of g and f are taken; None = global.
    input_bound: float | None
    output_bound_rad: float | None
    #: Samples the estimator waits before fusing a measurement (None: the design's default,
    #: the S/C delay bound, plus 2 with a single sensor so that late echoes are in).
    estimator_lag_samples: int | None = None
    #: Guaranteed-cost weights on the design state ``[x, u_prev, q]`` and on the input
    #: (None: the synthesis defaults, :class:`gcs.design.synthesis.Weights`).
    state_weights: tuple[float, ...] | None = None
    input_weights: tuple[float, ...] | None = None
    #: The links the design certifies: ``"any"``, every delay chain within each link's
    #: bound; ``"scenario"``, the links' own partly known matrices (points, intervals and
    #: "?" as written). Either way every arrival from the link's up to 1.
    links: str = "any"


#: Values of ``design.links``.
DESIGN_LINKS = ("any", "scenario")


@dataclass(frozen=True)
class BankSettings:
    """How ``gcs design --bank`` designs the schedules for sub-boxes of the fault box (None:
    as ``[design]``). Not part of the gains' fingerprint: the bank file records them."""

    state_weights: tuple[float, ...] | None = None
    input_weights: tuple[float, ...] | None = None


@dataclass(frozen=True)
class VehicleSettings:
    #: Without a usable command for this long the vehicle goes to its safe state.
    command_timeout_s: float = 0.2
    #: Commands are normalised torques in [-1, 1]; this is the torque of 1.0, per input.
    input_full_scale: tuple[float, ...] = (1.0, 1.0)


@dataclass(frozen=True)
class GcsSettings:
    telemetry_timeout_s: float = 0.3
    sync_timeout_s: float = 2.0
    #: Loss-rate excess (absolute) over the designed loss before the link counts as outside.
    loss_margin: float = 0.05


@dataclass(frozen=True)
class Scenario:
    name: str
    path: str
    description: str
    plant: PlantModel
    sensor_set: SensorSet
    faults: FaultModel
    sc: LinkConfig
    ca: LinkConfig
    reference: Reference
    design: DesignSet
    vehicle: VehicleSettings = field(default_factory=VehicleSettings)
    gcs: GcsSettings = field(default_factory=GcsSettings)
    duration_s: float = 20.0
    fingerprint: str = ""
    #: Noise, gyro bias and drift of the sensors (all zero: the exact model).
    sensor_errors: SensorErrors | None = None
    bank: BankSettings = field(default_factory=BankSettings)

    @property
    def errors(self) -> SensorErrors:
        """:attr:`sensor_errors`, or the exact sensors when the file has none."""
        if self.sensor_errors is None:
            return SensorErrors.exact(self.plant.n_outputs)
        return self.sensor_errors

    @property
    def dt_s(self) -> float:
        return self.plant.dt_s

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.plant.dt_s


class _Reader:
    """Reads typed values out of nested TOML tables, raising ScenarioError with the path."""

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, name: str, message: str) -> ScenarioError:
        return ScenarioError(self.path, name, message)

    def table(
        self, data: Mapping[str, Any], key: str, prefix: str, required: bool = True
    ) -> dict[str, Any]:
        name = f"{prefix}{key}"
        if key not in data:
            if required:
                raise self.fail(name, "missing table")
            return {}
        value = data[key]
        if not isinstance(value, dict):
            raise self.fail(name, "expected a table")
        return value

    def keys(self, data: Mapping[str, Any], allowed: set[str], prefix: str) -> None:
        for key in data:
            if key not in allowed:
                allowed_list = ", ".join(sorted(allowed))
                raise self.fail(f"{prefix}{key}", f"unknown key (allowed: {allowed_list})")

    def number(
        self,
        data: Mapping[str, Any],
        key: str,
        prefix: str,
        *,
        default: float | None = None,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
    ) -> float:
        name = f"{prefix}{key}"
        if key not in data:
            if default is None:
                raise self.fail(name, "missing value")
            return default
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(name, f"expected a number, got {short_repr(value)}")
        try:
            x = float(value)
        except OverflowError:  # a TOML integer beyond any float
            raise self.fail(name, "must be finite, got an integer too large") from None
        if not math.isfinite(x):
            raise self.fail(name, f"must be finite, got {x}")
        if lo is not None and (x < lo or (lo_open and x == lo)):
            raise self.fail(name, f"must be {'>' if lo_open else '>='} {lo:g}, got {x:g}")
        if hi is not None and x > hi:
            raise self.fail(name, f"must be <= {hi:g}, got {x:g}")
        return x

    def integer(
        self,
        data: Mapping[str, Any],
        key: str,
        prefix: str,
        *,
        default: int | None = None,
        lo: int | None = None,
        hi: int | None = None,
    ) -> int:
        """A whole number (an integer, or a float with no fraction such as ``2.0``)."""
        x = self.number(
            data,
            key,
            prefix,
            default=None if default is None else float(default),
            lo=None if lo is None else float(lo),
            hi=None if hi is None else float(hi),
        )
        if x != int(x):
            raise self.fail(f"{prefix}{key}", f"must be a whole number, got {x:g}")
        return int(x)

    def vector(
        self,
        data: Mapping[str, Any],
        key: str,
        prefix: str,
        length: int,
        *,
        lo: float | None = None,
        hi: float | None = None,
    ) -> tuple[float, ...]:
        name = f"{prefix}{key}"
        if key not in data:
            raise self.fail(name, "missing value")
        value = data[key]
        if not isinstance(value, list) or len(value) != length:
            raise self.fail(name, f"expected a list of {length} numbers")
        return tuple(self._element(v, f"{name}[{i}]", lo, hi) for i, v in enumerate(value))

    def _element(self, value: Any, name: str, lo: float | None, hi: float | None) -> float:
        return self.number({"": value}, "", name, lo=lo, hi=hi)

    def matrix(
        self, data: Mapping[str, Any], key: str, prefix: str, rows: int | None, cols: int | None
    ) -> tuple[tuple[float, ...], ...]:
        name = f"{prefix}{key}"
        value = data.get(key)
        if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
            raise self.fail(name, "expected a matrix (list of rows)")
        if rows is not None and len(value) != rows:
            raise self.fail(name, f"expected {rows} rows, got {len(value)}")
        width = cols if cols is not None else len(value[0])
        out = []
        for i, row in enumerate(value):
            if len(row) != width:
                raise self.fail(name, f"row {i + 1} has {len(row)} entries, expected {width}")
            out.append(
                tuple(self._element(v, f"{name}[{i}][{j}]", None, None) for j, v in enumerate(row))
            )
        return tuple(out)

    def string(
        self,
        data: Mapping[str, Any],
        key: str,
        prefix: str,
        default: str | None = None,
        choices: tuple[str, ...] | None = None,
    ) -> str:
        name = f"{prefix}{key}"
        if key not in data:
            if default is None:
                raise self.fail(name, "missing value")
            return default
        value = data[key]
        if not isinstance(value, str):
            raise self.fail(name, f"expected a string, got {short_repr(value)}")
        if choices is not None and value not in choices:
            raise self.fail(name, f"must be one of {', '.join(choices)}, got {short_repr(value)}")
        return value

    def array_of_tables(
        self, data: Mapping[str, Any], key: str, prefix: str
    ) -> list[dict[str, Any]]:
        value = data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail(f"{prefix}{key}", "expected an array of tables ([[...]])")
        return value


def _nonlinearity(
    r: _Reader, data: Mapping[str, Any], prefix: str, channels: tuple[int, ...] | None
) -> Nonlinearity:
    r.keys(data, {"kind", "gain"}, prefix)
    kind = r.string(data, "kind", prefix, default="none", choices=("none", "v_cos_v"))
    gain = r.number(data, "gain", prefix, default=0.0, lo=-10.0, hi=10.0)
    return Nonlinearity(kind=cast(Any, kind), gain=gain, channels=channels)


def _fault_state(
    r: _Reader,
    data: Mapping[str, Any],
    prefix: str,
    n_inputs: int,
    n_outputs: int,
    camera: int,
    default: FaultState | None,
) -> FaultState:
    theta = (
        r.vector(data, "theta", prefix, n_inputs, lo=0.0, hi=1.0)
        if "theta" in data
        else (default.theta if default else tuple([1.0] * n_inputs))
    )
    if "omega" in data:
        raw = data["omega"]
        if isinstance(raw, list):
            omega = r.vector(data, "omega", prefix, n_outputs, lo=0.0, hi=1.0)
        else:
            w = r.number(data, "omega", prefix, lo=0.0, hi=1.0)
            omega = tuple(w if i == camera else 1.0 for i in range(n_outputs))
    else:
        omega = default.omega if default else tuple([1.0] * n_outputs)
    return FaultState(theta=theta, omega=omega)


def _link_settings(
    r: _Reader, data: Mapping[str, Any], prefix: str, base: LinkSettings | None
) -> LinkSettings:
    arrival = r.number(
        data, "arrival", prefix, default=base.arrival if base else None, lo=0.0, hi=1.0
    )
    if "delay_modes" in data:
        raw = data["delay_modes"]
        if not isinstance(raw, list) or not all(isinstance(row, list) for row in raw):
            raise r.fail(f"{prefix}delay_modes", "expected a matrix (list of rows)")
        try:
            entries = parse_entries(raw)
            modes = PartialTransitionMatrix(entries)
        except TransitionMatrixError as exc:
            raise r.fail(f"{prefix}delay_modes", str(exc)) from None
        except TypeError:
            raise r.fail(f"{prefix}delay_modes", "expected a matrix (list of rows)") from None
        except OverflowError:  # a TOML integer beyond any float
            raise r.fail(f"{prefix}delay_modes", "an entry is an integer too large") from None
    elif base is not None:
        modes = base.delay_modes
    else:
        raise r.fail(f"{prefix}delay_modes", "missing value")
    bursts = base.bursts if base else None
    if "bursts" in data:
        b = r.table(data, "bursts", prefix)
        bp = f"{prefix}bursts."
        r.keys(b, {"p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad"}, bp)
        bursts = GilbertElliott(
            p_good_to_bad=r.number(b, "p_good_to_bad", bp, lo=0.0, hi=1.0),
            p_bad_to_good=r.number(b, "p_bad_to_good", bp, lo=0.0, hi=1.0),
            loss_good=r.number(b, "loss_good", bp, default=0.0, lo=0.0, hi=1.0),
            loss_bad=r.number(b, "loss_bad", bp, default=1.0, lo=0.0, hi=1.0),
        )
    dup = r.number(
        data,
        "duplicate_probability",
        prefix,
        default=base.duplicate_probability if base else 0.0,
        lo=0.0,
        hi=1.0,
    )
    return LinkSettings(
        arrival=arrival, delay_modes=modes, bursts=bursts, duplicate_probability=dup
    )


_LINK_KEYS = {"arrival", "delay_modes", "bursts", "duplicate_probability"}


def _link(r: _Reader, data: Mapping[str, Any], name: str, dt_s: float) -> LinkConfig:
    prefix = f"links.{name}."
    r.keys(data, _LINK_KEYS | {"initial_mode", "timeline", "blackouts"}, prefix)
    settings = _link_settings(r, data, prefix, None)
    initial = r.integer(data, "initial_mode", prefix, default=0, lo=0, hi=settings.tau_max)
    timeline: list[LinkChange] = []
    current = settings
    for i, item in enumerate(r.array_of_tables(data, "timeline", prefix)):
        p = f"{prefix}timeline[{i}]."
        r.keys(item, _LINK_KEYS | {"at_s"}, p)
        at_s = r.number(item, "at_s", p, lo=0.0)
        if timeline and at_s < timeline[-1].at_s:
            raise r.fail(f"{p}at_s", "timeline entries must be in time order")
        current = _link_settings(r, item, p, current)
        if current.tau_max != settings.tau_max:
            raise r.fail(f"{p}delay_modes", "the number of delay modes cannot change on a timeline")
        timeline.append(LinkChange(at_s, current))
    blackouts = []
    for i, item in enumerate(r.array_of_tables(data, "blackouts", prefix)):
        p = f"{prefix}blackouts[{i}]."
        r.keys(item, {"start_s", "duration_s"}, p)
        blackouts.append(
            Blackout(
                r.number(item, "start_s", p, lo=0.0),
                r.number(item, "duration_s", p, lo=0.0, lo_open=True),
            )
        )
    return LinkConfig(
        name=name,
        dt_s=dt_s,
        settings=settings,
        initial_mode=initial,
        timeline=tuple(timeline),
        blackouts=tuple(blackouts),
    )


_TOP_KEYS = {
    "name",
    "description",
    "duration_s",
    "plant",
    "faults",
    "links",
    "reference",
    "design",
    "vehicle",
    "gcs",
    "sensor_errors",
    "bank",
}

#: ``[sensor_errors]`` keys, each a pair (axis 1, axis 2), and their ranges: angles read by
#: encoders, rates by MEMS gyros (see :mod:`gcs.model.sensors`).
_SENSOR_ERROR_KEYS: dict[str, tuple[float, float]] = {
    "angle_noise_rad": (0.0, 1.0),
    "rate_noise_rad_s": (0.0, 1.0),
    "gyro_bias_rad_s": (-1.0, 1.0),
    "gyro_drift_rad_s_per_sqrt_s": (0.0, 1.0),
}


def _axis_pair(r: _Reader, data: Mapping[str, Any], key: str) -> tuple[float, float]:
    if key not in data:
        return (0.0, 0.0)
    lo, hi = _SENSOR_ERROR_KEYS[key]
    first, second = r.vector(data, key, "sensor_errors.", 2, lo=lo, hi=hi)
    return (first, second)


def _sensor_errors(r: _Reader, data: Mapping[str, Any], plant: PlantModel) -> SensorErrors | None:
    """The ``[sensor_errors]`` table on the channels of the sensor set (None: no table)."""
    if not data:
        return None
    r.keys(data, set(_SENSOR_ERROR_KEYS), "sensor_errors.")
    angle, rate, bias, drift = (_axis_pair(r, data, key) for key in _SENSOR_ERROR_KEYS)
    return SensorErrors.for_sensor_rows(plant.sensor_rows, angle, rate, bias, drift)


def parse_scenario(data: Mapping[str, Any], path: str) -> Scenario:
    """Validate a parsed TOML document into a :class:`Scenario`."""
    r = _Reader(path)
    r.keys(data, _TOP_KEYS, "")
    name = r.string(data, "name", "", default=Path(path).stem)
    if not name or not name.isprintable() or any(c in name for c in "/\\"):
        # it names log records and the cached gains' file
        raise r.fail(
            "name", f"must be a non-empty printable name without / or \\, got {short_repr(name)}"
        )
    description = r.string(data, "description", "", default="")
    duration_s = r.number(data, "duration_s", "", default=20.0, lo=0.0, lo_open=True)

    p = r.table(data, "plant", "")
    r.keys(p, {"a", "b", "dt_s", "sensors"}, "plant.")
    a = r.matrix(p, "a", "plant.", None, None)
    if len(a) != len(a[0]):
        raise r.fail("plant.a", f"must be square, got {len(a)}x{len(a[0])}")
    if len(a) != 4:
        raise r.fail("plant.a", "the gimbal model has 4 states (angle 1, rate 1, angle 2, rate 2)")
    b = r.matrix(p, "b", "plant.", len(a), 2)
    dt_s = r.number(p, "dt_s", "plant.", lo=1e-4, hi=1.0)
    sensor_set = cast(
        SensorSet, r.string(p, "sensors", "plant.", default="camera", choices=("camera", "full"))
    )
    plant = PlantModel(a_cont=a, b_cont=b, sensor_rows=SENSOR_ROWS[sensor_set], dt_s=dt_s)
    # |exp(M)| <= exp(|M|) for the zero-order-hold exponent M = [[A, B], [0, 0]] dt: a
    # bound past 700 (exp(709) is the largest float) could make the sampled plant infinite
    norm = dt_s * max(sum(abs(v) for v in (*ra, *rb)) for ra, rb in zip(a, b, strict=True))
    if norm > 700.0:
        big_a = max(abs(v) for row in a for v in row) >= max(abs(v) for row in b for v in row)
        raise r.fail(
            "plant.a" if big_a else "plant.b",
            f"too large for dt_s = {dt_s:g} (the sampled plant would grow by up to "
            f"exp({norm:.3g}) in one sample)",
        )
    n_in, n_out = plant.n_inputs, plant.n_outputs
    camera = plant.camera_output_index

    f = r.table(data, "faults", "", required=False)
    r.keys(
        f, {"theta", "omega", "actuator_nonlinearity", "sensor_nonlinearity", "timeline"}, "faults."
    )
    initial = _fault_state(r, f, "faults.", n_in, n_out, camera, None)
    events: list[FaultEvent] = []
    state = initial
    for i, item in enumerate(r.array_of_tables(f, "timeline", "faults.")):
        pre = f"faults.timeline[{i}]."
        r.keys(item, {"at_s", "theta", "omega"}, pre)
        at_s = r.number(item, "at_s", pre, lo=0.0)
        if events and at_s < events[-1].at_s:
            raise r.fail(f"{pre}at_s", "timeline entries must be in time order")
        state = _fault_state(r, item, pre, n_in, n_out, camera, state)
        events.append(FaultEvent(at_s, state))
    faults = FaultModel(
        initial=initial,
        timeline=tuple(events),
        actuator_nonlinearity=_nonlinearity(
            r,
            r.table(f, "actuator_nonlinearity", "faults.", required=False),
            "faults.actuator_nonlinearity.",
            None,
        ),
        sensor_nonlinearity=_nonlinearity(
            r,
            r.table(f, "sensor_nonlinearity", "faults.", required=False),
            "faults.sensor_nonlinearity.",
            (camera,),
        ),
    )

    links = r.table(data, "links", "")
    r.keys(links, {"sc", "ca"}, "links.")
    sc = _link(r, r.table(links, "sc", "links."), "sc", dt_s)
    ca = _link(r, r.table(links, "ca", "links."), "ca", dt_s)

    ref = r.table(data, "reference", "", required=False)
    r.keys(ref, {"steps", "sine", "smoothing_s"}, "reference.")
    steps = []
    for i, item in enumerate(r.array_of_tables(ref, "steps", "reference.")):
        pre = f"reference.steps[{i}]."
        r.keys(item, {"at_s", "value_rad"}, pre)
        steps.append(
            Step(
                r.number(item, "at_s", pre, lo=0.0),
                r.number(item, "value_rad", pre, lo=-1.0, hi=1.0),
            )
        )
    sine = None
    if "sine" in ref:
        s = r.table(ref, "sine", "reference.")
        pre = "reference.sine."
        r.keys(s, {"amplitude_rad", "frequency_hz", "start_s"}, pre)
        sine = Sine(
            r.number(s, "amplitude_rad", pre, lo=0.0, hi=1.0),
            r.number(s, "frequency_hz", pre, lo=0.0, hi=10.0),
            r.number(s, "start_s", pre, default=0.0, lo=0.0),
        )
    reference = Reference(
        steps=tuple(sorted(steps, key=lambda st: st.at_s)),
        sine=sine,
        smoothing_s=r.number(ref, "smoothing_s", "reference.", default=0.0, lo=0.0, hi=60.0),
    )

    d = r.table(data, "design", "", required=False)
    pre = "design."
    r.keys(
        d,
        {
            "theta_min",
            "theta_max",
            "omega_min",
            "omega_max",
            "input_bound",
            "output_bound_rad",
            "estimator_lag_samples",
            "state_weights",
            "input_weights",
            "links",
        },
        pre,
    )
    theta_min = (
        r.vector(d, "theta_min", pre, n_in, lo=0.0, hi=1.0)
        if "theta_min" in d
        else tuple([1.0] * n_in)
    )
    theta_max = (
        r.vector(d, "theta_max", pre, n_in, lo=0.0, hi=1.0)
        if "theta_max" in d
        else tuple([1.0] * n_in)
    )
    for i, (lo, hi) in enumerate(zip(theta_min, theta_max, strict=True)):
        if lo > hi:
            raise r.fail(f"design.theta_min[{i}]", f"{lo:g} exceeds theta_max {hi:g}")
    omega_min = r.number(d, "omega_min", pre, default=1.0, lo=0.0, hi=1.0)
    omega_max = r.number(d, "omega_max", pre, default=1.0, lo=0.0, hi=1.0)
    if omega_min > omega_max:
        raise r.fail("design.omega_min", f"{omega_min:g} exceeds omega_max {omega_max:g}")
    design = DesignSet(
        theta_min=theta_min,
        theta_max=theta_max,
        omega_min=omega_min,
        omega_max=omega_max,
        input_bound=r.number(d, "input_bound", pre, lo=0.0, lo_open=True)
        if "input_bound" in d
        else None,
        output_bound_rad=r.number(d, "output_bound_rad", pre, lo=0.0, lo_open=True)
        if "output_bound_rad" in d
        else None,
        estimator_lag_samples=r.integer(d, "estimator_lag_samples", pre, lo=0, hi=50)
        if "estimator_lag_samples" in d
        else None,
        state_weights=r.vector(d, "state_weights", pre, plant.n_states + n_in + 1, lo=1e-9)
        if "state_weights" in d
        else None,
        input_weights=r.vector(d, "input_weights", pre, n_in, lo=1e-9)
        if "input_weights" in d
        else None,
        links=r.string(d, "links", pre, default="any", choices=DESIGN_LINKS),
    )

    v = r.table(data, "vehicle", "", required=False)
    r.keys(v, {"command_timeout_s", "input_full_scale"}, "vehicle.")
    vehicle = VehicleSettings(
        command_timeout_s=r.number(
            v, "command_timeout_s", "vehicle.", default=0.2, lo=0.0, lo_open=True
        ),
        input_full_scale=r.vector(v, "input_full_scale", "vehicle.", n_in, lo=1e-6)
        if "input_full_scale" in v
        else tuple([1.0] * n_in),
    )
    g = r.table(data, "gcs", "", required=False)
    r.keys(g, {"telemetry_timeout_s", "sync_timeout_s", "loss_margin"}, "gcs.")
    gcs = GcsSettings(
        telemetry_timeout_s=r.number(
            g, "telemetry_timeout_s", "gcs.", default=0.3, lo=0.0, lo_open=True
        ),
        sync_timeout_s=r.number(g, "sync_timeout_s", "gcs.", default=2.0, lo=0.0, lo_open=True),
        loss_margin=r.number(g, "loss_margin", "gcs.", default=0.05, lo=0.0, hi=1.0),
    )
    sensor_errors = _sensor_errors(r, r.table(data, "sensor_errors", "", required=False), plant)
    bk = r.table(data, "bank", "", required=False)
    r.keys(bk, {"state_weights", "input_weights"}, "bank.")
    bank = BankSettings(
        state_weights=r.vector(bk, "state_weights", "bank.", plant.n_states + n_in + 1, lo=1e-9)
        if "state_weights" in bk
        else None,
        input_weights=r.vector(bk, "input_weights", "bank.", n_in, lo=1e-9)
        if "input_weights" in bk
        else None,
    )
    fingerprint = hashlib.sha256(
        json.dumps(_design_relevant(data), sort_keys=True).encode()
    ).hexdigest()[:16]
    return Scenario(
        name=name,
        path=path,
        description=description,
        plant=plant,
        sensor_set=sensor_set,
        faults=faults,
        sc=sc,
        ca=ca,
        reference=reference,
        design=design,
        vehicle=vehicle,
        gcs=gcs,
        duration_s=duration_s,
        fingerprint=fingerprint,
        sensor_errors=sensor_errors,
        bank=bank,
    )


def _design_relevant(data: Mapping[str, Any]) -> dict[str, Any]:
    """The parts of a scenario that a gain schedule depends on (for its fingerprint)."""
    links = data.get("links", {})
    return {
        "plant": data.get("plant"),
        "design": data.get("design"),
        # the sectors of the nonlinearities shape the certified box
        "nonlinearities": {
            k: data.get("faults", {}).get(k)
            for k in ("actuator_nonlinearity", "sensor_nonlinearity")
        },
        "vehicle": data.get("vehicle"),
        "links": {
            k: {kk: links.get(k, {}).get(kk) for kk in ("arrival", "delay_modes")}
            for k in ("sc", "ca")
        },
    }


def read_scenario_data(path: str | Path) -> dict[str, Any]:
    """The TOML document of a scenario file, not yet validated (see :func:`load_scenario`)."""
    p = str(path)
    try:
        with open(p, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(p, "file", "no such file") from None
    except OSError as exc:
        raise ScenarioError(p, "file", exc.strerror or str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(p, "toml", str(exc)) from None
    except UnicodeDecodeError as exc:  # tomllib decodes the bytes first
        raise ScenarioError(p, "toml", f"not UTF-8 text (byte {exc.start})") from None
    except RecursionError:
        raise ScenarioError(p, "toml", "nested too deeply") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises :class:`ScenarioError` on any problem."""
    return parse_scenario(read_scenario_data(path), str(path))
