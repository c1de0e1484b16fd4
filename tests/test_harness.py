"""The virtual harness itself (``tests/harness.py``): its clocks, its vehicle's boots and
faults, the station it drives by the station's own timer, and how it counts what it
injects. The station and vehicle tests trust these."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.control.interface import CommandSet
from gcs.model.scenario import Scenario, load_scenario
from gcs.units import NS_PER_S
from gcs.wire import protocol
from tests.harness import Setup, VirtualLoop
from tests.helpers import PROJECT_ROOT
from tests.standin import StandInController

DT_NS = 10_000_000


@pytest.fixture(scope="module")
def device() -> Scenario:
    return load_scenario(PROJECT_ROOT / "scenarios" / "device.toml")


def test_a_vehicle_already_running_starts_at_its_clock(device: Scenario) -> None:
    """Vehicle clock = station clock + offset: the first sample is the first of the vehicle's
    clock after the station's 0, and every packet's delay is its fate on the link."""
    run = VirtualLoop(device, StandInController(), Setup(offset_ns=123_456_789)).run(2.0)
    first_ns, first = run.truth[0]
    assert first.sample == first.clock_sample == 13  # 130 ms on the vehicle's clock
    assert first_ns == 130_000_000 - 123_456_789
    assert run.boots_ns == [-123_456_789]
    assert [t for t, _ in run.truth] == [first_ns + i * DT_NS for i in range(len(run.truth))]
    assert run.station.clock_offset_ns == pytest.approx(123_456_789 - 200_000, abs=1_000)
    sensor = [d for _, d in run.topic("sensor")]
    assert len(sensor) > 30
    assert all(d["delay_samples"] == run.sc_fate[d["stamp"]] for d in sensor)


def test_ticks_come_from_the_station_timer(device: Scenario) -> None:
    run = VirtualLoop(device, StandInController(), Setup(seed=2)).run(2.0)
    samples = [t.sample for t in run.ticks]
    assert len(samples) > 100
    assert samples == list(range(samples[0], samples[0] + len(samples)))
    assert all(t.skipped == 0 and t.command is not None for t in run.ticks)
    # each tick ran when it was due, and its command is the one sent
    timing = [d for _, d in run.topic("timing")]
    assert [d["tick_sample"] for d in timing] == samples
    assert all(d["lateness_ms"] == 0.0 and d["processing_ms"] == 0.1 for d in timing)
    sent = [
        protocol.usec_to_sample(m.time_usec, device.dt_s)
        for m in run.sent
        if m.get_msgId() == protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET
    ]
    assert sent == [s + 1 for s in samples] == sorted(run.ca_fate)


def test_a_vehicle_without_receipts_sends_none(device: Scenario) -> None:
    with_receipts = VirtualLoop(device, StandInController()).run(1.0)
    without = VirtualLoop(device, StandInController(), Setup(receipts=False)).run(1.0)
    ids = [
        {int.from_bytes(d[7:10], "little") for _, d in r.delivered}
        for r in (with_receipts, without)
    ]
    assert protocol.MSG_ID_NAMED_VALUE_INT in ids[0]
    assert protocol.MSG_ID_NAMED_VALUE_INT not in ids[1]
    assert ids[0] - ids[1] == {protocol.MSG_ID_NAMED_VALUE_INT}


def test_kill_boot_and_stop(device: Scenario) -> None:
    loop = VirtualLoop(device, StandInController(), Setup(offset_ns=-50_000_000))
    loop.kill_vehicle(1.0)
    loop.boot_vehicle(1.5)
    loop.stop_station(2.5)
    run = loop.run(3.0)
    assert run.boots_ns == [50_000_000, 1_500_000_000]
    times = [t for t, _ in run.truth]
    assert not [t for t in times if 1.0 * NS_PER_S <= t < 1.5 * NS_PER_S]  # dead in between
    reborn = [tr for t, tr in run.truth if t >= 1.5 * NS_PER_S]
    assert reborn[0].sample == 0 and run.truth[0][1].sample == 0
    assert max(t for t, _ in run.truth) == 3 * NS_PER_S  # the vehicle runs on, to the end
    assert max(t_ns for _, t_ns, _ in run.records) < 2.5 * NS_PER_S  # the station does not
    received = [t for t, _ in run.commands_received]
    assert not [t for t in received if 1.0 * NS_PER_S <= t < 1.5 * NS_PER_S]


def test_every_injected_datagram_is_counted_by_what_became_of_it(device: Scenario) -> None:
    loop = VirtualLoop(device, StandInController())
    vehicle = protocol.MavlinkCodec(protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)
    heartbeat = vehicle.encode(protocol.build_heartbeat(mavlink2.MAV_TYPE_GIMBAL))
    elsewhere = vehicle.encode(mavlink2.MAVLink_command_long_message(7, 1, 0, 0, *[0.0] * 7))
    bad_crc = heartbeat[:-1] + bytes([heartbeat[-1] ^ 0xFF])
    for i, (label, data) in enumerate(
        (
            ("heartbeat", heartbeat),
            ("elsewhere", elsewhere),
            ("bad_crc", bad_crc),
            ("junk", b"\x00junk"),
            ("empty", b""),
        )
    ):
        loop.inject(100_000_000 + i, data, label=label)
    loop.inject(2 * NS_PER_S, heartbeat, label="after the end")
    run = loop.run(1.0)
    assert run.injected == {
        ("heartbeat", "parsed"): 1,
        ("elsewhere", "other_system"): 1,
        ("bad_crc", "bad_crc"): 1,
        ("junk", "garbage"): 1,
        ("empty", "garbage"): 1,  # a datagram with no bytes is garbage to the codec
    }
    # injected datagrams are no genuine traffic
    assert all(d not in (heartbeat, elsewhere) for _, d in run.delivered)


class FailsOnce(StandInController):
    """Raises at the step for one sample."""

    def __init__(self, at_step: int) -> None:
        super().__init__()
        self.at_step = at_step

    def step(self, sample: int, reference_rad: float) -> CommandSet:
        if len(self.steps) == self.at_step:
            self.steps.append((sample, reference_rad))
            raise RuntimeError("boom")
        return super().step(sample, reference_rad)


def test_an_exception_hook_lets_the_run_go_on(device: Scenario) -> None:
    seen: list[tuple[str, str]] = []
    loop = VirtualLoop(
        device,
        FailsOnce(at_step=20),
        on_exception=lambda where, exc, _data: seen.append((where, str(exc))),
    )
    run = loop.run(2.0)
    assert seen == [("station timer", "boom")] and run.timer_errors == 1
    # the failed tick ran again at the next event, and the station ticked on after it
    clean = VirtualLoop(device, StandInController()).run(2.0)
    assert [t.sample for t in run.ticks] == [t.sample for t in clean.ticks]
    assert len(run.ticks) > 50
    with pytest.raises(RuntimeError, match="boom"):
        VirtualLoop(device, FailsOnce(at_step=20)).run(2.0)
