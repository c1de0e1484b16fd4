from __future__ import annotations

import dataclasses
import itertools
import json
import math
from pathlib import Path
from typing import Any

import pytest

from gcs.log.reader import read_log
from gcs.log.record import encode, json_schema
from gcs.log.writer import McapLog
from gcs.model.linkmodel import Blackout, LinkChange
from gcs.model.scenario import Scenario, load_scenario
from gcs.station.core import Station, StationConfig
from gcs.station.records import STATION_TOPICS, record_type_of
from gcs.station.supervisor import State
from gcs.wire import protocol
from gcs.wire.protocol import flag_names
from tests.harness import VEHICLE_IDS, Setup, VirtualLoop, VirtualRun
from tests.helpers import PROJECT_ROOT
from tests.standin import StandInController

SCENARIOS = PROJECT_ROOT / "scenarios"


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return load_scenario(SCENARIOS / "paper.toml")


@pytest.fixture(scope="module")
def paper_run(paper: Scenario) -> VirtualRun:
    # a device without command receipts: the C/A statistics come from the echoes alone
    return VirtualLoop(paper, StandInController(), Setup(seed=3, receipts=False)).run(6.0)


def test_syncs_and_closes_the_loop(paper_run: VirtualRun) -> None:
    st = paper_run.station
    assert st.synced
    # TIMESYNC is off by half the delay difference of its best exchange (whole samples);
    # the sensor packets' earliest arrivals place the sample instants (minus processing)
    assert st.sync.offset_ns == pytest.approx(123_456_789, abs=5_000_001)
    assert st.clock_offset_ns == pytest.approx(123_456_789 - 200_000, abs=1_000)
    assert st.supervisor.state is State.ACTIVE
    kinds = [target for _, _, target, _ in paper_run.transitions()]
    assert kinds[:2] == ["SYNCING", "ACTIVE"]


def test_sc_delay_per_packet_equals_truth(paper_run: VirtualRun) -> None:
    sensor = [d for _, d in paper_run.topic("sensor")]
    assert len(sensor) > 300
    for rec in sensor:
        assert rec["delay_samples"] == paper_run.sc_fate[rec["stamp"]]
        assert rec["delay_ms"] == pytest.approx(rec["delay_samples"] * 10.0)


def test_ca_first_use_delay_equals_truth(paper_run: VirtualRun) -> None:
    uses = [pair for _, d in paper_run.topic("delay_modes") for pair in d["ca_first_use"]]
    assert len(uses) > 40
    assert all(paper_run.ca_fate[s] == d for s, d in uses)


def realised_loss(fate: dict[int, int | None]) -> float:
    return sum(mode is None for mode in fate.values()) / len(fate)


def test_loss_estimates_match_the_realised_loss(paper_run: VirtualRun) -> None:
    """S/C loss is counted from the stamps: the realised loss but for the stamps at the
    ends of the run that cannot be told yet. C/A loss, from the echoes alone, is the
    overtaking filter's estimate: an overtaken command and a lost one look alike, and over
    the run's 500 commands its estimate spreads by up to 0.07 about the realised loss
    (seeds 0-7)."""
    st = paper_run.station
    sc_rate, ca_rate = st.sc.loss_rate(), st.ca.loss_rate()
    assert sc_rate is not None and abs(sc_rate - realised_loss(paper_run.sc_fate)) < 0.01
    assert ca_rate is not None and abs(ca_rate - realised_loss(paper_run.ca_fate)) < 0.08


def test_controller_fed_once_per_stamp_and_sample(paper_run: VirtualRun) -> None:
    ctl = paper_run.station.controller
    assert isinstance(ctl, StandInController)
    stamps = [s for s, _ in ctl.measurements]
    assert len(stamps) == len(set(stamps))
    # each sample's applied command once with its torques; its age alone (from a later
    # echo's history) at most once, and only before the echo itself arrived
    with_u = [s for s, _, u in ctl.echoes if u is not None]
    assert len(with_u) == len(set(with_u))
    age_only = [s for s, _, u in ctl.echoes if u is None]
    assert len(age_only) == len(set(age_only)) and age_only
    first_with_u = {s: i for i, (s, _, u) in reversed(list(enumerate(ctl.echoes))) if u is not None}
    assert all(
        first_with_u.get(s, 10**9) > i for i, (s, _, u) in enumerate(ctl.echoes) if u is None
    )
    ticks = [s for s, _ in ctl.steps]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))


def test_commands_stamped_next_sample(paper_run: VirtualRun) -> None:
    cmds = [
        m for m in paper_run.sent if m.get_msgId() == protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET
    ]
    ticks = [d["tick_sample"] for _, d in paper_run.topic("command")]
    stamps = [protocol.usec_to_sample(m.time_usec, 0.01) for m in cmds]
    assert stamps == [t + 1 for t in ticks]
    assert all(m.target_system == 1 and m.target_component == 154 for m in cmds)


def test_every_record_matches_its_schema(paper_run: VirtualRun) -> None:
    import jsonschema

    types = set(STATION_TOPICS.values())
    validators = {cls: jsonschema.Draft202012Validator(json_schema(cls)) for cls in types}
    seen = set()
    for topic, _, record in paper_run.records:
        cls = record_type_of(topic)
        assert cls is type(record), topic
        seen.add(topic.split("/", 2)[2])
        # through JSON, as in the file
        validators[cls].validate(json.loads(encode(record)))
    assert {
        "sensor",
        "command",
        "echo",
        "link/sc",
        "link/ca",
        "delay_modes",
        "estimator",
        "gains",
        "gain_in_use",
        "supervisor/state",
        "supervisor/events",
        "timing",
        "timesync",
        "reference",
    } <= seen


def test_snapshot_is_complete(paper_run: VirtualRun) -> None:
    st = paper_run.station
    snap = st.snapshot(10 * 10**9)
    assert snap.name == "v1" and snap.system_id == 1
    assert snap.supervisor.state == "ACTIVE"
    assert snap.sc.received > 0 and snap.ca.received > 0
    assert snap.timesync.synced
    assert snap.timesync.sample_offset_ms == pytest.approx(123.256789, abs=0.01)
    assert snap.controller.gain_modes == (0, 1, 2, 3)
    assert snap.gimbal.reference_rad is not None and snap.gimbal.output_rad is not None
    assert snap.faults.reported == ("ENCODER_ERROR", "MOTOR_ERROR")
    assert snap.timing.processing_ms_median == pytest.approx(0.1)
    assert any(e.kind == "sync" for e in snap.supervisor.recent_events)
    hash(snap)  # immutable all the way down


def test_gain_changes_logged() -> None:
    paper = load_scenario(SCENARIOS / "paper.toml")
    ctl = StandInController(gain_for=lambda s: (0, 1, 2, 3) if (s // 50) % 2 else (1, 1, 2, 3))
    run = VirtualLoop(paper, ctl).run(3.0)
    gains = [d for _, d in run.topic("gains")]
    assert len(gains) >= 3
    assert all(g["gain_modes"] != g["previous"] for g in gains[1:])


@pytest.mark.parametrize("phase", [0, 3, 13])
def test_link_statistics_every_tenth_sample_at_the_stations_phase(
    paper: Scenario, phase: int
) -> None:
    config = StationConfig(vehicle_ids=VEHICLE_IDS, stats_phase=phase)
    run = VirtualLoop(paper, StandInController(), Setup(station=config)).run(3.0)
    samples = [d["tick_sample"] for _, d in run.topic("link/sc")]
    assert len(samples) >= 15
    assert {s % 10 for s in samples} == {phase % 10}
    assert all(b - a == 10 for a, b in itertools.pairwise(samples))


def with_sc(scenario: Scenario, **changes: Any) -> Scenario:
    return dataclasses.replace(scenario, sc=dataclasses.replace(scenario.sc, **changes))


def test_degradation_goes_degraded_and_back(paper: Scenario) -> None:
    base = paper.sc.settings
    good = dataclasses.replace(base, arrival=0.9)
    timeline = (
        LinkChange(0.0, good),
        LinkChange(4.0, dataclasses.replace(base, arrival=0.4)),
        LinkChange(9.0, good),
    )
    run = VirtualLoop(with_sc(paper, timeline=timeline), StandInController(), Setup(seed=1)).run(
        16.0
    )
    states = [target for _, _, target, _ in run.transitions()]
    assert states[:2] == ["SYNCING", "ACTIVE"]
    assert "DEGRADED" in states
    i = states.index("DEGRADED")
    assert "ACTIVE" in states[i:]
    assert run.station.supervisor.state is State.ACTIVE
    reasons = [why for _, _, target, why in run.transitions() if target == "DEGRADED"]
    assert any("SC: loss" in reason for reason in reasons)


def test_blackout_goes_link_lost_and_back(paper: Scenario) -> None:
    scenario = with_sc(paper, blackouts=(Blackout(3.0, 1.0),))
    run = VirtualLoop(scenario, StandInController()).run(6.0)
    states = [target for _, _, target, _ in run.transitions()]
    assert "LINK_LOST" in states
    assert states[-1] in ("ACTIVE", "DEGRADED")


def test_no_telemetry_stays_waiting(paper: Scenario) -> None:
    st = Station(paper, StandInController())
    st.poll(0)
    out, _ = st.drain()
    ids = {m.get_msgId() for m in out}
    assert ids == {protocol.MSG_ID_HEARTBEAT, protocol.MSG_ID_TIMESYNC}
    st.poll(5 * 10**9)
    assert st.supervisor.state is State.WAITING
    assert st.sample_at(0) is None and st.tick_due_ns(10) is None


def test_answers_vehicle_timesync_and_ignores_others(paper: Scenario) -> None:
    st = Station(paper, StandInController())
    st.on_message(protocol.build_timesync_request(42), 1000)
    out, _ = st.drain()
    assert len(out) == 1 and out[0].tc1 == 1000 and out[0].ts1 == 42
    st.on_message(protocol.build_heartbeat(0), 2000)
    from pymavlink.dialects.v20 import common as mavlink2

    st.on_message(mavlink2.MAVLink_system_time_message(0, 0), 3000)
    assert st.ignored == 1
    assert st.supervisor.state is State.SYNCING


def test_flag_names() -> None:
    assert flag_names(0) == ()
    assert flag_names(8 | 32 | 128) == ("ENCODER_ERROR", "MOTOR_ERROR", "COMMS_ERROR")


def test_log_file_from_virtual_run(tmp_path: Path, paper: Scenario) -> None:
    path = tmp_path / "v.mcap"
    log = McapLog(path)
    run = VirtualLoop(paper, StandInController(), log=log).run(2.0)
    log.close()
    contents = read_log(path)
    assert contents.finished
    # every record the station made is in the file, one command and estimate per tick
    assert sum(m.topic.startswith("/v1/") for m in contents.messages) == len(run.records)
    assert sum(m.topic == "/v1/command" for m in contents.messages) == len(run.ticks) > 50
    est = [json.loads(m.data) for m in contents.messages if m.topic == "/v1/estimator"]
    assert len(est) == len(run.ticks)
    assert all(isinstance(v, float) and math.isfinite(v) for e in est for v in e["estimate"])


def test_loop_outside_its_certified_amplitude_is_degraded_whatever_the_links() -> None:
    """A gimbal that has fallen (the estimate far beyond the amplitude the sensor sector
    holds for) is DEGRADED with the reason, even with links inside the set."""
    from gcs.model.faultbox import camera_bound_rad

    scenario = load_scenario(SCENARIOS / "device.toml")
    bound = camera_bound_rad(scenario)
    assert bound is not None and abs(bound - 1.5708) < 1e-3

    fallen = StandInController(estimate=(0.0, 0.0, 2.0, 0.0))
    station = VirtualLoop(scenario, fallen).run(4.0).station
    assert station.supervisor.state is State.DEGRADED
    reasons = [e.reason for e in station.events]
    assert any("LOOP: camera angle 2 rad beyond the certified 1.57 rad" in r for r in reasons), (
        reasons
    )

    upright = VirtualLoop(scenario, StandInController()).run(4.0).station
    assert upright.supervisor.state is State.ACTIVE
