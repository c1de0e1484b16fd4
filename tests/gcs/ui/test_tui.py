"""The operator screen: render() on recorded and constructed snapshots at 80x24 and 160x48."""

from __future__ import annotations

import io
import os
import re
import sys
import time
from dataclasses import replace

import pytest
from rich.console import Console

from gcs.model.scenario import load_scenario
from gcs.station.snapshot import EventSnapshot, StationSnapshot, VehicleSnapshot
from gcs.ui.tui import LiveView, pct, prob, render, sparkline
from gcs.units import number
from tests.harness import Setup, VirtualLoop
from tests.helpers import PROJECT_ROOT
from tests.standin import StandInController

ROOT = PROJECT_ROOT
SIZES = [(80, 24), (160, 48)]
PANELS = ("S/C link", "C/A link", "controller", "gimbal", "faults", "supervisor")


@pytest.fixture(scope="module")
def recorded() -> list[StationSnapshot]:
    """Snapshots of a station run on the virtual clock (paper scenario), one per 0.1 s."""
    scenario = load_scenario(ROOT / "scenarios" / "device.toml")
    station = VirtualLoop(scenario, StandInController(), Setup(seed=2)).run(4.0).station
    last = station.snapshot(4 * 1_000_000_000)
    # a short history: the same vehicle with the camera angle moving
    history = []
    for i in range(30):
        g = replace(last.gimbal, output_rad=0.01 * i, reference_rad=0.1)
        history.append(
            StationSnapshot(
                now_s=3.0 + 0.1 * i,
                scenario=scenario.name,
                rate_hz=scenario.rate_hz,
                vehicles=(replace(last, gimbal=g),),
                log_path="logs/run.mcap",
            )
        )
    return history


def screen(
    snapshots: StationSnapshot | list[StationSnapshot], width: int, height: int, **kw: int
) -> str:
    console = Console(
        record=True, width=width, height=height, file=io.StringIO(), color_system=None
    )
    console.print(render(snapshots, width, height, **kw))
    return console.export_text()


def degraded(v: VehicleSnapshot, now_s: float) -> VehicleSnapshot:
    """The same vehicle with its S/C link outside the certified set and the estimate NaN."""
    sc = replace(
        v.sc,
        inside_certified_set=False,
        violations=("loss 0.52 above designed 0.30 + margin",),
        loss_rate=0.52,
        loss_ci=(0.48, 0.56),
        delay_now_samples=3,
        delay_now_ms=30.0,
    )
    sup = replace(
        v.supervisor,
        state="DEGRADED",
        since_s=now_s - 2.5,
        recent_events=(
            *v.supervisor.recent_events,
            EventSnapshot(now_s - 2.5, "transition", "DEGRADED", "SC: loss above the design"),
        ),
    )
    ctl = replace(
        v.controller, estimate_finite=False, estimate=(float("nan"),) * len(v.controller.estimate)
    )
    g = replace(v.gimbal, apply_mode="safe", applied_age=None)
    return replace(v, sc=sc, supervisor=sup, controller=ctl, gimbal=g)


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_every_panel_present_with_units(
    recorded: list[StationSnapshot], width: int, height: int
) -> None:
    text = screen(recorded, width, height)
    lines = text.splitlines()
    assert len(lines) == height
    assert all(len(line) <= width for line in lines)
    for panel in PANELS:
        assert panel in text, panel
    v = recorded[-1].vehicles[0]
    assert v.sc.delay_now_ms is not None
    # delay now in samples and in ms, loss in %, angles in rad, loop time in ms
    assert f"{v.sc.delay_now_samples} smp = {v.sc.delay_now_ms:.0f} ms" in text
    assert re.search(rf"loss +{100 * v.sc.loss_rate:.1f} %", text)  # type: ignore[operator]
    assert "reference +0.100 rad" in text
    assert "measured  +0.290 rad" in text
    assert "RMS" in text and " ms" in text
    assert "INSIDE certified set" in text or "not enough packets" in text
    # histogram, transition matrix beside the certified one ('?' = any entry)
    assert "hist" in text or "delay histogram" in text
    assert "any chain" in text or "certified (? any)" in text
    assert "  ?" in text
    # the device's report and the certified fault box
    assert "ENCODER" in text and "MOTOR" in text
    assert "θ 0.5–1×0.5–1" in text
    assert "ACTIVE" in text
    assert "trend" in text
    assert any(ch in text for ch in "▁▂▃▄▅▆▇█")  # the sparkline from the history


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_outside_and_diverged_are_words(
    recorded: list[StationSnapshot], width: int, height: int
) -> None:
    snap = recorded[-1]
    bad = replace(
        snap,
        vehicles=(degraded(snap.vehicles[0], snap.now_s),),
        messages=("scenario reloaded",),
        log_dropped=3,
    )
    text = screen(bad, width, height)
    assert "notice: scenario reloaded" in text
    assert "(3 dropped)" in text or "log writer dropped 3" in text
    assert "OUTSIDE certified set" in text
    assert "DEGRADED" in text
    assert "DIVERGED" in text
    assert "SAFE" in text
    assert re.search(r"loss +52.0 %", text)
    assert "3 smp = 30 ms" in text


def test_wide_layout_details(recorded: list[StationSnapshot]) -> None:
    text = screen(recorded, 160, 48)
    v = recorded[-1].vehicles[0]
    lo, hi = v.sc.loss_ci  # type: ignore[misc]
    assert f"95% CI {100 * lo:.1f}–{100 * hi:.1f} %" in text
    assert "certified 0..3 smp (30 ms) in any pattern" in text
    assert "(certified arrival 70 %..100 %)" in text
    assert "age 0: u =" in text and "N m" in text
    assert "loop timing and clock" in text
    assert "rate2" in text and "rad/s" in text
    assert "log run.mcap (0 dropped)" in text


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_several_vehicles_listed(recorded: list[StationSnapshot], width: int, height: int) -> None:
    snap = recorded[-1]
    v1 = snap.vehicles[0]
    v2 = replace(degraded(v1, snap.now_s), name="v2", system_id=2)
    text = screen(replace(snap, vehicles=(v1, v2)), width, height)
    assert "v1" in text and "v2" in text
    assert "v2:DEGRADED" in text  # the header lists the other vehicles
    if width >= 160:
        assert "vehicles" in text and "OUT" in text
    text2 = screen(replace(snap, vehicles=(v1, v2)), width, height, selected=1)
    assert re.search(r"v2( sys 2)? DEGRADED", text2)


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_before_any_packet(width: int, height: int) -> None:
    """A station that has heard nothing renders dashes, not errors."""
    scenario = load_scenario(ROOT / "scenarios" / "paper.toml")
    from gcs.station.core import Station

    station = Station(scenario, StandInController(n_states=4))
    snap = StationSnapshot(
        now_s=0.5, scenario="paper", rate_hz=100.0, vehicles=(station.snapshot(500_000_000),)
    )
    text = screen(snap, width, height)
    for panel in PANELS:
        assert panel in text
    assert "WAITING" in text
    assert "now –" in text or "delay now  –" in text
    empty = StationSnapshot(now_s=0.0, scenario="paper", rate_hz=100.0, vehicles=())
    assert "waiting for a vehicle" in screen(empty, width, height)


def test_formatting_helpers() -> None:
    assert number(None) == "–"
    assert number(float("nan"), ".1f", "ms") == "–"
    assert number(12.345, ".1f", "ms") == "12.3 ms"
    assert pct(0.305) == "30.5 %"
    assert prob(None) == "  ?" and prob(1.0) == "1.0" and prob(0.28) == ".28"
    assert sparkline([0.0, 1.0], 10) == "▁█"
    assert sparkline([None, 2.0], 10) == ""
    assert len(sparkline([float(i) for i in range(100)], 20)) == 20


def test_live_view_without_a_terminal(recorded: list[StationSnapshot]) -> None:
    """The shell draws frames from the provider and starts no key reader off a TTY."""
    console = Console(file=io.StringIO(), width=80, height=24, force_terminal=True)
    latest = iter(recorded)

    def provider() -> StationSnapshot | None:
        return next(latest, recorded[-1])

    view = LiveView(provider, rate_hz=50.0, console=console, screen=False)
    with view:
        deadline = time.monotonic() + 5.0
        while view.frames < 5 and time.monotonic() < deadline:
            time.sleep(0.02)
    assert view.error is None
    assert view.frames >= 5
    assert not view.quit_requested.is_set()
    assert "S/C link" in console.file.getvalue()  # type: ignore[attr-defined]


def test_live_view_switch_interval_restored(recorded: list[StationSnapshot]) -> None:
    console = Console(file=io.StringIO(), width=80, height=24, force_terminal=True)
    before = sys.getswitchinterval()
    view = LiveView(lambda: recorded[-1], console=console, screen=False)
    view.start()
    try:
        assert sys.getswitchinterval() <= 0.0005 + 1e-9
    finally:
        view.stop()
    assert sys.getswitchinterval() == pytest.approx(before)


def test_q_on_a_terminal_requests_quit(
    recorded: list[StationSnapshot], monkeypatch: pytest.MonkeyPatch
) -> None:
    """On a terminal (a pseudo-terminal here) the key thread turns q into on_quit, once,
    and gives the terminal its mode back."""
    import pty
    import termios

    master, slave = pty.openpty()
    tty_file = os.fdopen(slave, "r")
    try:
        monkeypatch.setattr(sys, "stdin", tty_file)
        saved = termios.tcgetattr(slave)
        calls: list[int] = []
        console = Console(file=io.StringIO(), width=80, height=24, force_terminal=True)
        view = LiveView(
            lambda: recorded[-1], on_quit=lambda: calls.append(1), console=console, screen=False
        )
        with view:
            time.sleep(0.3)
            os.write(master, b"xq")
            deadline = time.monotonic() + 5.0
            while not calls and time.monotonic() < deadline:
                time.sleep(0.02)
            os.write(master, b"q")
            time.sleep(0.3)
        assert calls == [1]
        assert view.quit_requested.is_set()
        assert view.error is None
        assert termios.tcgetattr(slave) == saved
    finally:
        tty_file.close()
        os.close(master)


@pytest.fixture(scope="module")
def active_alarm() -> StationSnapshot:
    """An active controller's station 1.5 s after the camera sensor fell to 0.4."""
    from gcs.control.active import ActiveController, design_box
    from gcs.control.bank import ScheduleBank
    from tests.helpers import lqr_schedule

    scenario, schedule = lqr_schedule(str(ROOT / "scenarios" / "device-fault-outside.toml"))
    controller = ActiveController(scenario, ScheduleBank.single(schedule, design_box(scenario)))
    station = VirtualLoop(scenario, controller, Setup(seed=2)).run(9.5).station
    return StationSnapshot(
        now_s=9.5,
        scenario=scenario.name,
        rate_hz=scenario.rate_hz,
        vehicles=(station.snapshot(9_500_000_000),),
    )


@pytest.mark.parametrize(("width", "height"), SIZES)
def test_faults_panel_shows_the_estimates_beside_the_box_and_the_alarm(
    active_alarm: StationSnapshot, width: int, height: int
) -> None:
    text = screen(active_alarm, width, height)
    lines = text.splitlines()
    assert len(lines) == height and all(len(line) <= width for line in lines)
    # the alarm, with the bound it crossed (it may wrap on the narrow screen)
    assert "FAULT omega 0.4" in text and "below the" in text and "certified 0.5" in text
    assert re.search(r"ω +0\.4\d±0\.0\d", text), text
    if width >= 150:
        assert "estimate ±2σ" in text and "certified" in text
        assert "schedule 0 of 1" in text
        assert re.search(r"gyro bias [+-]\d\.\d [+-]\d\.\d mrad/s", text)
    else:
        found = re.search(r"est ω 0\.4\d±0\.0\d θ (\d\.\d\d)±(\d\.\d\d)", text)
        assert found, text
        # motor 1 is healthy: its estimate is within two of its standard deviations of 1
        theta, std = float(found[1]), float(found[2])
        assert abs(theta - 1.0) <= 2 * std + 0.005, found[0]
