"""The gain schedule file written by ``gcs design`` and read by ``gcs run`` / ``gcs verify``.

JSON, versioned, with the scenario's fingerprint so that gains designed for one scenario are
refused for another. Holds the per-age feedback gains, the estimator, the certified set,
the formulation, solver and timings.
"""

from __future__ import annotations

import json
import math
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.errors import UsageError, load_json_object, short_repr
from gcs.model.faultbox import NetGainBox
from gcs.model.linkset import LinkSet
from gcs.model.markov import Entry, PartialTransitionMatrix, TransitionMatrixError
from gcs.model.scenario import Scenario

FORMAT_VERSION = 1


@dataclass(frozen=True)
class CertifiedSet:
    """What the certificate covers: the fault box and sectors, their amplitudes, the links."""

    box: NetGainBox
    input_bound: float | None
    output_bound_rad: float | None
    ca_arrival: float
    sc_arrival: float
    ca_completions: int
    note: str = ""
    #: The delay-mode chains certified on each side within its delay bound (entries as in a
    #: scenario: a number, None for "?", ``[lo, hi]``), for every arrival from the side's
    #: ``*_arrival`` up to 1. None (files written before link sets): the scenario's own
    #: matrices at exactly those arrivals.
    sc_chains: tuple[tuple[Entry, ...], ...] | None = None
    ca_chains: tuple[tuple[Entry, ...], ...] | None = None

    def link_sets(self, scenario: Scenario) -> tuple[LinkSet, LinkSet]:
        """(S/C, C/A) as certified; for a file without link sets, the scenario's links."""
        sides = []
        for link, chains, arrival in (
            (scenario.sc, self.sc_chains, self.sc_arrival),
            (scenario.ca, self.ca_chains, self.ca_arrival),
        ):
            matrix = (
                link.settings.delay_modes if chains is None else PartialTransitionMatrix(chains)
            )
            sides.append(LinkSet(link.settings.tau_max, matrix, arrival))
        return sides[0], sides[1]


@dataclass(frozen=True)
class GainSchedule:
    """Everything the ground station needs to run the designed controller."""

    scenario_name: str
    scenario_fingerprint: str
    dt_s: float
    n_ages: int
    sc_lag_samples: int
    ad: tuple[tuple[float, ...], ...]
    bd_nominal: tuple[tuple[float, ...], ...]
    c_nominal: tuple[tuple[float, ...], ...]
    #: One (n_u x n_z) gain per age row of a command packet; z = [x, u_prev, q].
    gains: tuple[tuple[tuple[float, ...], ...], ...]
    estimator_gain: tuple[tuple[float, ...], ...]
    certified: CertifiedSet
    formulation: str
    solver: str
    timings_s: dict[str, float] = field(default_factory=dict)
    certificate: dict[str, Any] = field(default_factory=dict)
    version: int = FORMAT_VERSION

    def gain_matrices(self) -> list[NDArray[np.float64]]:
        return [np.array(k, dtype=float) for k in self.gains]

    @property
    def a(self) -> NDArray[np.float64]:
        return np.array(self.ad, dtype=float)

    @property
    def b(self) -> NDArray[np.float64]:
        return np.array(self.bd_nominal, dtype=float)

    @property
    def c(self) -> NDArray[np.float64]:
        return np.array(self.c_nominal, dtype=float)

    @property
    def estimator_matrix(self) -> NDArray[np.float64]:
        return np.array(self.estimator_gain, dtype=float)

    def model_gains(
        self, bd: NDArray[np.float64], c: NDArray[np.float64], camera_row: int
    ) -> tuple[tuple[float, ...], float]:
        """The net gains the controller's model assumes, per actuator and on the camera
        channel: ``bd_nominal = bd diag(theta_hat)``, ``c_nominal[camera] = s_hat c[camera]``
        for the true plant's ``bd`` and ``c``. The design takes them at its box's centre;
        a box narrowed afterwards (:mod:`gcs.design.patterns`) keeps the gains and so these."""
        b_hat, c_hat = self.b, self.c
        theta = tuple(
            float(b_hat[:, i] @ bd[:, i] / (bd[:, i] @ bd[:, i])) for i in range(bd.shape[1])
        )
        row = c[camera_row]
        sensor = float(c_hat[camera_row] @ row / (row @ row))
        return theta, sensor

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, default=_json_default)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json() + "\n")

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "gains") -> GainSchedule:
        try:
            if data.get("version") != FORMAT_VERSION:
                raise UsageError(
                    f"{where}: version: expected {FORMAT_VERSION}, "
                    f"got {short_repr(data.get('version'))}"
                )
            _validate(data, where)
            cert_fields = _tuples(data["certified"])
            cert_fields["box"] = NetGainBox(**cert_fields["box"])
            cert = CertifiedSet(**cert_fields)
            fields = {k: v for k, v in data.items() if k != "certified"}
            fields = _tuples(fields, keep=("timings_s", "certificate"))
            schedule = cls(certified=cert, **fields)
        except UsageError:
            raise
        except KeyError as exc:
            raise UsageError(f"{where}: {exc.args[0]}: missing field") from None
        except TypeError as exc:
            raise UsageError(f"{where}: {exc}") from None
        schedule._check(where)
        return schedule

    def _check(self, where: str) -> None:
        n_u, n_x = np.shape(self.bd_nominal)[1], len(self.ad)
        n_z = n_x + n_u + 1
        if len(self.gains) != self.n_ages:
            raise UsageError(f"{where}: gains: expected {self.n_ages} matrices (one per age)")
        for i, k in enumerate(self.gains):
            if np.shape(k) != (n_u, n_z):
                raise UsageError(f"{where}: gains[{i}]: expected shape {n_u}x{n_z}")
            if not np.all(np.isfinite(np.array(k, dtype=float))):
                raise UsageError(f"{where}: gains[{i}]: not finite")
        if np.shape(self.estimator_gain)[0] != n_x:
            raise UsageError(f"{where}: estimator_gain: expected {n_x} rows")
        if not (0 < self.dt_s < 1 and math.isfinite(self.dt_s)):
            raise UsageError(f"{where}: dt_s: must be in (0, 1)")

    @classmethod
    def load(cls, path: str | Path, fingerprint: str | None = None) -> GainSchedule:
        """Read a gains file; with ``fingerprint``, refuse gains designed for another scenario."""
        p = str(path)
        schedule = cls.from_dict(load_json_object(p), p)
        if fingerprint is not None and schedule.scenario_fingerprint != fingerprint:
            raise UsageError(
                f"{p}: scenario_fingerprint: designed for scenario "
                f"{schedule.scenario_name!r} ({schedule.scenario_fingerprint}), not this one "
                f"({fingerprint}); run gcs design again"
            )
        return schedule


class _Fields:
    """Checks of the values in a gains file, each failing as ``FILE: field: problem``."""

    def __init__(self, where: str) -> None:
        self.where = where

    def fail(self, name: str, message: str) -> UsageError:
        return UsageError(f"{self.where}: {name}: {message}")

    def keys(self, data: dict[str, Any], cls: type, prefix: str) -> None:
        """No unknown field, and every field without a default present."""
        known = {f.name: f for f in fields(cls)}
        for key in data:
            if key not in known:
                raise self.fail(f"{prefix}{key}", "unknown field")
        for name, f in known.items():
            if name not in data and f.default is MISSING and f.default_factory is MISSING:
                raise self.fail(f"{prefix}{name}", "missing field")

    def table(self, value: Any, name: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(name, f"expected an object, got {short_repr(value)}")
        return value

    def string(self, value: Any, name: str) -> None:
        if not isinstance(value, str):
            raise self.fail(name, f"expected a string, got {short_repr(value)}")

    def number(
        self, value: Any, name: str, lo: float | None = None, hi: float | None = None
    ) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(name, f"expected a number, got {short_repr(value)}")
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            raise self.fail(name, f"not finite ({short_repr(value)})")
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            raise self.fail(name, f"must be in [{lo}, {hi}], got {x:g}")
        return x

    def integer(self, value: Any, name: str, lo: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"expected an integer, got {short_repr(value)}")
        if value < lo:
            raise self.fail(name, f"must be >= {lo}, got {value}")
        return value

    def chains(self, value: Any, name: str) -> None:
        """A partly known transition matrix: rows of numbers, nulls and [lo, hi] pairs."""
        if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
            raise self.fail(name, "expected a matrix (list of rows)")
        rows = []
        for i, row in enumerate(value):
            cells: list[Entry] = []
            for j, v in enumerate(row):
                if v is None:
                    cells.append(None)
                elif isinstance(v, list) and len(v) == 2:
                    lo = self.number(v[0], f"{name}[{i}][{j}][0]")
                    hi = self.number(v[1], f"{name}[{i}][{j}][1]")
                    cells.append((lo, hi))
                else:
                    cells.append(self.number(v, f"{name}[{i}][{j}]"))
            rows.append(tuple(cells))
        try:
            PartialTransitionMatrix(tuple(rows))
        except TransitionMatrixError as exc:
            raise self.fail(name, str(exc)) from None

    def vector(self, value: Any, name: str, length: int) -> None:
        if not isinstance(value, list) or len(value) != length:
            raise self.fail(name, f"expected a list of {length} numbers")
        for i, v in enumerate(value):
            self.number(v, f"{name}[{i}]")

    def matrix(self, value: Any, name: str, rows: int | None, cols: int | None) -> tuple[int, int]:
        """Check a matrix of finite numbers; returns its shape."""
        if not isinstance(value, list) or not value or not all(isinstance(r, list) for r in value):
            raise self.fail(name, "expected a matrix (list of rows)")
        if rows is not None and len(value) != rows:
            raise self.fail(name, f"expected shape {rows}x{cols}, got {len(value)} rows")
        width = cols if cols is not None else len(value[0])
        if width == 0:
            raise self.fail(name, "expected a matrix (list of rows), got empty rows")
        for i, row in enumerate(value):
            if len(row) != width:
                raise self.fail(
                    name, f"expected shape {len(value)}x{width}, row {i} has {len(row)} entries"
                )
            for j, v in enumerate(row):
                self.number(v, f"{name}[{i}][{j}]")
        return len(value), width


def _validate(data: dict[str, Any], where: str) -> None:
    """Every field of a gains file has the type and shape the controller needs, so that a
    bad file is one named error when it is loaded, never a crash once the loop runs."""
    f = _Fields(where)
    f.keys(data, GainSchedule, "")
    for name in ("scenario_name", "scenario_fingerprint", "formulation", "solver"):
        f.string(data[name], name)
    f.number(data["dt_s"], "dt_s")
    n_ages = f.integer(data["n_ages"], "n_ages", 1)
    f.integer(data["sc_lag_samples"], "sc_lag_samples", 0)
    n_x, _ = f.matrix(data["ad"], "ad", None, None)
    if len(data["ad"][0]) != n_x:
        raise f.fail("ad", f"must be square, got {n_x}x{len(data['ad'][0])}")
    _, n_u = f.matrix(data["bd_nominal"], "bd_nominal", n_x, None)
    n_y, _ = f.matrix(data["c_nominal"], "c_nominal", None, n_x)
    f.matrix(data["estimator_gain"], "estimator_gain", n_x, n_y)
    gains = data["gains"]
    if not isinstance(gains, list) or len(gains) != n_ages:
        raise f.fail("gains", f"expected {n_ages} matrices (one per age)")
    for i, k in enumerate(gains):
        f.matrix(k, f"gains[{i}]", n_u, n_x + n_u + 1)
    cert = f.table(data["certified"], "certified")
    f.keys(cert, CertifiedSet, "certified.")
    box = f.table(cert["box"], "certified.box")
    f.keys(box, NetGainBox, "certified.box.")
    for name in ("fault_scale", "sector_scale", "omega_min", "omega_max"):
        f.number(box[name], f"certified.box.{name}")
    for name in ("theta_min", "theta_max"):
        f.vector(box[name], f"certified.box.{name}", n_u)
    for name in ("g_sector", "f_sector"):
        f.vector(box[name], f"certified.box.{name}", 2)
    for name in ("input_bound", "output_bound_rad"):
        if cert[name] is not None:
            f.number(cert[name], f"certified.{name}", lo=0.0)
    for name in ("ca_arrival", "sc_arrival"):
        f.number(cert[name], f"certified.{name}", lo=0.0, hi=1.0)
    f.integer(cert["ca_completions"], "certified.ca_completions", 0)
    for name in ("sc_chains", "ca_chains"):
        if cert.get(name) is not None:
            f.chains(cert[name], f"certified.{name}")
    if "note" in cert:
        f.string(cert["note"], "certified.note")
    if "timings_s" in data:
        for key, value in f.table(data["timings_s"], "timings_s").items():
            f.number(value, f"timings_s.{key}")
    if "certificate" in data:
        f.table(data["certificate"], "certificate")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.floating | np.integer):
        return value.item()
    raise TypeError(f"cannot serialise {type(value).__name__}")


def _tuples(data: dict[str, Any], keep: tuple[str, ...] = ()) -> dict[str, Any]:
    def conv(v: Any) -> Any:
        if isinstance(v, list):
            return tuple(conv(x) for x in v)
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        return v

    return {k: (v if k in keep else conv(v)) for k, v in data.items()}


def matrix_tuple(m: NDArray[np.float64]) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in np.atleast_2d(m))
