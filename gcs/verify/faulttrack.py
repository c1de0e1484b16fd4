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
) -> list[float | None]:
    """Per event, seconds from it until the estimate (at the tick it was known) is within
    ``tolerance`` of the truth in every ``estimated`` value, to the next event (None:
    never)."""
    t = np.asarray(samples, dtype=float) * dt_s
    v: NDArray[np.float64] = np.asarray(values, dtype=float).reshape(len(t), -1)
    mask = np.asarray(estimated, dtype=bool)
    out: list[float | None] = []
    for i, event in enumerate(events):
        end = events[i + 1].at_s if i + 1 < len(events) else duration_s
        inside = (t >= event.at_s) & (t < end)
        if not np.any(inside):
            out.append(None)
            continue
        truth = np.asarray(truth_at(faults, event.at_s + 1e-9, camera_output))
        # the truth of an event holds from its own time on; an earlier event's truth can
        # differ, which is the point: the estimate must move to the new one
        err = np.abs(v[inside] - truth)[:, mask]
        bad = np.flatnonzero(np.any(err > tolerance, axis=1))
        times = t[inside]
        if bad.size == 0:
            out.append(0.0)
        elif bad[-1] + 1 < times.size:
            out.append(float(times[bad[-1] + 1] - event.at_s))
        else:
            out.append(None)
    return out


def tracking_summary(
    events: Sequence[FaultEvent], runs: Sequence[Sequence[float | None]]
) -> list[dict[str, Any]]:
    """Per event over the runs: median and 95th percentile of the time to the truth (runs
    that never got there counted apart, as if at infinity in the percentile)."""
    out = []
    for i, event in enumerate(events):
        times = [r[i] for r in runs if i < len(r)]
        found = [x for x in times if x is not None]
        padded = np.array([x if x is not None else np.inf for x in times], dtype=float)
        out.append(
            {
                "at_s": event.at_s,
                "kind": event.kind,
                "runs": len(times),
                "never": len(times) - len(found),
                "median_s": _finite(np.median(padded)) if times else None,
                "p95_s": _finite(np.percentile(padded, 95)) if times else None,
                "worst_s": _finite(np.max(padded)) if times else None,
            }
        )
    return out


def _finite(value: float) -> float | None:
    """JSON has no infinity: a time never reached is None."""
    v = float(value)
    return v if np.isfinite(v) else None
