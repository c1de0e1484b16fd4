"""Where the camera points: per reference step, how far the true camera angle settles from
the value asked for, how far it overshoots and how long it takes to settle.

For step ``i`` of the scenario's reference (from ``v_{i-1}`` to ``v_i`` at ``t_i``; ``v_{-1}
= 0``), up to the next change ``T_i`` (the next step, the sine's start or the run's end):

* steady-state error: ``(v_i - mean(angle over [T_i - window, T_i))) / |v_i - v_{i-1}|``,
  the share of the step it falls short by (signed: negative when it goes past);
* overshoot: ``max((angle - v_i) sign(v_i - v_{i-1})) / |v_i - v_{i-1}|`` over the step, not
  below 0;
* settling time: from ``t_i`` until the angle stays within ``band`` of the step around
  ``v_i`` up to ``T_i`` (None: it does not).

A run that ends first ends the last step (``T_i`` is then the run's end). Steps held too
short for the window, or of zero size, are left out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.model.scenario import Reference

#: The window before the next change that "steady state" is averaged over.
WINDOW_S = 1.0
#: Settled: within this share of the step.
SETTLE_BAND = 0.05


@dataclass(frozen=True)
class StepWindow:
    """One reference step and the time up to the next change."""

    at_s: float
    end_s: float
    value_rad: float
    size_rad: float


@dataclass(frozen=True)
class StepPointing:
    """How one run pointed during one step."""

    error_share: float  #: steady-state error as a share of the step (signed)
    overshoot_share: float
    settling_s: float | None


def step_windows(
    reference: Reference, duration_s: float, window_s: float = WINDOW_S
) -> list[StepWindow]:
    """The steps the pointing is measured on (see the module docstring)."""
    steps = list(reference.steps)
    out = []
    previous = 0.0
    for i, step in enumerate(steps):
        end = min(steps[i + 1].at_s if i + 1 < len(steps) else duration_s, duration_s)
        if reference.sine is not None and reference.sine.start_s > step.at_s:
            end = min(end, reference.sine.start_s)
        size = step.value_rad - previous
        previous = step.value_rad
        if size != 0.0 and end - step.at_s >= window_s:
            out.append(StepWindow(step.at_s, end, step.value_rad, size))
    return out


def step_pointing(
    camera_rad: NDArray[np.float64],
    dt_s: float,
    windows: Sequence[StepWindow],
    window_s: float = WINDOW_S,
    band: float = SETTLE_BAND,
) -> list[StepPointing]:
    """Each step's :class:`StepPointing` from the true camera angle at every sample."""
    out = []
    for w in windows:
        start = round(w.at_s / dt_s)
        end = min(round(w.end_s / dt_s), camera_rad.size)
        tail = max(start, end - round(window_s / dt_s))
        angle = camera_rad[start:end]
        scale = abs(w.size_rad)
        sign = 1.0 if w.size_rad > 0 else -1.0
        error = (w.value_rad - float(np.mean(camera_rad[tail:end]))) / w.size_rad
        overshoot = max(0.0, float(np.max((angle - w.value_rad) * sign)) / scale)
        outside = np.flatnonzero(np.abs(angle - w.value_rad) > band * scale)
        if outside.size == 0:
            settling: float | None = 0.0
        elif outside[-1] + 1 < angle.size:
            settling = (outside[-1] + 1) * dt_s
        else:
            settling = None
        out.append(StepPointing(error, overshoot, settling))
    return out


def _summary(values: Sequence[float]) -> dict[str, float] | None:
    if not values:
        return None
    a = np.asarray(values, dtype=float)
    return {
        "mean": float(np.mean(a)),
        "p95": float(np.percentile(a, 95)),
        "worst": float(np.max(a)),
    }


def pointing_summary(
    windows: Sequence[StepWindow], runs: Sequence[Sequence[StepPointing]]
) -> list[dict[str, Any]]:
    """Per step, over the runs: the absolute steady-state error (mean, 95th percentile,
    worst), the mean of the signed one, overshoot and settling time (runs that did not
    settle are counted, not averaged)."""
    out = []
    for i, w in enumerate(windows):
        rows = [r[i] for r in runs if i < len(r)]
        settled = [r.settling_s for r in rows if r.settling_s is not None]
        out.append(
            {
                "at_s": w.at_s,
                "value_rad": w.value_rad,
                "step_rad": w.size_rad,
                "error_share": _summary([abs(r.error_share) for r in rows]),
                "error_share_signed_mean": (
                    float(np.mean([r.error_share for r in rows])) if rows else None
                ),
                "overshoot_share": _summary([r.overshoot_share for r in rows]),
                "settling_s": _summary(settled),
                "not_settled": len(rows) - len(settled),
                "runs": len(rows),
            }
        )
    return out


def worst_step(summary: Sequence[dict[str, Any]], key: str = "mean") -> float | None:
    """The largest steady-state error share over the steps (``mean`` or ``p95``)."""
    values = [s["error_share"][key] for s in summary if s["error_share"] is not None]
    return max(values) if values else None
