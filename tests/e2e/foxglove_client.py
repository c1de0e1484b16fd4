"""A Foxglove WebSocket protocol client, as the Foxglove app speaks it: offer the
protocol's subprotocols (``foxglove.websocket.v1``, and ``foxglove.sdk.v1``, its name in
foxglove-sdk 0.30, whose server refuses a client offering only the first), read the
server's advertisements, subscribe to topics, decode the binary message-data frames
(opcode 1, subscription id, log time, payload)."""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.sync.client import ClientConnection, connect

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")


@dataclass
class FoxgloveClient:
    url: str
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)  #: topic -> channel
    #: topic -> (log time ns, decoded JSON) of every message received
    messages: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)
    server_info: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        offered: list[Any] = list(SUBPROTOCOLS)
        self.ws: ClientConnection = connect(self.url, subprotocols=offered, open_timeout=10)
        self._topic_of: dict[int, str] = {}
        self._next_id = 1

    @property
    def subprotocol(self) -> str | None:
        return self.ws.subprotocol

    def _take(self, frame: str | bytes) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == "serverInfo":
                self.server_info = msg
            elif msg.get("op") == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["topic"]] = ch
            return
        if frame and frame[0] == MESSAGE_DATA:
            _, sub_id, log_time = _HEADER.unpack_from(frame)
            topic = self._topic_of.get(sub_id)
            if topic is not None:
                payload = json.loads(frame[_HEADER.size :])
                self.messages.setdefault(topic, []).append((log_time, payload))

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                self._take(self.ws.recv(timeout=left))
            except TimeoutError:
                return

    def wait_for_topics(self, topics: list[str], timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not all(t in self.channels for t in topics):
            self.pump(0.2)
        missing = [t for t in topics if t not in self.channels]
        assert not missing, f"not advertised: {missing}; advertised: {sorted(self.channels)}"

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for topic in topics:
            sub_id = self._next_id
            self._next_id += 1
            self._topic_of[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def close(self) -> None:
        self.ws.close()
