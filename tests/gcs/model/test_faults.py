import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.faults import Nonlinearity


@settings(derandomize=True, max_examples=200)
@given(
    gain=st.floats(-2.0, 2.0).filter(lambda g: abs(g) > 1e-3),
    lo_frac=st.floats(-1.5, 1.0),
    width=st.floats(0.0, 2.0),
)
def test_sector_holds_exactly_up_to_its_amplitude(
    gain: float, lo_frac: float, width: float
) -> None:
    """Inside the amplitude the ratio n(v)/v is in the sector; just beyond it, it is not."""
    n = Nonlinearity("v_cos_v", gain)
    lo = lo_frac * abs(gain)
    hi = lo + width * abs(gain)
    amplitude = n.sector_amplitude(lo, hi)
    if amplitude is None:
        # no sector even for small signals: the small-signal gain itself is outside (an
        # exact comparison, as the sector is: a tolerance here would call 1 - 1e-16 inside)
        assert not (lo <= gain <= hi)
        return
    v = np.linspace(0.0, min(amplitude, 20.0), 401)[1:]
    if v.size and v[-1] > 0.0:
        ratio = n.apply(v) / v
        assert np.all((ratio >= lo - 1e-9) & (ratio <= hi + 1e-9))
    if math.isfinite(amplitude) and amplitude < math.pi - 1e-3:
        beyond = amplitude + 1e-3
        r = float(n.apply(np.array([beyond]))[0]) / beyond
        assert not (lo - 1e-12 <= r <= hi + 1e-12)


def test_widened_sector_of_the_scenarios_holds_to_a_quarter_turn() -> None:
    """device.toml's g = 0.6 u cos u in [0, 0.6]: holds while cos u >= 0."""
    assert Nonlinearity("v_cos_v", 0.6).sector_amplitude(0.0, 0.6) == math.pi / 2
    assert Nonlinearity("v_cos_v", 0.6).sector_amplitude(0.0, 0.3) is None
    assert Nonlinearity().sector_amplitude(0.0, 0.0) == math.inf
