"""The link emulator's core on a virtual clock: fidelity, scheduling, phase, logging info."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.model.linkmodel import Blackout, LinkConfig
from gcs.model.scenario import Scenario, load_scenario
from gcs.wire import protocol
from sim_vehicle.emulator import EmulatorCore, direction_seeds, empirical_transitions
from tests.helpers import PROJECT_ROOT

ROOT = PROJECT_ROOT
N_PACKETS = 10_000


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return load_scenario(ROOT / "scenarios" / "paper.toml")


def datagram(k: int) -> bytes:
    codec = protocol.MavlinkCodec(1, 154)
    return codec.encode(protocol.build_status(k, 0.01, np.array([0.0]), "camera", 0))


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("direction", ["sc", "ca"])
def test_fidelity_over_ten_thousand_packets(paper: Scenario, seed: int, direction: str) -> None:
    """Loss within 0.02 and the transition matrix within 0.03 of the completion drawn.

    0.03 is about three standard errors for the rarer modes at 10,000 packets: over seeds
    0..49 it held for 95 % of (seed, direction) pairs, so this test also checks every entry
    against its own standard error, which must hold for any seed.
    """
    core = EmulatorCore(paper.sc, paper.ca, seed)
    dt = paper.dt_s
    payload = b"not parsed here"
    fates = []
    # one packet per sample with a little jitter, as a sender on a real clock
    jitter = np.random.default_rng(seed).uniform(-0.002, 0.002, N_PACKETS)
    for k in range(N_PACKETS):
        fates.append(core.offer(direction, payload, 0.3 + k * dt + jitter[k]))
    config = paper.sc if direction == "sc" else paper.ca
    loss = sum(f.dropped for f in fates) / N_PACKETS
    assert abs(loss - (1 - config.settings.arrival)) <= 0.02
    # one emulator sample per packet: the phase lock keeps jittered packets in their period
    assert [f.sample for f in fates] == list(range(N_PACKETS))
    empirical, counts = empirical_transitions([f.mode for f in fates], 4)
    completion = core.completion(direction)
    assert np.all(counts.sum(axis=1) > 200)
    assert np.nanmax(np.abs(empirical - completion)) <= 0.03
    n_row = counts.sum(axis=1, keepdims=True)
    stderr = np.sqrt(completion * (1 - completion) / n_row)
    assert np.all(np.abs(empirical - completion) <= 4.5 * stderr + 1e-3)
    # the completion respects the known entries of the partly known matrix
    for i, row in enumerate(config.settings.delay_modes.entries):
        for j, value in enumerate(row):
            if value is not None:
                assert completion[i, j] == pytest.approx(value)
    # the delay given is the mode, in samples
    for f in fates:
        assert f.delay_s == pytest.approx(f.mode * dt)
        assert (f.due_s is None) == f.dropped
        if f.due_s is not None:
            assert f.due_s == pytest.approx(f.received_s + f.delay_s)


def test_same_seed_same_decisions_other_seed_differs(paper: Scenario) -> None:
    def run(seed: int) -> list[tuple[int, bool]]:
        core = EmulatorCore(paper.sc, paper.ca, seed)
        return [(f.mode, f.dropped) for f in (core.offer("sc", b"x", k * 0.01) for k in range(500))]

    assert run(7) == run(7)
    assert run(7) != run(8)
    seeds = direction_seeds(7)
    assert seeds["sc"] != seeds["ca"]


def test_scheduler_delivers_in_due_order(paper: Scenario) -> None:
    core = EmulatorCore(paper.sc, paper.ca, 4)
    fates = [core.offer("sc", datagram(k), k * 0.01) for k in range(300)]
    delivered = [f for f in fates if not f.dropped]
    assert core.pending == len(delivered)  # no duplicates in this scenario
    out = []
    t = 0.0
    while core.pending:
        nxt = core.next_due_s()
        assert nxt is not None
        t = max(t, nxt)
        out.extend(core.pop_due(t))
    dues = [d.due_s for d in out]
    assert dues == sorted(dues)
    assert sorted(d.fate_index for d in out) == [f.index for f in delivered]
    assert core.next_due_s() is None and core.pop_due(1e9) == []
    # modes differ, so some packets overtake earlier ones (reordering)
    order = [d.fate_index for d in out]
    assert order != sorted(order)


def test_pop_due_only_returns_what_is_due(paper: Scenario) -> None:
    core = EmulatorCore(paper.sc, paper.ca, 5)
    fate = next(
        f
        for f in (core.offer("ca", b"p", k * 0.01) for k in range(100))
        if not f.dropped and f.mode > 0
    )
    assert fate.due_s is not None
    while core.next_due_s() is not None and core.next_due_s() < fate.due_s:  # type: ignore[operator]
        core.pop_due(core.next_due_s())  # type: ignore[arg-type]
    assert all(d.due_s <= fate.due_s for d in core.pop_due(fate.due_s))


def test_blackout_and_no_peer(paper: Scenario) -> None:
    sc = LinkConfig(
        name="sc", dt_s=0.01, settings=paper.sc.settings, blackouts=(Blackout(1.0, 0.5),)
    )
    core = EmulatorCore(sc, paper.ca, 1)
    fates = [core.offer("sc", b"z", k * 0.01) for k in range(300)]
    in_blackout = [f for f in fates if 1.0 <= f.link_time_s < 1.5]
    assert in_blackout and all(f.dropped and f.reason == "blackout" for f in in_blackout)
    f = core.offer("ca", b"z", 3.0, has_peer=False)
    assert f.dropped and f.reason in ("no_peer", "loss", "burst")
    assert core.stats["sc"].dropped["blackout"] == len(in_blackout)


def test_duplicates_are_scheduled_twice(paper: Scenario) -> None:
    from dataclasses import replace

    settings = replace(paper.sc.settings, arrival=1.0, duplicate_probability=0.5)
    sc = replace(paper.sc, settings=settings)
    core = EmulatorCore(sc, paper.ca, 3)
    fates = [core.offer("sc", b"d", k * 0.01) for k in range(1000)]
    dups = sum(f.duplicate for f in fates)
    assert 400 < dups < 600
    assert core.pending == 1000 + dups
    assert core.stats["sc"].duplicated == dups


def test_packet_info_for_matching_records(paper: Scenario) -> None:
    core = EmulatorCore(paper.sc, paper.ca, 1)
    tx = protocol.MavlinkCodec(255, 190)
    cmd = tx.encode(protocol.build_command(42, np.zeros((4, 2)), (20.0, 2.0), 0.01))
    f = core.offer("ca", cmd, 0.0)
    assert f.info.parsed
    assert f.info.msg_ids == (protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET,)
    assert f.info.msg_types == ("SET_ACTUATOR_CONTROL_TARGET",)
    assert f.info.stamps == (420_000,) and f.info.seqs == (0,) and f.info.src_systems == (255,)
    g = core.offer("sc", datagram(9), 0.001)
    assert g.info.stamps == (90,)
    garbage = core.offer("sc", b"\x00\x01 not mavlink", 0.002)
    assert not garbage.info.parsed
    assert core.stats["sc"].unparsed == 1 and core.garbage_count() >= 1


def test_phase_lock_aligns_each_direction_to_its_traffic(paper: Scenario) -> None:
    core = EmulatorCore(paper.sc, paper.ca, 1)
    # vehicle packets every 10 ms from t=0.0049, ground station's from t=0.0551
    a = [core.offer("sc", b"a", 0.0049 + k * 0.01) for k in range(50)]
    b = [core.offer("ca", b"b", 0.0551 + k * 0.01) for k in range(50)]
    assert [f.sample for f in a] == list(range(50))
    assert [f.sample for f in b] == list(range(5, 55))
    assert all(abs((f.link_time_s % 0.01) - 0.005) < 1e-9 for f in a + b)


def test_stamped_packets_follow_their_stamps_despite_late_sends(paper: Scenario) -> None:
    """Jitter beyond half a period (a busy sender) does not mix up the chain steps."""
    core = EmulatorCore(paper.sc, paper.ca, 2)
    codec = protocol.MavlinkCodec(1, 154)
    rng = np.random.default_rng(0)
    lateness = np.where(
        rng.random(N_PACKETS) < 0.05,
        rng.uniform(0.005, 0.04, N_PACKETS),
        rng.uniform(0.0, 0.002, N_PACKETS),
    )
    fates = []
    for k in range(N_PACKETS):
        data = codec.encode(protocol.build_status(k, 0.01, np.array([0.0]), "camera", 0))
        fates.append(core.offer("sc", data, 0.2 + k * 0.01 + lateness[k]))
    assert {f.sample - k for k, f in enumerate(fates)} == {fates[0].sample}
    empirical, counts = empirical_transitions([f.mode for f in fates], 4)
    completion = core.completion("sc")
    stderr = np.sqrt(completion * (1 - completion) / counts.sum(axis=1, keepdims=True))
    assert np.all(np.abs(empirical - completion) <= 4.5 * stderr + 1e-3)


def test_unstamped_packets_take_the_current_step_and_bad_stamps_are_ignored(
    paper: Scenario,
) -> None:
    core = EmulatorCore(paper.sc, paper.ca, 2)
    codec = protocol.MavlinkCodec(1, 154)

    def status(k: int) -> bytes:
        return codec.encode(protocol.build_status(k, 0.01, np.array([0.0]), "camera", 0))

    a = core.offer("sc", status(0), 0.0)
    hb = core.offer("sc", codec.encode(protocol.build_heartbeat(26)), 0.0095)
    assert hb.sample == a.sample and hb.mode == a.mode
    b = core.offer("sc", status(1), 0.0096)
    assert b.sample == a.sample + 1
    # a stamp a day ahead must not run the chain a day ahead (nor take a day to compute)
    bogus = core.offer("sc", status(8_640_000), 0.02)
    assert bogus.sample <= 3
    c = core.offer("sc", status(3), 0.03)
    assert c.sample <= 4
    # a restarted sender (stamps from 0 again) re-anchors
    d = core.offer("sc", status(0), 5.0)
    e = core.offer("sc", status(1), 5.01)
    assert e.sample == d.sample + 1 and d.sample >= 499
