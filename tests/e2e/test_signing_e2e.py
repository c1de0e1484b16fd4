"""MAVLink 2 signing with real processes: a signed vehicle and ground station keep the loop
closed while an attacker sends unsigned, wrong-key and replayed command packets.

The ground station reaches the vehicle through a plain forwarder in the test (the wire an
attacker on the path can read): it records what the station sends, and the attacker replays
those signed frames later from its own socket, beside unsigned and wrong-key commands that
would swing the gimbal to full torque if they were used.
"""

from __future__ import annotations

import json
import re
import select
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.log.check import check_log
from gcs.log.reader import read_log
from gcs.wire import protocol, signing
from tests.helpers import (
    PROJECT_ROOT,
    ManagedProcess,
    port_of,
    start_process,
    start_sim_vehicle,
    venv_script,
)

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(90)]

ROOT = PROJECT_ROOT
IDEAL = str(ROOT / "tests" / "data" / "device_ideal.toml")
FULL_SCALE = (20.0, 2.0)
DT_S = 0.01


@dataclass
class Tap:
    """A forwarder between the ground station and the vehicle that keeps what the station
    sent (time received, datagram)."""

    vehicle: tuple[str, int]
    gcs_side: socket.socket = field(init=False)
    vehicle_side: socket.socket = field(init=False)
    captured: list[tuple[float, bytes]] = field(default_factory=list)
    forwarded_to_vehicle: int = 0
    stop: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        self.gcs_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs_side.bind(("127.0.0.1", 0))
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", 0))
        self._gcs_addr: tuple[str, int] | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._lock = threading.Lock()

    @property
    def port(self) -> int:
        return int(self.gcs_side.getsockname()[1])

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        socks = [self.gcs_side, self.vehicle_side]
        while not self.stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.05)
            for s in ready:
                data, addr = s.recvfrom(65536)
                if s is self.gcs_side:
                    self._gcs_addr = addr
                    with self._lock:
                        self.captured.append((time.monotonic(), data))
                        self.forwarded_to_vehicle += 1
                    self.vehicle_side.sendto(data, self.vehicle)
                elif self._gcs_addr is not None:
                    self.gcs_side.sendto(data, self._gcs_addr)

    def commands_before(self, t: float) -> list[bytes]:
        """Captured command frames (SET_ACTUATOR_CONTROL_TARGET) received before ``t``."""
        with self._lock:
            frames = [d for at, d in self.captured if at < t]
        return [
            d
            for d in frames
            if len(d) > 9
            and int.from_bytes(d[7:10], "little") == protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET
        ]

    def close(self) -> None:
        self.stop.set()
        self._thread.join(2.0)
        self.gcs_side.close()
        self.vehicle_side.close()


@contextmanager
def tapped_loop(
    tmp_path: Path, key_file: Path | None, duration_s: float
) -> Iterator[tuple[ManagedProcess, ManagedProcess, Tap, Path, Path]]:
    """sim-vehicle (listening) <- tap <- gcs run (conventional controller), both signed with
    ``key_file`` (or neither)."""
    signed = [] if key_file is None else ["--signing-key-file", str(key_file)]
    veh_log = tmp_path / "vehicle.mcap"
    gcs_log = tmp_path / "gcs.mcap"
    procs: list[ManagedProcess] = []
    tap: Tap | None = None
    try:
        vehicle, out = start_sim_vehicle(IDEAL, "udpin:127.0.0.1:0", "--log", str(veh_log), *signed)
        procs.append(vehicle)
        tap = Tap(("127.0.0.1", port_of(out)))
        tap.start()
        gcs = start_process(
            [
                venv_script("gcs"),
                "run",
                "--headless",
                "--scenario",
                IDEAL,
                "--controller",
                "conventional",
                "--master",
                f"udpout:127.0.0.1:{tap.port}",
                "--duration",
                str(duration_s),
                "--log",
                str(gcs_log),
                *signed,
            ],
            cwd=str(ROOT),
        )
        procs.append(gcs)
        gcs.wait_for_line(r"^gcs run: v1 master=", timeout_s=20)
        yield vehicle, gcs, tap, veh_log, gcs_log
    finally:
        for p in reversed(procs):
            p.stop()
        if tap is not None:
            tap.close()


def counters(line: str) -> dict[str, str]:
    return dict(re.findall(r"(\w+)=(\S+)", line))


def records(path: Path, topic: str) -> list[dict[str, Any]]:
    return [json.loads(m.data) for m in read_log(path).messages if m.topic == topic]


def tracking_rms(veh_log: Path, after_s: float) -> float:
    states = [s for s in records(veh_log, "/truth/state") if s["time_s"] >= after_s]
    errors = np.array([s["angle2_rad"] - 0.1 for s in states])
    return float(np.sqrt(np.mean(errors**2)))


def attack_frames(key: bytes, replays: list[bytes], n: int) -> tuple[list[bytes], list[bytes]]:
    """``n`` unsigned and ``n`` wrong-key command frames: full torque, stamped near now on
    the vehicle's clock (they would be used if accepted)."""
    now_ns = time.time_ns()
    unsigned = protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID)
    forger = protocol.MavlinkCodec(
        protocol.GCS_SYSTEM_ID,
        protocol.GCS_COMPONENT_ID,
        signing=signing.SigningConfig(signing.new_key(), 0),
    )
    full = np.array([FULL_SCALE] * protocol.N_AGES)
    # stamps taken from a captured command: the vehicle's own clock, a little ahead
    last = replays[-1]
    usec = int.from_bytes(last[10:18], "little")
    base = protocol.usec_to_sample(usec, DT_S) + 50
    a = [
        unsigned.encode(protocol.build_command(base + i, full, FULL_SCALE, DT_S)) for i in range(n)
    ]
    b = [
        forger.encode(protocol.build_command(base + i, full, FULL_SCALE, DT_S), now_ns)
        for i in range(n)
    ]
    assert key != forger.signing.key  # type: ignore[union-attr]
    return a, b


def test_signed_loop_tracks_and_refuses_every_attack(tmp_path: Path) -> None:
    key = signing.new_key()
    key_file = tmp_path / "link.key"
    key_file.write_text(signing.format_key(key))
    key_file.chmod(0o600)
    n = 50
    with tapped_loop(tmp_path, key_file, duration_s=12.0) as (vehicle, gcs, tap, veh_log, gcs_log):
        assert f"signing=on key={signing.key_id(key)}" in vehicle.seen[0]
        time.sleep(4.0)
        replays = tap.commands_before(time.monotonic() - 1.0)[-n:]
        assert len(replays) == n
        unsigned, forged = attack_frames(key, replays, n)
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for batch in (unsigned, forged, replays):
                for frame in batch:
                    attacker.sendto(frame, tap.vehicle)
                    time.sleep(0.01)
        finally:
            attacker.close()
        summary = gcs.wait_for_line(r"^gcs run: \d+\.\d s", timeout_s=30).string
        assert gcs.proc.wait(15) == 0, gcs.stderr()
        time.sleep(0.2)  # the last frames the tap forwarded reach the vehicle
        vehicle.stop()
        closing = vehicle.seen[-1]
        forwarded = tap.forwarded_to_vehicle
    print(f"attack: {n} unsigned, {n} wrong-key, {n} replayed; tap forwarded {forwarded}")
    print(closing)
    print(summary)
    v = counters(closing)
    assert closing.startswith("sim-vehicle: samples="), vehicle.seen
    # every attack frame refused and counted, each in its own class
    assert (int(v["unsigned"]), int(v["bad_signature"]), int(v["replayed"])) == (n, n, n), closing
    # exactly the station's frames were handled: none of the attacker's was accepted
    assert int(v["messages"]) == forwarded, (closing, forwarded)
    assert int(v["received"]) == forwarded + 3 * n, (closing, forwarded)
    assert int(v["handler_errors"]) == 0
    # no attack command was ever applied: the torques stayed far from full scale
    applied = records(veh_log, "/truth/applied")
    assert max(abs(a["u"][1]) for a in applied) < 0.9 * FULL_SCALE[1]
    # the loop ran: ACTIVE, tracking the 0.1 rad step, station saw nothing refused
    assert re.search(r"v1: state=ACTIVE .* rejected=0 ", summary), summary
    # (vehicle time: the station starts a second or two after the vehicle; the step settles
    # by 5 s, the attack comes after that)
    rms = tracking_rms(veh_log, after_s=5.5)
    print(f"camera tracking rms from 5.5 s on (the attack included): {rms:.4f} rad")
    assert rms < 0.01
    codec = records(gcs_log, "/v1/codec")
    assert codec and codec[-1]["signing"] and codec[-1]["rejected"] == 0
    assert codec[-1]["messages"] > 1000
    result = check_log(gcs_log)
    assert result.ok, result.problems


def test_unsigned_by_default_and_attack_frames_would_be_used(tmp_path: Path) -> None:
    """Without a key nothing is signed or checked (the default): the loop works, and an
    unsigned attacker's command is taken, which is why links should be signed."""
    with tapped_loop(tmp_path, None, duration_s=6.0) as (vehicle, gcs, tap, veh_log, gcs_log):
        assert "signing=off" in vehicle.seen[0]
        time.sleep(3.0)
        replays = tap.commands_before(time.monotonic())[-5:]
        unsigned, _ = attack_frames(signing.new_key(), replays, 5)
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for frame in unsigned:
                attacker.sendto(frame, tap.vehicle)
        finally:
            attacker.close()
        summary = gcs.wait_for_line(r"^gcs run: \d+\.\d s", timeout_s=30).string
        assert gcs.proc.wait(15) == 0, gcs.stderr()
        vehicle.stop()
        closing = vehicle.seen[-1]
    v = counters(closing)
    assert v["signing"] == "off" and int(v["unsigned"]) == 0 and int(v["replayed"]) == 0
    assert "rejected=" not in summary, summary
    targets = [
        r["target"] for r in records(gcs_log, "/v1/supervisor/events") if r["kind"] == "transition"
    ]
    assert "ACTIVE" in targets, targets
    applied = records(veh_log, "/truth/applied")
    # the attack landed: full torque applied, and the station's overtaken commands look lost
    assert max(abs(a["u"][1]) for a in applied) > 0.99 * FULL_SCALE[1]
