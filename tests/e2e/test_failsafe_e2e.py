"""Failsafes, crash safety and clean stops with real processes on loopback.

``gcs run`` (designed gains), ``sim-link`` and ``sim-vehicle`` as in ``gcs demo``; each test
injects one fault (a killed ground station, a blackout of both links, a restarted vehicle,
jumps of the vehicle's clock, a signal) and measures from the logs what held: the
vehicle's truth log (``/truth/applied`` modes per sample) and the ground station's MCAP
log (supervisor events, packet receive times, commands). Measured values are printed
(``pytest -s``) and the figures in docs/reliability.md come from them.
"""

from __future__ import annotations

import json
import re
import signal
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from gcs.log.check import check_log
from gcs.log.reader import read_log
from gcs.log.recover import recover_log
from gcs.units import NS_PER_S
from tests.helpers import (
    PROJECT_ROOT,
    ManagedProcess,
    designed_gains,
    port_of,
    start_gcs,
    start_sim_link,
    start_sim_vehicle,
)

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(180)]

ROOT = PROJECT_ROOT
DEVICE = ROOT / "scenarios" / "device.toml"
#: After a return the camera error stays within this of its level before the blackout (the
#: loop's own settling toward its steady error moves it by about half as much meanwhile; a
#: stale estimate moves it by tenths of a radian). test_blackout_leaves_no_lasting_trace
#: compares with the same loop without a blackout, exactly.
TRACKING_BAND_RAD = 0.02


@pytest.fixture(scope="module")
def gains() -> str:
    """The device scenario's gains, designed once and cached as ``gcs demo`` does."""
    return str(designed_gains(DEVICE))


def device_variant(
    tmp_path: Path, name: str, *, blackout: tuple[float, float] | None = None, steady: bool = False
) -> str:
    """device.toml (same fingerprint, so the same gains) with a blackout of both links
    and/or a reference that steps once at 1 s and then stays (0.1 rad)."""
    text = DEVICE.read_text()
    text = re.sub(r'^name = ".*"$', f'name = "{name}"', text, count=1, flags=re.M)
    if blackout is not None:
        line = f"blackouts = [{{ start_s = {blackout[0]}, duration_s = {blackout[1]} }}]\n"
        text = text.replace("\n[links.ca]", f"{line}\n[links.ca]")
        text = text.replace("\n[reference]", f"{line}\n[reference]")
    if steady:
        text = re.sub(
            r"^steps = .*$", "steps = [{ at_s = 1.0, value_rad = 0.1 }]", text, count=1, flags=re.M
        )
        text = re.sub(r"^sine = .*\n", "", text, count=1, flags=re.M)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return str(path)


@dataclass
class Loop:
    gcs: ManagedProcess
    link: ManagedProcess
    vehicle: ManagedProcess
    link_a: str
    gcs_log: Path
    link_log: Path
    vehicle_log: Path
    scenario: str
    procs: list[ManagedProcess] = field(default_factory=list)


@contextmanager
def loop(
    tmp_path: Path,
    scenario: str,
    gains: str,
    *,
    gcs_args: tuple[str, ...] = (),
    vehicle_args: tuple[str, ...] = (),
) -> Iterator[Loop]:
    """gcs run + sim-link + sim-vehicle on loopback; every process stopped in the end."""
    gcs_log, link_log = tmp_path / "gcs.mcap", tmp_path / "link.mcap"
    vehicle_log = tmp_path / "vehicle.mcap"
    procs: list[ManagedProcess] = []
    try:
        gcs, bound = start_gcs(
            [
                "--scenario",
                scenario,
                "--gains",
                gains,
                "--master",
                "udpin:127.0.0.1:0",
                "--log",
                str(gcs_log),
                *gcs_args,
            ]
        )
        procs.append(gcs)
        link, a, _ = start_sim_link(
            scenario,
            "udpin:127.0.0.1:0",
            f"udpout:127.0.0.1:{port_of(bound[0])}",
            "--seed",
            "3",
            "--log",
            str(link_log),
        )
        procs.append(link)
        vehicle, _ = start_sim_vehicle(
            scenario, f"udpout:127.0.0.1:{port_of(a)}", "--log", str(vehicle_log), *vehicle_args
        )
        procs.append(vehicle)
        yield Loop(gcs, link, vehicle, a, gcs_log, link_log, vehicle_log, scenario, procs)
    finally:
        for p in reversed(procs):
            p.stop(timeout_s=5.0)


def records(path: Path, topic: str) -> list[tuple[int, dict[str, Any]]]:
    """(log time ns, record) of one topic, from a finished or unfinished file."""
    return [
        (m.log_time_ns, json.loads(m.data)) for m in read_log(path).messages if m.topic == topic
    ]


def events(path: Path) -> list[dict[str, Any]]:
    return [d for _, d in records(path, "/v1/supervisor/events")]


def transitions(path: Path) -> list[dict[str, Any]]:
    return [d for d in events(path) if d["kind"] == "transition"]


def arrivals(path: Path) -> list[float]:
    """Receive times (ground-station monotonic s) of every sensor packet and echo."""
    return sorted(
        d["receive_s"] for topic in ("/v1/sensor", "/v1/echo") for _, d in records(path, topic)
    )


def safe_after_last_use(vehicle_log: Path, after_sample: int = 0) -> tuple[int, int, int, int]:
    """(last FRESH sample, first SAFE sample after it, and their log times in ns) from the
    vehicle's truth log: the failsafe timing as the vehicle applied it."""
    applied = [
        (t, d) for t, d in records(vehicle_log, "/truth/applied") if d["sample"] >= after_sample
    ]
    first_safe = None
    last_fresh = None
    for t, d in applied:
        if d["mode"] == "fresh":
            last_fresh = (t, d["sample"])
            first_safe = None
        elif d["mode"] == "safe" and last_fresh is not None and first_safe is None:
            first_safe = (t, d["sample"])
    assert last_fresh is not None and first_safe is not None
    return last_fresh[1], first_safe[1], last_fresh[0], first_safe[0]


def port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


# ------------------------------------------------------------------ 1 + 5: kill -9 the GCS


def test_killed_ground_station_vehicle_goes_safe_and_log_recovers(
    tmp_path: Path, gains: str
) -> None:
    """SIGKILL ``gcs run`` after ~5 s: the vehicle is safe ``command_timeout_s`` (20 samples)
    after the last command it used; ``gcs log recover`` makes a finished file of the killed
    run's log whose last message is within 1 s of the kill."""
    with loop(tmp_path, str(DEVICE), gains) as run:
        time.sleep(5.0)
        kill_ns = time.time_ns()
        run.gcs.stop(signal.SIGKILL)
        time.sleep(1.0)
        for p in (run.vehicle, run.link):
            assert p.stop() == 0
    assert "ACTIVE" in [t["target"] for t in transitions(run.gcs_log)]
    fresh, safe, fresh_ns, safe_ns = safe_after_last_use(run.vehicle_log)
    timeout = 20
    assert safe - fresh == timeout
    kill_to_safe_s = (safe_ns - kill_ns) / NS_PER_S
    assert 0.0 < kill_to_safe_s < 0.2 + 0.1, kill_to_safe_s
    broken = read_log(run.gcs_log)
    assert not broken.finished
    fixed = tmp_path / "fixed.mcap"
    recovered = recover_log(run.gcs_log, fixed)
    result = check_log(fixed)
    assert result.ok and result.contents.finished, result.problems
    last_ns = max(m.log_time_ns for m in result.contents.messages)
    lost_s = (kill_ns - last_ns) / NS_PER_S
    assert 0.0 <= lost_s <= 1.0, lost_s
    assert recovered.messages == len(result.contents.messages) > 1000
    print(
        f"\nfailsafe: last fresh sample {fresh}, first safe {safe} "
        f"({safe - fresh} samples, {(safe_ns - fresh_ns) / 1e6:.1f} ms by the vehicle's log "
        f"clock); kill -> safe {kill_to_safe_s * 1e3:.1f} ms"
    )
    print(
        f"recovery: {recovered.messages} messages, {recovered.span_s:.2f} s, last message "
        f"{lost_s * 1e3:.0f} ms before the kill"
    )


# ------------------------------------------------------------------ 2 + 3: blackout


def test_blackout_link_lost_in_time_and_back_within_a_second(tmp_path: Path, gains: str) -> None:
    """Both links blacked out for 2 s at 5 s (emulator link time), the vehicle holding its
    camera angle in its safe state: LINK_LOST within 0.1 s after the telemetry timeout, no
    commands while lost, the clock checked again and ACTIVE within 1 s of the first packet
    back; the failsafe holds the camera where the last command had it; after the return
    every torque commanded within the design's input bound (0.5 N m) and the camera error
    within ``TRACKING_BAND_RAD`` of its level before the blackout (peak and 0.5-1 s RMS)."""
    from gcs.model.scenario import load_scenario

    scenario = device_variant(tmp_path, "blackout", blackout=(5.0, 2.0), steady=True)
    with loop(
        tmp_path,
        scenario,
        gains,
        gcs_args=("--duration", "12"),
        vehicle_args=("--failsafe", "hold"),
    ) as run:
        run.gcs.wait_for_line(r"^gcs run: \d+\.\d s", timeout_s=30)
        assert run.gcs.proc.wait(10) == 0, run.gcs.stderr()
    sc = load_scenario(scenario)
    timeout_s = sc.gcs.telemetry_timeout_s
    trans = transitions(run.gcs_log)
    # (not a LINK_LOST of a slow first sync: "no clock sync within 2 s")
    lost = next(
        t["at_s"] for t in trans if t["target"] == "LINK_LOST" and "no telemetry" in t["reason"]
    )
    back = next(t["at_s"] for t in trans if t["target"] == "ACTIVE" and t["at_s"] > lost)
    times = arrivals(run.gcs_log)
    last_before = max(t for t in times if t < lost)
    first_after = min(t for t in times if t > lost)
    link_lost_latency_s = lost - last_before - timeout_s
    recovery_s = back - first_after
    assert 0.0 < link_lost_latency_s <= 0.1, link_lost_latency_s
    assert 1.5 < first_after - last_before < 2.5  # the blackout itself
    assert recovery_s < 1.0, recovery_s
    ticks = [d["due_s"] for _, d in records(run.gcs_log, "/v1/timing")]
    assert not [t for t in ticks if lost < t < back]  # no tick, no command while lost
    assert [t for t in ticks if t > back]
    # the vehicle's truth against the wall clock of the ground station's log
    lost_wall = (
        next(
            t
            for t, d in records(run.gcs_log, "/v1/supervisor/events")
            if d.get("target") == "LINK_LOST" and d["at_s"] == lost
        )
        / NS_PER_S
    )
    back_wall = lost_wall + (back - lost)
    resumed_wall = lost_wall + (first_after - lost)
    applied = records(run.vehicle_log, "/truth/applied")
    states = records(run.vehicle_log, "/truth/state")
    bound = sc.design.input_bound
    assert bound is not None
    after_return = [
        d
        for t, d in applied
        if back_wall <= t / NS_PER_S < resumed_wall + 2.0 and d["mode"] in ("fresh", "hold")
    ]
    torque = max(abs(u) for d in after_return for u in d["u"])
    assert torque <= bound, torque

    def errors(t0: float, t1: float) -> list[float]:
        return [
            d["angle2_rad"] - sc.reference.at(d["time_s"])
            for t, d in states
            if t0 <= t / NS_PER_S < t1
        ]

    def rms(t0: float, t1: float) -> float:
        errs = errors(t0, t1)
        return (sum(e * e for e in errs) / len(errs)) ** 0.5 if errs else float("inf")

    blackout_wall = lost_wall - timeout_s
    before = rms(blackout_wall - 1.0, blackout_wall)
    before_peak = max(abs(e) for e in errors(blackout_wall - 1.0, blackout_wall))
    held = abs(errors(back_wall, back_wall + 0.05)[0])  # where the failsafe left the camera
    peak = max(abs(e) for e in errors(back_wall, resumed_wall + 2.0))
    after = rms(resumed_wall + 0.5, resumed_wall + 1.0)
    # The loop is still settling toward its steady error when the blackout comes (about
    # 25 mrad: the estimate follows the camera sensor's fault) and goes on settling after;
    # what must not be there is a kick from the return.
    assert held <= before_peak + 0.005, (before_peak, held)  # the failsafe held the camera
    assert peak <= before_peak + TRACKING_BAND_RAD, (before_peak, peak)
    assert after <= before + TRACKING_BAND_RAD, (before, after)
    assert check_log(run.gcs_log).ok
    print(
        f"\nblackout: LINK_LOST {link_lost_latency_s * 1e3:.1f} ms after the "
        f"{timeout_s:g} s timeout; ACTIVE {recovery_s * 1e3:.0f} ms after the first packet "
        f"back; max commanded |u| after return {torque:.3f} N m (bound {bound:g}); "
        f"camera error before {before * 1e3:.1f} mrad rms, held {held * 1e3:.1f}, peak "
        f"after return {peak * 1e3:.1f} (before {before_peak * 1e3:.1f}), 0.5-1 s after "
        f"{after * 1e3:.1f} mrad rms"
    )


# ------------------------------------------------------------------ 4: restart, clock jumps


def test_restarted_vehicle_is_resynchronised(tmp_path: Path, gains: str) -> None:
    """Kill the vehicle (SIGKILL) after 4 s and start a new one through the same emulator
    port: its clock starts at 0 again. The station goes LINK_LOST, sees the restart, measures
    the clock again and closes the loop on the new vehicle."""
    restarted = tmp_path / "vehicle2.mcap"
    with loop(tmp_path, str(DEVICE), gains, gcs_args=("--duration", "11")) as run:
        time.sleep(4.0)
        run.vehicle.stop(signal.SIGKILL)
        second, _ = start_sim_vehicle(
            str(DEVICE), f"udpout:127.0.0.1:{port_of(run.link_a)}", "--log", str(restarted)
        )
        run.procs.append(second)
        started_wall = time.time_ns() / NS_PER_S
        run.gcs.wait_for_line(r"^gcs run: \d+\.\d s", timeout_s=30)
        assert run.gcs.proc.wait(10) == 0, run.gcs.stderr()
        assert second.stop() == 0
    evs = events(run.gcs_log)
    targets = [e["target"] for e in evs if e["kind"] == "transition"]
    i = targets.index("LINK_LOST")
    assert targets[i:] == ["LINK_LOST", "SYNCING", "ACTIVE"], targets
    clock = [e for e in evs if e["kind"] == "clock"]
    assert len(clock) == 1 and "vehicle restarted" in clock[0]["reason"], clock
    back_wall = (
        max(
            t
            for t, d in records(run.gcs_log, "/v1/supervisor/events")
            if d.get("target") == "ACTIVE"
        )
        / NS_PER_S
    )
    applied = [d for t, d in records(restarted, "/truth/applied") if t / NS_PER_S > back_wall + 0.2]
    fresh = sum(d["mode"] == "fresh" for d in applied) / max(1, len(applied))
    assert fresh > 0.5, fresh
    assert check_log(run.gcs_log).ok
    print(
        f"\nrestart: loop closed on the new vehicle {back_wall - started_wall:.2f} s after "
        f"it was started (includes its start-up); fresh commands after: {fresh:.0%}; "
        f"{clock[0]['reason']}"
    )


def test_vehicle_clock_jumps_are_resynchronised(tmp_path: Path, gains: str) -> None:
    """``--clock-jump 5:500 --clock-jump 8:-300``: each jump is reported with its size,
    the loop opens (SYNCING), the clock is measured again and ACTIVE regained."""
    with loop(
        tmp_path,
        str(DEVICE),
        gains,
        gcs_args=("--duration", "13"),
        vehicle_args=("--clock-jump", "5:500", "--clock-jump", "8:-300"),
    ) as run:
        run.gcs.wait_for_line(r"^gcs run: \d+\.\d s", timeout_s=30)
        assert run.gcs.proc.wait(10) == 0, run.gcs.stderr()
    evs = events(run.gcs_log)
    log_times = records(run.gcs_log, "/v1/supervisor/events")
    first_active_wall = next(t for t, d in log_times if d.get("target") == "ACTIVE") / NS_PER_S
    jumps = records(run.vehicle_log, "/truth/clock")
    assert [d["jump_ms"] for _, d in jumps] == [500.0, -300.0]
    # a jump before the first sync (which can take a few seconds on these links) is part
    # of that sync; every jump after it must be seen, by its size, and the loop closed again
    expected = [d["jump_ms"] for t, d in jumps if t / NS_PER_S > first_active_wall + 0.1]
    assert expected, "the first sync came after both jumps"
    clock = [(t / NS_PER_S, d) for t, d in log_times if d["kind"] == "clock"]
    sizes = [
        int(m.group(1))
        for _, d in clock
        if (m := re.search(r"jumped by ([+-]\d+) ms", d["reason"])) is not None
    ]
    # the size is told from the packets' delays, which the link varies by up to its delay
    # bound (3 samples, 30 ms): to within that
    assert len(sizes) == len(expected), clock
    assert all(abs(a - b) <= 30 for a, b in zip(sizes, expected, strict=True)), (sizes, expected)
    regained = []
    for _, e in clock:
        back = next(
            t["at_s"]
            for t in evs
            if t["kind"] == "transition" and t["target"] == "ACTIVE" and t["at_s"] > e["at_s"]
        )
        regained.append(back - e["at_s"])
    assert all(r < 1.5 for r in regained), regained
    assert transitions(run.gcs_log)[-1]["target"] in ("ACTIVE", "DEGRADED")
    assert check_log(run.gcs_log).ok
    print(
        f"\nclock jumps {sizes} ms seen and re-synchronised, loop closed again "
        f"{', '.join(f'{r:.2f}' for r in regained)} s after each was seen"
    )


# ------------------------------------------------------------------ 6: signals


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signals_stop_every_process_cleanly(tmp_path: Path, gains: str, sig: int) -> None:
    """SIGINT or SIGTERM to sim-vehicle, sim-link and gcs run: exit status 0, the closing
    line printed, no traceback, a finished log that checks, the listening port free."""
    with loop(tmp_path, str(DEVICE), gains) as run:
        gcs_port = port_of(run.gcs.seen[0].split("master=")[1].split()[0])
        link_port = port_of(run.link_a)
        time.sleep(3.0)
        codes = {
            name: p.stop(sig)
            for name, p in (
                ("sim-vehicle", run.vehicle),
                ("sim-link", run.link),
                ("gcs run", run.gcs),
            )
        }
    assert codes == {"sim-vehicle": 0, "sim-link": 0, "gcs run": 0}, codes
    for name, p, closing in (
        ("sim-vehicle", run.vehicle, r"^sim-vehicle: samples="),
        ("sim-link", run.link, r"^sim-link: sc: offered="),
        ("gcs run", run.gcs, r"^gcs run: \d+\.\d s"),
    ):
        err = p.stderr()
        assert "Traceback" not in err, (name, err)
        assert any(re.search(closing, line) for line in p.seen[1:]), (name, p.seen)
    for log in (run.gcs_log, run.link_log, run.vehicle_log):
        result = check_log(log)
        assert result.ok and result.contents.finished, (log, result.problems)
    assert port_free(gcs_port) and port_free(link_port)


def test_blackout_leaves_no_lasting_trace(gains: str) -> None:
    """The same loop (designed gains, hold failsafe, virtual clock, same seed, exact
    sensors) with and without a 2 s blackout at 10 s, once the loop has settled: from 1 s
    after the return on the camera error differs by less than 5 mrad (the two runs' links
    draw differently after the blackout: about 3 mrad of that is their own spread; the
    scenario's sensor noise and gyro bias would add their own, 5-8 mrad over seeds 9-11,
    to what is a test of the failsafe); the commanded torque stays within the input bound
    meanwhile."""
    import dataclasses

    from gcs.control.gains import GainSchedule
    from gcs.control.remote import RemoteController
    from gcs.model.linkmodel import Blackout
    from gcs.model.scenario import Reference, Step, load_scenario
    from tests.harness import Setup, VirtualLoop

    base = dataclasses.replace(
        load_scenario(DEVICE),
        reference=Reference(steps=(Step(1.0, 0.1),), smoothing_s=0.3),
        sensor_errors=None,
    )
    bo = (Blackout(10.0, 2.0),)
    gap = dataclasses.replace(
        base,
        sc=dataclasses.replace(base.sc, blackouts=bo),
        ca=dataclasses.replace(base.ca, blackouts=bo),
    )
    schedule = GainSchedule.load(gains, fingerprint=base.fingerprint)
    # the vehicle boots 50 ms after the ground station starts
    setup = Setup(seed=9, offset_ns=-50_000_000, failsafe="hold")
    runs = {
        name: VirtualLoop(sc, RemoteController(schedule), setup).run(15.0)
        for name, sc in (("gap", gap), ("none", base))
    }
    err = {
        name: {tr.sample: tr.x[2] - base.reference.at(tr.time_s) for _, tr in r.truth}
        for name, r in runs.items()
    }
    boot = runs["gap"].boots_ns[0] / NS_PER_S
    back = 10.0 + 2.0  # link time of the return
    later = [k for k in err["gap"] if back + 1.0 <= k * base.dt_s <= back + 2.5]
    worst = max(abs(err["gap"][k] - err["none"][k]) for k in later)
    used = [
        tr.u
        for t_ns, tr in runs["gap"].truth
        if t_ns / NS_PER_S > boot + back and tr.mode in ("fresh", "hold")
    ]
    torque = max(abs(u) for pair in used for u in pair)
    assert worst < 0.005, worst
    assert torque <= (base.design.input_bound or 0.0), torque
    print(
        f"\nblackout vs none: camera error differs by at most {worst * 1e3:.2f} mrad from "
        f"1 s after the return; max commanded |u| after it {torque:.3f} N m"
    )
