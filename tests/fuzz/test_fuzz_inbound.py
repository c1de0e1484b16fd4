"""A short, seeded run of the inbound fuzzer (``tests/fuzz/fuzz_inbound.py``) for CI, and
regression tests for what it found: no inbound datagram makes a core raise, every datagram
is accounted for (it reached the handler, or the codec counted why not), a stated share of
them reaches the handlers, and the ground station's loop keeps producing its commands."""

from __future__ import annotations

import copy
import math
import random
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from gcs.model.actuator import ApplyMode
from gcs.model.scenario import Scenario, load_scenario
from gcs.station.core import Station, StationConfig
from gcs.wire import protocol
from sim_vehicle.emulator import EmulatorCore
from sim_vehicle.vehicle import VehicleCore
from tests.fuzz import fuzz_inbound as fz
from tests.harness import Setup, VirtualLoop, codec_counts, datagram_outcome

FAST = settings(
    max_examples=150, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
IDS = (protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)
GCS_IDS = (protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID)
#: Shares of the fuzz datagrams that must reach the handler. Half the random ones are framed
#: under a valid CRC, and about one in three of those is a message addressed to a system
#: the random bytes name (refused by the codec, counted ``other_system``): about 1/3 reach.
#: Frames packed by the path's senders (any_id, ours) reach it more often than not (the
#: others are addressed elsewhere); mutated ones less: half keep their damage and, signed,
#: the replays among them are refused.
REACHED = {"random": 0.25, "mutated": 0.3, "any_id": 0.5, "ours": 0.5}


@pytest.fixture(scope="module")
def device() -> Scenario:
    return load_scenario(fz.DEVICE)


# --------------------------------------------------------------------------- seeded runs


@pytest.mark.parametrize("key", [None, fz.KEY], ids=["unsigned", "signed"])
def test_vehicle_path_never_raises(device: Scenario, key: bytes | None) -> None:
    r = fz.fuzz_vehicle(device, 2000, seed=11, key=key)
    assert r.exception_count == 0, r.examples
    assert r.checks["commands_applied_within_full_scale"]
    assert sum(r.by_kind.values()) == r.frames == 2000 and all(r.by_kind[k] for k in fz.KINDS)
    assert_accounted_and_reached(r)


def test_emulator_path_never_raises_and_forwards_bytes_unchanged(device: Scenario) -> None:
    r = fz.fuzz_emulator(device, 2000, seed=12)
    assert r.exception_count == 0, r.examples
    assert r.checks["forwarded_unchanged"]
    assert r.rejected["garbage"] > 0
    assert_accounted_and_reached(r)


@pytest.mark.parametrize("key", [None, fz.KEY], ids=["unsigned", "signed"])
def test_station_path_never_raises_and_keeps_its_loop(device: Scenario, key: bytes | None) -> None:
    r = fz.fuzz_station(device, 1000, seed=13, key=key)
    assert r.exception_count == 0, r.examples
    c = r.checks
    assert c["commands_every_tick"] and c["nonfinite_estimates"] == 0, c
    assert_accounted_and_reached(r)
    # absurd frames that reached the station were refused there with a reason
    assert sum(v for k, v in r.rejected.items() if k.startswith("station_")) > 0
    assert c["ticks"] > 0.8 * c["ticks_clean"] and c["skipped"] == 0, c


def assert_accounted_and_reached(r: fz.PathResult) -> None:
    """Every fuzz datagram reached the handler or was counted with a reason, and each kind
    reached the handler as often as :data:`REACHED` says."""
    assert r.unaccounted() == 0, r.outcomes
    outcomes = {outcome for _, outcome in r.outcomes}
    assert "uncounted" not in outcomes and "exception" not in outcomes, r.outcomes
    assert sum(r.outcomes.values()) == r.frames
    for kind, share in REACHED.items():
        assert r.reached(kind) >= share, (kind, r.reached(kind), r.outcomes)


def test_flood_of_duplicates_and_stale_packets_changes_no_command(device: Scenario) -> None:
    baseline, flooded, injected = fz.flood_compare(device, 4.0, seed=14)
    assert injected > 10 * len(baseline.ticks)  # ten times the sensor packets and echoes
    # (copies of genuine frames: every one that came before the end reached the station)
    assert set(flooded.injected) == {("flood", "parsed")}
    assert len(baseline.ticks) > 200 and sum(t.skipped for t in flooded.ticks) == 0
    assert flooded.commands() == baseline.commands()  # sample by sample, exactly


# --------------------------------------------------------------------------- any bytes

#: Raw bytes, or (``framed``) a message id of the dialect over random payload bytes under a
#: valid CRC: without the frame, random bytes almost never make a message.
any_datagram = st.one_of(
    st.binary(max_size=300),
    st.tuples(st.sampled_from(fz.MSG_IDS), st.binary(min_size=1, max_size=255)),
)
AnyDatagram = bytes | tuple[int, bytes]


def as_datagram(item: AnyDatagram, sender: tuple[int, int]) -> tuple[bytes, int | None]:
    """The datagram's bytes, and the message id it was framed as (None: raw bytes)."""
    if isinstance(item, bytes):
        return item, None
    msg_id, payload = item
    return fz.random_frame(msg_id, payload, sender), msg_id


def assert_counted(
    before: tuple[int, ...], codec: protocol.MavlinkCodec, data: bytes, msg_id: int | None
) -> None:
    """The codec gave the datagram to the handler or counted why not; a framed one it
    always parsed: handed on, unless it is addressed (by its random bytes) elsewhere."""
    outcome = datagram_outcome(before, codec_counts(codec.counters))
    assert outcome != "uncounted", data.hex()
    if msg_id is not None:
        addressed = "target_system" in mavlink2.mavlink_map[msg_id].fieldnames
        assert outcome in (("parsed", "other_system") if addressed else ("parsed",)), outcome


@FAST
@given(st.lists(any_datagram, min_size=1, max_size=8))
def test_any_bytes_into_the_vehicle(items: list[AnyDatagram]) -> None:
    core = VehicleCore(_device())
    codec = protocol.MavlinkCodec(*IDS)
    for i, item in enumerate(items):
        data, msg_id = as_datagram(item, GCS_IDS)
        before = codec_counts(codec.counters)
        for m in codec.decode(data):
            core.on_message(m, 0.01 * i)
        assert_counted(before, codec, data, msg_id)
        core.tick(core.next_sample)


@FAST
@given(st.lists(st.tuples(st.booleans(), any_datagram), min_size=1, max_size=8))
def test_any_bytes_into_the_emulator(items: list[tuple[bool, AnyDatagram]]) -> None:
    sc = _device()
    core = EmulatorCore(sc.sc, sc.ca, seed=1)
    sent = []
    for i, (side, item) in enumerate(items):
        data, msg_id = as_datagram(item, IDS if side else GCS_IDS)
        sent.append(data)
        fate = core.offer("sc" if side else "ca", data, 0.003 * i)
        assert fate.size == len(data)
        if msg_id is not None:  # the emulator reads what it forwards (for its log)
            assert fate.info.msg_ids == (msg_id,), (fate.info, msg_id)
        for delivery in core.pop_due(0.003 * i):
            assert delivery.datagram in sent


@FAST
@given(st.lists(any_datagram, min_size=1, max_size=8), st.booleans())
def test_any_bytes_into_the_station(items: list[AnyDatagram], synced: bool) -> None:
    station, codec, now = _station(synced)
    for i, item in enumerate(items):
        data, msg_id = as_datagram(item, IDS)
        before = codec_counts(codec.counters)
        for m in codec.decode(data):
            station.on_message(m, now + 1000 * i)
        assert_counted(before, codec, data, msg_id)
    station.handle_timer(now + 1_000_000)


# --------------------------------------------------------------------------- absurd values

finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=32)
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)


@FAST
@given(
    u32,
    st.lists(finite_or_not, min_size=4, max_size=4),
    finite_or_not,
    finite_or_not,
    u32,
    u64,
    st.lists(finite_or_not, min_size=8, max_size=8),
    st.sampled_from([0, 1, 2, 3, 255]),
)
def test_absurd_sensor_packets_and_echoes_reach_the_station_harmlessly(
    time_boot_ms: int,
    q: list[float],
    rx: float,
    ry: float,
    flags: int,
    time_usec: int,
    controls: list[float],
    group: int,
) -> None:
    """Valid frames from the vehicle's ids with any field values, before and after sync."""
    for synced in (False, True):
        station, codec, now = _station(synced)
        frames = [
            mavlink2.MAVLink_gimbal_device_attitude_status_message(
                0, 0, time_boot_ms, 0, q, rx, ry, math.nan, flags, math.nan, math.nan, 0
            ),
            mavlink2.MAVLink_actuator_control_target_message(time_usec, group, controls),
        ]
        for msg in frames:
            for m in codec.decode(_vehicle_codec().encode(msg)):
                station.on_message(m, now)
        cmd = station.tick(station.sample_at(now + 1) or 0, now + 1) if synced else None
        if synced:
            assert cmd is not None
            assert np.all(np.isfinite(np.asarray(station.controller.state.estimate)))


@FAST
@given(st.sampled_from(sorted(mavlink2.mavlink_map)), st.integers(0, 2**32))
def test_every_message_id_with_random_values(msg_id: int, seed: int) -> None:
    """Every message of the dialect, random field values, into the vehicle and the station."""
    rnd = random.Random(seed)
    msg = fz.random_message(rnd, msg_id)
    core = VehicleCore(_device())
    vcodec = protocol.MavlinkCodec(*IDS)
    for m in vcodec.decode(protocol.MavlinkCodec(255, 190).encode(msg)):
        for reply in core.on_message(m, 1.0):
            vcodec.encode(reply)
    station, codec, now = _station(True)
    for m in codec.decode(_vehicle_codec().encode(msg)):
        station.on_message(m, now)
    assert station.tick(station.sample_at(now + 1) or 0, now + 1) is not None


# --------------------------------------------------------------------------- regressions


def test_one_far_future_sensor_packet_before_sync_does_not_stop_sync(device: Scenario) -> None:
    """Found by the fuzzer: one sensor packet stamped near the end of time_boot_ms, taken
    before the clock was known, made the sample phase see a vehicle restart at every later
    packet, so the station never synchronised."""
    loop = VirtualLoop(device, fz.remote_controller(device), Setup(seed=3))
    bogus = _vehicle_codec().encode(
        protocol.build_status((2**32 - 10) // 10, device.dt_s, np.zeros(4), "full", 0)
    )

    def inject(lp: VirtualLoop, k: int, at: int) -> None:
        if k % 7 == 0 and k < 400:  # before TIMESYNC answers, before sync, and after
            lp.inject(at + 1000, bogus)

    run = loop.run(3.0, inject)
    assert loop.station.synced and len(run.ticks) > 150
    assert loop.station.rejected.get("future_stamp", 0) > 0
    assert loop.station.clock_offset_ns == pytest.approx(123_456_789 - 200_000, abs=1e6)


def test_a_lone_future_suspect_is_not_used_as_a_late_packet(device: Scenario) -> None:
    """Found by the fuzzer: once the clock was trusted, a packet far ahead of it was held as
    a suspect and then handed back as a "late" packet, which moved the sample phase by
    2**32 ms and the ticks with it."""
    station, codec, now = _station(True)
    before = station.clock_offset_ns
    sample = (station.sample_at(now) or 0) + 2  # not received yet
    far = _vehicle_codec().encode(
        protocol.build_status(sample + 10**6, device.dt_s, np.zeros(4), "full", 0)
    )
    for m in codec.decode(far):
        station.on_message(m, now)
    assert station.watch.holding == 1
    near = _vehicle_codec().encode(
        protocol.build_status(sample, device.dt_s, np.zeros(4), "full", 0)
    )
    for m in codec.decode(near):
        station.on_message(m, _arrival(station, sample))
    assert station.watch.holding == 0
    assert station.clock_offset_ns == before
    assert station.rejected.get("future_stamp") == 1


def test_impossible_echo_ages_are_refused(device: Scenario) -> None:
    """Found by the fuzzer: an echo repeating absurd ages of earlier samples made the C/A
    statistics classify thousands of stamps in one tick (hundreds of ms)."""
    station, codec, now = _station(True)
    sample = station.sample_at(now) or 0
    for age, history in ((-3, ()), (9, ()), (1, (1, 2, 10**9)), (0, (4,))):
        echo = protocol.build_echo(
            sample, age, ApplyMode.FRESH, np.zeros(2), (20.0, 2.0), device.dt_s, history
        )
        for m in codec.decode(_vehicle_codec().encode(echo)):
            station.on_message(m, now)
    assert station.rejected.get("bad_age") == 4
    held = protocol.build_echo(
        sample, -2, ApplyMode.HOLD, np.zeros(2), (20.0, 2.0), device.dt_s, (protocol.HELD, None, 3)
    )
    for m in codec.decode(_vehicle_codec().encode(held)):
        station.on_message(m, now)  # a held command may show a negative age: taken
    assert station.rejected.get("bad_age") == 4


def test_other_sources_on_the_link_are_refused(device: Scenario) -> None:
    station, codec, now = _station(True)
    intruder = protocol.MavlinkCodec(7, 154)
    sample = station.sample_at(now) or 0
    status = protocol.build_status(sample, device.dt_s, np.full(4, 0.3), "full", 0)
    for m in codec.decode(intruder.encode(status)):
        station.on_message(m, now)
    assert station.rejected.get("other_source") == 1
    assert station.system_id == protocol.VEHICLE_SYSTEM_ID


def test_station_checks_stamps_only_against_a_known_clock(device: Scenario) -> None:
    """Before TIMESYNC answers, packets are held; afterwards they are judged in order."""
    station = Station(device, fz.remote_controller(device), StationConfig(vehicle_ids=IDS))
    codec = protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID)
    veh = _vehicle_codec()
    for k, stamp in enumerate((5, 10**7, 6)):
        msg = protocol.build_status(stamp, device.dt_s, np.zeros(4), "full", 0)
        for m in codec.decode(veh.encode(msg)):
            station.on_message(m, k * 10_000_000)
    assert station.rejected == {}
    station.poll(30_000_000)
    request = station.drain()[0][-1]
    reply = protocol.build_timesync_reply(request, 30_000_000 + 100_000_000)
    for m in codec.decode(veh.encode(reply)):
        station.on_message(m, 31_000_000)
    status = protocol.build_status(7, device.dt_s, np.zeros(4), "full", 0)
    for m in codec.decode(veh.encode(status)):
        station.on_message(m, 32_000_000)
    assert station.rejected == {"future_stamp": 1}


# --------------------------------------------------------------------------- helpers

_CACHE: dict[str, Any] = {}


def _device() -> Scenario:
    if "device" not in _CACHE:
        _CACHE["device"] = load_scenario(fz.DEVICE)
    return _CACHE["device"]  # type: ignore[no-any-return]


def _vehicle_codec() -> protocol.MavlinkCodec:
    return protocol.MavlinkCodec(*IDS)


def _station(synced: bool) -> tuple[Station, protocol.MavlinkCodec, int]:
    """A station fed by the virtual loop until ``synced`` (or a fresh one), its codec and a
    local time just before its next tick (a copy each call: the run is made once)."""
    sc = _device()
    if not synced:
        return (
            Station(sc, fz.remote_controller(sc), StationConfig(vehicle_ids=IDS)),
            protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID),
            0,
        )
    if "loop" not in _CACHE:
        loop = VirtualLoop(sc, fz.remote_controller(sc), Setup(seed=5))
        loop.run(1.5)
        assert loop.station.synced and loop.station.last_tick_sample is not None
        _CACHE["loop"] = loop.station
    station = copy.deepcopy(_CACHE["loop"])
    now = station.tick_due_ns(station.last_tick_sample + 1) - 1_000_000
    return station, protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID), now


def _arrival(station: Station, stamp: int) -> int:
    """Local time at which the sensor packet of ``stamp`` arrives with no delay (1 ms)."""
    due = station.tick_due_ns(stamp)
    assert due is not None
    return due - round(station.config.tick_guard_ms * 1e6) + 1_000_000
