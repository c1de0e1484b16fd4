"""sim-link as a real process between two raw UDP endpoints: fates, delays, log, stats."""

from __future__ import annotations

import json
import signal
import socket
import statistics
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.log.reader import read_log
from gcs.wire import protocol
from tests.helpers import (
    PROJECT_ROOT,
    assert_log_matches_schemas,
    port_of,
    start_sim_link,
    venv_script,
)

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]

ROOT = PROJECT_ROOT
PAPER = str(ROOT / "scenarios" / "paper.toml")


class Side:
    """One endpoint talking to the emulator; records arrival times by stamp."""

    def __init__(self, port: int, system: int, component: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = ("127.0.0.1", port)
        self.codec = protocol.MavlinkCodec(system, component)
        self.rx = protocol.MavlinkCodec(0, 0)
        self.arrivals: list[tuple[float, Any]] = []
        self.raw: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._recv, daemon=True)
        self._thread.start()

    def _recv(self) -> None:
        self.sock.settimeout(0.05)
        while not self._stop.is_set():
            try:
                data, _ = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            now = time.monotonic()
            self.raw.append(data)
            for m in self.rx.parse(data):
                self.arrivals.append((now, m))

    def send(self, msg: Any) -> float:
        data = self.codec.encode(msg)
        t = time.monotonic()
        self.sock.sendto(data, self.addr)
        return t

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


def test_link_proxies_both_directions_with_logged_fates(tmp_path: Path) -> None:
    log = tmp_path / "link.mcap"
    link, a_conn, b_conn = start_sim_link(
        PAPER, "udpin:127.0.0.1:0", "udpin:127.0.0.1:0", "--seed", "11", "--log", str(log)
    )
    vehicle = Side(port_of(a_conn), 1, 154)
    gcs = Side(port_of(b_conn), 255, 190)
    sent_status: dict[int, float] = {}
    sent_cmd: dict[int, float] = {}
    try:
        # both sides say hello so the emulator learns their addresses (udpin on both sides)
        gcs.send(protocol.build_heartbeat(mavlink2.MAV_TYPE_GCS))
        vehicle.send(protocol.build_heartbeat(mavlink2.MAV_TYPE_GIMBAL))
        time.sleep(0.1)
        start = time.monotonic()
        n = 400
        for k in range(n):
            target = start + k * 0.01
            while time.monotonic() < target:
                time.sleep(0.0005)
            sent_status[k] = vehicle.send(
                protocol.build_status(k, 0.01, np.array([0.01 * k]), "camera", 0)
            )
            sent_cmd[k + 1] = gcs.send(
                protocol.build_command(k + 1, np.zeros((4, 2)), (20.0, 2.0), 0.01)
            )
        vehicle.sock.sendto(b"this is not mavlink", vehicle.addr)
        time.sleep(0.3)
    finally:
        vehicle.close()
        gcs.close()
        code = link.stop(signal.SIGINT)
    assert code == 0
    summary = link.seen[-1]
    assert summary.startswith("sim-link: sc: offered=")
    assert "ca: offered=" in summary

    contents = read_log(log)
    assert contents.finished
    assert assert_log_matches_schemas(log) == len(contents.messages)
    records: dict[str, list[dict[str, Any]]] = {"sc": [], "ca": []}
    for m in contents.messages:
        if m.topic.endswith("/decision"):
            d = json.loads(m.data)
            records[d["direction"]].append(d)
    info = [json.loads(m.data) for m in contents.messages if m.topic == "/link/info"]
    assert info[-1]["final"] and np.array(info[0]["sc_completion"]).shape == (4, 4)

    # every packet has a logged fate that names its message and stamp
    sc = [r for r in records["sc"] if r["msg_id"] == protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS]
    ca = [r for r in records["ca"] if r["msg_id"] == protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET]
    assert sorted(r["stamp"] for r in sc) == [10 * k for k in range(400)]
    assert sorted(r["stamp"] for r in ca) == [10_000 * (k + 1) for k in range(400)]
    assert any(r["msg_id"] is None for r in records["sc"])  # the garbage datagram

    for direction, recs, side, sent, per_sample in (
        ("sc", sc, gcs, sent_status, 10),
        ("ca", ca, vehicle, sent_cmd, 10_000),
    ):

        def to_key(stamp: int, per_sample: int = per_sample) -> int:
            return stamp // per_sample

        arrived: dict[int, float] = {}
        for t, m in side.arrivals:
            stamp = protocol.stamp_of(m)
            if stamp is not None and m.get_msgId() in (
                protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS,
                protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
            ):
                arrived.setdefault(to_key(stamp), t)
        delivered = [r for r in recs if not r["dropped"]]
        dropped = [r for r in recs if r["dropped"]]
        # what was logged as delivered arrived, what was logged as dropped did not
        assert {to_key(r["stamp"]) for r in delivered} == set(arrived)
        assert not {to_key(r["stamp"]) for r in dropped} & set(arrived)
        loss = len(dropped) / len(recs)
        assert abs(loss - 0.3) < 0.08, (direction, loss)
        assert {r["reason"] for r in dropped} <= {"loss", "burst", "blackout"}
        # the delay given matches the delay drawn (lenient here; benchmarks measure it)
        errors_ms = [
            (arrived[to_key(r["stamp"])] - sent[to_key(r["stamp"])]) * 1e3 - r["delay_ms"]
            for r in delivered
        ]
        assert statistics.median(errors_ms) < 2.0
        assert {r["mode"] for r in delivered} == {0, 1, 2, 3}
        for r in delivered:
            assert r["delay_ms"] == pytest.approx(r["mode"] * 10.0)


def test_link_duration_and_stats_line() -> None:
    link, a_conn, b_conn = start_sim_link(
        PAPER, "udpin:127.0.0.1:0", "udpout:127.0.0.1:9", "--duration", "1"
    )
    try:
        link.proc.wait(10)
    finally:
        link.stop()
    assert link.proc.returncode == 0
    assert a_conn.startswith("udpin:127.0.0.1:") and port_of(a_conn) > 0
    assert b_conn == "udpout:127.0.0.1:9"
    assert link.seen[-1].startswith("sim-link: sc: offered=0")


def test_link_bad_input_exits_2_with_one_line(tmp_path: Path) -> None:
    result = subprocess.run(
        [
            venv_script("sim-link"),
            "--scenario",
            str(tmp_path / "missing.toml"),
            "--a",
            "udpin:127.0.0.1:0",
            "--b",
            "udpout:127.0.0.1:9",
        ],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "missing.toml" in lines[0] and "Traceback" not in result.stderr
