"""Time from a fault event to an estimate within 0.05 of the truth, on made-up traces."""

from __future__ import annotations

from gcs.model.faults import FaultEvent as Change
from gcs.model.faults import FaultModel, FaultState
from gcs.model.scenario import Reference, Step
from gcs.verify.faulttrack import fault_events, time_to_truth, tracking_summary

FAULTS = FaultModel(
    FaultState((1.0, 0.7), (1.0, 1.0, 0.6, 1.0)),
    (Change(8.0, FaultState((1.0, 0.5), (1.0, 1.0, 0.8, 1.0))),),
)


def test_events_are_the_first_move_and_each_change() -> None:
    events = fault_events(FAULTS, Reference(steps=(Step(1.0, 0.1),)), 20.0)
    assert [(e.at_s, e.kind) for e in events] == [(1.0, "appear"), (8.0, "change")]


def test_time_to_truth_per_value_and_for_all() -> None:
    events = fault_events(FAULTS, Reference(steps=(Step(1.0, 0.1),)), 12.0)
    samples = list(range(0, 1200, 10))
    values = []
    for k in samples:
        t = k * 0.01
        if t < 1.5:
            values.append((0.75, 0.75, 0.75))
        elif t < 8.0:
            values.append((0.6, 0.96, 0.7))
        elif t < 8.3:
            values.append((0.6, 0.96, 0.7))  # not moved yet
        elif t < 8.9:
            values.append((0.8, 0.96, 0.6))  # omega found, theta2 not yet
        else:
            values.append((0.8, 0.96, 0.5))
    out = time_to_truth(samples, values, 0.01, FAULTS, events, 12.0, 2, (True, True, True))
    assert out[0] == {"all": 0.5, "omega": 0.5, "theta1": 0.5, "theta2": 0.5}
    assert abs(out[1]["omega"] - 0.3) < 1e-9  # type: ignore[operator]
    assert abs(out[1]["theta2"] - 0.9) < 1e-9  # type: ignore[operator]
    assert out[1]["theta1"] == 0.0 and out[1]["all"] == out[1]["theta2"]
    summary = tracking_summary(events, [out, [{"all": None, "omega": None}, out[1]]])
    assert summary[0]["all"]["never"] == 1 and summary[0]["all"]["p95_s"] is None
    assert summary[1]["omega"]["median_s"] is not None
