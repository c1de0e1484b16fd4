"""The loop's reference: the script exactly, an operator's target shaped, refused or clamped
outside the certified range, rates stopped at its edge, the script back without a jump."""

from __future__ import annotations

import itertools
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.scenario import load_scenario
from gcs.station.reference import (
    KEYS,
    SCRIPT,
    CameraReference,
    PointingDecision,
    PointingLimits,
    ReferenceSource,
)
from tests.helpers import PROJECT_ROOT

DT = 0.01
LIMITS = PointingLimits(certified_rad=0.3, range_rad=0.15, rate_rad_s=0.2, smoothing_s=0.3)
CLIENT = ReferenceSource("mavlink", 1, 190)
MAX_STEP = LIMITS.rate_rad_s * DT


def _ref(script: object = None) -> tuple[CameraReference, list[PointingDecision]]:
    log: list[PointingDecision] = []
    fn = script if callable(script) else (lambda t: 0.0)
    return CameraReference(fn, DT, LIMITS, log=lambda _ns, d: log.append(d)), log


def _run(ref: CameraReference, start: int, n: int) -> list[float]:
    return [ref.on_tick(s, s * 10_000_000) for s in range(start, start + n)]


def test_the_script_drives_exactly_as_written() -> None:
    scenario = load_scenario(PROJECT_ROOT / "scenarios" / "device.toml")
    ref = CameraReference(scenario.reference.at, DT, PointingLimits.of(scenario))
    values = _run(ref, 0, 2000)
    assert values == [scenario.reference.at(s * DT) for s in range(2000)]
    assert ref.at(1500) == scenario.reference.at(15.0)
    assert ref.source == SCRIPT


def test_limits_come_from_the_design() -> None:
    scenario = load_scenario(PROJECT_ROOT / "scenarios" / "device.toml")
    limits = PointingLimits.of(scenario)
    # device.toml certifies the camera angle over |y| <= 0.3 rad; half of it is offered
    assert math.isclose(limits.certified_rad, 0.3)
    assert math.isclose(limits.range_rad, 0.15)
    assert math.isclose(limits.smoothing_s, 0.3)


def test_a_target_is_reached_no_faster_than_the_rate_limit() -> None:
    ref, log = _ref()
    _run(ref, 0, 10)
    decision = ref.point(0.1, CLIENT, "test", 0)
    assert decision.outcome == "accepted" and ref.source == CLIENT
    values = _run(ref, 10, 600)
    steps = [abs(b - a) for a, b in itertools.pairwise(values)]
    assert max(steps) <= MAX_STEP + 1e-12
    assert abs(values[-1] - 0.1) < 1e-4
    assert values[49] < 0.1 - 0.01  # half a second in, still on the way (0.2 rad/s)
    assert log == [decision]


def test_outside_the_range_is_refused_or_clamped() -> None:
    ref, log = _ref()
    _run(ref, 0, 5)
    refused = ref.point(0.2, CLIENT, "test", 0)
    assert refused.outcome == "refused" and "certified range" in refused.reason
    assert ref.target_rad is None and ref.source == SCRIPT  # nothing changed
    clamped = ref.point(-0.5, KEYS, "key", 0, clamp=True)
    assert clamped.outcome == "clamped" and ref.target_rad == -LIMITS.range_rad
    assert [d.outcome for d in log] == ["refused", "clamped"]
    assert ref.point(math.nan, CLIENT, "test", 0).outcome == "refused"


def test_keys_step_from_where_the_reference_is() -> None:
    ref, _ = _ref(lambda t: 0.05)
    _run(ref, 0, 5)
    ref.step(math.radians(1.0), KEYS, "key up", 0)
    assert math.isclose(ref.target_rad or 0.0, 0.05 + math.radians(1.0))
    values = _run(ref, 5, 3)
    assert abs(values[0] - 0.05) <= MAX_STEP  # no jump when the keys take over
    for _ in range(20):
        ref.step(math.radians(1.0), KEYS, "key up", 0)
    assert ref.target_rad == LIMITS.range_rad


def test_a_rate_moves_the_target_and_stops_at_the_edge() -> None:
    ref, log = _ref()
    _run(ref, 0, 5)
    decision = ref.move(1.0, CLIENT, "rate", 0)
    assert decision.outcome == "clamped"  # faster than the limit
    assert ref.rate_rad_s == LIMITS.rate_rad_s
    _run(ref, 5, 200)  # 2 s at 0.2 rad/s: the edge (0.15) after 0.75 s
    assert ref.target_rad == LIMITS.range_rad and ref.rate_rad_s == 0.0
    assert log[-1].request == "limit" and log[-1].outcome == "clamped"
    ref.move(-0.05, CLIENT, "rate", 0)
    _run(ref, 205, 100)
    assert math.isclose(ref.target_rad or 0.0, LIMITS.range_rad - 0.05, abs_tol=1e-9)


def test_release_returns_to_the_script_without_a_jump() -> None:
    def script(t: float) -> float:
        return 0.05 * math.sin(2 * math.pi * 0.2 * t)

    ref, _ = _ref(script)
    _run(ref, 0, 100)
    ref.point(-0.1, CLIENT, "test", 0)
    _run(ref, 100, 400)
    ref.release(CLIENT, "configure", 0)
    values = _run(ref, 500, 1000)
    # the script moves at most 0.063 rad/s; the offset decays at the rate limit
    steps = [abs(b - a) for a, b in itertools.pairwise(values)]
    assert max(steps) <= MAX_STEP + 0.063 * DT + 1e-9
    assert values[-1] == script(1499 * DT)  # exactly the script again
    assert ref.source == SCRIPT and ref.target_rad is None


def test_the_reference_at_a_measurement_stamp() -> None:
    ref, _ = _ref()
    _run(ref, 0, 10)
    ref.point(0.1, CLIENT, "test", 0)
    values = _run(ref, 10, 50)
    assert ref.at(30) == values[20]
    assert math.isnan(ref.at(10_000))  # never ticked
    values = _run(ref, 0, 3)  # a new vehicle clock: samples from 0 again
    assert ref.at(1) == values[1]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(0, 200),
            st.sampled_from(["point", "step", "move", "release"]),
            st.floats(-0.5, 0.5, allow_nan=False),
        ),
        max_size=12,
    )
)
def test_any_requests_keep_the_reference_in_range_and_pace(
    requests: list[tuple[int, str, float]],
) -> None:
    ref, _ = _ref()
    values: list[float] = []
    sample = 0
    for wait, kind, value in requests:
        values += _run(ref, sample, wait)
        sample += wait
        if kind == "point":
            ref.point(value, CLIENT, "p", 0)
        elif kind == "step":
            ref.step(value, KEYS, "k", 0)
        elif kind == "move":
            ref.move(value, CLIENT, "m", 0)
        else:
            ref.release(CLIENT, "r", 0)
    values += _run(ref, sample, 50)
    assert all(abs(v) <= LIMITS.range_rad + 1e-12 for v in values)
    steps = [abs(b - a) for a, b in itertools.pairwise(values)]
    assert all(s <= MAX_STEP + 1e-12 for s in steps)
