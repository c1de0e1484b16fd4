"""The ground station's record types: the topic table, and the link statistics written once
for the screen and the log."""

from __future__ import annotations

import dataclasses
import re
from typing import get_args, get_type_hints

import gcs.station.records as records_module
from gcs.log.stats import LogStatsRecord
from gcs.model.scenario import load_scenario
from gcs.station.linkstats import LinkDesign, LinkStats, PacketKind
from gcs.station.records import (
    STATION_TOPICS,
    CodecRecord,
    LinkStatsRecord,
    SensorKind,
    SupervisorStateRecord,
    record_type_of,
)
from gcs.station.snapshot import LinkFigures, LinkSnapshot
from gcs.station.supervisor import State
from tests.helpers import PROJECT_ROOT


def test_record_type_of_a_topic() -> None:
    assert record_type_of("/v1/link/sc") is LinkStatsRecord
    assert record_type_of("/v1/link/ca") is LinkStatsRecord
    assert record_type_of("/v12/codec") is CodecRecord
    assert record_type_of("/log/stats") is LogStatsRecord
    for other in ("/truth/state", "/link/sc/decision", "v1/codec", "/v1", "/v1/", "/v1/nope", ""):
        assert record_type_of(other) is None, other


def test_the_module_lists_every_topic_with_its_record() -> None:
    """The topic table of the module's docstring is the table the code uses."""
    doc = records_module.__doc__ or ""
    listed = dict(re.findall(r"^``/V/(\S+)``\s+(\w+)", doc, flags=re.MULTILINE))
    assert listed == {topic: cls.__name__ for topic, cls in STATION_TOPICS.items()}
    assert re.search(r"^``/log/stats``\s+LogStatsRecord", doc, flags=re.MULTILINE)
    for cls in set(STATION_TOPICS.values()):
        assert f"({cls.SCHEMA})" in doc, cls


def test_literal_fields_hold_the_values_of_their_enums() -> None:
    assert set(get_args(SensorKind)) == {k.value for k in PacketKind} | {"presync"}
    states = get_type_hints(SupervisorStateRecord)["state"]
    assert set(get_args(states)) == {s.value for s in State}


def test_link_statistics_are_written_once_for_screen_and_log() -> None:
    scenario = load_scenario(PROJECT_ROOT / "scenarios" / "paper.toml")
    stats = LinkStats(LinkDesign.from_config(scenario.sc, 0.05))
    for stamp in range(400):
        if stamp % 4:  # every fourth lost
            stats.on_packet(stamp, stamp % 3)
    stats.on_packet(10, 0)  # a duplicate
    snapshot = stats.snapshot()
    record = LinkStatsRecord.of(snapshot, tick_sample=401)
    shared = [f.name for f in dataclasses.fields(LinkFigures)]
    assert {f.name for f in dataclasses.fields(LinkStatsRecord)} - set(shared) == {
        "link", "tick_sample", "loss_ci_low", "loss_ci_high"
    }  # fmt: skip
    assert {f.name for f in dataclasses.fields(LinkSnapshot)} - set(shared) == {
        "name", "dt_ms", "loss_ci", "transition_matrix", "designed_matrix", "loss_margin"
    }  # fmt: skip
    for name in shared:
        assert record[name] == getattr(snapshot, name), name
    assert snapshot.loss_ci is not None and snapshot.duplicates == 1
    assert (record.link, record.tick_sample) == ("sc", 401)
    assert (record.loss_ci_low, record.loss_ci_high) == snapshot.loss_ci
    empty = LinkStatsRecord.of(LinkStats(LinkDesign.from_config(scenario.ca, 0.05)).snapshot(), 0)
    assert empty.link == "ca" and empty.loss_ci_low is None and empty.loss_ci_high is None
