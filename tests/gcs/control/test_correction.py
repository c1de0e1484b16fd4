"""The inversions of accommodation: exact on the increasing branch, the branch's end past
it (the most the faulted motor gives), the actuator's limit respected."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.control.correction import forward, invert, monotone_limit
from gcs.model.faults import Nonlinearity

G = Nonlinearity("v_cos_v", 0.6)


@settings(derandomize=True, max_examples=400)
@given(gain=st.floats(0.3, 1.2), value=st.floats(-1.0, 1.0))
def test_invert_undoes_forward_on_the_branch(gain: float, value: float) -> None:
    if abs(value) >= monotone_limit(gain, G):
        return
    assert math.isclose(invert(forward(value, gain, G), gain, G), value, abs_tol=1e-10)


def test_the_branch_ends_where_the_slope_does() -> None:
    end = monotone_limit(0.7, G)
    assert 1.3 < end < 1.45
    slope = 0.7 + 0.6 * (math.cos(end) - end * math.sin(end))
    assert abs(slope) < 1e-9
    assert monotone_limit(0.7, Nonlinearity()) == math.inf


def test_a_torque_beyond_the_peak_asks_for_the_peak() -> None:
    end = monotone_limit(0.5, G)
    assert invert(10.0, 0.5, G) == end
    assert invert(-10.0, 0.5, G) == -end
    assert invert(10.0, 0.5, G, limit=0.7) == 0.7


def test_without_a_nonlinearity_it_is_a_division() -> None:
    assert invert(0.3, 0.6, Nonlinearity()) == 0.3 / 0.6
    assert invert(3.0, 0.5, Nonlinearity(), limit=2.0) == 2.0
