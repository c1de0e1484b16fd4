"""``gcs run --foxglove``: a Foxglove WebSocket client (the protocol's subprotocol,
advertise, subscribe, message data) gets the sensor, link and supervisor topics while the
loop runs, with the log's schemas, and the loop keeps its pace."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from tests.e2e.test_pointing_e2e import _finished, _records, device_gains, pointing_loop

pytestmark = [
    pytest.mark.e2e,
    pytest.mark.timeout(300),
    pytest.mark.skipif(
        importlib.util.find_spec("foxglove") is None
        or importlib.util.find_spec("websockets") is None,
        reason="needs foxglove-sdk and websockets (pip install -e '.[dev]')",
    ),
]

__all__ = ["device_gains"]  # the fixture, shared with the pointing tests

TOPICS = ["/v1/sensor", "/v1/link/sc", "/v1/link/ca", "/v1/supervisor/state", "/v1/reference"]


def test_foxglove_client_gets_the_topics_live(tmp_path: Path, device_gains: Path) -> None:
    from tests.e2e.foxglove_client import SUBPROTOCOLS, FoxgloveClient

    with pointing_loop(tmp_path, device_gains, ("--foxglove", "127.0.0.1:0")) as loop:
        url = loop.gcs.wait_for_line(r"^gcs run: foxglove=(\S+)").group(1)
        client = FoxgloveClient(url)
        try:
            assert client.subprotocol in SUBPROTOCOLS
            client.wait_for_topics(TOPICS, timeout_s=20)
            client.subscribe(TOPICS)
            client.pump(3.0)
        finally:
            client.close()
    _finished(loop)
    assert client.server_info is not None and client.server_info["name"] == "gimbal-ftc"
    for topic in TOPICS:
        channel = client.channels[topic]
        assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
        assert json.loads(channel["schema"])["type"] == "object"
    got = {t: client.messages.get(t, []) for t in TOPICS}
    # 3 s live: the sensor at 100 Hz (less the S/C losses), the links at 10 Hz
    assert len(got["/v1/sensor"]) > 150, {t: len(m) for t, m in got.items()}
    assert len(got["/v1/link/sc"]) >= 20 and len(got["/v1/link/ca"]) >= 20
    assert got["/v1/supervisor/state"], "the state is logged once a second"
    assert {"stamp", "delay_samples", "kind"} <= set(got["/v1/sensor"][0][1])
    assert {"loss_rate", "inside_certified_set"} <= set(got["/v1/link/sc"][0][1])
    assert got["/v1/supervisor/state"][-1][1]["state"] == "ACTIVE"
    # what came live is what the log holds, at the log's times
    logged = {t: d for t, d in _records(loop.gcs_log, "/v1/link/sc")}
    for log_time, data in got["/v1/link/sc"]:
        assert logged[log_time] == data
