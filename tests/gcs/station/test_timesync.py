from __future__ import annotations

import random

from hypothesis import given
from hypothesis import strategies as st

from gcs.station.timesync import TimeSync, TimeSyncConfig

MS = 1_000_000


def exchange(sync: TimeSync, now_ns: int, offset_ns: int, up_ns: int, down_ns: int) -> bool:
    """One request at ``now_ns``; the vehicle (clock = ours + offset) answers on arrival."""
    ts1 = sync.request(now_ns)
    tc1 = now_ns + up_ns + offset_ns
    return sync.on_reply(tc1, ts1, now_ns + up_ns + down_ns).accepted


def test_symmetric_exchange_gives_exact_offset_and_rtt() -> None:
    sync = TimeSync(TimeSyncConfig(min_replies=3))
    for i in range(3):
        assert exchange(sync, i * 50 * MS, offset_ns=-123 * MS, up_ns=MS // 2, down_ns=MS // 2)
    assert sync.synced
    assert sync.offset_ns == -123 * MS
    assert sync.last_rtt_ns == MS
    assert sync.to_vehicle_ns(1000) == 1000 - 123 * MS
    assert sync.to_local_ns(1000 - 123 * MS) == 1000


def test_not_synced_before_min_samples() -> None:
    sync = TimeSync(TimeSyncConfig(min_samples=3, min_replies=1))
    assert sync.offset_ns is None and not sync.synced
    exchange(sync, 0, 5 * MS, MS, MS)
    assert not sync.synced and sync.offset_ns == 5 * MS


def test_asymmetric_slow_exchanges_are_rejected() -> None:
    rng = random.Random(0)
    sync = TimeSync()
    offset = 7_654_321
    for i in range(200):
        up = rng.choice([0, 10, 20, 30]) * MS + 300_000
        down = rng.choice([0, 10, 20, 30]) * MS + 300_000
        exchange(sync, i * 20 * MS, offset, up, down)
    assert sync.synced
    est = sync.offset_ns
    assert est is not None and abs(est - offset) < 0.5 * MS
    assert sync.rejected > sync.accepted


def test_early_slow_sample_is_superseded() -> None:
    sync = TimeSync(TimeSyncConfig(min_samples=1, min_replies=1))
    exchange(sync, 0, 0, 30 * MS, 0)  # asymmetric: offset looks like +15 ms
    assert sync.offset_ns == 15 * MS
    exchange(sync, 100 * MS, 0, MS, MS)
    assert sync.offset_ns == 0


def test_replies_without_request_are_rejected() -> None:
    sync = TimeSync()
    ts1 = sync.request(10)
    assert sync.on_reply(20, ts1, 30).accepted
    dup = sync.on_reply(20, ts1, 40)
    assert not dup.accepted and dup.reason == "no_request"
    assert sync.on_reply(5, 999, 50).reason == "no_request"


def test_too_large_rtt_rejected_and_pending_bounded() -> None:
    sync = TimeSync(TimeSyncConfig(max_rtt_ns=100 * MS, max_pending=4))
    ts1 = sync.request(0)
    assert sync.on_reply(0, ts1, 500 * MS).reason == "rtt_too_large"
    first = sync.request(1)
    for i in range(10):
        sync.request(2 + i)
    assert sync.on_reply(0, first, 100).reason == "no_request"


def test_unique_ts1_for_same_instant() -> None:
    sync = TimeSync()
    assert sync.request(5) != sync.request(5)


@given(st.integers(-(10**15), 10**15), st.integers(0, 5 * MS))
def test_offset_exact_for_any_symmetric_delay(offset: int, half: int) -> None:
    sync = TimeSync(TimeSyncConfig(min_samples=1, min_replies=1))
    exchange(sync, 10**12, offset, half, half)
    assert sync.offset_ns == offset


def test_needs_enough_replies() -> None:
    sync = TimeSync(TimeSyncConfig(min_samples=1, min_replies=5))
    for i in range(4):
        exchange(sync, i * MS, 0, 10 * MS, 0)
    assert not sync.synced
    exchange(sync, 10 * MS, 0, 10 * MS, 0)
    assert sync.synced


# ------------------------------------------------------------------ sample instants


def test_sample_phase_places_instants_at_earliest_arrivals() -> None:
    from gcs.station.timesync import SamplePhase

    dt = 10 * MS
    offset = 7_777_777  # vehicle minus local
    phase = SamplePhase(dt, window=200, min_packets=20)
    rng = random.Random(1)
    for k in range(300):
        delay = rng.choice([0, 0, 1, 2, 3]) * dt + rng.randrange(200_000, 900_000)
        phase.on_status(k, k * dt - offset + delay)  # local receive time
        if k < 19:
            assert phase.offset_ns is None
    est = phase.offset_ns
    assert est is not None
    # earliest arrivals are the mode-0 packets, 0.2 ms of processing after the instant
    assert offset - 250_000 < est <= offset - 200_000


def test_sample_phase_window_forgets_and_restart_clears() -> None:
    from gcs.station.timesync import SamplePhase

    dt = 10 * MS
    phase = SamplePhase(dt, window=50, min_packets=10)
    for k in range(60):
        phase.on_status(k, k * dt + (0 if k == 0 else 5 * MS))
    assert phase.offset_ns == -5 * MS  # the early packet 0 left the window
    for k in range(100_000, 100_011):
        phase.on_status(k, k * dt + 5 * MS)
    phase.on_status(3, 10**12)  # the vehicle restarted
    assert phase.count == 1 and phase.offset_ns is None
