"""How fast a fault estimate finds the truth: after the faults appear (the first move of
the reference: nothing is identifiable at rest) and after each change of the scenario's
fault timeline, the time until every estimated value is within a tolerance of the truth
and stays there until the next change."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.model.faults import FaultModel
from gcs.model.scenario import Reference

#: Within this of the truth (absolute: effectiveness factors are in [0, 1]).
TOLERANCE = 0.05


@dataclass(frozen=True)
class FaultEvent:
    """From ``at_s`` the faults are as they then are; ``kind``: ``appear`` or ``change``."""

    at_s: float
    kind: str


def fault_events(faults: FaultModel, reference: Reference, duration_s: float) -> list[FaultEvent]:
    """The first move of the reference, then every change of the timeline within the run."""
    starts = [s.at_s for s in reference.steps]
    if reference.sine is not None:
        starts.append(reference.sine.start_s)
    events = [FaultEvent(min(starts), "appear")] if starts else []
    events += [FaultEvent(e.at_s, "change") for e in faults.timeline if e.at_s < duration_s]
    return sorted(events, key=lambda e: e.at_s)


def truth_at(faults: FaultModel, now_s: float, camera_output: int) -> tuple[float, ...]:
    """``(omega of the camera channel, theta_1 .. theta_m)`` in force at ``now_s``."""
    state = faults.at(now_s)
    return (state.omega[camera_output], *state.theta)


def _settle(times: NDArray[np.float64], bad: NDArray[np.bool_], at_s: float) -> float | None:
    """Seconds from ``at_s`` to the first time after which ``bad`` is never true again."""
    idx = np.flatnonzero(bad)
    if idx.size == 0:
        return 0.0
    if idx[-1] + 1 < times.size:
        return float(times[idx[-1] + 1] - at_s)
    return None


def time_to_truth(
    samples: Sequence[int],
    values: Sequence[Sequence[float]],
    dt_s: float,
    faults: FaultModel,
    events: Sequence[FaultEvent],
    duration_s: float,
    camera_output: int,
    estimated: Sequence[bool],
    tolerance: float = TOLERANCE,
) -> list[dict[str, float | None]]:
    """Per event, seconds from it until the estimate (at the tick it was known) is within
    ``tolerance`` of the truth and stays there to the next event (None: it does not): for
    each estimated value (``omega``, ``theta1`` ...) and for ``all`` of them at once."""
    t = np.asarray(samples, dtype=float) * dt_s
    v: NDArray[np.float64] = np.asarray(values, dtype=float).reshape(len(t), -1)
    names = value_names(v.shape[1])
    keep = [i for i, e in enumerate(estimated) if e]
    out: list[dict[str, float | None]] = []
    for i, event in enumerate(events):
        end = events[i + 1].at_s if i + 1 < len(events) else duration_s
        inside = (t >= event.at_s) & (t < end)
        if not np.any(inside):
            out.append({name: None for name in ("all", *(names[k] for k in keep))})
            continue
        truth = np.asarray(truth_at(faults, event.at_s + 1e-9, camera_output))
        bad = np.abs(v[inside] - truth) > tolerance
        times = t[inside]
        row = {"all": _settle(times, np.any(bad[:, keep], axis=1), event.at_s)}
        for k in keep:
            row[names[k]] = _settle(times, bad[:, k], event.at_s)
        out.append(row)
    return out


def value_names(count: int) -> list[str]:
    """``omega``, ``theta1``, ``theta2`` ... for the columns of an estimate trace."""
    return ["omega", *(f"theta{j + 1}" for j in range(count - 1))]


def _stats(times: Sequence[float | None]) -> dict[str, Any]:
    found = [x for x in times if x is not None]
    padded = np.array([x if x is not None else np.inf for x in times], dtype=float)
    if not times:
        return {"median_s": None, "p95_s": None, "worst_s": None, "never": 0}
    return {
        "median_s": _finite(np.percentile(padded, 50, method="higher")),
        "p95_s": _finite(np.percentile(padded, 95, method="higher")),
        "worst_s": _finite(np.max(padded)),
        "never": len(times) - len(found),
    }


def tracking_summary(
    events: Sequence[FaultEvent], runs: Sequence[Sequence[dict[str, float | None]]]
) -> list[dict[str, Any]]:
    """Per event over the runs, for ``all`` values and each: the median and 95th percentile
    of the time to the truth (a run that never got there counts as infinitely late, and as
    ``never``)."""
    out = []
    for i, event in enumerate(events):
        rows = [r[i] for r in runs if i < len(r)]
        names = list(rows[0]) if rows else []
        out.append(
            {
                "at_s": event.at_s,
                "kind": event.kind,
                "runs": len(rows),
                **{name: _stats([r.get(name) for r in rows]) for name in names},
            }
        )
    return out


def _finite(value: float) -> float | None:
    """JSON has no infinity: a time never reached is None."""
    v = float(value)
    return v if np.isfinite(v) else None
