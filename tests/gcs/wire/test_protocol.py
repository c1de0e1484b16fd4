"""The wire mapping: round trips, NaN at the boundary, the codec's counters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from gcs.wire import protocol

DT_S = 0.01
FULL_SCALE = (20.0, 2.0)

angles = st.floats(min_value=-1.5, max_value=1.5, allow_nan=False)
rates = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False)
samples = st.integers(min_value=0, max_value=10_000_000)


def roundtrip(
    msg: mavlink2.MAVLink_message,
    sender: protocol.MavlinkCodec | None = None,
    receiver: protocol.MavlinkCodec | None = None,
) -> mavlink2.MAVLink_message:
    sender = sender or protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID)
    receiver = receiver or protocol.MavlinkCodec(
        protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID
    )
    out = receiver.decode(sender.encode(msg))
    assert len(out) == 1
    return out[0]


@given(angles, angles, st.floats(min_value=-3.0, max_value=3.0))
def test_quaternion_roundtrip(roll: float, pitch: float, yaw: float) -> None:
    q = protocol.euler_to_quaternion(roll, pitch, yaw)
    assert math.isclose(sum(v * v for v in q), 1.0, rel_tol=1e-12)
    r, p, y = protocol.quaternion_to_euler(q)
    assert r == pytest.approx(roll, abs=1e-9)
    assert p == pytest.approx(pitch, abs=1e-9)
    assert y == pytest.approx(yaw, abs=1e-9)


def test_quaternion_of_pitch_only_is_rotation_about_y() -> None:
    w, x, y, z = protocol.euler_to_quaternion(0.0, 0.4, 0.0)
    assert (x, z) == (0.0, 0.0)
    assert w == pytest.approx(math.cos(0.2)) and y == pytest.approx(math.sin(0.2))


def test_zero_quaternion_is_refused() -> None:
    with pytest.raises(ValueError):
        protocol.quaternion_to_euler((0.0, 0.0, 0.0, 0.0))


@given(samples, angles, rates, angles, rates)
def test_status_full_roundtrip(k: int, a1: float, r1: float, a2: float, r2: float) -> None:
    y = np.array([a1, r1, a2, r2])
    msg = roundtrip(
        protocol.build_status(k, DT_S, y, "full", 0),
        protocol.MavlinkCodec(1, 154),
        protocol.MavlinkCodec(255, 190),
    )
    report = protocol.parse_status(msg, DT_S)
    assert report.sample == k
    assert report.time_boot_ms == k * 10
    got = report.measurement("full")
    assert got is not None
    np.testing.assert_allclose(got, y, atol=1e-5, rtol=1e-6)
    assert math.isnan(msg.angular_velocity_z)
    assert math.isnan(msg.delta_yaw) and math.isnan(msg.delta_yaw_velocity)


@given(samples, angles)
def test_status_camera_roundtrip(k: int, a2: float) -> None:
    msg = roundtrip(
        protocol.build_status(k, DT_S, np.array([a2]), "camera", 0),
        protocol.MavlinkCodec(1, 154),
        protocol.MavlinkCodec(255, 190),
    )
    assert all(
        math.isnan(v)
        for v in (msg.angular_velocity_x, msg.angular_velocity_y, msg.angular_velocity_z)
    )
    report = protocol.parse_status(msg, DT_S)
    got = report.measurement("camera")
    assert got is not None and got[0] == pytest.approx(a2, abs=1e-6)
    assert report.roll_rad == pytest.approx(0.0, abs=1e-7)
    # a camera-only report does not make a full measurement
    assert report.measurement("full") is None


def test_status_nan_angle_gives_nan_quaternion_and_none() -> None:
    msg = roundtrip(protocol.build_status(3, DT_S, np.array([math.nan]), "camera", 0))
    assert all(math.isnan(v) for v in msg.q)
    report = protocol.parse_status(msg, DT_S)
    assert report.pitch_rad is None and report.measurement("camera") is None


def test_status_huge_values_do_not_break_packing() -> None:
    y = np.array([0.1, 1e300, 0.2, -1e300])
    msg = roundtrip(protocol.build_status(1, DT_S, y, "full", 0))
    report = protocol.parse_status(msg, DT_S)
    assert report.rate_x_rad_s is None and report.rate_y_rad_s is None


def test_failure_flags() -> None:
    assert protocol.failure_flags_for((1.0, 1.0), (1.0,), False) == 0
    flags = protocol.failure_flags_for((1.0, 0.7), (0.6,), True)
    assert flags & mavlink2.GIMBAL_DEVICE_ERROR_FLAGS_MOTOR_ERROR
    assert flags & mavlink2.GIMBAL_DEVICE_ERROR_FLAGS_ENCODER_ERROR
    assert flags & mavlink2.GIMBAL_DEVICE_ERROR_FLAGS_COMMS_ERROR


torques = st.tuples(st.floats(-20, 20), st.floats(-2, 2))


@given(samples, st.lists(torques, min_size=4, max_size=4))
def test_command_roundtrip(stamp: int, rows: list[tuple[float, float]]) -> None:
    table = np.array(rows)
    msg = roundtrip(protocol.build_command(stamp, table, FULL_SCALE, DT_S))
    assert msg.time_usec == stamp * 10_000
    assert (msg.target_system, msg.target_component) == (1, 154)
    cmd = protocol.parse_command(msg, FULL_SCALE, DT_S)
    assert cmd is not None and cmd.stamp == stamp
    np.testing.assert_allclose(cmd.u_by_age, table, atol=1e-5 * 20)


def test_command_clips_to_full_scale() -> None:
    table = np.array([[100.0, -100.0]] * 4)
    msg = protocol.build_command(0, table, FULL_SCALE, DT_S)
    assert list(msg.controls[:2]) == [1.0, -1.0]
    cmd = protocol.parse_command(msg, FULL_SCALE, DT_S)
    assert cmd is not None
    np.testing.assert_allclose(cmd.u_by_age[0], [20.0, -2.0])


def test_command_nan_row_ends_the_table() -> None:
    table = np.array([[1.0, 0.5], [2.0, 1.0], [math.nan, 0.0], [3.0, 1.0]])
    msg = roundtrip(protocol.build_command(5, table, FULL_SCALE, DT_S))
    cmd = protocol.parse_command(msg, FULL_SCALE, DT_S)
    assert cmd is not None and cmd.u_by_age.shape == (2, 2)


def test_command_short_table_and_unusable_commands() -> None:
    msg = protocol.build_command(5, np.array([[1.0, 0.5]]), FULL_SCALE, DT_S)
    assert all(math.isnan(v) for v in msg.controls[2:])
    nothing = protocol.build_command(5, np.full((4, 2), math.nan), FULL_SCALE, DT_S)
    assert protocol.parse_command(nothing, FULL_SCALE, DT_S) is None
    other_group = mavlink2.MAVLink_set_actuator_control_target_message(0, 0, 1, 154, [0.0] * 8)
    assert protocol.parse_command(other_group, FULL_SCALE, DT_S) is None


@given(
    samples,
    st.one_of(st.none(), st.integers(0, 50)),
    st.sampled_from(["fresh", "hold", "safe", "onboard"]),
    torques,
)
def test_echo_roundtrip(k: int, age: int | None, mode: str, u: tuple[float, float]) -> None:
    msg = roundtrip(
        protocol.build_echo(k, age, mode, np.array(u), FULL_SCALE, DT_S),
        protocol.MavlinkCodec(1, 154),
        protocol.MavlinkCodec(255, 190),
    )
    echo = protocol.parse_echo(msg, FULL_SCALE, DT_S)
    assert echo is not None
    assert echo.sample == k and echo.age == age and echo.mode == mode
    assert echo.stamp == (None if age is None else k - age)
    np.testing.assert_allclose(echo.u, u, atol=1e-4)
    assert all(math.isnan(v) for v in msg.controls[4:])
    if age is None:
        assert math.isnan(msg.controls[2])


def test_timesync_reply_echoes_ts1() -> None:
    req = protocol.build_timesync_request(123_456_789)
    assert req.tc1 == 0
    reply = protocol.build_timesync_reply(roundtrip(req), 42)
    assert (reply.tc1, reply.ts1) == (42, 123_456_789)
    # a reply is never mistaken for a request, even at time 0
    assert protocol.build_timesync_reply(req, 0).tc1 == 1


def test_heartbeat_identity() -> None:
    sender = protocol.MavlinkCodec(protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)
    msg = roundtrip(
        protocol.build_heartbeat(mavlink2.MAV_TYPE_GIMBAL), sender, protocol.MavlinkCodec(255, 190)
    )
    assert msg.type == mavlink2.MAV_TYPE_GIMBAL
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 154)
    assert protocol.VEHICLE_COMPONENT_ID == 154


def test_codec_advances_seq_and_wraps() -> None:
    codec = protocol.MavlinkCodec(1, 154)
    rx = protocol.MavlinkCodec(255, 190)
    seqs = []
    for _ in range(300):
        (msg,) = rx.decode(codec.encode(protocol.build_heartbeat(mavlink2.MAV_TYPE_GIMBAL)))
        seqs.append(msg.get_seq())
    assert seqs[:3] == [0, 1, 2]
    assert seqs[255:258] == [255, 0, 1]
    assert codec.counters.sent == 300


def test_codec_counts_garbage_bad_crc_unknown_and_other_system() -> None:
    tx = protocol.MavlinkCodec(255, 190)
    rx = protocol.MavlinkCodec(1, 154)
    good = tx.encode(protocol.build_command(1, np.zeros((4, 2)), FULL_SCALE, DT_S))
    assert rx.decode(b"not mavlink at all") == []
    assert rx.decode(b"") == []
    corrupt = bytearray(good)
    corrupt[-1] ^= 0xFF
    assert rx.decode(bytes(corrupt)) == []
    assert rx.decode(good[:8]) == []
    unknown = bytearray(tx.encode(protocol.build_heartbeat(6)))
    unknown[7:10] = b"\xee\xee\x00"
    assert rx.decode(bytes(unknown)) == []
    other = mavlink2.MAVLink_set_actuator_control_target_message(0, 2, 7, 154, [0.0] * 8)
    assert rx.decode(tx.encode(other)) == []
    other_comp = mavlink2.MAVLink_set_actuator_control_target_message(0, 2, 1, 1, [0.0] * 8)
    assert rx.decode(tx.encode(other_comp)) == []
    assert len(rx.decode(good)) == 1
    c = rx.counters
    assert c.garbage >= 2 and c.bad_crc == 1 and c.unknown == 1 and c.other_system == 2
    assert c.messages == 1


def test_codec_several_messages_in_one_datagram_and_trailing_garbage() -> None:
    tx = protocol.MavlinkCodec(1, 154)
    rx = protocol.MavlinkCodec(255, 190)
    data = (
        tx.encode(protocol.build_heartbeat(26))
        + b"\x00junk"
        + tx.encode(protocol.build_timesync_request(1))
    )
    msgs = rx.decode(data)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "TIMESYNC"]
    assert rx.counters.garbage == 1


@settings(max_examples=300)
@given(st.binary(max_size=400))
def test_codec_never_raises_on_random_bytes(data: bytes) -> None:
    rx = protocol.MavlinkCodec(1, 154)
    rx.decode(data)
    tx = protocol.MavlinkCodec(255, 190)
    good = tx.encode(protocol.build_heartbeat(6))
    # state from a bad datagram never spoils the next good one
    assert len(rx.decode(good)) == 1


def test_wire_nan_boundary() -> None:
    assert math.isnan(protocol.to_wire(None))
    assert protocol.from_wire(math.nan) is None
    assert protocol.from_wire(math.inf) is None
    assert protocol.to_wire(1e300) == math.inf
    assert protocol.from_wire(0.25) == 0.25


def test_stamp_of() -> None:
    status = protocol.build_status(7, DT_S, np.array([0.0]), "camera", 0)
    assert protocol.stamp_of(status) == 70
    cmd = protocol.build_command(7, np.zeros((4, 2)), FULL_SCALE, DT_S)
    assert protocol.stamp_of(cmd) == 70_000
    assert protocol.stamp_of(protocol.build_heartbeat(6)) is None


def test_clock_conversions() -> None:
    for k in (0, 1, 99, 123_456):
        assert protocol.ms_to_sample(protocol.sample_to_ms(k, DT_S), DT_S) == k
        assert protocol.usec_to_sample(protocol.sample_to_usec(k, DT_S), DT_S) == k
    assert protocol.sample_to_ms(3, 0.004) == 12
