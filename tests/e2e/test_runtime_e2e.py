"""The ground-station runtime against the real vehicle and link emulator processes.

Each test starts ``sim-vehicle``, ``sim-link`` and a ground station as processes on
loopback (OS-chosen ports), lets them run 10-15 s and compares the ground station's log
with the emulator's decisions and the vehicle's true record. Link measurements do not
depend on the control law, so those tests run the real runtime with a zero-torque
controller; the control tests run ``gcs run`` with a designed gain schedule.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from gcs.log.check import check_log
from gcs.log.reader import read_log
from tests.helpers import (
    PROJECT_ROOT,
    ManagedProcess,
    port_of,
    start_gcs,
    start_sim_link,
    start_sim_vehicle,
)

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]

ROOT = PROJECT_ROOT
PAPER = ROOT / "scenarios" / "paper.toml"
PAPER_SC = (
    '[[0.3, 0.4, "?", 0.3], ["?", 0.5, 0.3, "?"], [0.5, 0.1, "?", 0.2], [0.4, "?", 0.5, "?"]]'
)
PAPER_CA = (
    '[[0.3, 0.4, "?", 0.3], ["?", 0.4, 0.4, "?"], [0.2, 0.6, "?", 0.1], [0.1, "?", 0.5, "?"]]'
)


def scenario_with_links(tmp_path: Path, name: str, sc: str, ca: str) -> str:
    """paper.toml with its [links.sc] and [links.ca] tables replaced."""
    text = PAPER.read_text()
    start = text.index("[links.sc]")
    end = text.index("[reference]")
    body = f"[links.sc]\n{sc.strip()}\n\n[links.ca]\n{ca.strip()}\n\n"
    text = text[:start] + body + text[end:]
    text = re.sub(r'^name = ".*"$', f'name = "{name}"', text, count=1, flags=re.M)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return str(path)


@dataclass
class Run:
    gcs_log: Path
    link_logs: list[Path]
    vehicle_logs: list[Path]
    gcs_lines: list[str]


@contextmanager
def closed_loop(
    tmp_path: Path,
    gcs_scenario: str,
    link_scenarios: list[str],
    duration_s: float,
    gcs_args: tuple[str, ...] = (),
    fake: bool = True,
    seed: int = 1,
) -> Iterator[Run]:
    """A ground station serving one vehicle (through its own emulator) per link scenario."""
    procs: list[ManagedProcess] = []
    tmp_path.mkdir(parents=True, exist_ok=True)
    gcs_log = tmp_path / "gcs.mcap"
    masters = [a for _ in link_scenarios for a in ("--master", "udpin:127.0.0.1:0")]
    try:
        gcs, bound = start_gcs(
            [
                "--scenario",
                gcs_scenario,
                *masters,
                "--log",
                str(gcs_log),
                "--duration",
                str(duration_s),
                *gcs_args,
            ],
            fake=fake,
        )
        procs.append(gcs)
        links, vehicles = [], []
        for i, (scenario, master) in enumerate(zip(link_scenarios, bound, strict=True)):
            link_log = tmp_path / f"link{i + 1}.mcap"
            veh_log = tmp_path / f"vehicle{i + 1}.mcap"
            link, a, _ = start_sim_link(
                scenario,
                "udpin:127.0.0.1:0",
                f"udpout:127.0.0.1:{port_of(master)}",
                "--seed",
                str(seed + i),
                "--log",
                str(link_log),
            )
            procs.append(link)
            vehicle, _ = start_sim_vehicle(
                scenario, f"udpout:127.0.0.1:{port_of(a)}", "--log", str(veh_log)
            )
            procs.append(vehicle)
            links.append(link_log)
            vehicles.append(veh_log)
        gcs.wait_for_line(r"^gcs run: \d+\.\d s", timeout_s=duration_s + 30)
        assert gcs.proc.wait(15) == 0, gcs.stderr()
        for p in procs[1:]:
            p.stop()
        yield Run(gcs_log, links, vehicles, gcs.seen)
    finally:
        for p in procs:
            p.stop()


def records(path: Path, topic: str) -> list[dict[str, Any]]:
    return [json.loads(m.data) for m in read_log(path).messages if m.topic == topic]


def truth_by_stamp(
    link_log: Path, direction: str, msg_id: int, unit: int
) -> dict[int, dict[str, Any]]:
    """The emulator's first decision per stamp of one message type (``unit`` per sample)."""
    out: dict[int, dict[str, Any]] = {}
    for d in records(link_log, f"/link/{direction}/decision"):
        if d["msg_id"] == msg_id and d["stamp"] is not None:
            out.setdefault(round(d["stamp"] / unit), d)
    return out


def realised_loss(link_log: Path, direction: str, msg_id: int, unit: int) -> float:
    """Fraction of one message type's stamps the emulator dropped (after the first second,
    as the ground station counts from when it is synchronised)."""
    fates = truth_by_stamp(link_log, direction, msg_id, unit)
    steady = [d for stamp, d in fates.items() if stamp >= 100]
    return sum(1 for d in steady if d["dropped"]) / max(1, len(steady))


def fraction(pairs: list[tuple[Any, Any]]) -> float:
    return sum(a == b for a, b in pairs) / max(1, len(pairs))


def transitions(path: Path, vehicle: str) -> list[tuple[str, str, str]]:
    return [
        (r["source"], r["target"], r["reason"])
        for r in records(path, f"/{vehicle}/supervisor/events")
        if r["kind"] == "transition"
    ]


def check_delays(run: Run, i: int) -> dict[str, float]:
    """Per-packet delays of vehicle ``i`` against the emulator and the vehicle's record."""
    v = f"v{i + 1}"
    sc_truth = truth_by_stamp(run.link_logs[i], "sc", 285, 10)
    ca_truth = truth_by_stamp(run.link_logs[i], "ca", 139, 10_000)
    applied = {r["sample"]: r for r in records(run.vehicle_logs[i], "/truth/applied")}
    sensor = [r for r in records(run.gcs_log, f"/{v}/sensor") if r["kind"] != "duplicate"]
    uses = [pair for r in records(run.gcs_log, f"/{v}/delay_modes") for pair in r["ca_first_use"]]
    echoes = records(run.gcs_log, f"/{v}/echo")
    gains = records(run.gcs_log, f"/{v}/gain_in_use")
    return {
        "sc_packets": len(sensor),
        "sc_delay_match": fraction(
            [
                (r["delay_samples"], sc_truth[r["stamp"]]["mode"])
                for r in sensor
                if r["stamp"] in sc_truth
            ]
        ),
        "ca_uses": len(uses),
        "ca_delay_match": fraction([(d, ca_truth[s]["mode"]) for s, d in uses if s in ca_truth]),
        "echo_age_match": fraction(
            [(e["age"], applied[e["sample"]]["age"]) for e in echoes if e["sample"] in applied]
        ),
        "gain_events": len(gains),
        # the gain in use is the row of the packet the actuator applied: its stamp and age
        "gain_match": fraction(
            [
                (
                    (g["stamp"], g["age"]),
                    (applied[g["sample"]]["stamp"], applied[g["sample"]]["age"]),
                )
                for g in gains
                if g["sample"] in applied
            ]
        ),
    }


def final_link(run: Run, vehicle: str, link: str) -> dict[str, Any]:
    return records(run.gcs_log, f"/{vehicle}/link/{link}")[-1]


def test_two_vehicles_delays_losses_and_gain_switching(tmp_path: Path) -> None:
    """One process serves two vehicles: v1's sensor link loses 25 %, v2's command link 30 %.

    Delays per packet agree with the emulator's draws, losses with the configured rates, the
    gain in use (row chosen by the age) with what the vehicle applied.
    """
    sc_lossy = scenario_with_links(
        tmp_path,
        "sc-lossy",
        f"arrival = 0.75\ndelay_modes = {PAPER_SC}",
        f"arrival = 1.0\ndelay_modes = {PAPER_CA}",
    )
    ca_lossy = scenario_with_links(
        tmp_path,
        "ca-lossy",
        f"arrival = 1.0\ndelay_modes = {PAPER_SC}",
        f"arrival = 0.7\ndelay_modes = {PAPER_CA}",
    )
    with closed_loop(tmp_path, str(PAPER), [sc_lossy, ca_lossy], duration_s=15.0) as run:
        result = check_log(run.gcs_log)
        assert result.ok, result.problems
        assert result.contents.finished
        for i, v in enumerate(("v1", "v2")):
            states = [t[1] for t in transitions(run.gcs_log, v)]
            assert "ACTIVE" in states, states
            m = check_delays(run, i)
            assert m["sc_packets"] > 500 and m["ca_uses"] > 100, m
            assert m["sc_delay_match"] >= 0.95, m
            assert m["ca_delay_match"] >= 0.95, m
            assert m["echo_age_match"] >= 0.95, m
            assert m["gain_events"] > 50 and m["gain_match"] >= 0.95, m
        # within 0.02 of the loss the emulator really gave (that bounds the estimate) and
        # within 0.05 of the configured rates 0.25 and 0.30 (that adds a 15 s run's spread)
        sc = final_link(run, "v1", "sc")
        truth_sc = realised_loss(run.link_logs[0], "sc", 285, 10)
        assert abs(sc["loss_rate"] - truth_sc) <= 0.02, (sc, truth_sc)
        assert abs(sc["loss_rate"] - 0.25) <= 0.05, sc
        ca = final_link(run, "v2", "ca")
        truth_ca = realised_loss(run.link_logs[1], "ca", 139, 10_000)
        assert abs(ca["loss_rate"] - truth_ca) <= 0.02, (ca, truth_ca)
        assert abs(ca["loss_rate"] - 0.30) <= 0.05, ca
        print(
            f"loss: S/C {sc['loss_rate']:.3f} (link {truth_sc:.3f}), "
            f"C/A {ca['loss_rate']:.3f} (link {truth_ca:.3f})"
        )
        assert final_link(run, "v2", "sc")["lost"] == 0


def test_reorder_and_duplicates_only_count_no_loss(tmp_path: Path) -> None:
    links = scenario_with_links(
        tmp_path,
        "reorder",
        f"arrival = 1.0\nduplicate_probability = 0.2\ndelay_modes = {PAPER_SC}",
        f"arrival = 1.0\nduplicate_probability = 0.2\ndelay_modes = {PAPER_CA}",
    )
    with closed_loop(tmp_path, links, [links], duration_s=10.0) as run:
        sc = final_link(run, "v1", "sc")
        assert sc["lost"] == 0 and sc["loss_rate"] == 0.0, sc
        assert sc["duplicates"] > 100 and sc["reordered"] > 50, sc
        ca = final_link(run, "v1", "ca")
        # commands overtaken before their first use are not losses
        assert ca["loss_rate"] < 0.03, ca
        assert check_log(run.gcs_log).ok


def test_degradation_goes_degraded_and_back(tmp_path: Path) -> None:
    """S/C arrival 0.9, then 0.65 (the edge of the certified 0.7 - 0.05), then 0.45 (beyond),
    then 0.9 again: ACTIVE -> DEGRADED (while beyond) -> ACTIVE."""
    links = scenario_with_links(
        tmp_path,
        "degrade",
        f"""arrival = 0.9
delay_modes = {PAPER_SC}
timeline = [{{ at_s = 3.0, arrival = 0.65 }}, {{ at_s = 6.0, arrival = 0.45 }},
            {{ at_s = 9.0, arrival = 0.9 }}]""",
        f"arrival = 0.9\ndelay_modes = {PAPER_CA}",
    )
    with closed_loop(tmp_path, str(PAPER), [links], duration_s=16.0) as run:
        states = transitions(run.gcs_log, "v1")
        degraded = [i for i, t in enumerate(states) if t[1] == "DEGRADED" and "SC: loss" in t[2]]
        assert degraded, states
        assert "ACTIVE" in [t[1] for t in states[degraded[0] + 1 :]], states
        stats = records(run.gcs_log, "/v1/link/sc")
        outside = [r["tick_sample"] for r in stats if r["inside_certified_set"] is False]
        # outside only once the loss went beyond the edge (vehicle time 6 s), back inside
        # once the window has refilled at 0.9 (timeline at 9 s + window 5 s)
        assert outside and min(outside) >= 600, outside[:5]
        assert max(outside) < 1450, outside[-5:]
        assert stats[-1]["inside_certified_set"] is True


# ------------------------------------------------------------------ control (designed gains)


@pytest.fixture(scope="module")
def demo_gains() -> tuple[str, str]:
    """The demo scenario and its gains, designed once and cached as ``gcs demo`` does
    (a minute or two the first time on a new machine)."""
    from gcs.design.cache import gains_for
    from gcs.design.choice import DEFAULT_CHOICES, SCENARIO_DIR
    from gcs.model.scenario import load_scenario

    for name in DEFAULT_CHOICES:
        scenario = load_scenario(SCENARIO_DIR / name)
        gains, _reason = gains_for(scenario)
        if gains is not None:
            return scenario.path, str(gains)
    pytest.fail("no default demo scenario could be designed")


def tracking(run: Run, i: int, scenario_path: str, settle_s: float = 2.0) -> tuple[float, float]:
    """RMS tracking error of the camera angle (true state) after ``settle_s``, and the
    largest angle, from the vehicle's log."""
    from gcs.model.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    states = records(run.vehicle_logs[i], "/truth/state")
    commanded = [s for s in states if s["time_s"] >= settle_s]
    errors = [s["angle2_rad"] - scenario.reference.at(s["time_s"]) for s in commanded]
    rms = (sum(e * e for e in errors) / max(1, len(errors))) ** 0.5
    biggest = max(max(abs(s["angle1_rad"]), abs(s["angle2_rad"])) for s in states)
    return rms, biggest


def model_tracking(
    scenario_path: str, gains: str, duration_s: float, settle_s: float = 2.0
) -> float:
    """RMS camera tracking error of the same controller in the virtual-clock loop model."""
    import numpy as np

    from gcs.control.gains import GainSchedule
    from gcs.control.remote import RemoteController
    from gcs.model.scenario import load_scenario
    from gcs.verify.campaign import loop_setup
    from gcs.verify.simloop import run_loop

    sc = load_scenario(scenario_path)
    schedule = GainSchedule.load(gains, fingerprint=sc.fingerprint)
    setup = loop_setup(sc)
    r = run_loop(setup, RemoteController(schedule), duration_s, 0, keep_trace=True)
    assert r.camera_rad is not None and r.reference_rad is not None and not r.diverged
    k = round(settle_s / sc.dt_s)
    e = r.camera_rad[k:] - r.reference_rad[k:]
    return float(np.sqrt(np.mean(e * e)))


def test_designed_loop_tracks_like_the_model_and_beats_conventional(
    tmp_path: Path, demo_gains: tuple[str, str]
) -> None:
    """Real processes, designed gains: the loop stays bounded and tracks as well as the same
    controller does in the virtual-clock model of the loop (``gcs.verify.simloop``); the
    conventional controller on the same link (same emulator seed) tracks measurably worse.

    In the model (200 seeds, ``benchmarks/control_quality.py``) the conventional RMS is
    about 1.5 times ours; 1.2 leaves room for one live run's spread."""
    scenario, gains = demo_gains
    # From 5 s on (vehicle time): the loop is closed by then even when the clock takes a
    # while to synchronise on a busy machine, and the steps at 6 s and 10 s and the sine
    # from 12 s are all inside the window.
    window_start_s = 5.0
    model_rms = model_tracking(scenario, gains, 15.0, settle_s=window_start_s)
    with closed_loop(
        tmp_path / "ftc",
        scenario,
        [scenario],
        duration_s=15.0,
        fake=False,
        gcs_args=("--gains", gains),
    ) as run:
        rms, biggest = tracking(run, 0, scenario, settle_s=window_start_s)
        assert biggest < 0.5, biggest
        assert rms < 1.3 * model_rms + 0.01, (rms, model_rms)
        assert "ACTIVE" in [t[1] for t in transitions(run.gcs_log, "v1")]
        assert check_log(run.gcs_log).ok
    with closed_loop(
        tmp_path / "conventional",
        scenario,
        [scenario],
        duration_s=15.0,
        fake=False,
        gcs_args=("--controller", "conventional"),
    ) as run:
        conventional_rms, _ = tracking(run, 0, scenario, settle_s=window_start_s)
    print(
        f"tracking rms from {window_start_s:g} s: ftc {rms:.4f} (model {model_rms:.4f}), "
        f"conventional {conventional_rms:.4f}"
    )
    assert conventional_rms > 1.2 * rms, (conventional_rms, rms)


def test_demo_headless_writes_a_log_that_checks(
    tmp_path: Path, demo_gains: tuple[str, str]
) -> None:
    """The README's first command: ``gcs demo --headless --duration ... --log X.mcap``."""
    from tests.helpers import start_process, venv_script

    log = tmp_path / "demo.mcap"
    demo = start_process(
        [venv_script("gcs"), "demo", "--headless", "--duration", "10", "--log", str(log)],
        cwd=str(ROOT),
    )
    try:
        demo.wait_for_line(r"^gcs demo: log ", timeout_s=60)
        assert demo.proc.wait(20) == 0, demo.stderr()
    finally:
        demo.stop()
    text = "\n".join(demo.seen)
    assert re.search(r"gcs demo: scenario \S+", text), text
    assert re.search(r"gcs run: \d+\.\d s v1: state=(ACTIVE|DEGRADED)", text), text
    result = check_log(log)
    assert result.ok and result.contents.finished, result.problems


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_signal_stops_with_a_finished_log(tmp_path: Path, sig: str) -> None:
    import signal as signals

    links = str(PAPER)
    log = tmp_path / "sig.mcap"
    gcs, bound = start_gcs(
        ["--scenario", links, "--master", "udpin:127.0.0.1:0", "--log", str(log)], fake=True
    )
    procs = [gcs]
    try:
        link, a, _ = start_sim_link(
            links, "udpin:127.0.0.1:0", f"udpout:127.0.0.1:{port_of(bound[0])}"
        )
        procs.append(link)
        vehicle, _ = start_sim_vehicle(links, f"udpout:127.0.0.1:{port_of(a)}")
        procs.append(vehicle)
        import time

        time.sleep(3.0)
        assert gcs.stop(getattr(signals, sig)) == 0, gcs.stderr()
    finally:
        for p in procs:
            p.stop()
    assert any(line.startswith("gcs run: ") and " s v1: " in line for line in gcs.seen)
    result = check_log(log)
    assert result.ok and result.contents.finished, result.problems
    assert result.counts["/v1/sensor"] > 50
