"""The numbers of a run: tracking errors, time in each supervisor state, delays and losses."""

from __future__ import annotations

import math
import statistics
from collections import Counter
from collections.abc import Sequence
from typing import Any

from gcs.report.run import LinkSeries, VehicleRun
from gcs.station.supervisor import State

#: The supervisor's states, in the order of the figures.
STATES = tuple(s.value for s in State)


def rms(values: Sequence[float]) -> float | None:
    """Root mean square of the finite values (None: there are none)."""
    finite = [x for x in values if math.isfinite(x)]
    return math.sqrt(statistics.fmean(x * x for x in finite)) if finite else None


def true_errors(v: VehicleRun) -> list[float]:
    """Reference minus the true camera angle at the same vehicle sample."""
    truth = {round(t / v.dt_s): x[2] for t, x in v.truth}
    out = []
    for t, ref, _, _ in v.ticks:
        angle = truth.get(round(t / v.dt_s))
        if angle is not None:
            out.append(ref - angle)
    return out


def time_in_states(v: VehicleRun, end_s: float) -> dict[str, float]:
    """Seconds spent in each supervisor state (from the state records' log times)."""
    out: dict[str, float] = dict.fromkeys(STATES, 0.0)
    changes: list[tuple[float, str]] = []
    for t, state in v.states:
        if not changes or changes[-1][1] != state:
            changes.append((t, state))
    for (t, state), nxt in zip(changes, [*changes[1:], (end_s, "")], strict=False):
        out[state] = out.get(state, 0.0) + max(0.0, nxt[0] - t)
    return out


def delay_stats(link: LinkSeries) -> dict[str, Any]:
    """Packets received and lost, the loss share, the delay's mean, median, maximum and
    histogram (samples)."""
    delays = [d for _, d in link.received]
    n = len(delays)
    lost = len(link.lost_s)
    counts = Counter(delays)
    return {
        "received": n,
        "lost": lost,
        "loss": lost / (n + lost) if n + lost else None,
        "mean": statistics.fmean(delays) if delays else None,
        "median": statistics.median(delays) if delays else None,
        "max": max(delays) if delays else None,
        "histogram": {d: counts[d] for d in sorted(counts)},
    }
