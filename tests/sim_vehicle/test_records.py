"""The vehicle's and the emulator's record types: built from the cores' outputs, the topic
tables, and the module's listing of them."""

from __future__ import annotations

import re

import numpy as np

import sim_vehicle.records as records_module
from gcs.log.stats import LogStatsRecord
from gcs.model.scenario import load_scenario
from gcs.wire import protocol
from sim_vehicle.emulator import EmulatorCore
from sim_vehicle.records import (
    LINK_TOPICS,
    VEHICLE_TOPICS,
    DecisionRecord,
    DirectionStatsRecord,
    TruthAppliedRecord,
    TruthStateRecord,
    record_type_of,
)
from sim_vehicle.vehicle import ClockJump, VehicleCore
from tests.helpers import PROJECT_ROOT

PAPER = PROJECT_ROOT / "scenarios" / "paper.toml"


def test_truth_records_carry_the_true_time_and_the_clock_as_sent() -> None:
    scenario = load_scenario(PAPER)
    core = VehicleCore(scenario, clock_jumps=(ClockJump(0.05, 100),))
    outs = [core.tick(k) for k in range(8)]
    for k, out in enumerate(outs):
        state = TruthStateRecord.of(out.truth, scenario.dt_s)
        applied = TruthAppliedRecord.of(out.truth, scenario.dt_s)
        clock = k + (100 if k >= 5 else 0)  # the clock stepped by 100 samples at 0.05 s
        assert (state.sample, state.time_s) == (k, out.truth.time_s)
        assert state.time_boot_ms == clock * 10 and applied.time_usec == clock * 10_000
        assert (state.angle1_rad, state.rate1_rad_s, state.angle2_rad, state.rate2_rad_s) == (
            out.truth.x[:4]
        )
        assert state.y == out.truth.y and applied.u == out.truth.u
        assert applied.mode == "safe" and applied.stamp is None and applied.stamp_usec is None
        assert applied.torque == out.truth.torque
        assert applied.failure_flags == out.truth.failure_flags
    assert [out.clock_jump for out in outs] == [0, 0, 0, 0, 0, 100, 0, 0]


def test_a_decision_names_what_the_datagram_held() -> None:
    scenario = load_scenario(PAPER)
    core = EmulatorCore(scenario.sc, scenario.ca, seed=1)
    codec = protocol.MavlinkCodec(protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)
    status = protocol.build_status(7, scenario.dt_s, np.zeros(4), "full", 0)
    fate = core.offer("sc", codec.encode(status), 0.5)
    record = DecisionRecord.of(fate, received_time_ns=123, clock_origin_s=1000.0)
    assert (record.index, record.direction, record.received_time_ns) == (0, "sc", 123)
    assert record.received_s == 0.5 and record.received_monotonic_s == 1000.5
    assert record.delay_ms == fate.delay_s * 1e3 and record.mode == fate.mode
    assert (record.msg_id, record.msg_ids) == (
        protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS,
        (protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS,),
    )
    assert record.msg_type == "GIMBAL_DEVICE_ATTITUDE_STATUS"
    assert (record.stamp, record.stamps, record.seq, record.seqs) == (70, (70,), 0, (0,))
    garbage = DecisionRecord.of(core.offer("ca", b"\x00junk", 0.6), 0)
    assert garbage.msg_id is None and garbage.msg_type is None and garbage.stamp is None
    assert garbage.msg_ids == garbage.seqs == garbage.stamps == ()
    counts = DirectionStatsRecord.of(core.stats["ca"])
    assert (counts.offered, counts.unparsed) == (1, 1)


def test_topic_tables() -> None:
    assert record_type_of("/truth/state") is TruthStateRecord
    assert record_type_of("/link/ca/decision") is DecisionRecord
    assert record_type_of("/log/stats") is LogStatsRecord
    assert record_type_of("/v1/sensor") is None and record_type_of("/truth") is None
    assert not set(VEHICLE_TOPICS) & set(LINK_TOPICS)


def test_the_module_lists_every_topic_with_its_record() -> None:
    doc = records_module.__doc__ or ""
    listed = dict(re.findall(r"^``(/\S+)``\s+(\w+Record)", doc, flags=re.MULTILINE))
    tables = {**VEHICLE_TOPICS, **LINK_TOPICS}
    assert listed == {topic: cls.__name__ for topic, cls in tables.items()}
    for cls in set(tables.values()):
        assert f"({cls.SCHEMA})" in doc, cls
