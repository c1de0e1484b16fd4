"""``gcs demo`` with its live screen in a real terminal (tmux): panels, live numbers, q quits.

The test starts its own tmux server (a private socket), runs ``gcs demo --scenario
scenarios/device.toml --log`` in an 80x24 pane, reads the pane until the loop is ACTIVE,
checks that the panels are there and that the numbers move, sends ``q`` and expects a clean
stop with a finished, valid log. The device scenario's gains are designed first if they are
not cached yet (as ``gcs demo`` does: a minute or two on a new machine).
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.helpers import PROJECT_ROOT, designed_gains

#: generous: the fixture may design the gains (a minute or two) first
pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]

ROOT = PROJECT_ROOT
DEVICE = ROOT / "scenarios" / "device.toml"
TMUX = shutil.which("tmux")
PANELS = ("S/C link", "C/A link", "gimbal", "controller", "faults", "supervisor")


def _gcs() -> str:
    script = Path(sys.executable).with_name("gcs")
    return str(script) if script.exists() else f"{sys.executable} -m gcs.cli.main"


class Tmux:
    def __init__(self, socket: Path) -> None:
        assert TMUX is not None
        self.base = [TMUX, "-S", str(socket)]

    def __call__(self, *args: str) -> str:
        return subprocess.run(
            [*self.base, *args], capture_output=True, text=True, timeout=10
        ).stdout

    def pane(self) -> str:
        return self("capture-pane", "-p", "-t", "demo")

    def wait_for(self, predicate: object, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        text = ""
        while time.monotonic() < deadline:
            text = self.pane()
            if predicate(text):  # type: ignore[operator]
                return text
            time.sleep(0.2)
        raise AssertionError(f"pane did not show what was expected:\n{text}")


@pytest.fixture(scope="module")
def device_gains() -> Path:
    """The device scenario's gains, cached as ``gcs demo`` caches them (designed here the
    first time on a new machine), so that the demo starts without designing."""
    return designed_gains(DEVICE)


@pytest.mark.skipif(TMUX is None, reason="tmux is not installed (apt-get install tmux)")
def test_demo_screen_in_tmux(tmp_path: Path, device_gains: Path) -> None:
    from gcs.log.check import check_log

    log = tmp_path / "demo.mcap"
    # the demo would stop by itself after 40 s; q must stop it long before
    command = (
        f"{_gcs()} demo --scenario {shlex.quote(str(DEVICE))} --duration 40 "
        f"--log {shlex.quote(str(log))}; echo DEMO-EXIT=$?; sleep 60"
    )
    tmux = Tmux(tmp_path / "tmux.sock")
    env = {**os.environ, "TERM": "xterm-256color"}
    subprocess.run(
        [*tmux.base, "new-session", "-d", "-s", "demo", "-x", "80", "-y", "24", command],
        check=True,
        env=env,
        timeout=10,
    )
    try:
        # ACTIVE, and the link statistics have counted packets
        first = tmux.wait_for(
            lambda t: (
                "ACTIVE" in t
                and re.search(r"sample \d+", t)
                and re.search(r"now \d smp = \d+ ms", t)
                and re.search(r"loss \d+\.\d %", t)
            ),
            timeout_s=15,
        )
        for panel in PANELS:
            assert panel in first, panel
        assert re.search(r"now \d smp = \d+ ms", first), first
        assert re.search(r"loss \d+\.\d %", first), first
        assert re.search(r"reference [+-]\d\.\d{3} rad", first), first
        assert "q quits" in first
        sample1 = int(re.search(r"sample (\d+)", first).group(1))  # type: ignore[union-attr]
        second = tmux.wait_for(
            lambda t: (
                (m := re.search(r"sample (\d+)", t)) is not None and int(m.group(1)) > sample1 + 20
            ),
            timeout_s=5,
        )
        assert "ACTIVE" in second
        tmux("send-keys", "-t", "demo", "q")
        done = tmux.wait_for(lambda t: "DEMO-EXIT=" in t, timeout_s=15)
        assert "DEMO-EXIT=0" in done, done
        assert "gcs run:" in done  # the ground station's closing summary line
    finally:
        tmux("kill-server")
    result = check_log(log)
    assert result.contents.finished, "q must leave a finished log"
    assert result.ok, result.problems[:5]
    check = subprocess.run(
        [*shlex.split(_gcs()), "log", "check", str(log)], capture_output=True, text=True, timeout=30
    )
    assert check.returncode == 0, check.stdout[-2000:]
    assert "gcs log check: OK" in check.stdout


@pytest.mark.skipif(TMUX is None, reason="tmux is not installed (apt-get install tmux)")
def test_keys_point_the_camera_in_tmux(tmp_path: Path, device_gains: Path) -> None:
    """c centres, three ↑ raise the target 3°, r hands back to the script: on the screen
    (the gimbal panel's source and reference) and in the log (/v1/pointing, /v1/reference);
    q still stops with a finished log."""
    import json

    from gcs.log.check import check_log
    from gcs.log.reader import read_log

    log = tmp_path / "keys.mcap"
    command = (
        f"{_gcs()} demo --scenario {shlex.quote(str(DEVICE))} --duration 60 "
        f"--log {shlex.quote(str(log))}; echo DEMO-EXIT=$?; sleep 60"
    )
    tmux = Tmux(tmp_path / "tmux.sock")
    env = {**os.environ, "TERM": "xterm-256color"}
    subprocess.run(
        [*tmux.base, "new-session", "-d", "-s", "demo", "-x", "80", "-y", "24", command],
        check=True,
        env=env,
        timeout=10,
    )
    try:
        first = tmux.wait_for(lambda t: "ACTIVE" in t and "← script" in t, timeout_s=20)
        assert "↑↓ ±1°" in first  # the keys' help line
        tmux("send-keys", "-t", "demo", "c")
        for _ in range(3):
            tmux("send-keys", "-t", "demo", "Up")
        # 3° = 0.052 rad, reached at the rate limit and through the lag in about 2 s
        moved = tmux.wait_for(
            lambda t: "← key" in t and re.search(r"reference \+0\.052 rad", t), timeout_s=10
        )
        assert "key: accepted +0.052 rad" in moved, moved
        tmux("send-keys", "-t", "demo", "r")
        tmux.wait_for(lambda t: "← script" in t, timeout_s=5)
        tmux("send-keys", "-t", "demo", "q")
        done = tmux.wait_for(lambda t: "DEMO-EXIT=" in t, timeout_s=15)
        assert "DEMO-EXIT=0" in done, done
    finally:
        tmux("kill-server")
    result = check_log(log)
    assert result.contents.finished and result.ok, result.problems[:5]
    messages = read_log(log).messages
    pointing = [json.loads(m.data) for m in messages if m.topic == "/v1/pointing"]
    assert [(d["via"], d["source"], d["outcome"]) for d in pointing] == [
        ("key c", "key", "accepted"),
        ("key ↑", "key", "accepted"),
        ("key ↑", "key", "accepted"),
        ("key ↑", "key", "accepted"),
        ("key r", "key", "accepted"),
    ]
    assert abs(pointing[3]["target_rad"] - 0.0523599) < 1e-6
    refs = [json.loads(m.data)["reference_rad"] for m in messages if m.topic == "/v1/reference"]
    assert any(abs(r - 0.0523599) < 1e-3 for r in refs)
