"""The gain schedule file written by ``gcs design`` and read by ``gcs run`` / ``gcs verify``.

JSON, versioned, with the scenario's fingerprint so that gains designed for one scenario are
refused for another. Holds the per-age feedback gains, the estimator, the certified set,
the formulation, solver and timings.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.errors import UsageError
from gcs.faultbox import NetGainBox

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

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, default=_json_default)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json() + "\n")

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "gains") -> GainSchedule:
        try:
            if data.get("version") != FORMAT_VERSION:
                raise UsageError(f"{where}: version: expected {FORMAT_VERSION}, "
                                 f"got {data.get('version')!r}")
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
        try:
            data = json.loads(Path(p).read_text())
        except FileNotFoundError:
            raise UsageError(f"{p}: file: no such file") from None
        except json.JSONDecodeError as exc:
            raise UsageError(f"{p}: json: {exc}") from None
        if not isinstance(data, dict):
            raise UsageError(f"{p}: json: expected an object")
        schedule = cls.from_dict(data, p)
        if fingerprint is not None and schedule.scenario_fingerprint != fingerprint:
            raise UsageError(
                f"{p}: scenario_fingerprint: designed for scenario "
                f"{schedule.scenario_name!r} ({schedule.scenario_fingerprint}), not this one "
                f"({fingerprint}); run gcs design again")
        return schedule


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
