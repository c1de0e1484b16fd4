"""The station's timeouts, resynchronisation and failsafe interplay with the real vehicle
core, on a virtual clock (:class:`tests.harness.VirtualLoop`): blackouts, a stopped ground
station, a restarted vehicle and jumps of the vehicle's clock. Times are exact."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from gcs.model.linkmodel import Blackout
from gcs.model.scenario import Reference, Scenario, Step, load_scenario
from gcs.units import NS_PER_S
from sim_vehicle.vehicle import ClockJump
from tests.harness import Setup, VirtualLoop, VirtualRun
from tests.helpers import PROJECT_ROOT, lqr_schedule
from tests.standin import StandInController

ROOT = PROJECT_ROOT
DEVICE = ROOT / "scenarios" / "device.toml"
#: One reference step at 1 s, then constant: tracking before and after a gap compare.
STEADY = Reference(steps=(Step(1.0, 0.1),), smoothing_s=0.3)
#: Tracking after a return may be this much worse than before the gap (and 2 mrad).
TRACKING_SLACK = 1.25
#: The vehicle boots 50 ms after the ground station starts (its clock from 0 then).
BOOT = Setup(offset_ns=-50_000_000)


@pytest.fixture(scope="module")
def device() -> Scenario:
    return dataclasses.replace(load_scenario(DEVICE), reference=STEADY)


def with_blackout(scenario: Scenario, start_s: float, duration_s: float) -> Scenario:
    bo = (Blackout(start_s, duration_s),)
    return dataclasses.replace(
        scenario,
        sc=dataclasses.replace(scenario.sc, blackouts=bo),
        ca=dataclasses.replace(scenario.ca, blackouts=bo),
    )


def last_arrival_before(run: VirtualRun, t_s: float) -> float:
    """Receive time of the last sensor packet or echo before ``t_s`` (station clock)."""
    times = [d["receive_s"] for suffix in ("sensor", "echo") for _, d in run.topic(suffix)]
    return float(max(t for t in times if t < t_s))


def first_arrival_after(run: VirtualRun, t_s: float) -> float:
    times = [d["receive_s"] for suffix in ("sensor", "echo") for _, d in run.topic(suffix)]
    return float(min(t for t in times if t > t_s))


def state_at(run: VirtualRun, target: str, after_s: float = 0.0) -> float:
    return next(t for t, _, dst, _ in run.transitions() if dst == target and t >= after_s)


def test_link_lost_within_its_timeout_and_nothing_commanded_until_the_clock_checks(
    device: Scenario,
) -> None:
    """2 s blackout of both links: LINK_LOST 0.3 s (+ at most one tick: the clock is trusted
    until then, so every tick, one a sample, checks the timeout) after the last packet; no
    command between LINK_LOST and the return to ACTIVE; the vehicle is safe exactly
    ``command_timeout_s`` (20 samples) after the last command it used."""
    scenario = with_blackout(device, 3.0, 2.0)
    run = VirtualLoop(scenario, StandInController(), dataclasses.replace(BOOT, seed=4)).run(7.0)
    lost = state_at(run, "LINK_LOST")
    latency = lost - last_arrival_before(run, lost)
    assert 0.3 < latency <= 0.3 + device.dt_s + 1e-9, latency
    back = state_at(run, "ACTIVE", after_s=lost)
    sent = [t_ns / NS_PER_S for t_ns, _ in run.topic("command")]
    assert not [t for t in sent if lost < t < back]
    assert [t for t in sent if t > back]
    # the vehicle: first SAFE after the last FRESH sample, exactly the timeout later
    truth = [tr for _, tr in run.truth]
    gap = [tr.sample for tr in truth if tr.mode == "safe" and tr.time_s > 2.5]
    last_fresh = max(tr.sample for tr in truth if tr.mode == "fresh" and tr.sample < gap[0])
    assert gap[0] - last_fresh == round(device.vehicle.command_timeout_s / device.dt_s) == 20


def test_vehicle_goes_safe_when_the_ground_station_stops(device: Scenario) -> None:
    loop = VirtualLoop(device, StandInController(), dataclasses.replace(BOOT, seed=2))
    loop.stop_station(2.5)
    run = loop.run(4.0)
    truth = [tr for _, tr in run.truth]
    fresh = [tr.sample for tr in truth if tr.mode == "fresh"]
    safe_after = [tr.sample for tr in truth if tr.mode == "safe" and tr.sample > fresh[-1]]
    assert safe_after[0] - fresh[-1] == 20
    assert all(tr.mode == "safe" for tr in truth if tr.sample >= safe_after[0])
    assert all(tr.failure_flags & 128 for tr in truth if tr.sample >= safe_after[0])  # COMMS


def tracking(
    run: VirtualRun, scenario: Scenario, start_s: float, end_s: float
) -> tuple[float, tuple[float, float]]:
    """True camera tracking RMS over [start_s, end_s) (station clock) and the largest torque
    the ground station commanded there (applied fresh or held; not the failsafe's own)."""
    window = [tr for t_ns, tr in run.truth if start_s <= t_ns / NS_PER_S < end_s]
    err = [tr.x[2] - scenario.reference.at(tr.time_s) for tr in window]
    used = [tr.u for tr in window if tr.mode in ("fresh", "hold")] or [(0.0, 0.0)]
    biggest = np.max(np.abs(np.array(used)), axis=0)
    return float(np.sqrt(np.mean(np.square(err)))), (float(biggest[0]), float(biggest[1]))


def test_after_a_blackout_the_loop_is_back_within_a_second_without_a_transient(
    device: Scenario,
) -> None:
    """Hold failsafe, 2 s blackout of both links at 5 s: ACTIVE again within 1 s of the first
    packet (the clock is checked, not measured again), every torque commanded after the
    return within the design's input bound (|u| <= 0.5 N m, where the sectors of g are
    certified), and tracking back under its level before the blackout within 1 s.

    The estimator restart is what makes this hold: without it the stale estimate of the
    unstable plant asks for full-scale torques."""
    from gcs.control.remote import RemoteController

    scenario = with_blackout(device, 5.0, 2.0)
    _, schedule = lqr_schedule(str(DEVICE))
    bound = device.design.input_bound
    assert bound is not None
    results = {}
    setup = dataclasses.replace(BOOT, failsafe="hold", seed=5)
    for name, ctl in (
        ("reset", RemoteController(schedule)),
        ("stale", StandInController(law=RemoteController(schedule), forward_reset=False)),
    ):
        run = VirtualLoop(scenario, ctl, setup).run(9.5)
        lost = state_at(run, "LINK_LOST")
        back = state_at(run, "ACTIVE", after_s=lost)
        resumed = first_arrival_after(run, lost)
        before, _ = tracking(run, device, 4.0, 5.0)
        after, _ = tracking(run, device, resumed + 0.5, resumed + 1.0)
        _, torque = tracking(run, device, back, resumed + 2.0)
        results[name] = (back - resumed, before, after, torque)
    recovery_s, before, after, torque = results["reset"]
    assert recovery_s < 1.0, results
    assert max(torque) <= bound, results
    assert after <= TRACKING_SLACK * before + 0.002, results
    assert max(results["stale"][3]) > 2 * bound, results  # what the reset avoids


def test_vehicle_restart_is_seen_and_the_clock_measured_again(device: Scenario) -> None:
    loop = VirtualLoop(device, StandInController(), dataclasses.replace(BOOT, seed=6))
    loop.kill_vehicle(3.0)
    loop.boot_vehicle(4.0)
    run = loop.run(8.0)
    targets = [(dst, why) for _, _, dst, why in run.transitions()]
    lost = state_at(run, "LINK_LOST")
    assert 3.3 <= lost <= 3.3 + 0.03
    assert targets[-2:] == [
        ("SYNCING", "telemetry resumed, syncing"),
        ("ACTIVE", "clock synchronised"),
    ], targets
    [(at, why)] = run.notices("clock")
    assert "vehicle restarted" in why and at - run.boots_ns[1] / NS_PER_S < 0.3
    back = state_at(run, "ACTIVE", after_s=lost)
    assert back - run.boots_ns[1] / NS_PER_S < 1.5
    # the new vehicle uses the commands of the new clock
    after = [
        tr for t_ns, tr in run.truth if t_ns > run.boots_ns[1] and t_ns / NS_PER_S > back + 0.1
    ]
    assert sum(tr.mode == "fresh" for tr in after) > 0.5 * len(after)
    assert run.station.clock_epoch == 1


@pytest.mark.parametrize("jump_ms", [500, -300, 2000])
def test_clock_jump_is_seen_and_the_loop_closes_again(device: Scenario, jump_ms: int) -> None:
    jump = ClockJump(3.0, round(jump_ms / 10))
    setup = dataclasses.replace(BOOT, clock_jumps=(jump,), seed=7)
    run = VirtualLoop(device, StandInController(), setup).run(6.0)
    [(at, why)] = run.notices("clock")
    # the size is told from the fastest delay among the run of packets that showed the
    # jump: exact when the run holds one at the link's fastest mode, else short by that
    # packet's delay (at most tau_max samples)
    told = re.search(r"jumped by ([+-]\d+) ms", why)
    assert told is not None, why
    tau_ms = device.sc.settings.tau_max * device.dt_s * 1e3
    assert jump_ms - tau_ms <= int(told.group(1)) <= jump_ms, why
    jumped_s = (run.boots_ns[0] / NS_PER_S) + 3.0
    assert at - jumped_s < 0.3
    targets = [(t, dst) for t, _, dst, _ in run.transitions() if t > jumped_s]
    assert targets[0][1] == "SYNCING" and targets[-1][1] == "ACTIVE"
    assert targets[-1][0] - jumped_s < 1.5
    after = [tr for t_ns, tr in run.truth if t_ns / NS_PER_S > targets[-1][0] + 0.1]
    assert sum(tr.mode == "fresh" for tr in after) > 0.5 * len(after)


def test_no_clock_change_in_an_ordinary_run(device: Scenario) -> None:
    """Delays 0-3 samples and 30 % loss on both links for 8 s: the clock is never doubted."""
    run = VirtualLoop(device, StandInController(), dataclasses.replace(BOOT, seed=8)).run(8.0)
    assert run.notices("clock") == []
    assert [dst for _, _, dst, _ in run.transitions()] == ["SYNCING", "ACTIVE"]
    assert run.station.watch.changes == 0


def constant_delay(scenario: Scenario, sc_samples: int, ca_samples: int) -> Scenario:
    """Both links lossless, every packet ``sc_samples`` / ``ca_samples`` late (a route with
    a constant latency); the matrices keep the scenario's 4 delay modes."""
    from gcs.model.linkmodel import LinkSettings
    from gcs.model.markov import PartialTransitionMatrix

    def settings(d: int) -> LinkSettings:
        row = tuple(1.0 if j == d else 0.0 for j in range(4))
        return LinkSettings(1.0, PartialTransitionMatrix((row,) * 4))

    return dataclasses.replace(
        scenario,
        sc=dataclasses.replace(scenario.sc, settings=settings(sc_samples), initial_mode=sc_samples),
        ca=dataclasses.replace(scenario.ca, settings=settings(ca_samples), initial_mode=ca_samples),
    )


@pytest.mark.parametrize("latency", [0, 1, 3])
def test_a_constant_latency_is_placed_by_timesync(device: Scenario, latency: int) -> None:
    """Every packet ``latency`` samples late both ways: the earliest arrivals are that many
    samples late, which TIMESYNC's symmetric exchanges tell; the station counts every S/C
    delay as ``latency`` and the vehicle applies every command at age ``latency``."""
    scenario, schedule = lqr_schedule(str(DEVICE))
    links = constant_delay(dataclasses.replace(scenario, reference=STEADY), latency, latency)
    from gcs.control.remote import RemoteController

    loop = VirtualLoop(links, RemoteController(schedule), Setup(seed=1))
    run = loop.run(4.0)
    assert loop.station.clock.late_samples == latency
    histogram = run.topic("link/sc")[-1][1]["delay_histogram"]
    assert histogram[latency] > 200 and sum(histogram) == histogram[latency], histogram
    closed = state_at(run, "ACTIVE") + 0.5
    applied = [tr for _, tr in run.truth if tr.time_s > closed]
    assert applied and all(tr.mode == "fresh" and tr.age == latency for tr in applied), {
        (tr.mode, tr.age) for tr in applied
    }
