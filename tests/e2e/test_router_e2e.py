"""A clean link, as real installations route MAVLink: the station must stay ACTIVE.

The vehicle (``sim-vehicle`` with device.toml) and ``gcs run`` with device.toml's designed
gains, on loopback with no link emulator: straight, through a plain UDP forwarder written
here (what any MAVLink router does: the vehicle's datagrams to the station, the station's
to the last address the vehicle sent from), and through MAVProxy when it is installed
(``pip install -e '.[interop]'``). No loss and no delay is inside every certified link set
(delays up to the bound in any Markov pattern, arrival up to 1), so once the clock is in
sync the station is ACTIVE and stays ACTIVE until the vehicle ends, and the loop tracks.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from gcs.log.check import check_log
from tests.helpers import (
    PROJECT_ROOT,
    ManagedProcess,
    ProcessResult,
    crash_signs,
    designed_gains,
    free_udp_port,
    port_of,
    records,
    start_gcs,
    start_process,
    start_sim_vehicle,
    supervisor_transitions,
    venv_script,
)

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]

DEVICE = PROJECT_ROOT / "scenarios" / "device.toml"
DT_S = 0.01
DURATION_S = 8.0
#: the loop closes within this on an idle machine in well under a second
CLOSED_BY_S = 3.0
#: "tracks as the model does": the allowance of the other e2e tests of the designed loop
RMS_FACTOR, RMS_SLACK_RAD = 1.3, 0.01

MAVPROXY = shutil.which("mavproxy.py") or (
    venv_script("mavproxy.py") if Path(venv_script("mavproxy.py")).exists() else None
)
HAVE_MAVPROXY = MAVPROXY is not None and importlib.util.find_spec("MAVProxy") is not None


@pytest.fixture(scope="module")
def device_gains() -> str:
    return str(designed_gains(DEVICE))


class Forwarder:
    """A MAVLink router at its plainest: datagrams from the vehicle side go to the station,
    the station's go back to where the vehicle last sent from."""

    def __init__(self, station_port: int) -> None:
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", 0))
        self.station_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.station_side.bind(("127.0.0.1", 0))
        self.station = ("127.0.0.1", station_port)
        self.forwarded = [0, 0]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return int(self.vehicle_side.getsockname()[1])

    def _run(self) -> None:
        vehicle: tuple[str, int] | None = None
        while not self._stop.is_set():
            ready, _, _ = select.select([self.vehicle_side, self.station_side], [], [], 0.05)
            for sock in ready:
                data, source = sock.recvfrom(65535)
                if sock is self.vehicle_side:
                    vehicle = source
                    self.station_side.sendto(data, self.station)
                    self.forwarded[0] += 1
                elif vehicle is not None:
                    self.vehicle_side.sendto(data, vehicle)
                    self.forwarded[1] += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.vehicle_side.close()
        self.station_side.close()


@contextlib.contextmanager
def router(how: str, station_port: int, workdir: Path) -> Iterator[int]:
    """The port the vehicle sends to: the station's own, a forwarder's or MAVProxy's."""
    if how == "direct":
        yield station_port
    elif how == "forwarder":
        forwarder = Forwarder(station_port)
        try:
            yield forwarder.port
        finally:
            forwarder.close()
        assert min(forwarder.forwarded) > 100, forwarder.forwarded
    else:
        assert MAVPROXY is not None
        port = free_udp_port()
        proxy = start_process(
            [
                sys.executable, MAVPROXY, f"--master=udpin:127.0.0.1:{port}",
                f"--out=udpout:127.0.0.1:{station_port}", "--non-interactive", "--daemon",
                "--nowait", "--default-modules=link", f"--state-basedir={workdir}",
            ],
            env={"MAVLINK20": "1", "HOME": str(workdir)},
            cwd=str(workdir),
        )  # fmt: skip
        try:
            yield port
        finally:
            proxy.stop(signal.SIGTERM)


@pytest.mark.parametrize(
    "how",
    [
        "direct",
        "forwarder",
        pytest.param(
            "mavproxy",
            marks=pytest.mark.skipif(
                not HAVE_MAVPROXY,
                reason="MAVProxy is not installed (pip install -e '.[interop]')",
            ),
        ),
    ],
)
def test_a_clean_link_stays_active_the_whole_run(
    how: str, tmp_path: Path, device_gains: str
) -> None:
    gcs_log = str(tmp_path / "gcs.mcap")
    vehicle_log = str(tmp_path / "vehicle.mcap")
    procs: list[ManagedProcess] = []
    try:
        gcs, masters = start_gcs(
            ["--scenario", str(DEVICE), "--gains", device_gains, "--master",
             "udpin:127.0.0.1:0", "--log", gcs_log],
        )  # fmt: skip
        procs.append(gcs)
        with router(how, port_of(masters[0]), tmp_path) as port:
            vehicle, _ = start_sim_vehicle(
                str(DEVICE), f"udpout:127.0.0.1:{port}", "--log", vehicle_log,
                "--duration", str(DURATION_S),
            )  # fmt: skip
            procs.append(vehicle)
            with contextlib.suppress(subprocess.TimeoutExpired):
                vehicle.proc.wait(DURATION_S + 60)
    finally:
        codes = [(p, p.stop()) for p in reversed(procs)]
    for p, code in codes:
        result = ProcessResult(os.path.basename(p.proc.args[0]), code, tuple(p.seen), p.stderr())
        assert not crash_signs(result), crash_signs(result)
    checked = check_log(gcs_log)
    assert checked.ok and checked.contents.finished, checked.problems[:5]

    transitions, last_s = supervisor_transitions(gcs_log, DURATION_S, DT_S)
    states = [(round(t.at_s, 2), t.target, t.reason) for t in transitions]
    print(f"{how}: {states}; last tick {last_s:.2f} s")
    active = next((t for t in transitions if t.target == "ACTIVE"), None)
    assert active is not None and active.at_s < CLOSED_BY_S, states
    after = [t for t in transitions if t.at_s > active.at_s]
    assert after == [], states
    assert last_s > DURATION_S - 1.0, last_s
    # inside the certified set on both links at every assessment once the loop is closed
    for link in ("sc", "ca"):
        verdicts = [r["inside_certified_set"] for r in records(gcs_log, f"/v1/link/{link}")]
        assert verdicts.count(False) == 0 and verdicts.count(True) > 10, (link, verdicts[:20])
    # and the loop tracks as the same controller does on a perfect link in the model
    from_s, to_s = active.at_s + 2.0, last_s
    rms = tracking_rms(records(vehicle_log, "/truth/state"), from_s, to_s)
    model = model_rms(device_gains, from_s, to_s)
    print(f"{how}: tracking rms [{from_s:.2f}, {to_s:.2f}) s {rms:.4f} rad, model {model:.4f}")
    assert rms < RMS_FACTOR * model + RMS_SLACK_RAD, (rms, model)


def tracking_rms(truth: list[dict[str, Any]], from_s: float, to_s: float) -> float:
    from gcs.model.scenario import load_scenario

    reference = load_scenario(DEVICE).reference
    e = [s["angle2_rad"] - reference.at(s["time_s"]) for s in truth if from_s <= s["time_s"] < to_s]
    assert len(e) > 0.9 * (to_s - from_s) / DT_S, (from_s, to_s, len(e))
    return (sum(x * x for x in e) / len(e)) ** 0.5


def model_rms(gains: str, from_s: float, to_s: float) -> float:
    """The camera's tracking error of the designed loop on a perfect link, virtual clock."""
    from gcs.control.gains import GainSchedule
    from gcs.control.remote import RemoteController
    from gcs.model.scenario import load_scenario
    from gcs.verify.campaign import link_case, loop_setup
    from gcs.verify.simloop import run_loop

    scenario = load_scenario(DEVICE)
    schedule = GainSchedule.load(gains, fingerprint=scenario.fingerprint)
    setup = loop_setup(link_case(scenario, "perfect", schedule))
    r = run_loop(setup, RemoteController(schedule), to_s + 0.5, seed=1, keep_trace=True)
    assert not r.diverged and r.camera_rad is not None and r.reference_rad is not None
    a, b = round(from_s / DT_S), round(to_s / DT_S)
    e = r.camera_rad[a:b] - r.reference_rad[a:b]
    return float((e @ e / len(e)) ** 0.5)
