"""The echo ledger: each sample's applied command once, whatever the link does to echoes."""

from __future__ import annotations

import random

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.actuator import ApplyMode
from gcs.station.echoes import KEEP_SAMPLES, EchoLedger
from gcs.wire.protocol import HELD, Echo


def _echo(
    sample: int,
    age: int | None,
    mode: ApplyMode = ApplyMode.FRESH,
    history: tuple[int | None, ...] = (),
) -> Echo:
    return Echo(sample, age, mode, np.array([float(sample), 0.0]), history)


def _stream(n: int) -> list[Echo]:
    """Echoes of samples 0..n-1, each repeating the ages of the 4 samples before it."""
    ages = [s % 3 for s in range(n)]
    out = []
    for s in range(n):
        history = tuple(ages[s - b] if s - b >= 0 else None for b in range(1, 5))
        out.append(_echo(s, ages[s], history=history))
    return out


@settings(derandomize=True, max_examples=60)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 0.6), st.floats(0.0, 0.3))
def test_each_sample_is_told_once_in_any_order(seed: int, loss: float, dup: float) -> None:
    rnd = random.Random(seed)
    echoes = _stream(200)
    delivered = [e for e in echoes if rnd.random() >= loss]
    delivered += [e for e in delivered if rnd.random() < dup]
    rnd.shuffle(delivered)
    ledger = EchoLedger()
    torques: list[int] = []
    ages_only: list[int] = []
    for echo in delivered:
        known, _ = ledger.take(echo)
        for a in known:
            (torques if a.u is not None else ages_only).append(a.sample)
    # the echo of a sample tells its torques once; a later echo's history tells its age
    # once, and only while its own echo has not come
    assert len(torques) == len(set(torques)) == len({e.sample for e in delivered})
    assert len(ages_only) == len(set(ages_only))
    own = {e.sample for e in delivered}
    assert own == set(torques)
    # every sample within the history of a delivered echo is known, one way or the other
    covered = {e.sample - b for e in delivered for b in range(1, 5) if e.sample - b >= 0}
    assert covered <= set(torques) | set(ages_only)


def test_history_tells_held_samples_and_ages() -> None:
    ledger = EchoLedger()
    known, _ = ledger.take(_echo(10, 2, history=(HELD, 1, None, 0)))
    assert [(a.sample, a.age, a.u is None, a.fresh) for a in known] == [
        (10, 2, False, True),
        (9, None, True, False),
        (8, 1, True, True),
        (6, 0, True, True),
    ]
    known, _ = ledger.take(_echo(9, None, ApplyMode.HOLD))
    assert [(a.sample, a.fresh) for a in known] == [(9, False)]  # its own echo: torques
    assert ledger.take(_echo(9, None, ApplyMode.HOLD))[0] == []  # a copy adds nothing


def test_gain_in_use_follows_the_newest_echo_and_its_packet_table() -> None:
    ledger = EchoLedger()
    ledger.on_command(10, (0, 1, 2, 3))
    ledger.on_command(11, (0, 0, 2, 2))
    _, change = ledger.take(_echo(12, 2))  # packet 10 at age 2
    assert change is not None and (change.gain, change.previous) == (2, None)
    _, change = ledger.take(_echo(13, 2))  # packet 11 at age 2: same gain, no change
    assert change is None
    _, change = ledger.take(_echo(11, 1))  # older than the newest: not the gain in use
    assert change is None and ledger.gain_in_use == 2
    _, change = ledger.take(_echo(14, 3))  # packet 11 at age 3: gain 2 still
    assert change is None and ledger.gain_in_use == 2
    _, change = ledger.take(_echo(15, None, ApplyMode.HOLD))
    assert change is not None and change.gain is None


def test_old_records_are_forgotten_and_not_told_again() -> None:
    ledger = EchoLedger()
    for s in range(KEEP_SAMPLES + 1):
        ledger.take(_echo(s, 0))
    ledger.prune(KEEP_SAMPLES)
    floor = KEEP_SAMPLES - KEEP_SAMPLES // 2
    assert ledger.take(_echo(floor - 10, 0))[0] == []  # below the floor: ignored
    assert [a.sample for a in ledger.take(_echo(KEEP_SAMPLES + 5, 0))[0]] == [KEEP_SAMPLES + 5]
