from __future__ import annotations

import heapq
import itertools
import random
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.model.actuator import AgeSelector, ApplyMode
from gcs.model.linkmodel import LinkConfig, LinkModel, LinkSettings
from gcs.model.markov import PartialTransitionMatrix
from gcs.station.linkstats import (
    CommandUseTracker,
    LinkDesign,
    LinkStats,
    LinkStatsConfig,
    PacketKind,
    wilson_interval,
)

PAPER_SC = PartialTransitionMatrix(
    ((0.3, 0.4, None, 0.3), (None, 0.5, 0.3, None), (0.5, 0.1, None, 0.2), (0.4, None, 0.5, None))
)
DT = 0.01


# ------------------------------------------------------------------ links alone
# The statistics see stamps and delays only: packets over a link model, sample by sample
# (no station, no clock), with the ground truth of each stamp.


@dataclass(frozen=True)
class EchoRecord:
    """What the vehicle applied at ``sample`` (as the echo reports it)."""

    sample: int
    age: int | None
    fresh: bool
    stamp: int | None


def simulate_command_link(
    config: LinkConfig, n_samples: int, seed: int, n_ages: int = 4, timeout_samples: int = 20
) -> tuple[list[EchoRecord], dict[int, int | None]]:
    """Commands over a C/A link model into an :class:`AgeSelector`, one per sample.

    The command stamped ``s + 1`` is sent at the tick for sample ``s`` (3 ms after it); with
    delay mode ``d`` it is usable from sample ``s + 1 + d`` on. Returns the echoes (one per
    sample) and the ground truth: stamp -> delay mode (None when dropped).
    """
    model = LinkModel(config, seed)
    selector = AgeSelector(2, n_ages, timeout_samples)
    dt = config.dt_s
    in_flight: list[tuple[int, int]] = []  # (usable sample, stamp)
    truth: dict[int, int | None] = {}
    echoes: list[EchoRecord] = []
    for t in range(n_samples):
        # the tick for sample t - 1 sent stamp t (before the vehicle applies at t)
        if t >= 1:
            stamp = t
            decision = model.decide((t - 1) * dt + 0.003)
            truth[stamp] = None if decision.dropped else decision.mode
            if not decision.dropped:
                heapq.heappush(in_flight, (stamp + decision.mode, stamp))
        while in_flight and in_flight[0][0] <= t:
            _, stamp = heapq.heappop(in_flight)
            selector.receive(stamp, np.zeros((n_ages, 2)) + stamp)
        applied = selector.apply(t)
        echoes.append(EchoRecord(t, applied.age, applied.mode is ApplyMode.FRESH, applied.stamp))
    return echoes, truth


def simulate_sensor_link(
    config: LinkConfig, n_samples: int, seed: int
) -> tuple[list[tuple[int, int]], dict[int, int | None]]:
    """Sensor packets over an S/C link model: ``(stamp, delay)`` in arrival order (with
    duplicates) and the ground truth stamp -> delay mode (None when dropped)."""
    model = LinkModel(config, seed)
    arrivals: list[tuple[int, int, int]] = []  # (arrival sample, seq, stamp)
    truth: dict[int, int | None] = {}
    seq = 0
    for k in range(n_samples):
        decision = model.decide(k * config.dt_s)
        truth[k] = None if decision.dropped else decision.mode
        if decision.dropped:
            continue
        copies = 2 if decision.duplicate else 1
        for _ in range(copies):
            arrivals.append((k + decision.mode, seq, k))
            seq += 1
    arrivals.sort()
    return [(stamp, at - stamp) for at, _, stamp in arrivals], truth


def design(arrival: float = 0.7, modes: PartialTransitionMatrix = PAPER_SC) -> LinkDesign:
    return LinkDesign(
        name="sc", tau_max=modes.size - 1, arrival=arrival, modes=modes, dt_s=DT, loss_margin=0.05
    )


def link(
    arrival: float, modes: PartialTransitionMatrix = PAPER_SC, duplicate: float = 0.0
) -> LinkConfig:
    return LinkConfig(
        name="sc",
        dt_s=DT,
        settings=LinkSettings(arrival=arrival, delay_modes=modes, duplicate_probability=duplicate),
    )


# ------------------------------------------------------------------ Wilson interval


@given(st.integers(0, 10_000), st.integers(1, 10_000), st.floats(0.5, 5.0))
def test_wilson_interval_contains_estimate(k: int, n: int, z: float) -> None:
    k = min(k, n)
    lo, hi = wilson_interval(k, n, z)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_interval_known_value_and_empty() -> None:
    lo, hi = wilson_interval(30, 100, 1.96)
    assert lo == pytest.approx(0.2189, abs=1e-3)
    assert hi == pytest.approx(0.3958, abs=1e-3)
    assert wilson_interval(0, 0, 1.96) == (0.0, 1.0)


# ------------------------------------------------------------------ counting from stamps

packets = st.lists(st.tuples(st.integers(0, 400), st.integers(0, 5)), min_size=1, max_size=300)


@given(packets, st.randoms(use_true_random=False), st.integers(0, 50))
def test_loss_counted_from_stamps_is_order_and_duplicate_invariant(
    pkts: list[tuple[int, int]], rnd: random.Random, n_dup: int
) -> None:
    stamps = {s: d for s, d in pkts}
    base = LinkStats(design())
    for s in sorted(stamps):
        base.on_packet(s, stamps[s])
    stream = list(stamps.items()) + [rnd.choice(list(stamps.items())) for _ in range(n_dup)]
    rnd.shuffle(stream)
    stats = LinkStats(design())
    kinds = [stats.on_packet(s, d) for s, d in stream]
    top = max(stamps) - 4  # stamps within tau_max + 1 of the newest may still come
    settled = {s for s in stamps if s <= top}
    assert stats.lost == base.lost == max(0, top - min(stamps) + 1) - len(settled)
    assert stats.received == len(stamps)
    assert stats.duplicates == n_dup == kinds.count(PacketKind.DUPLICATE)
    assert stats.transition_counts == base.transition_counts
    assert sum(stats.histogram) == len(stamps)


def test_reorder_and_duplicates_only_link_counts_no_loss() -> None:
    arrivals, truth = simulate_sensor_link(link(1.0, duplicate=0.2), 3000, seed=4)
    stats = LinkStats(design(arrival=1.0))
    for stamp, delay in arrivals:
        stats.on_packet(stamp, delay)
    assert stats.lost == 0
    assert stats.loss_rate() == 0.0
    assert stats.duplicates > 400
    assert stats.reordered > 100
    assert stats.received == len(truth)


def test_delays_and_loss_match_ground_truth() -> None:
    arrivals, truth = simulate_sensor_link(link(0.7), 5000, seed=1)
    stats = LinkStats(design())
    for stamp, delay in arrivals:
        assert truth[stamp] == delay
        stats.on_packet(stamp, delay)
    lost_truth = sum(v is None for v in truth.values())
    # only the dropped stamps before the first / near the last delivered are not counted
    assert abs(stats.lost - lost_truth) <= 8
    rate = stats.loss_rate()
    assert rate is not None and abs(rate - 0.3) < 0.03
    ci = stats.loss_interval()
    assert ci is not None and ci[0] <= rate <= ci[1]


def test_transition_counts_equal_consecutive_pairs() -> None:
    delays = [0, 1, 1, 2, 3, 0, 0, 2]
    stats = LinkStats(design())
    for s, d in reversed(list(enumerate(delays))):
        stats.on_packet(s, d)
    expected = [[0] * 4 for _ in range(4)]
    for a, b in itertools.pairwise(delays):
        expected[a][b] += 1
    assert stats.transition_counts == expected


def test_stale_and_reset() -> None:
    cfg = LinkStatsConfig(window_samples=50)
    stats = LinkStats(design(), cfg)
    for s in range(1000):
        stats.on_packet(s, 0)
    assert stats.on_packet(10, 0) is PacketKind.STALE
    assert stats.lost == 0
    assert stats.on_packet(5, 0) is PacketKind.STALE
    # a vehicle restart: stamps start again near zero
    stats2 = LinkStats(design(), cfg)
    for s in range(5000, 7000):
        stats2.on_packet(s, 0)
    assert stats2.on_packet(3, 1) is PacketKind.RESET
    assert stats2.received == 1 and stats2.lost == 0 and stats2.resets == 1


# ------------------------------------------------------------------ certified-set test


def run_link(cfg_link: LinkConfig, n: int, seed: int, d: LinkDesign) -> LinkStats:
    stats = LinkStats(d)
    arrivals, _ = simulate_sensor_link(cfg_link, n, seed)
    for stamp, delay in arrivals:
        stats.on_packet(stamp, delay)
    return stats


@pytest.mark.parametrize("seed", range(5))
def test_designed_link_is_inside(seed: int) -> None:
    stats = run_link(link(0.7), 3000, seed, design())
    a = stats.assess()
    assert a.inside is True, a.violations


def test_too_few_packets_is_unknown() -> None:
    stats = run_link(link(0.7), 50, 0, design())
    assert stats.assess().inside is None


def test_heavy_loss_is_outside() -> None:
    stats = run_link(link(0.45), 3000, 0, design())
    a = stats.assess()
    assert a.inside is False
    assert any("loss" in v for v in a.violations)


def test_loss_at_the_edge_is_inside() -> None:
    stats = run_link(link(0.67), 3000, 2, design())
    assert stats.assess().inside is True


def test_other_transition_matrix_is_outside() -> None:
    other = PartialTransitionMatrix(
        ((0.9, 0.1, 0.0, 0.0), (0.9, 0.1, 0.0, 0.0), (0.9, 0.1, 0.0, 0.0), (0.9, 0.1, 0.0, 0.0))
    )
    stats = run_link(link(0.7, other), 3000, 0, design())
    a = stats.assess()
    assert a.inside is False
    assert any("transition" in v for v in a.violations)


def test_delays_beyond_tau_max_are_outside() -> None:
    stats = LinkStats(design(arrival=1.0))
    for s in range(600):
        stats.on_packet(s, 5 if s % 10 == 0 else 0)
    a = stats.assess()
    assert a.inside is False
    assert any("tau_max" in v for v in a.violations)


def test_window_recovers_after_bad_period() -> None:
    cfg = LinkStatsConfig(window_samples=300, check_transitions=False)
    stats = LinkStats(design(arrival=0.9), cfg)
    rng = random.Random(3)
    s = 0
    for arrival, n in ((0.9, 600), (0.4, 600), (0.9, 600)):
        for _ in range(n):
            if rng.random() < arrival:
                stats.on_packet(s, 0)
            s += 1
        yield_inside = stats.assess().inside
        assert yield_inside is (arrival > 0.5)


def test_snapshot_fields() -> None:
    stats = run_link(link(0.7), 1000, 0, design())
    snap = stats.snapshot()
    assert snap.name == "sc" and snap.tau_max == 3
    assert snap.received == stats.received and snap.lost == stats.lost
    assert len(snap.delay_histogram) == 5 and len(snap.transition_matrix) == 4
    for row, counts in zip(snap.transition_matrix, snap.transition_counts, strict=True):
        assert sum(row) == pytest.approx(1.0 if sum(counts) else 0.0)
    assert snap.delay_now_samples is not None
    assert snap.delay_now_ms == pytest.approx(snap.delay_now_samples * 10.0)


# ------------------------------------------------------------------ C/A from echoes


def ca_stats(
    config: LinkConfig, n: int, seed: int, arrival_design: float, echo_arrival: float = 1.0
) -> tuple[LinkStats, dict[int, int | None], list[tuple[int, int]]]:
    echoes, truth = simulate_command_link(config, n, seed)
    tracker = CommandUseTracker(ca_tau_max=3, sc_tau_max=3)
    d = LinkDesign(
        name="ca", tau_max=3, arrival=arrival_design, modes=config.settings.delay_modes, dt_s=DT
    )
    stats = LinkStats(d, LinkStatsConfig(overtaking=True, check_transitions=False))
    used: list[tuple[int, int]] = []
    rng = random.Random(seed)
    for e in echoes:
        if rng.random() < echo_arrival:
            tracker.on_echo(e.sample, e.age, e.fresh)
        used.extend(tracker.settle_into(e.sample, stats))
    return stats, truth, used


def test_first_use_delay_equals_true_delay() -> None:
    _, truth, used = ca_stats(link(0.7), 3000, 0, 0.7)
    assert used
    assert all(truth[s] == d for s, d in used)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("echo_arrival", [1.0, 0.9])
@pytest.mark.parametrize("arrival", [0.5, 0.7, 0.9])
def test_ca_loss_corrected_for_overtaking(arrival: float, echo_arrival: float, seed: int) -> None:
    """Commands overtaken before use are not counted as lost (the filter's estimate is
    within 4 % absolute, 6 % when echoes are lost; the raw count of unused commands is far
    off)."""
    stats, _truth, _ = ca_stats(link(arrival), 5000, seed, arrival, echo_arrival)
    raw = stats.lost / stats.expected
    est = stats.loss_rate()
    assert est is not None
    assert raw > (1 - arrival) + 0.05  # overtaken commands look lost
    assert abs(est - (1 - arrival)) < (0.04 if echo_arrival == 1.0 else 0.06)


def test_ca_constant_delay_loss_is_exact() -> None:
    const = PartialTransitionMatrix(((0.0, 1.0, 0.0, 0.0),) * 4)
    stats, truth, _ = ca_stats(
        LinkConfig("ca", DT, LinkSettings(0.7, const), initial_mode=1), 3000, 2, 0.7
    )
    lost_truth = sum(v is None for s, v in truth.items() if s <= (stats.newest_stamp or 0))
    assert abs(stats.lost - lost_truth) <= 3


@given(st.randoms(use_true_random=False))
@settings(max_examples=20, deadline=None)
def test_use_tracker_insensitive_to_echo_order_and_duplicates(rnd: random.Random) -> None:
    echoes, _ = simulate_command_link(link(0.7), 400, 5)

    def settled(stream: list[tuple[int, int | None, bool]]) -> tuple[object, ...]:
        tracker = CommandUseTracker(3, 3)
        stats = LinkStats(LinkDesign("ca", 3, 0.7, PAPER_SC, DT), LinkStatsConfig(overtaking=True))
        for sample, age, fresh in stream:
            tracker.on_echo(sample, age, fresh)
        used = tracker.settle_into(10_000, stats)
        return used, stats.unused, stats.unobserved, stats.histogram

    plain = [(e.sample, e.age, e.fresh) for e in echoes]
    shuffled = plain + [rnd.choice(plain) for _ in range(50)]
    rnd.shuffle(shuffled)
    assert settled(shuffled) == settled(plain)


def test_lost_echoes_make_stamps_unobserved_not_lost() -> None:
    stats, truth, used = ca_stats(link(1.0), 3000, 3, 1.0, echo_arrival=0.6)
    assert stats.unobserved > 0
    assert all(truth[s] == d for s, d in used)
    rate = stats.loss_rate()
    assert rate is not None and rate < 0.05


@given(
    st.lists(
        st.one_of(
            st.tuples(st.just("used"), st.integers(0, 3)),
            st.tuples(st.just("unused"), st.integers(1, 8)),
            st.tuples(st.just("unobserved"), st.none()),
        ),
        max_size=200,
    ),
    st.floats(0.05, 1.0),
)
def test_overtaking_filter_estimates_stay_probabilities(
    steps: list[tuple[str, int | None]], arrival: float
) -> None:
    from gcs.station.linkstats import OvertakingFilter

    f = OvertakingFilter(PAPER_SC, arrival, 20.0, 2.0)
    for kind, value in steps:
        lost = f.step(kind, value)
        if kind == "unobserved":
            assert lost is None
        else:
            assert lost is not None and 0.0 <= lost <= 1.0 + 1e-12
            assert (lost == 0.0) == (kind == "used")
        assert 0.0 < f.p <= 1.0
    assert all(c >= 0 for row in f.transition_counts() for c in row)
    for row in f.matrix():
        assert sum(row) == pytest.approx(1.0)


@given(st.randoms(use_true_random=False), st.floats(0.5, 1.0))
@settings(max_examples=15, deadline=None)
def test_use_tracker_classifies_each_stamp_once_in_order(
    rnd: random.Random, echo_arrival: float
) -> None:
    echoes, _ = simulate_command_link(link(0.7), 300, rnd.randrange(100))
    seen: list[int] = []

    class Recorder(LinkStats):
        def on_packet(self, stamp: int, delay_samples: int) -> PacketKind:
            seen.append(stamp)
            return super().on_packet(stamp, delay_samples)

        def on_unused(self, stamp: int, k: int) -> None:
            seen.append(stamp)
            super().on_unused(stamp, k)

        def on_unobserved(self, stamp: int) -> None:
            seen.append(stamp)
            super().on_unobserved(stamp)

    stats = Recorder(LinkDesign("ca", 3, 0.7, PAPER_SC, DT), LinkStatsConfig(overtaking=True))
    tracker = CommandUseTracker(3, 3)
    for e in echoes:
        if rnd.random() < echo_arrival:
            tracker.on_echo(e.sample, e.age, e.fresh)
        tracker.settle_into(e.sample, stats)
    assert seen == sorted(seen) and len(seen) == len(set(seen))
    assert stats.received + stats.unused + stats.unobserved == len(seen)
    if seen:
        assert seen == list(range(seen[0], seen[-1] + 1))


def test_command_blackout_is_counted_lost_not_unobserved() -> None:
    """A 2 s blackout of the command link with 30 % of echoes lost: each stamp needs only
    the echoes of the samples at which it could have been used (ages 0..3), so the
    blackout's stamps are counted (lost) and take the link out of the set as soon as the
    first command after it is used; they are not all hidden as unobserved."""
    from gcs.model.linkmodel import Blackout

    for seed in range(3):
        config = LinkConfig("ca", DT, LinkSettings(0.7, PAPER_SC), blackouts=(Blackout(6.0, 2.0),))
        echoes, _ = simulate_command_link(config, 900, seed)
        tracker = CommandUseTracker(3, 3)
        stats = LinkStats(
            LinkDesign("ca", 3, 0.7, PAPER_SC, DT),
            LinkStatsConfig(overtaking=True, check_transitions=False),
        )
        rng = random.Random(seed)
        outside_at = None
        for e in echoes:
            if rng.random() < 0.7:
                tracker.on_echo(e.sample, e.age, e.fresh)
            tracker.settle_into(e.sample, stats)
            if outside_at is None and e.sample % 10 == 0 and stats.assess().inside is False:
                outside_at = e.sample
        assert outside_at is not None and 800 <= outside_at <= 850, (seed, outside_at)
        assert stats.unused > 100, stats.unused


def first_transition_alarm(cfg_link: LinkConfig, n: int, seed: int) -> int | None:
    """The first sample at which the S/C test (asked every 10 samples, as the station does)
    says a transition entry changed; packets are taken when they arrive."""
    arrivals, _ = simulate_sensor_link(cfg_link, n, seed)
    stats = LinkStats(design())
    i = 0
    for t in range(n):
        while i < len(arrivals) and sum(arrivals[i]) <= t:
            stats.on_packet(*arrivals[i])
            i += 1
        if t % 10 == 0 and any("transition" in v for v in stats.assess().violations):
            return t
    return None


@pytest.mark.parametrize("arrival", [0.7, 1.0])
def test_sequential_transition_test_has_no_false_alarm_in_ten_minutes(arrival: float) -> None:
    """Asked ten times a second for ten minutes of a designed link, the transition test
    never says the matrix changed (a window test at z = 3 did so in about one minute of
    seven)."""
    assert first_transition_alarm(link(arrival), 60_000, 11) is None


def test_sequential_transition_test_finds_a_lasting_shift() -> None:
    """One known entry moved by 0.15 (row 1: 0.3 -> 0.15) is found within 40 s; a wholly
    different matrix within 2 s. (Each link runs twice as long as the bound, so a test
    that finds the shift late, or never, fails.)"""
    shifted = PartialTransitionMatrix(
        ((0.15, 0.55, 0.0, 0.3), (0.1, 0.5, 0.3, 0.1), (0.5, 0.1, 0.2, 0.2), (0.4, 0.05, 0.5, 0.05))
    )
    other = PartialTransitionMatrix(((0.9, 0.1, 0.0, 0.0),) * 4)
    for seed in range(3):
        found = first_transition_alarm(link(0.7, shifted), 8000, seed)
        assert found is not None and found < 4000, (seed, found)
        found = first_transition_alarm(link(0.7, other), 400, seed)
        assert found is not None and found < 200, (seed, found)
