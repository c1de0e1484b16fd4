"""The numbers of a run, on runs made by hand."""

from __future__ import annotations

import math

import pytest

from gcs.report.run import LinkSeries, VehicleRun
from gcs.report.stats import STATES, delay_stats, rms, time_in_states, true_errors


def test_states_are_the_supervisors() -> None:
    assert STATES == ("WAITING", "SYNCING", "ACTIVE", "DEGRADED", "LINK_LOST")


def test_rms_skips_what_is_not_finite() -> None:
    assert rms([3.0, -4.0, math.nan, math.inf]) == pytest.approx(math.sqrt(12.5), rel=1e-9)
    assert rms([]) is None and rms([math.nan]) is None


def test_time_in_states_counts_each_stretch_once() -> None:
    v = VehicleRun(
        "v1", states=[(1.0, "SYNCING"), (1.5, "ACTIVE"), (2.0, "ACTIVE"), (4.0, "DEGRADED")]
    )
    spent = time_in_states(v, end_s=5.0)
    assert spent == pytest.approx(
        {"WAITING": 0.0, "SYNCING": 0.5, "ACTIVE": 2.5, "DEGRADED": 1.0, "LINK_LOST": 0.0}
    )


def test_delay_stats_of_a_link() -> None:
    link = LinkSeries("sc", received=[(0.0, 1), (0.01, 1), (0.02, 3), (0.04, 0)], lost_s=[0.03])
    s = delay_stats(link)
    assert (s["received"], s["lost"], s["max"], s["median"]) == (4, 1, 3, 1.0)
    assert s["loss"] == pytest.approx(0.2) and s["mean"] == pytest.approx(1.25)
    assert s["histogram"] == {0: 1, 1: 2, 3: 1}
    empty = delay_stats(LinkSeries("ca"))
    assert empty["loss"] is None and empty["mean"] is None and empty["histogram"] == {}


def test_true_errors_pair_reference_and_truth_by_sample() -> None:
    v = VehicleRun(
        "v1",
        dt_s=0.01,
        ticks=[(0.0, 0.1, None, ()), (0.01, 0.2, None, ()), (0.02, 0.3, None, ())],
        truth=[(0.0, (0.0, 0.0, 0.05, 0.0)), (0.02, (0.0, 0.0, 0.25, 0.0))],
    )
    assert true_errors(v) == pytest.approx([0.05, 0.05])
