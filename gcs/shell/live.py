"""The run live in Foxglove: the log's topics served over the Foxglove WebSocket protocol.

:class:`LiveServer` serves every record the stations make, on the topics and with the
jsonschemas of the MCAP log (so ``docs/foxglove-layout.json`` plots the run while it
happens), through the ``foxglove-sdk`` package (the optional ``live`` extra: its server
runs in native threads, and speaks the protocol's subprotocol ``foxglove.websocket.v1``:
advertise, subscribe, message data). Like :class:`gcs.log.writer.McapLog` it never blocks
the loop: :meth:`LiveServer.write` puts the record on a bounded queue (a full queue drops
and counts), and a thread of its own encodes the JSON and hands it to the server.
"""

from __future__ import annotations

import contextlib
import json
import queue
import threading
from dataclasses import dataclass
from typing import Any, Protocol

from gcs.errors import UsageError
from gcs.log.record import LogRecord, encode, json_schema

#: Records waiting for the live server at most (about 10 s of one vehicle at 100 Hz).
QUEUE_CAPACITY = 20_000
EXTRA_HINT = "pip install 'gimbal-ftc[live]'"


class RecordSink(Protocol):
    """Where the stations' records go: the MCAP log, the live server, or both."""

    def write(self, topic: str, log_time_ns: int, record: LogRecord) -> bool: ...


class Tee:
    """Every record to each sink."""

    def __init__(self, *sinks: RecordSink) -> None:
        self.sinks = sinks

    def write(self, topic: str, log_time_ns: int, record: LogRecord) -> bool:
        ok = True
        for sink in self.sinks:
            ok = sink.write(topic, log_time_ns, record) and ok
        return ok


@dataclass(frozen=True)
class LiveAddress:
    host: str
    port: int

    @classmethod
    def parse(cls, text: str, option: str = "--foxglove") -> LiveAddress:
        """``[HOST:]PORT`` (port 0: the system chooses; the host by default 127.0.0.1)."""
        host, _, port_text = text.rpartition(":")
        try:
            port = int(port_text)
        except ValueError:
            raise UsageError(f"{option}: expected [HOST:]PORT, got {text!r}") from None
        if not 0 <= port <= 65535:
            raise UsageError(f"{option}: port {port} out of range")
        return cls(host or "127.0.0.1", port)


_STOP = object()


class LiveServer:
    """A Foxglove WebSocket server for the records of a run (module docstring)."""

    def __init__(self, address: LiveAddress, capacity: int = QUEUE_CAPACITY) -> None:
        self.address = address
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=capacity)
        self._thread: threading.Thread | None = None
        self._server: Any = None
        self._context: Any = None
        self._channels: dict[str, Any] = {}
        self.written = 0
        self.dropped = 0
        self.error: BaseException | None = None

    def start(self) -> None:
        """Bind the server (a UsageError naming the extra when foxglove-sdk is missing, or
        naming the address when it cannot bind) and start the thread."""
        try:
            import foxglove
        except ImportError:
            raise UsageError(f"--foxglove: needs the foxglove-sdk package ({EXTRA_HINT})") from None
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name="gimbal-ftc",
                host=self.address.host,
                port=self.address.port,
                context=self._context,
            )
        except Exception as exc:
            raise UsageError(
                f"--foxglove: cannot serve on {self.address.host}:{self.address.port}: {exc}"
            ) from None
        self._thread = threading.Thread(target=self._run, name="gcs-live", daemon=True)
        self._thread.start()

    @property
    def host(self) -> str:
        return self.address.host

    @property
    def port(self) -> int:
        """The port bound (the one the system chose for port 0)."""
        return int(self._server.port) if self._server is not None else self.address.port

    def write(self, topic: str, log_time_ns: int, record: LogRecord) -> bool:
        """Queue a record for the live view; never blocks (False: queue full, dropped)."""
        try:
            self._queue.put_nowait((topic, log_time_ns, record))
        except queue.Full:
            self.dropped += 1
            return False
        return True

    def stop(self, timeout_s: float = 5.0) -> None:
        if self._thread is not None:
            with contextlib.suppress(queue.Full):
                self._queue.put(_STOP, timeout=timeout_s)
            self._thread.join(timeout_s)
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    def _run(self) -> None:
        import foxglove

        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            topic, log_time_ns, record = item
            try:
                channel = self._channels.get(topic)
                if channel is None:
                    schema = foxglove.Schema(
                        name=record.SCHEMA,
                        encoding="jsonschema",
                        data=json.dumps(json_schema(type(record))).encode(),
                    )
                    channel = self._channels[topic] = foxglove.Channel(
                        topic, schema=schema, message_encoding="json", context=self._context
                    )
                channel.log(encode(record), log_time=log_time_ns)
                self.written += 1
            except Exception as exc:  # the live view must never take the run down
                self.error = exc
                self.dropped += 1
