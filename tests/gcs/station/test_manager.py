"""The gimbal manager: each pointing message answered as the gimbal protocol v2 says, who may
point, messages on request and at their rates, and nothing vehicle-side passed on."""

from __future__ import annotations

import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mav

from gcs.station.manager import GimbalManager, ManagerConfig, Outgoing
from gcs.station.reference import KEYS, CameraReference, PointingDecision, PointingLimits
from gcs.wire import gimbal, protocol

DT = 0.01
MS = 1_000_000
LIMITS = PointingLimits(certified_rad=0.3, range_rad=0.15, rate_rad_s=0.2, smoothing_s=0.3)
QGC = (255, 190)
MAVPROXY = (255, 230)
A, B = ("127.0.0.1", 5000), ("127.0.0.1", 5001)
NAN = math.nan


class Bench:
    """A manager over a reference whose ticks the test runs (script: 0)."""

    def __init__(self) -> None:
        self.decisions: list[PointingDecision] = []
        self.ref = CameraReference(
            lambda t: 0.0, DT, LIMITS, log=lambda _ns, d: self.decisions.append(d)
        )
        self.manager = GimbalManager(ManagerConfig(system_id=1), self.ref)
        self.sample = 0
        self.now_ns = 0
        self.to_vehicle: list[Any] = []

    def send(self, msg: Any, ids: tuple[int, int], client: Any = A) -> list[Outgoing]:
        """``msg`` as sent by ``ids`` (packed and parsed, as on the wire)."""
        tx = mav.MAVLink(None, srcSystem=ids[0], srcComponent=ids[1])
        rx = mav.MAVLink(None)
        parsed = rx.parse_buffer(bytes(msg.pack(tx)))
        assert parsed is not None
        self.manager.on_message(parsed[0], self.now_ns, client)
        return self.manager.drain()[0]

    def run(self, seconds: float) -> list[Outgoing]:
        out: list[Outgoing] = []
        for _ in range(round(seconds / DT)):
            self.now_ns += 10 * MS
            self.ref.on_tick(self.sample, self.now_ns)
            self.sample += 1
            while self.manager.next_timer_ns() <= self.now_ns:
                self.manager.handle_timer(self.now_ns)
            clients, vehicle = self.manager.drain()
            out += clients
            self.to_vehicle += vehicle
        return out


def _acks(out: list[Outgoing]) -> list[tuple[int, int, int, tuple[int, int]]]:
    return [
        (o.msg.command, o.msg.result, o.msg.result_param2, (o.msg.target_system, o.msg.target_component))  # noqa: E501
        for o in out
        if o.msg.get_msgId() == gimbal.MSG_ID_COMMAND_ACK
    ]  # fmt: skip


def _texts(out: list[Outgoing]) -> list[str]:
    """The STATUSTEXTs, chunks joined."""
    texts: list[str] = []
    for o in out:
        if o.msg.get_type() != "STATUSTEXT":
            continue
        text = o.msg.text
        text = text.decode() if isinstance(text, bytes) else str(text)
        if o.msg.chunk_seq > 0:
            texts[-1] += text
        else:
            texts.append(text)
    return texts


def _pitchyaw(pitch_deg: float, yaw_deg: float = NAN, rate: float = NAN, device: int = 0) -> Any:
    return mav.MAVLink_command_long_message(
        1, 1, gimbal.CMD_PITCHYAW, 0, pitch_deg, yaw_deg, rate, NAN, 0, 0, device
    )


def test_pitchyaw_command_long_and_int_are_acknowledged() -> None:
    bench = Bench()
    out = bench.send(_pitchyaw(5.0), QGC)
    assert _acks(out) == [(gimbal.CMD_PITCHYAW, mav.MAV_RESULT_ACCEPTED, 0, QGC)]
    assert math.isclose(bench.ref.target_rad or 0.0, math.radians(5.0))
    assert bench.manager.primary == QGC
    as_int = mav.MAVLink_command_int_message(
        1, 1, 0, gimbal.CMD_PITCHYAW, 0, 0, -3.0, 0.0, NAN, NAN, 0, 0, 154
    )
    out = bench.send(as_int, QGC)
    assert _acks(out)[-1][:2] == (gimbal.CMD_PITCHYAW, mav.MAV_RESULT_ACCEPTED)
    assert math.isclose(bench.ref.target_rad or 0.0, math.radians(-3.0))


def test_a_target_outside_the_certified_range_is_denied_with_the_reason() -> None:
    bench = Bench()
    out = bench.send(_pitchyaw(20.0), QGC)
    assert _acks(out) == [(gimbal.CMD_PITCHYAW, mav.MAV_RESULT_DENIED, 1, QGC)]
    assert any("certified range" in t for t in _texts(out)), _texts(out)
    assert bench.ref.target_rad is None
    assert bench.decisions[-1].outcome == "refused"


def test_yaw_is_denied_in_a_command_and_ignored_in_a_stream() -> None:
    bench = Bench()
    out = bench.send(_pitchyaw(5.0, yaw_deg=30.0), QGC)
    assert _acks(out) == [(gimbal.CMD_PITCHYAW, mav.MAV_RESULT_DENIED, 2, QGC)]
    assert bench.ref.target_rad is None
    level = bench.send(_pitchyaw(5.0, yaw_deg=0.0), QGC)  # what ground stations send
    assert _acks(level)[0][1] == mav.MAV_RESULT_ACCEPTED
    stream = mav.MAVLink_gimbal_manager_set_pitchyaw_message(1, 1, 0, 0, -0.05, 0.5, NAN, NAN)
    out = bench.send(stream, QGC)
    assert _acks(out) == []  # a stream has no acknowledgement
    assert math.isclose(bench.ref.target_rad or 0.0, -0.05, rel_tol=1e-6)
    assert any("yaw ignored" in t for t in _texts(out))
    again = bench.send(stream, QGC)
    assert _texts(again) == []  # said once, not at the stream's rate


def test_set_attitude_angles_and_rates() -> None:
    bench = Bench()
    q = protocol.euler_to_quaternion(0.0, 0.02, 0.0)
    out = bench.send(
        mav.MAVLink_gimbal_manager_set_attitude_message(1, 1, 0, 0, q, NAN, NAN, NAN), QGC
    )
    assert _texts(out) == [] and math.isclose(bench.ref.target_rad or 0, 0.02, rel_tol=1e-6)
    rate = mav.MAVLink_gimbal_manager_set_attitude_message(
        1, 1, 0, 0, [NAN] * 4, 0.0, math.radians(2.0), 0.0
    )
    bench.send(rate, MAVPROXY)  # another client: QGC has control
    assert math.isclose(bench.ref.target_rad or 0, 0.02, rel_tol=1e-6)
    bench.send(rate, QGC)
    assert math.isclose(bench.ref.rate_rad_s, math.radians(2.0), rel_tol=1e-6)
    bench.run(1.0)
    assert math.isclose(bench.ref.target_rad or 0, 0.02 + math.radians(2.0), rel_tol=0.02)
    bench.run(2.0)  # not repeated within 2.5 s: it stops
    assert bench.ref.rate_rad_s == 0.0
    assert bench.decisions[-1].via == "rate not repeated"


def test_mount_control_as_mavproxy_sends_it() -> None:
    bench = Bench()
    angle = mav.MAVLink_command_long_message(
        0, 0, gimbal.CMD_MOUNT_CONTROL, 0, 5.0, 0.0, 0.0, 0, 0, 0,
        mav.MAV_MOUNT_MODE_MAVLINK_TARGETING,
    )  # fmt: skip
    out = bench.send(angle, MAVPROXY)
    assert _acks(out) == [(gimbal.CMD_MOUNT_CONTROL, mav.MAV_RESULT_ACCEPTED, 0, MAVPROXY)]
    assert math.isclose(bench.ref.target_rad or 0, math.radians(5.0))
    gps = mav.MAVLink_command_long_message(
        0, 0, gimbal.CMD_MOUNT_CONTROL, 0, 0, 0, 0, 0, 1, 1, mav.MAV_MOUNT_MODE_GPS_POINT
    )
    assert _acks(bench.send(gps, MAVPROXY))[0][1:3] == (mav.MAV_RESULT_DENIED, 7)


def test_control_passes_by_configure_but_not_from_the_operator() -> None:
    bench = Bench()
    bench.send(_pitchyaw(2.0), QGC)
    out = bench.send(_pitchyaw(4.0), MAVPROXY, B)
    assert _acks(out)[0][1] == mav.MAV_RESULT_DENIED
    assert any("has control" in t for t in _texts(out))
    take = mav.MAVLink_command_long_message(1, 1, gimbal.CMD_CONFIGURE, 0, -2, -2, -1, -1, 0, 0, 0)
    assert _acks(bench.send(take, MAVPROXY, B))[0][1] == mav.MAV_RESULT_ACCEPTED
    assert bench.manager.primary == MAVPROXY and bench.ref.target_rad is None  # script waits
    assert _acks(bench.send(_pitchyaw(4.0), MAVPROXY, B))[0][1] == mav.MAV_RESULT_ACCEPTED
    bench.ref.step(0.01, KEYS, "key up", 0)  # the station's operator takes over
    assert bench.manager.primary == (1, 1)  # the manager itself: its operator
    assert _acks(bench.send(take, QGC))[0][1] == mav.MAV_RESULT_DENIED
    assert _acks(bench.send(_pitchyaw(1.0), QGC))[0][1] == mav.MAV_RESULT_DENIED


def test_messages_on_request_and_at_start() -> None:
    bench = Bench()
    start = bench.run(0.05)
    kinds = [o.msg.get_type() for o in start]
    assert "GIMBAL_MANAGER_INFORMATION" in kinds and "HEARTBEAT" in kinds
    status = next(o.msg for o in start if o.msg.get_type() == "GIMBAL_MANAGER_STATUS")
    assert status.gimbal_device_id == 154 and status.primary_control_sysid == 0
    info = next(o.msg for o in start if o.msg.get_type() == "GIMBAL_MANAGER_INFORMATION")
    assert info.gimbal_device_id == 154 and math.isclose(info.pitch_max, 0.15, rel_tol=1e-6)
    info_id = gimbal.MSG_ID_GIMBAL_MANAGER_INFORMATION
    ask = mav.MAVLink_command_long_message(1, 1, gimbal.CMD_REQUEST_MESSAGE, 0, info_id, *[0] * 6)
    out = bench.send(ask, QGC)
    assert [o.msg.get_type() for o in out if o.to == A].count("GIMBAL_MANAGER_INFORMATION") >= 1
    assert _acks(out)[-1][1] == mav.MAV_RESULT_ACCEPTED
    statuses = [o for o in bench.run(2.0) if o.msg.get_type() == "GIMBAL_MANAGER_STATUS"]
    assert 9 <= len(statuses) <= 11  # 5 Hz
    status_id = gimbal.MSG_ID_GIMBAL_MANAGER_STATUS
    interval = mav.MAVLink_command_long_message(
        1, 1, gimbal.CMD_SET_MESSAGE_INTERVAL, 0, status_id, 1e6, *[0] * 5
    )
    assert _acks(bench.send(interval, QGC))[-1][1] == mav.MAV_RESULT_ACCEPTED
    statuses = [o for o in bench.run(3.0) if o.msg.get_type() == "GIMBAL_MANAGER_STATUS"]
    assert 2 <= len(statuses) <= 4  # 1 Hz


def test_the_vehicle_is_asked_for_its_information_and_forwarded() -> None:
    bench = Bench()
    bench.run(2.5)
    requests = bench.to_vehicle
    assert len(requests) == 3  # at start, then once a second until answered
    assert all(m.command == mav.MAV_CMD_REQUEST_MESSAGE for m in requests)
    assert {(m.target_system, m.target_component) for m in requests} == {(1, 154)}
    info = mav.MAVLink_gimbal_device_information_message(
        0, b"v", b"m", b"c", 1, 1, 0, 0, 0, -1.5, 1.5, -1.5, 1.5, NAN, NAN
    )
    bench.manager.from_vehicle(info, bench.now_ns)
    out, _ = bench.manager.drain()
    assert [(o.msg.get_type(), o.source, o.to) for o in out] == [
        ("GIMBAL_DEVICE_INFORMATION", "device", None)
    ]
    bench.run(3.0)
    assert len(bench.to_vehicle) == 3  # answered: not asked again
    forwarded = 0
    for k in range(200):  # 2 s of 100 Hz attitude
        status = protocol.build_status(k, DT, [0.0, 0.0, 0.01, 0.0], "full", 0)
        bench.manager.from_vehicle(status, k * 10 * MS)
        forwarded += sum(
            o.msg.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS" for o in bench.manager.drain()[0]
        )
    assert forwarded == 20  # 10 Hz


@pytest.mark.parametrize(
    "msg",
    [
        protocol.build_command(5, [[0.1, 0.1]], (20.0, 2.0), DT),
        mav.MAVLink_gimbal_device_set_attitude_message(1, 154, 0, [1, 0, 0, 0], NAN, NAN, NAN),
        mav.MAVLink_command_long_message(1, 154, mav.MAV_CMD_DO_SET_MODE, 0, 0, 0, 0, 0, 0, 0, 0),
    ],
    ids=["torques", "device setpoint", "device command"],
)
def test_vehicle_side_messages_are_never_passed_on(msg: Any) -> None:
    bench = Bench()
    bench.run(0.05)
    bench.manager.drain()
    out = bench.send(msg, QGC)
    _, to_vehicle = bench.manager.drain()
    assert to_vehicle == []
    assert bench.manager.counters.vehicle_side == 1
    assert any("only the station commands" in t for t in _texts(out))
    assert bench.ref.target_rad is None
