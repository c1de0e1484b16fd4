from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from gcs.station.clockwatch import ClockVerdict, ClockWatch, ClockWatchConfig

CFG = ClockWatchConfig.for_link(3)


def feed(watch: ClockWatch[int], packets: list[tuple[int, int]]) -> list[ClockVerdict]:
    return [watch.observe(stamp, delay, stamp).verdict for stamp, delay in packets]


def test_window_follows_the_delay_bound() -> None:
    assert (CFG.low_samples, CFG.high_samples, CFG.spread_samples) == (-1, 4, 4)


@given(st.lists(st.integers(-1, 4), max_size=300))
def test_packets_inside_the_window_never_change_the_clock(delays: list[int]) -> None:
    watch: ClockWatch[int] = ClockWatch(CFG)
    verdicts = feed(watch, [(k, d) for k, d in enumerate(delays)])
    assert set(verdicts) <= {ClockVerdict.INSIDE}
    assert watch.inside_run == len(delays)


def test_a_late_burst_after_a_stall_is_handed_back() -> None:
    """A 200 ms stall: the packets of 20 samples arrive at once, with apparent delays 20, 19,
    ..., 1. They do not agree with each other: late packets, not a moved clock."""
    watch: ClockWatch[int] = ClockWatch(CFG)
    feed(watch, [(k, 1) for k in range(50)])
    released: list[int] = []
    for i in range(20):
        seen = watch.observe(50 + i, 20 - i, 50 + i)
        assert seen.verdict is not ClockVerdict.CHANGED
        released.extend(seen.released)
    inside = [50 + i for i in range(20) if 20 - i <= CFG.high_samples]
    assert sorted(released + inside) == list(range(50, 70))  # every packet used once
    assert watch.changes == 0


def test_a_jump_forward_is_a_change_with_its_size() -> None:
    watch: ClockWatch[int] = ClockWatch(CFG)
    feed(watch, [(k, k % 4) for k in range(100)])  # typical delay 1.5
    verdicts = feed(watch, [(150 + k, -50 + k % 4) for k in range(8)])  # +50 samples
    assert verdicts[:7] == [ClockVerdict.SUSPECT] * 7
    assert verdicts[7] is ClockVerdict.CHANGED
    watch2: ClockWatch[int] = ClockWatch(CFG)
    feed(watch2, [(k, k % 4) for k in range(100)])
    for k in range(7):
        watch2.observe(150 + k, -50 + k % 4, k)
    change = watch2.observe(157, -47, 7).change
    assert change is not None and change.shift_samples in (49, 50, 51)
    assert change.first_stamp == 150 and change.newest_before == 99
    assert change.items == tuple(range(8)) and not change.restarted


def test_a_restart_is_told_from_a_jump() -> None:
    watch: ClockWatch[int] = ClockWatch(CFG)
    feed(watch, [(k, 1) for k in range(2000)])
    # the vehicle counts from 0 again while our clock says sample ~2100
    for k in range(7):
        assert watch.observe(3 + k, 2100 + 1 - k % 2, k).verdict is ClockVerdict.SUSPECT
    change = watch.observe(10, 2101, 7).change
    assert change is not None and change.restarted and change.shift_samples < -2000


def test_one_packet_inside_ends_a_run_and_hands_it_back() -> None:
    watch: ClockWatch[int] = ClockWatch(CFG)
    feed(watch, [(k, 1) for k in range(20)])
    for k in range(5):
        assert watch.observe(20 + k, 9, 20 + k).verdict is ClockVerdict.SUSPECT
    seen = watch.observe(25, 2, 25)
    assert seen.verdict is ClockVerdict.INSIDE and seen.released == (20, 21, 22, 23, 24)
    assert watch.holding == 0 and watch.changes == 0


def test_verification_counts_packets_inside_in_a_row() -> None:
    watch: ClockWatch[int] = ClockWatch(CFG)
    feed(watch, [(k, 1) for k in range(20)])
    watch.restart_run()
    assert not watch.verified
    feed(watch, [(k, 1) for k in range(100, 104)])
    assert not watch.verified
    watch.observe(104, 9, 104)  # one suspect breaks the run
    feed(watch, [(k, 1) for k in range(105, 109)])
    assert not watch.verified
    feed(watch, [(109, 0)])
    assert watch.verified
