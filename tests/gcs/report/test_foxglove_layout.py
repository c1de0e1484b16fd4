"""The Foxglove layout shipped for viewing run logs names what the logs hold."""

from __future__ import annotations

import json
import re

from gcs.log.mcaplog import SCHEMAS, TOPIC_SCHEMAS
from tests.helpers import PROJECT_ROOT

ROOT = PROJECT_ROOT


def test_foxglove_layout_paths_exist_in_the_schemas() -> None:
    """Every message path of docs/foxglove-layout.json names a logged topic and field."""
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    truth_fields = {"angle1_rad", "rate1_rad_s", "angle2_rad", "rate2_rad_s", "y"}
    paths = []
    for panel_id, config in layout["configById"].items():
        paths += [p["value"] for p in config.get("paths", [])]
        if "topicPath" in config:
            paths.append(config["topicPath"] + ".at_s")
        assert panel_id in json.dumps(layout["layout"]), panel_id
    assert len(paths) > 15
    for path in paths:
        topic, _, field_path = path.rpartition(".")
        name = re.sub(r"\[\d+\]$", "", field_path)
        if topic == "/truth/state":
            assert name in truth_fields
            continue
        suffix = topic.removeprefix("/v1/")
        schema = SCHEMAS[TOPIC_SCHEMAS[suffix]]
        assert name in schema["properties"], path
