"""``LinkModel.draw_many``: the fates of ``draw`` from the same stream, drawn as a block."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.linkmodel import Blackout, GilbertElliott, LinkConfig, LinkModel, LinkSettings
from gcs.model.markov import PartialTransitionMatrix

MODES = PartialTransitionMatrix(
    ((0.3, 0.4, None, 0.3), (None, 0.5, 0.3, None), (0.5, 0.1, None, 0.2), (0.4, None, 0.5, None))
)


def _config(kind: str, arrival: float, initial: int) -> LinkConfig:
    settings = LinkSettings(arrival, MODES)
    if kind == "bursts":
        settings = LinkSettings(arrival, MODES, GilbertElliott(0.05, 0.3))
    elif kind == "duplicates":
        settings = LinkSettings(arrival, MODES, duplicate_probability=0.2)
    blackouts = (Blackout(0.05, 0.03),) if kind == "blackout" else ()
    return LinkConfig("sc", 0.01, settings, initial_mode=initial, blackouts=blackouts)


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from(["plain", "bursts", "duplicates", "blackout"]),
    st.floats(0.0, 1.0),
    st.integers(0, 3),
    st.lists(st.sampled_from([0.0, 0.0, 0.004, 0.01, 0.01, 0.03]), min_size=1, max_size=300),
    st.integers(0, 2**32 - 1),
)
def test_draw_many_is_draw(
    kind: str, arrival: float, initial: int, gaps: list[float], seed: int
) -> None:
    times = np.cumsum(gaps)
    one, block = LinkModel(_config(kind, arrival, initial), seed), None
    want = [one.draw(float(t)) for t in times]
    block = LinkModel(_config(kind, arrival, initial), seed)
    split = len(times) // 3  # two blocks in a row continue one stream
    parts = [block.draw_many(times[:split]), block.draw_many(times[split:])]
    modes, codes, dups = (np.concatenate([p[i] for p in parts]) for i in range(3))
    assert [(int(m), int(c), bool(d)) for m, c, d in zip(modes, codes, dups, strict=True)] == want
    assert block.draw(float(times[-1]) + 0.02) == one.draw(float(times[-1]) + 0.02)
