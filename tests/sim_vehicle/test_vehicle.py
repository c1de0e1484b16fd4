"""The vehicle core on a virtual clock: status, clock, commands by age, hold, safe, replies."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from gcs.model.physics import GimbalPhysics
from gcs.model.scenario import Scenario, load_scenario
from gcs.model.sensors import SensorErrorModel
from gcs.wire import protocol
from sim_vehicle.vehicle import VehicleCore
from tests.helpers import PROJECT_ROOT

ROOT = PROJECT_ROOT
DEVICE = ROOT / "scenarios" / "device.toml"
PAPER = ROOT / "scenarios" / "paper.toml"
IDEAL = ROOT / "tests" / "data" / "device_ideal.toml"


@pytest.fixture(scope="module")
def device() -> Scenario:
    return load_scenario(DEVICE)


@pytest.fixture(scope="module")
def ideal() -> Scenario:
    return load_scenario(IDEAL)


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return load_scenario(PAPER)


def of_type(messages: list[Any], name: str) -> list[Any]:
    return [m for m in messages if m.get_type() == name]


def command(core: VehicleCore, stamp: int, table: np.ndarray) -> Any:
    msg = protocol.build_command(stamp, table, core.full_scale, core.dt_s)
    # through the wire, as a ground station would send it
    tx = protocol.MavlinkCodec(255, 190)
    rx = protocol.MavlinkCodec(1, 154)
    (parsed,) = rx.decode(tx.encode(msg))
    return parsed


def table_for(stamp: int) -> np.ndarray:
    """A command table whose values identify stamp and age."""
    return np.array([[0.1 * (stamp % 50) + age, 0.01 * age] for age in range(4)])


def test_status_and_echo_every_sample_with_monotonic_clock(device: Scenario) -> None:
    core = VehicleCore(device)
    stamps = []
    heartbeats = 0
    for k in range(250):
        out = core.tick(k)
        statuses = of_type(out.messages, "GIMBAL_DEVICE_ATTITUDE_STATUS")
        echoes = of_type(out.messages, "ACTUATOR_CONTROL_TARGET")
        assert len(statuses) == 1 and len(echoes) == 1
        stamps.append(statuses[0].time_boot_ms)
        assert echoes[0].time_usec == k * 10_000
        heartbeats += len(of_type(out.messages, "HEARTBEAT"))
    assert stamps == [10 * k for k in range(250)]
    assert heartbeats == 3  # samples 0, 100, 200: 1 Hz


def test_ticks_must_be_in_order(device: Scenario) -> None:
    core = VehicleCore(device)
    core.tick(0)
    with pytest.raises(ValueError):
        core.tick(5)


def test_status_matches_physics_measurement(device: Scenario) -> None:
    """The vehicle reports what the physics measures, sensor noise and gyro bias included:
    the same seeded model as the Monte Carlo's (the vehicle's --seed)."""
    x0 = np.array([0.02, -0.1, 0.05, 0.3])
    core = VehicleCore(device, x0=x0, seed=11)
    twin = GimbalPhysics(
        device.plant,
        device.faults,
        input_limit=np.asarray(device.vehicle.input_full_scale),
        x0=x0,
        sensor_errors=SensorErrorModel(device.errors, device.dt_s, 11),
    )
    for k in range(20):
        out = core.tick(k)
        (status,) = of_type(out.messages, "GIMBAL_DEVICE_ATTITUDE_STATUS")
        y = protocol.parse_status(status, core.dt_s).measurement("full")
        assert y is not None
        np.testing.assert_allclose(y, twin.measure(), atol=1e-5)
        np.testing.assert_allclose(out.truth.x, twin.x)
        twin.step(np.zeros(2))
    assert device.errors.active  # the noise and the bias were in it


def test_the_vehicles_seed_draws_its_sensor_noise(device: Scenario) -> None:
    def readings(seed: int) -> list[tuple[float, ...]]:
        core = VehicleCore(device, seed=seed)
        return [core.tick(k).truth.y for k in range(10)]

    assert readings(1) == readings(1)
    assert readings(1) != readings(2)


def test_camera_scenario_reports_only_the_camera_channel(paper: Scenario) -> None:
    core = VehicleCore(paper, x0=np.array([0.01, 0.0, 0.04, 0.0]))
    (status,) = of_type(core.tick(0).messages, "GIMBAL_DEVICE_ATTITUDE_STATUS")
    assert math.isnan(status.angular_velocity_x) and math.isnan(status.angular_velocity_y)
    report = protocol.parse_status(status, paper.dt_s)
    assert report.roll_rad == pytest.approx(0.0, abs=1e-7)
    expected = paper.faults.sensor_output(np.array([0.04]), 0.0)[0]
    assert report.pitch_rad == pytest.approx(expected, abs=1e-6)


def test_failure_flags_report_faults_and_comms(device: Scenario) -> None:
    core = VehicleCore(device)
    flags = of_type(core.tick(0).messages, "GIMBAL_DEVICE_ATTITUDE_STATUS")[0].failure_flags
    assert flags & mavlink2.GIMBAL_DEVICE_ERROR_FLAGS_MOTOR_ERROR
    assert flags & mavlink2.GIMBAL_DEVICE_ERROR_FLAGS_ENCODER_ERROR
    assert flags & mavlink2.GIMBAL_DEVICE_ERROR_FLAGS_COMMS_ERROR  # no command yet: safe
    ideal = VehicleCore(load_scenario(IDEAL))
    ideal.on_message(command(ideal, 0, table_for(0)), 0.0)
    flags = of_type(ideal.tick(0).messages, "GIMBAL_DEVICE_ATTITUDE_STATUS")[0].failure_flags
    assert flags == 0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 3), min_size=30, max_size=30))
def test_commands_applied_by_age(device: Scenario, delays: list[int]) -> None:
    """Command stamped s+1 sent at sample s, arriving after d samples, is used at age d."""
    core = VehicleCore(device)
    inbox: dict[int, list[int]] = {}
    for s, d in enumerate(delays):
        inbox.setdefault(s + 1 + d, []).append(s + 1)
    newest: int | None = None
    for t in range(len(delays) + 5):
        for stamp in inbox.get(t, []):
            core.on_message(command(core, stamp, table_for(stamp)), t * core.dt_s)
            if newest is None or stamp > newest:
                newest = stamp
        out = core.tick(t)
        (echo_msg,) = of_type(out.messages, "ACTUATOR_CONTROL_TARGET")
        echo = protocol.parse_echo(echo_msg, core.full_scale, core.dt_s)
        assert echo is not None
        if newest is not None and 0 <= t - newest < protocol.N_AGES:
            assert echo.mode == "fresh"
            assert echo.stamp == newest and echo.age == t - newest
            np.testing.assert_allclose(echo.u, table_for(newest)[t - newest], atol=1e-4)
            assert out.truth.stamp == newest


def test_hold_past_the_table_then_safe_after_timeout(device: Scenario) -> None:
    core = VehicleCore(device)
    timeout = round(device.vehicle.command_timeout_s / device.dt_s)
    assert core.timeout_samples == timeout == 20
    core.on_message(command(core, 1, table_for(1)), 0.0)
    modes = []
    us = []
    for t in range(40):
        out = core.tick(t)
        modes.append(out.truth.mode)
        us.append(out.truth.u)
    assert modes[0] == "safe"
    assert modes[1:5] == ["fresh"] * 4
    last_fresh = us[4]
    # hold the last applied pair until the timeout counted from the last fresh sample
    assert modes[5 : 4 + timeout] == ["hold"] * (timeout - 1)
    assert all(u == last_fresh for u in us[5 : 4 + timeout])
    assert modes[4 + timeout :] == ["safe"] * (40 - 4 - timeout)
    assert all(u == (0.0, 0.0) for u in us[4 + timeout :])
    assert core.counters.fresh == 4


def test_echo_content_in_hold_and_safe(device: Scenario) -> None:
    core = VehicleCore(device)
    core.on_message(command(core, 0, table_for(0)), 0.0)
    echoes = []
    for t in range(30):
        (m,) = of_type(core.tick(t).messages, "ACTUATOR_CONTROL_TARGET")
        echoes.append(m)
    hold = echoes[6]
    assert hold.controls[3] == protocol.APPLY_MODE_CODES["hold"] and hold.controls[2] == 6
    safe = echoes[29]
    assert safe.controls[3] == protocol.APPLY_MODE_CODES["safe"]
    assert math.isnan(safe.controls[2]) and safe.controls[0] == 0.0
    assert all(math.isnan(v) for v in safe.controls[4:])


def test_stale_invalid_and_future_commands_are_counted(device: Scenario) -> None:
    core = VehicleCore(device)
    core.on_message(command(core, 5, table_for(5)), 0.0)
    core.on_message(command(core, 3, table_for(3)), 0.0)
    bad = mavlink2.MAVLink_set_actuator_control_target_message(0, 2, 1, 154, [math.nan] * 8)
    core.on_message(bad, 0.0)
    core.on_message(command(core, 10_000, table_for(0)), 0.0)
    c = core.counters
    assert (c.commands, c.commands_stale, c.commands_invalid, c.commands_future) == (1, 1, 1, 1)
    assert core.selector.newest_stamp == 5


def test_timesync_answered_with_vehicle_time(device: Scenario) -> None:
    core = VehicleCore(device)
    (reply,) = core.on_message(protocol.build_timesync_request(987_654_321), 1.5)
    assert reply.get_type() == "TIMESYNC"
    assert reply.ts1 == 987_654_321 and reply.tc1 == 1_500_000_000
    assert core.on_message(mavlink2.MAVLink_timesync_message(5, 6), 1.5) == []


def test_request_gimbal_information_and_unknown_command(device: Scenario) -> None:
    core = VehicleCore(device)
    req = mavlink2.MAVLink_command_long_message(
        1, 154, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0, 283, 0, 0, 0, 0, 0, 0
    )
    req._header = mavlink2.MAVLink_header(76, srcSystem=255, srcComponent=190)
    info, ack = core.on_message(req, 0.5)
    assert info.get_type() == "GIMBAL_DEVICE_INFORMATION"
    assert ack.get_type() == "COMMAND_ACK"
    assert ack.command == mavlink2.MAV_CMD_REQUEST_MESSAGE
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    other = mavlink2.MAVLink_command_long_message(1, 154, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    other._header = mavlink2.MAVLink_header(76, srcSystem=255, srcComponent=190)
    (ack2,) = core.on_message(other, 0.5)
    assert ack2.result == mavlink2.MAV_RESULT_UNSUPPORTED


def test_set_attitude_runs_the_onboard_loop(device: Scenario) -> None:
    ideal = load_scenario(IDEAL)
    core = VehicleCore(ideal)
    q = protocol.euler_to_quaternion(0.05, 0.1, 0.0)
    msg = mavlink2.MAVLink_gimbal_device_set_attitude_message(
        1, 154, 0, list(q), math.nan, math.nan, math.nan
    )
    core.on_message(msg, 0.0)
    for t in range(300):
        out = core.tick(t)
    assert out.truth.mode == "onboard"
    assert out.truth.x[0] == pytest.approx(0.05, abs=2e-3)
    assert out.truth.x[2] == pytest.approx(0.1, abs=2e-3)
    # a remote command takes over again
    core.on_message(command(core, 300, table_for(300)), 3.0)
    assert core.tick(300).truth.mode == "fresh"


def test_unused_messages_are_ignored_and_counted(device: Scenario) -> None:
    core = VehicleCore(device)
    assert core.on_message(mavlink2.MAVLink_system_time_message(0, 0), 0.0) == []
    assert core.on_message(protocol.build_heartbeat(mavlink2.MAV_TYPE_GCS), 0.0) == []
    assert core.counters.ignored == 1 and core.counters.heartbeats_received == 1


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=32)


@settings(max_examples=150, deadline=None)
@given(
    st.integers(0, 2**64 - 1),
    st.integers(0, 255),
    st.lists(finite_or_not, min_size=8, max_size=8),
    st.lists(finite_or_not, min_size=4, max_size=4),
    finite_or_not,
    finite_or_not,
    st.integers(0, 65535),
    st.lists(finite_or_not, min_size=7, max_size=7),
)
def test_any_field_values_never_break_the_vehicle(
    ideal: Scenario,
    time_usec: int,
    group: int,
    controls: list[float],
    q: list[float],
    wx: float,
    wy: float,
    command_id: int,
    params: list[float],
) -> None:
    core = VehicleCore(ideal)
    core.tick(0)
    msgs = [
        mavlink2.MAVLink_set_actuator_control_target_message(time_usec, group, 1, 154, controls),
        mavlink2.MAVLink_gimbal_device_set_attitude_message(1, 154, group, q, wx, wy, 0.0),
        mavlink2.MAVLink_command_long_message(1, 154, command_id, 0, *params),
        mavlink2.MAVLink_timesync_message(time_usec % 2**63, time_usec % 2**63),
    ]
    tx = protocol.MavlinkCodec(255, 190)
    rx = protocol.MavlinkCodec(1, 154)
    for msg in msgs:
        for parsed in rx.decode(tx.encode(msg)):
            for reply in core.on_message(parsed, 0.01):
                tx.encode(reply)
    for t in range(1, 5):
        out = core.tick(t)
        for m in out.messages:
            rx.encode(m)
        assert all(math.isfinite(v) for v in out.truth.u)


def test_a_diverged_plant_still_reports(device: Scenario) -> None:
    """Once the state overflows, the vehicle keeps sending (NaN/inf on the wire)."""
    import json

    import jsonschema

    from gcs.log.record import encode, json_schema
    from sim_vehicle.records import TruthAppliedRecord, TruthStateRecord

    validators = [
        jsonschema.Draft202012Validator(json_schema(cls))
        for cls in (TruthStateRecord, TruthAppliedRecord)
    ]

    core = VehicleCore(device, x0=np.full(4, np.finfo(float).max))
    tx = protocol.MavlinkCodec(1, 154)
    rx = protocol.MavlinkCodec(255, 190)
    with np.errstate(all="ignore"):
        for t in range(10):
            out = core.tick(t)
            for m in out.messages:
                assert len(rx.decode(tx.encode(m))) == 1
            state = TruthStateRecord.of(out.truth, core.dt_s)
            applied = TruthAppliedRecord.of(out.truth, core.dt_s)
            assert state.sample == applied.sample == t
            for validator, record in zip(validators, (state, applied), strict=True):
                validator.validate(json.loads(encode(record)))  # non-finite: null
    assert not np.all(np.isfinite(core.physics.x))


# ------------------------------------------------------------------ failsafe and clock faults


@settings(max_examples=40, deadline=None)
@given(st.lists(st.booleans(), min_size=5, max_size=60))
def test_safe_exactly_timeout_samples_after_the_last_usable_command(
    device: Scenario, arrivals: list[bool]
) -> None:
    """Whatever the pattern of arrivals, the first SAFE sample after a used command is the
    last FRESH sample + the timeout (20 samples = command_timeout_s 0.2 s), never earlier."""
    core = VehicleCore(device)
    timeout = core.timeout_samples
    modes: list[str] = []
    for t in range(len(arrivals) + timeout + 5):
        if t < len(arrivals) and arrivals[t]:
            core.on_message(command(core, t, table_for(t)), t * core.dt_s)
        modes.append(core.tick(t).truth.mode)
    fresh = [t for t, m in enumerate(modes) if m == "fresh"]
    if not fresh:
        assert set(modes) == {"safe"}
        return
    last = fresh[-1]
    assert all(m == "hold" for m in modes[last + 1 : last + timeout])
    assert modes[last + timeout] == "safe"
    # between uses, a gap shorter than the timeout never goes safe
    for a, b in itertools.pairwise(fresh):
        assert ("safe" in modes[a:b]) == (b - a > timeout)


def test_hold_failsafe_keeps_the_attitude(device: Scenario) -> None:
    """With failsafe "hold" the camera angle stays (safe mode, COMMS flag) and angle 1 is
    levelled, instead of falling as it does with zero torque."""
    x0 = np.array([0.02, 0.0, -0.05, 0.0])
    runs = {}
    for failsafe in ("zero", "hold"):
        core = VehicleCore(device, x0=x0, failsafe=failsafe)
        outs = [core.tick(t) for t in range(200)]
        assert {o.truth.mode for o in outs} == {"safe"}
        flags = of_type(outs[-1].messages, "GIMBAL_DEVICE_ATTITUDE_STATUS")[0].failure_flags
        assert flags & mavlink2.GIMBAL_DEVICE_ERROR_FLAGS_COMMS_ERROR
        runs[failsafe] = np.array([o.truth.x for o in outs])
    held = runs["hold"]
    assert np.max(np.abs(held[:, 2] - x0[2])) < 0.02, held[-1]
    assert np.max(np.abs(held[:, 0])) <= 0.02 + 1e-9 and abs(held[-1, 0]) < 0.002, held[-1]
    assert abs(runs["zero"][-1, 2]) > 0.3  # zero torque: the unstable gimbal falls


def test_hold_failsafe_returns_to_the_angle_of_the_last_used_command(device: Scenario) -> None:
    """The held last command lets the camera drift during the timeout; the failsafe brings
    it back to where the last used command had it."""
    core = VehicleCore(device, x0=np.array([0.0, 0.0, 0.05, 0.0]), failsafe="hold")
    core.on_message(command(core, 0, np.tile([0.0, 0.5], (4, 1))), 0.0)
    outs = [core.tick(t) for t in range(150)]
    assert [o.truth.mode for o in outs[:4]] == ["fresh"] * 4
    pitch_at_last_use = outs[3].truth.x[2]
    drifted = outs[23].truth.x[2]  # after 20 samples of holding the last command
    assert outs[24].truth.mode == "safe"
    assert abs(drifted - pitch_at_last_use) > 0.005
    assert outs[-1].truth.x[2] == pytest.approx(pitch_at_last_use, abs=0.003)


def test_hold_failsafe_gives_way_to_the_next_command(device: Scenario) -> None:
    core = VehicleCore(device, x0=np.array([0.0, 0.0, 0.1, 0.0]), failsafe="hold")
    for t in range(30):
        assert core.tick(t).truth.mode == "safe"
    core.on_message(command(core, 30, table_for(30)), 0.3)
    out = core.tick(30)
    assert out.truth.mode == "fresh"
    np.testing.assert_allclose(out.truth.u, table_for(30)[0], atol=1e-4)


def test_clock_jump_shifts_every_stamp_and_forgets_held_commands(device: Scenario) -> None:
    from sim_vehicle.vehicle import ClockJump

    core = VehicleCore(device, clock_jumps=(ClockJump(0.5, 30), ClockJump(1.0, -80)))
    core.on_message(command(core, 49, table_for(49)), 0.49)
    stamps, echo_times, jumps = [], [], {}
    for t in range(120):
        out = core.tick(t)
        if out.clock_jump:
            jumps[t] = out.clock_jump
        stamps.append(of_type(out.messages, "GIMBAL_DEVICE_ATTITUDE_STATUS")[0].time_boot_ms)
        echo_times.append(of_type(out.messages, "ACTUATOR_CONTROL_TARGET")[0].time_usec)
        if t == 49:
            assert out.truth.mode == "fresh"
        if t == 50:  # the packet of the old clock is not used after the jump
            assert out.truth.mode == "safe"
    assert jumps == {50: 30, 100: -80}
    assert stamps[49] == 490 and stamps[50] == 800 and stamps[99] == 1290
    assert stamps[100] == 500 and stamps[119] == 690
    assert [u // 1000 for u in echo_times] == stamps
    assert core.clock_sample == 120 - 50 and core.next_sample == 120
    (reply,) = core.on_message(protocol.build_timesync_request(5), 1.2)
    assert reply.tc1 == round((1.2 - 0.5) * 1e9)


def test_receipts_count_distinct_commands_in_time_once_settled(device: Scenario) -> None:
    """CMD_RX at sample k: distinct stamps up to k - 4 that came in time (a duplicate, an
    overtaken packet and one too late to use are each handled as the receipts define)."""
    core = VehicleCore(device)
    reports: dict[int, int] = {}
    for k in range(31):
        if k == 12:
            core.on_message(command(core, 13, table_for(13)), k * core.dt_s)
            core.on_message(command(core, 12, table_for(12)), k * core.dt_s)  # overtaken
            core.on_message(command(core, 13, table_for(13)), k * core.dt_s)  # duplicate
        if k == 20:
            core.on_message(command(core, 15, table_for(15)), k * core.dt_s)  # age 5: late
        for msg in core.tick(k).messages:
            if msg.get_msgId() == protocol.MSG_ID_NAMED_VALUE_INT:
                sample, count = protocol.parse_receipts(msg, core.dt_s) or (-1, -1)
                reports[sample] = count
    assert reports == {0: 0, 10: 0, 20: 2, 30: 2}
