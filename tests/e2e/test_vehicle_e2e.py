"""sim-vehicle as a real process, seen by clients written against the MAVLink spec only."""

from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.linalg
from pymavlink.dialects.v20 import common as mavlink2

from gcs.log.reader import read_log
from tests.helpers import (
    PROJECT_ROOT,
    ManagedProcess,
    assert_log_matches_schemas,
    port_of,
    start_process,
    start_sim_link,
    start_sim_vehicle,
    venv_script,
)

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]

ROOT = PROJECT_ROOT
DEVICE = str(ROOT / "scenarios" / "device.toml")
IDEAL = str(ROOT / "tests" / "data" / "device_ideal.toml")
FULL_SCALE = np.array([20.0, 2.0])


class RawClient:
    """A ground station in a few lines of raw pymavlink (MAVLink 2, common dialect)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.addr = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def recv(self, timeout_s: float = 0.2) -> list[Any]:
        self.sock.settimeout(timeout_s)
        try:
            data, _ = self.sock.recvfrom(65536)
        except TimeoutError:
            return []
        return [
            m
            for m in (self.mav.parse_buffer(data) or [])
            if not isinstance(m, mavlink2.MAVLink_bad_data)
        ]

    def heartbeat(self) -> None:
        self.send(
            mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_GCS,
                mavlink2.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink2.MAV_STATE_ACTIVE,
                3,
            )
        )

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def vehicle_udpin(tmp_path: Path) -> Iterator[tuple[ManagedProcess, int, Path]]:
    log = tmp_path / "vehicle.mcap"
    proc, conn = start_sim_vehicle(
        DEVICE, "udpin:127.0.0.1:0", "--duration", "15", "--log", str(log)
    )
    try:
        yield proc, port_of(conn), log
    finally:
        proc.stop()


def command_table(stamp: int) -> list[float]:
    """Normalised controls that identify the stamp and the age row."""
    base = (stamp % 100) / 200.0
    return [v for age in range(4) for v in (base + 0.1 * age, -base)]


def test_raw_client_sees_a_well_behaved_gimbal(
    vehicle_udpin: tuple[ManagedProcess, int, Path],
) -> None:
    proc, port, log = vehicle_udpin
    client = RawClient(port)
    try:
        client.heartbeat()  # the vehicle listens (udpin) and answers whoever sent last
        heartbeats: list[Any] = []
        heartbeat_times: list[float] = []
        stamps: list[int] = []
        echoes: list[Any] = []
        sent_stamps: set[int] = set()
        timesync: list[Any] = []
        acks: list[Any] = []
        infos: list[Any] = []
        window_start = None
        garbage_sent_at = None
        statuses_after_garbage = 0
        t_end = time.monotonic() + 4.0
        while time.monotonic() < t_end:
            now = time.monotonic()
            if garbage_sent_at is None and now > t_end - 1.5:
                garbage_sent_at = now
                client.send_raw(b"\x00\xff garbage \xfd\x09")
                client.send_raw(os.urandom(300))
                bad = bytearray(
                    mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(client.mav)
                )
                bad[-2] ^= 0x55
                client.send_raw(bytes(bad))
                client.send(
                    mavlink2.MAVLink_set_actuator_control_target_message(0, 2, 42, 154, [0.0] * 8)
                )  # for another system
            for msg in client.recv():
                kind = msg.get_type()
                if kind == "HEARTBEAT":
                    heartbeats.append(msg)
                    heartbeat_times.append(time.monotonic())
                elif kind == "GIMBAL_DEVICE_ATTITUDE_STATUS":
                    if window_start is None:
                        window_start = time.monotonic()
                        client.send(mavlink2.MAVLink_timesync_message(0, 123_456_789))
                        client.send(
                            mavlink2.MAVLink_command_long_message(
                                1, 154, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0, 283, 0, 0, 0, 0, 0, 0
                            )
                        )
                    stamps.append(int(msg.time_boot_ms))
                    if garbage_sent_at is not None:
                        statuses_after_garbage += 1
                    stamp = int(msg.time_boot_ms) // 10 + 1
                    client.send(
                        mavlink2.MAVLink_set_actuator_control_target_message(
                            stamp * 10_000, 2, 1, 154, command_table(stamp)
                        )
                    )
                    sent_stamps.add(stamp)
                elif kind == "ACTUATOR_CONTROL_TARGET":
                    echoes.append(msg)
                elif kind == "TIMESYNC":
                    timesync.append(msg)
                elif kind == "COMMAND_ACK":
                    acks.append(msg)
                elif kind == "GIMBAL_DEVICE_INFORMATION":
                    infos.append(msg)
        assert window_start is not None
        elapsed = time.monotonic() - window_start
    finally:
        client.close()

    # heartbeat of the right type and ids
    assert heartbeats
    hb = heartbeats[0]
    assert hb.type == mavlink2.MAV_TYPE_GIMBAL
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 154)
    # MAVLink 2 framing, unsigned (no incompatibility flags)
    assert hb.get_msgbuf()[0] == mavlink2.PROTOCOL_MARKER_V2 and hb._header.incompat_flags == 0
    # status at the scenario rate, monotonic time_boot_ms on the 10 ms grid
    rate_hz = len(stamps) / elapsed
    print(
        f"\nstatus rate {rate_hz:.2f} Hz over {elapsed:.2f} s ({len(stamps)} packets); "
        f"heartbeat period {np.mean(np.diff(heartbeat_times)):.3f} s"
    )
    assert len(heartbeats) >= 3
    assert np.all(np.abs(np.diff(heartbeat_times) - 1.0) < 0.1)
    assert rate_hz >= 95.0, f"status rate {rate_hz:.1f} Hz"
    assert all(b > a for a, b in itertools.pairwise(stamps))
    assert all(s % 10 == 0 for s in stamps)
    # TIMESYNC answered (ts1 echoed, tc1 = vehicle time in ns)
    assert [m.ts1 for m in timesync] == [123_456_789]
    assert timesync[0].tc1 > 0
    # REQUEST_MESSAGE(283) answered with the message and an ACK
    assert len(infos) == 1 and infos[0].vendor_name
    assert [(a.command, a.result) for a in acks] == [
        (mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAV_RESULT_ACCEPTED)
    ]
    # stamps of applied commands echoed: stamp = t - age, values of that age's row
    fresh = [e for e in echoes if e.controls[3] == 0.0]
    assert len(fresh) > 200
    for e in fresh:
        t = e.time_usec // 10_000
        age = int(e.controls[2])
        stamp = t - age
        assert stamp in sent_stamps
        row = command_table(stamp)[2 * age : 2 * age + 2]
        assert e.controls[0] == pytest.approx(row[0], abs=1e-6)
        assert e.controls[1] == pytest.approx(row[1], abs=1e-6)
    # the stream is alive after garbage datagrams
    assert statuses_after_garbage > 100

    assert proc.stop(signal.SIGTERM) == 0
    summary = proc.seen[-1]
    assert summary.startswith("sim-vehicle: samples=")
    stats = dict(kv.split("=", 1) for kv in summary.split()[1:] if "=" in kv)
    assert int(stats["garbage"]) >= 2 and int(stats["bad_crc"]) >= 1
    assert int(stats["other_system"]) == 1 and int(stats["timesync"]) == 1
    contents = read_log(log)
    assert contents.finished
    topics = {m.topic for m in contents.messages}
    assert {"/truth/state", "/truth/applied", "/truth/faults", "/vehicle/info"} <= topics


MAVUTIL_CLIENT = textwrap.dedent("""
    import json, os, sys, time
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255,
                                      source_component=190)
    print(conn.port.getsockname()[1], flush=True)
    hb = conn.wait_heartbeat(timeout=10)
    statuses = []
    t_end = time.time() + 2.0
    while time.time() < t_end:
        m = conn.recv_match(type="GIMBAL_DEVICE_ATTITUDE_STATUS", blocking=True, timeout=1)
        if m is not None:
            statuses.append(m.time_boot_ms)
    print(json.dumps({"type": hb.type if hb else None,
                      "sys": hb.get_srcSystem() if hb else None,
                      "comp": hb.get_srcComponent() if hb else None,
                      "mavlink20": conn.WIRE_PROTOCOL_VERSION,
                      "statuses": statuses}), flush=True)
""")


def test_mavutil_connection_receives_heartbeat_and_status() -> None:
    client = start_process([sys.executable, "-c", MAVUTIL_CLIENT])
    vehicle = None
    try:
        port = int(client.wait_for_line(r"^(\d+)$").group(1))
        vehicle, _ = start_sim_vehicle(DEVICE, f"udpout:127.0.0.1:{port}", "--duration", "8")
        result = json.loads(client.wait_for_line(r"^\{.*\}$", timeout_s=15).group(0))
    finally:
        client.stop()
        if vehicle is not None:
            vehicle.stop()
    assert result["type"] == mavlink2.MAV_TYPE_GIMBAL
    assert (result["sys"], result["comp"]) == (1, 154)
    assert result["mavlink20"] == "2.0"
    assert len(result["statuses"]) >= 150
    assert result["statuses"] == sorted(result["statuses"])


@pytest.mark.skipif(
    shutil.which("mavproxy.py") is None
    and not (Path(sys.executable).parent / "mavproxy.py").exists(),
    reason="MAVProxy is not installed (pip install MAVProxy)",
)
def test_mavproxy_connects_and_sees_the_gimbal(tmp_path: Path) -> None:
    mavproxy = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    vehicle, conn = start_sim_vehicle(DEVICE, "udpin:127.0.0.1:0", "--duration", "15")
    proxy = None
    try:
        proxy = start_process(
            [
                sys.executable,
                mavproxy,
                f"--master=udpout:127.0.0.1:{port_of(conn)}",
                "--non-interactive",
                "--daemon",
                "--nowait",
                "--default-modules=link",
                "--show-errors",
                f"--state-basedir={tmp_path}",
            ],
            env={"MAVLINK20": "1", "HOME": str(tmp_path)},
            cwd=str(tmp_path),
        )
        # MAVProxy announces the vehicle (system:component) it detects on its link
        m = proxy.wait_for_line(r"Detected vehicle (\d+):(\d+) on link", timeout_s=15)
    finally:
        if proxy is not None:
            proxy.stop(signal.SIGTERM)
        vehicle.stop()
    assert (int(m.group(1)), int(m.group(2))) == (1, 154)


# --------------------------------------------------------------------------- closed loop


class StandInController:
    """LQR state feedback for the delay-free plant with a one-sample predictor.

    The command computed from the status of sample k is stamped k+1 (applied one sample
    later), so the controller predicts x(k+1) with the command it knows is applied at k.
    """

    def __init__(self) -> None:
        a = np.array([[0, 1, 0, 0], [8.96, 0, 0, 2.43], [0, 0, 0, 1], [2.06, 0, 2.4, 0.2]])
        b = np.array([[0, 0], [0.15, 0], [0, 0], [0, 11.3]])
        dt = 0.01
        n = 4
        block = np.zeros((6, 6))
        block[:n, :n] = a * dt
        block[:n, n:] = b * dt
        phi = scipy.linalg.expm(block)
        self.ad, self.bd = phi[:n, :n], phi[:n, n:]
        self.a, self.b = a, b
        q = np.diag([100.0, 1.0, 100.0, 1.0])
        r = np.diag([0.01, 1.0])
        p = scipy.linalg.solve_discrete_are(self.ad, self.bd, q, r)
        self.k = np.linalg.solve(r + self.bd.T @ p @ self.bd, self.bd.T @ p @ self.ad)
        self.applied: dict[int, np.ndarray] = {}

    def equilibrium(self, angle2: float) -> tuple[np.ndarray, np.ndarray]:
        x = np.array([0.0, 0.0, angle2, 0.0])
        rhs = -(self.a @ x)
        u = np.linalg.lstsq(self.b[[1, 3]], rhs[[1, 3]], rcond=None)[0]
        return x, u

    def step(self, k: int, y: np.ndarray, reference: float) -> np.ndarray:
        u_k = self.applied.get(k, np.zeros(2))
        x_next = self.ad @ y + self.bd @ u_k
        x_ref, u_ref = self.equilibrium(reference)
        u = np.asarray(np.clip(u_ref - self.k @ (x_next - x_ref), -FULL_SCALE, FULL_SCALE))
        self.applied[k + 1] = u
        return u


def test_closed_loop_over_sockets_and_the_emulator_stays_stable(tmp_path: Path) -> None:
    """Vehicle -> sim-link (perfect link) -> stand-in LQR controller, 6 s, reference step.

    The controller uses the full sensor set of the device scenario with faults off
    (tests/data/device_ideal.toml).
    """
    from gcs.wire.protocol import quaternion_to_euler

    vlog = tmp_path / "vehicle.mcap"
    llog = tmp_path / "link.mcap"
    link, a_conn, b_conn = start_sim_link(
        IDEAL, "udpin:127.0.0.1:0", "udpin:127.0.0.1:0", "--log", str(llog), "--seed", "3"
    )
    vehicle = None
    client = RawClient(port_of(b_conn))
    ctl = StandInController()
    angles: list[tuple[int, float, float]] = []
    try:
        client.heartbeat()  # so the emulator knows where side b is
        time.sleep(0.2)
        vehicle, _ = start_sim_vehicle(
            IDEAL, f"udpout:127.0.0.1:{port_of(a_conn)}", "--duration", "6", "--log", str(vlog)
        )
        t_end = time.monotonic() + 12.0
        while time.monotonic() < t_end and vehicle.proc.poll() is None:
            for msg in client.recv():
                if msg.get_type() != "GIMBAL_DEVICE_ATTITUDE_STATUS":
                    continue
                k = int(msg.time_boot_ms) // 10
                roll, pitch, _ = quaternion_to_euler(msg.q)
                y = np.array([roll, msg.angular_velocity_x, pitch, msg.angular_velocity_y])
                angles.append((k, roll, pitch))
                reference = 0.1 if k * 0.01 >= 1.0 else 0.0
                u = ctl.step(k, y, reference)
                controls = [float(v) for v in (u / FULL_SCALE)] * 4
                client.send(
                    mavlink2.MAVLink_set_actuator_control_target_message(
                        (k + 1) * 10_000, 2, 1, 154, controls
                    )
                )
    finally:
        client.close()
        if vehicle is not None:
            assert vehicle.stop() == 0
        assert link.stop() == 0
    assert len(angles) > 500
    # what the device reports: bounded, and at the reference at the end
    assert max(abs(p) for _, _, p in angles) < 0.2
    assert max(abs(r) for _, r, _ in angles) < 0.2
    assert angles[-1][2] == pytest.approx(0.1, abs=0.01)
    # the ground truth agrees, and the loop ran on fresh commands of age 0
    truth = read_log(vlog)
    assert assert_log_matches_schemas(vlog) > 1000
    assert assert_log_matches_schemas(llog) > 1000
    states = [json.loads(m.data) for m in truth.messages if m.topic == "/truth/state"]
    applied = [json.loads(m.data) for m in truth.messages if m.topic == "/truth/applied"]
    assert all(math.isfinite(s["angle2_rad"]) and abs(s["angle2_rad"]) < 0.2 for s in states)
    assert states[-1]["angle2_rad"] == pytest.approx(0.1, abs=0.01)
    assert abs(states[-1]["angle1_rad"]) < 0.01
    late = [a for a in applied if a["sample"] > 100]
    # mostly fresh commands (a busy machine may make the stand-in client miss a sample,
    # then the vehicle uses the older packet's next age, or holds), never the safe state
    fresh = sum(1 for a in late if a["mode"] == "fresh")
    assert fresh >= 0.8 * len(late)
    assert not any(a["mode"] == "safe" for a in late)
    decisions = [
        json.loads(m.data) for m in read_log(llog).messages if m.topic == "/link/sc/decision"
    ]
    assert decisions and all(d["delay_ms"] == 0.0 for d in decisions)
    assert sum(d["dropped"] for d in decisions if d["reason"] != "no_peer") == 0


def test_bad_scenario_exits_2_with_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant]\na = 1\n")
    result = subprocess.run(
        [venv_script("sim-vehicle"), "--scenario", str(bad), "--out", "udpin:127.0.0.1:0"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and "Traceback" not in result.stderr


@pytest.mark.parametrize("option", ["--realtime", "--no-realtime"])
def test_realtime_option_runs_or_warns(option: str) -> None:
    """--realtime asks for SCHED_FIFO; where it is refused the run goes on at normal priority."""
    result = subprocess.run(
        [
            venv_script("sim-vehicle"),
            "--scenario",
            DEVICE,
            "--out",
            "udpin:127.0.0.1:0",
            "--duration",
            "0.3",
            option,
        ],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 0
    assert "Traceback" not in result.stderr
    if option == "--no-realtime":
        assert result.stderr == ""
    assert result.stdout.strip().splitlines()[-1].startswith("sim-vehicle: samples=30 ")


def test_set_attitude_points_the_gimbal_with_its_onboard_loop() -> None:
    """A standard gimbal manager's GIMBAL_DEVICE_SET_ATTITUDE, no remote loop at all."""
    from gcs.wire.protocol import euler_to_quaternion, quaternion_to_euler

    vehicle, conn = start_sim_vehicle(IDEAL, "udpin:127.0.0.1:0", "--duration", "10")
    client = RawClient(port_of(conn))
    pitches: list[float] = []
    modes: list[float] = []
    try:
        q = list(euler_to_quaternion(0.0, 0.1, 0.0))
        t_end = time.monotonic() + 3.0
        next_setpoint = 0.0
        while time.monotonic() < t_end:
            if time.monotonic() >= next_setpoint:  # a manager sends setpoints at 5 Hz
                client.send(
                    mavlink2.MAVLink_gimbal_device_set_attitude_message(
                        1, 154, 0, q, math.nan, math.nan, math.nan
                    )
                )
                next_setpoint = time.monotonic() + 0.2
            for msg in client.recv(0.05):
                if msg.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS":
                    pitches.append(quaternion_to_euler(msg.q)[1])
                elif msg.get_type() == "ACTUATOR_CONTROL_TARGET":
                    modes.append(msg.controls[3])
    finally:
        client.close()
        vehicle.stop()
    assert pitches[-1] == pytest.approx(0.1, abs=0.005)
    assert modes[-1] == 3.0  # the onboard loop is driving


def test_killed_vehicle_leaves_a_readable_log(tmp_path: Path) -> None:
    log = tmp_path / "killed.mcap"
    vehicle, _ = start_sim_vehicle(DEVICE, "udpin:127.0.0.1:0", "--log", str(log))
    time.sleep(2.0)
    vehicle.stop(signal.SIGKILL)
    contents = read_log(log)
    assert not contents.finished
    states = [json.loads(m.data) for m in contents.messages if m.topic == "/truth/state"]
    assert len(states) > 50
    assert [s["sample"] for s in states] == list(range(len(states)))
