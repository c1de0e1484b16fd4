"""Other ground stations point the camera through ``gcs run --out``: a pymavlink client with
each of the four pointing messages, and MAVProxy's ``gimbal`` commands when it is installed.

``gcs run`` flies the device scenario's designed gains over its lossy, delaying network
(``sim-link``); the vehicle's sensor is healthy here (its motors keep their faults), and
exact (``--exact-sensors``: a rate gyro's bias, which the passive gains do not estimate,
leaves the true angle about 0.01 rad off the request): the station tracks what the sensor
reports, so with device.toml's faulted camera sensor the true angle settles at
1/(0.6 + 0.7 cos y) of the request, as it does for the scenario's own script
(docs/pointing.md). Each request is checked on the client's side (its COMMAND_ACK,
its STATUSTEXT) and on the vehicle's true camera angle from the vehicle's log: over the last
second before the next request it lies within 10 % of the angle asked for.
"""

from __future__ import annotations

import contextlib
import importlib.util
import itertools
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mav

from gcs.log.check import check_log
from gcs.log.reader import read_log
from tests.e2e.gimbal_client import GimbalClient
from tests.helpers import (
    PROJECT_ROOT,
    ManagedProcess,
    designed_gains,
    port_of,
    start_gcs,
    start_sim_link,
    start_sim_vehicle,
)

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(420)]

DEVICE = PROJECT_ROOT / "scenarios" / "device.toml"
#: Long enough for the loop to settle after a reversal on the paper's network (its integral
#: is slow: 5 s left 20 % in a virtual run, 8 s at most 6 %).
DWELL_S = 8.0
NAN = math.nan


@pytest.fixture(scope="module")
def device_gains() -> Path:
    """The device scenario's gains, cached as ``gcs demo`` caches them."""
    return designed_gains(DEVICE)


def healthy_sensor(tmp_path: Path) -> Path:
    """device.toml with the camera sensor's fault taken away (motor faults kept)."""
    text = DEVICE.read_text().replace("omega = 0.6", "omega = 1.0")
    text = re.sub(r"^sensor_nonlinearity = .*$", "", text, flags=re.M)
    path = tmp_path / "device-healthy-sensor.toml"
    path.write_text(text)
    return path


@dataclass
class Loop:
    gcs: ManagedProcess
    out_port: int
    gcs_log: Path
    vehicle_log: Path


@contextlib.contextmanager
def pointing_loop(tmp_path: Path, gains: Path, extra: tuple[str, ...] = ()) -> Iterator[Loop]:
    """``gcs run --out`` (and ``extra`` options) serving sim-vehicle through sim-link; every
    process stopped after."""
    gcs_log, vehicle_log = tmp_path / "gcs.mcap", tmp_path / "vehicle.mcap"
    procs: list[ManagedProcess] = []
    try:
        gcs, masters = start_gcs(
            [
                "--scenario", str(DEVICE), "--gains", str(gains),
                "--master", "udpin:127.0.0.1:0", "--out", "udpin:127.0.0.1:0",
                "--log", str(gcs_log), "--duration", "300", *extra,
            ]
        )  # fmt: skip
        procs.append(gcs)
        out = gcs.wait_for_line(r"^gcs run: out=(\S+)").group(1)
        link, a, _ = start_sim_link(
            str(DEVICE), "udpin:127.0.0.1:0", f"udpout:127.0.0.1:{port_of(masters[0])}"
        )
        procs.append(link)
        vehicle, _ = start_sim_vehicle(
            str(healthy_sensor(tmp_path)),
            f"udpout:127.0.0.1:{port_of(a)}",
            "--log",
            str(vehicle_log),
            "--exact-sensors",
        )
        procs.append(vehicle)
        yield Loop(gcs, port_of(out), gcs_log, vehicle_log)
    finally:
        for p in reversed(procs):  # the vehicle first: its log ends with the run
            p.stop()


def _records(path: Path, topic: str) -> list[tuple[int, dict[str, Any]]]:
    return [
        (m.log_time_ns, json.loads(m.data)) for m in read_log(path).messages if m.topic == topic
    ]


def _settled(loop: Loop, requests: list[tuple[int, float]]) -> list[str]:
    """Where the true camera angle fails to settle within 10 % of each request over the last
    second before the next one (``requests``: (wall ns, angle), the last one ending now)."""
    truth = _records(loop.vehicle_log, "/truth/state")
    problems = []
    for (start_ns, target), (end_ns, _) in itertools.pairwise(requests):
        window = [
            d["angle2_rad"]
            for t, d in truth
            if end_ns - 1_000_000_000 <= t < end_ns and t > start_ns
        ]
        if len(window) < 50:
            problems.append(f"{target:+.3f} rad: only {len(window)} samples of truth")
            continue
        worst = max(abs(a - target) for a in window)
        if worst > 0.1 * abs(target):
            problems.append(
                f"{target:+.3f} rad: off by {worst:.4f} rad ({worst / abs(target):.0%})"
            )
    return problems


def _finished(loop: Loop) -> None:
    result = check_log(loop.gcs_log)
    assert result.contents.finished and result.ok, result.problems[:5]


def test_a_client_points_with_each_pointing_message(tmp_path: Path, device_gains: Path) -> None:
    with pointing_loop(tmp_path, device_gains) as loop:
        client = GimbalClient(loop.out_port)
        try:
            # the manager and the device as a ground station sees them
            client.wait_for(lambda m: m.get_type() == "GIMBAL_MANAGER_INFORMATION", 10)
            status = client.wait_for(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 5)
            assert (status.gimbal_device_id, status.primary_control_sysid) == (154, 0)
            attitude = client.wait_for(
                lambda m: m.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS", 15
            )
            assert (attitude.get_srcSystem(), attitude.get_srcComponent()) == (1, 154)
            client.seen_or_wait(lambda m: m.get_type() == "GIMBAL_DEVICE_INFORMATION", 10)
            client.send(
                mav.MAVLink_command_long_message(
                    1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 280, 0, 0, 0, 0, 0, 0
                )
            )
            assert client.ack_for(mav.MAV_CMD_REQUEST_MESSAGE).result == mav.MAV_RESULT_ACCEPTED
            info = next(
                m for _, m in reversed(client.received)
                if m.get_type() == "GIMBAL_MANAGER_INFORMATION"
            )  # fmt: skip
            range_rad = info.pitch_max
            assert math.isclose(range_rad, 0.15, rel_tol=1e-6)  # half device.toml's 0.3 rad
            client.pump(2.0)  # the loop is ACTIVE well before this

            requests: list[tuple[int, float]] = []

            def point(msg: Any, target: float, command: int | None) -> None:
                requests.append((time.time_ns(), target))
                client.send(msg)
                if command is not None:
                    ack = client.ack_for(command)
                    assert ack.result == mav.MAV_RESULT_ACCEPTED, (ack, client.texts())
                    assert (ack.target_system, ack.target_component) == client.ids
                client.pump(DWELL_S)

            pitchyaw = mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
            point(
                mav.MAVLink_command_long_message(1, 1, pitchyaw, 0, 5.0, NAN, NAN, NAN, 0, 0, 0),
                math.radians(5.0),
                pitchyaw,
            )
            point(
                mav.MAVLink_command_int_message(
                    1, 1, 0, pitchyaw, 0, 0, -4.0, 0.0, NAN, NAN, 0, 0, 154
                ),
                math.radians(-4.0),
                pitchyaw,
            )
            point(
                mav.MAVLink_gimbal_manager_set_pitchyaw_message(1, 1, 0, 154, 0.12, NAN, NAN, NAN),
                0.12,
                None,
            )
            q = [math.cos(-0.05), 0.0, math.sin(-0.05), 0.0]  # pitch -0.1 rad
            point(
                mav.MAVLink_gimbal_manager_set_attitude_message(1, 1, 0, 0, q, NAN, NAN, NAN),
                -0.1,
                None,
            )
            point(
                mav.MAVLink_command_long_message(
                    1,
                    1,
                    mav.MAV_CMD_DO_MOUNT_CONTROL,
                    0,
                    3.0,
                    0.0,
                    0.0,
                    0,
                    0,
                    0,
                    mav.MAV_MOUNT_MODE_MAVLINK_TARGETING,
                ),
                math.radians(3.0),
                mav.MAV_CMD_DO_MOUNT_CONTROL,
            )
            requests.append((time.time_ns(), NAN))
            # beyond the certified range: refused, with the reason, and nothing moves
            client.send(
                mav.MAVLink_command_long_message(1, 1, pitchyaw, 0, 20.0, NAN, NAN, NAN, 0, 0, 0)
            )
            ack = client.ack_for(pitchyaw)
            assert (ack.result, ack.result_param2) == (mav.MAV_RESULT_DENIED, 1)
            client.pump(0.5)
            assert any("certified range" in t for t in client.texts()), client.texts()
        finally:
            client.close()
    _finished(loop)
    problems = _settled(loop, requests)
    assert not problems, problems
    pointing = [d for _, d in _records(loop.gcs_log, "/v1/pointing")]
    assert [(d["via"], d["outcome"]) for d in pointing] == [
        ("DO_GIMBAL_MANAGER_PITCHYAW", "accepted"),
        ("DO_GIMBAL_MANAGER_PITCHYAW", "accepted"),
        ("GIMBAL_MANAGER_SET_PITCHYAW", "accepted"),
        ("GIMBAL_MANAGER_SET_ATTITUDE", "accepted"),
        ("DO_MOUNT_CONTROL", "accepted"),
        ("DO_GIMBAL_MANAGER_PITCHYAW", "refused"),
    ]
    assert {(d["source"], d["system"], d["component"]) for d in pointing} == {("mavlink", 250, 190)}
    # the logged reference never left the certified range
    refs = [d["reference_rad"] for _, d in _records(loop.gcs_log, "/v1/reference")]
    assert max(abs(r) for r in refs[-int(5 * DWELL_S * 100) :]) <= range_rad + 1e-9


MAVPROXY = shutil.which("mavproxy.py") or (
    str(Path(sys.executable).with_name("mavproxy.py"))
    if Path(sys.executable).with_name("mavproxy.py").exists()
    else None
)
HAVE_MAVPROXY = MAVPROXY is not None and importlib.util.find_spec("MAVProxy") is not None
#: MAVProxy's gimbal module imports its map's window toolkit and OpenCV when it loads.
HAVE_GIMBAL_MODULE = HAVE_MAVPROXY and all(
    importlib.util.find_spec(name) is not None for name in ("wx", "cv2")
)
RATE_2_DEG = repr(math.radians(2.0))
#: What ``gimbal rate ROLL PITCH YAW`` sends (once a second), as MAVProxy's message command.
SET_ATTITUDE = "message GIMBAL_MANAGER_SET_ATTITUDE 1 1 0 0 [float('nan')]*4 0 {rate} 0"


def _mavproxy(
    tmp_path: Path, port: int, modules: str, lines: list[tuple[float, str]]
) -> tuple[str, dict[str, int]]:
    """Run MAVProxy on ``port`` with ``modules`` and type each line after its pause (a line
    ``@NAME`` is not typed: the wall time then is kept as NAME); returns what it printed
    and those times."""
    marks: dict[str, int] = {}
    assert MAVPROXY is not None
    env = {**os.environ, "MAVLINK20": "1", "PYTHONUNBUFFERED": "1"}
    proxy = subprocess.Popen(
        [
            sys.executable, MAVPROXY, f"--master=udpout:127.0.0.1:{port}",
            "--source-system=251", "--nowait", f"--cmd={modules}",
            f"--state-basedir={tmp_path}", "--default-modules=",
        ],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    try:
        assert proxy.stdin is not None
        for pause_s, line in lines:
            time.sleep(pause_s)
            if line.startswith("@"):
                marks[line[1:]] = time.time_ns()
                continue
            proxy.stdin.write(line + "\n")
            proxy.stdin.flush()
        shown, _ = proxy.communicate(timeout=20)
    finally:
        if proxy.poll() is None:
            proxy.kill()
            proxy.communicate(timeout=5)
    (tmp_path / "mavproxy.txt").write_text(shown)
    return shown, marks


@pytest.mark.parametrize(
    "how",
    [
        pytest.param(
            "gimbal",
            marks=pytest.mark.skipif(
                not HAVE_GIMBAL_MODULE,
                reason="MAVProxy's gimbal module needs wxPython and OpenCV (for its map view)",
            ),
        ),
        pytest.param(
            "long",
            marks=pytest.mark.skipif(
                not HAVE_MAVPROXY,
                reason="MAVProxy is not installed (pip install 'gimbal-ftc[interop]')",
            ),
        ),
    ],
)
def test_mavproxy_points_the_camera(tmp_path: Path, device_gains: Path, how: str) -> None:
    """``gimbal angle 0 5 0`` (DO_MOUNT_CONTROL) then ``gimbal rate 0 2 0`` for about 2 s
    (GIMBAL_MANAGER_SET_ATTITUDE, once a second) and ``gimbal rate 0 0 0``: with MAVProxy's
    gimbal module, or with its ``long`` and ``message`` commands sending those very messages
    (the gimbal module does not load without its map's window toolkit)."""
    if how == "gimbal":
        modules = "module load gimbal"
        angle = [(0.0, "gimbal angle 0 5 0")]
        rate = [(0.0, "gimbal rate 0 2 0"), (2.0, "gimbal rate 0 0 0")]
    else:
        modules = "module load cmdlong; module load message"
        angle = [(0.0, f"long DO_MOUNT_CONTROL 5 0 0 0 0 0 {mav.MAV_MOUNT_MODE_MAVLINK_TARGETING}")]
        rate = [
            (0.0, SET_ATTITUDE.format(rate=RATE_2_DEG)),
            (1.0, SET_ATTITUDE.format(rate=RATE_2_DEG)),
            (1.0, SET_ATTITUDE.format(rate=0.0)),
        ]
    with pointing_loop(tmp_path, device_gains) as loop:
        script = [(6.0, "@angle"), *angle, (DWELL_S, "@rate"), *rate, (0.0, "@stop")]
        script += [(DWELL_S, "@end"), (0.0, "exit")]
        shown, marks = _mavproxy(tmp_path, loop.out_port, modules, script)
    _finished(loop)
    assert "online system 1" in shown, shown[-3000:]
    assert re.search(r"DO_MOUNT_CONTROL: ACCEPTED", shown), shown[-3000:]
    pointing = [d for _, d in _records(loop.gcs_log, "/v1/pointing")]
    vias = [(d["via"], d["outcome"], d["system"]) for d in pointing]
    assert vias[0] == ("DO_MOUNT_CONTROL", "accepted", 251), vias
    rates = [d for d in pointing if d["via"] == "GIMBAL_MANAGER_SET_ATTITUDE" and d["rate_rad_s"]]
    assert rates and math.isclose(rates[0]["rate_rad_s"], math.radians(2.0), rel_tol=1e-5)
    # the angle settled; the rate moved the target by 2 deg/s for 1-3 s, then held it
    assert not _settled(loop, [(marks["angle"], math.radians(5.0)), (marks["rate"], NAN)])
    stopped = [d for d in pointing if d["request"] == "rate" and d["rate_rad_s"] == 0.0]
    target = stopped[-1]["target_rad"]
    assert math.radians(5.0 + 1.0) <= target <= math.radians(5.0 + 2.0 * 3.5), target
    assert not _settled(loop, [(marks["stop"], target), (marks["end"], NAN)])
