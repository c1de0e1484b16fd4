"""A small MAVLink 2 ground station for the pointing tests: one UDP socket to ``gcs run
--out``, pymavlink's ``common`` dialect, every message kept with its receive time."""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mav

CLIENT_IDS = (250, 190)


@dataclass
class GimbalClient:
    port: int
    ids: tuple[int, int] = CLIENT_IDS
    received: list[tuple[float, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = mav.MAVLink(None, srcSystem=self.ids[0], srcComponent=self.ids[1])
        self.parser = mav.MAVLink(None)
        self.parser.robust_parsing = True
        self._last_heartbeat = 0.0

    def send(self, msg: Any) -> None:
        self.sock.sendto(bytes(msg.pack(self.mav)), ("127.0.0.1", self.port))
        self.mav.seq = (self.mav.seq + 1) % 256

    def pump(self, seconds: float) -> list[Any]:
        """Receive for ``seconds`` (a heartbeat each second, as a ground station does)."""
        got: list[Any] = []
        end = time.monotonic() + seconds
        while True:
            now = time.monotonic()
            if now - self._last_heartbeat >= 1.0:
                self._last_heartbeat = now
                self.send(
                    mav.MAVLink_heartbeat_message(
                        mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
                    )
                )
            if now >= end:
                return got
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            for msg in self.parser.parse_buffer(data) or []:
                if isinstance(msg, mav.MAVLink_bad_data):
                    continue
                self.received.append((time.time(), msg))
                got.append(msg)

    def wait_for(self, predicate: Any, timeout_s: float) -> Any:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for msg in self.pump(0.1):
                if predicate(msg):
                    return msg
        seen = sorted({m.get_type() for _, m in self.received})
        raise AssertionError(f"nothing expected came within {timeout_s} s; seen {seen}")

    def ack_for(self, command: int, timeout_s: float = 5.0) -> Any:
        return self.wait_for(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s
        )

    def texts(self) -> list[str]:
        """STATUSTEXTs received, chunks joined."""
        out: list[str] = []
        for _, m in self.received:
            if m.get_type() != "STATUSTEXT":
                continue
            text = m.text if isinstance(m.text, str) else m.text.decode("ascii", "replace")
            if m.chunk_seq > 0 and out:
                out[-1] += text
            else:
                out.append(text)
        return out

    def close(self) -> None:
        self.sock.close()
