"""The ``--out`` endpoints: other ground stations, served by each vehicle's gimbal manager.

:class:`ClientLinks` is the shell of :class:`gcs.station.manager.GimbalManager`: UDP
endpoints named as MAVProxy names them (``udpin:`` listens and serves every peer that has
sent in the last :data:`PEER_TIMEOUT_S`; ``udpout:`` sends to one), a codec per identity
(vehicle ``vN`` is system N to the clients: its manager component 1, its gimbal device
component 154), one timer at the time the managers ask for, and the vehicle's messages
handed on as the station's shell receives them. A client's message goes to the manager of
the system it addresses (target 0: every one); the managers decide everything else.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Hashable, Sequence
from typing import Any

from gcs.shell.udp import Address, ConnectionSpec, UdpEndpoint
from gcs.station.manager import GimbalManager, ManagerConfig, Outgoing
from gcs.station.reference import CameraReference
from gcs.units import NS_PER_S
from gcs.wire import protocol

#: A listening endpoint serves a peer this long after it last sent.
PEER_TIMEOUT_S = 10.0

ClientRef = tuple[int, Address]  #: (endpoint index, peer address)


class ClientLinks:
    """Every ``--out`` endpoint, for every vehicle's manager (see the module docstring)."""

    def __init__(
        self,
        specs: Sequence[ConnectionSpec],
        references: Sequence[CameraReference],
        send_to_vehicle: Sequence[Any],
        now_ns: int,
    ) -> None:
        """``references[i]`` is vehicle ``i``'s; ``send_to_vehicle[i](msg)`` sends a message
        of its manager to that vehicle (through the station's own link and codec)."""
        self.specs = specs
        self.managers = [
            GimbalManager(ManagerConfig(system_id=i + 1), ref, now_ns)
            for i, ref in enumerate(references)
        ]
        self._send_to_vehicle = send_to_vehicle
        self.endpoints = [
            UdpEndpoint(spec, self._receiver(i), learn_peer=False) for i, spec in enumerate(specs)
        ]
        self._rx = protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID)
        self._tx: dict[tuple[int, str], protocol.MavlinkCodec] = {}
        self._peers: list[dict[Address, int]] = [{} for _ in specs]
        self._timer: asyncio.TimerHandle | None = None
        self._stopped = False
        self.not_ours = 0  #: client messages addressed to a system we do not serve

    async def open(self) -> None:
        for endpoint in self.endpoints:
            await endpoint.open()
        self._on_timer()

    def describe(self) -> list[str]:
        return [e.describe() for e in self.endpoints]

    def close(self) -> None:
        self._stopped = True
        if self._timer is not None:
            self._timer.cancel()
        for endpoint in self.endpoints:
            endpoint.close()

    # ------------------------------------------------------------------ in

    def _receiver(self, index: int) -> Any:
        def on_datagram(data: bytes, addr: Address, arrival_s: float) -> None:
            self._on_datagram(index, data, addr, round(arrival_s * NS_PER_S))

        return on_datagram

    def _on_datagram(self, index: int, data: bytes, addr: Address, now_ns: int) -> None:
        self._peers[index][addr] = now_ns
        client: ClientRef = (index, addr)
        for msg in self._rx.parse(data):
            target = protocol.target_of(msg)
            system = 0 if target is None else target[0]
            if system == 0:
                for manager in self.managers:
                    manager.on_message(msg, now_ns, client)
            elif 1 <= system <= len(self.managers):
                self.managers[system - 1].on_message(msg, now_ns, client)
            else:
                self.not_ours += 1
        self._flush()
        self._arm()

    def from_vehicle(self, index: int, msg: Any, now_ns: int) -> None:
        """A message of vehicle ``index``, as its station received it."""
        self.managers[index].from_vehicle(msg, now_ns)
        self._flush()

    # ------------------------------------------------------------------ timer

    def _arm(self) -> None:
        if self._stopped:
            return
        due = min(m.next_timer_ns() for m in self.managers)
        if self._timer is not None:
            self._timer.cancel()
        self._timer = asyncio.get_running_loop().call_at(due / NS_PER_S, self._on_timer)

    def _on_timer(self) -> None:
        self._timer = None
        now = time.monotonic_ns()
        for manager in self.managers:
            if manager.next_timer_ns() <= now:
                manager.handle_timer(now)
        self._flush()
        self._arm()

    # ------------------------------------------------------------------ out

    def _flush(self) -> None:
        now_ns = time.monotonic_ns()
        for i, manager in enumerate(self.managers):
            out, vehicle = manager.drain()
            for msg in vehicle:
                self._send_to_vehicle[i](msg)
            for item in out:
                self._send(i, item, now_ns)

    def _codec(self, vehicle: int, source: str) -> protocol.MavlinkCodec:
        codec = self._tx.get((vehicle, source))
        if codec is None:
            config = self.managers[vehicle].config
            component = config.component_id if source == "manager" else config.device_id
            codec = self._tx[(vehicle, source)] = protocol.MavlinkCodec(config.system_id, component)
        return codec

    def _send(self, vehicle: int, item: Outgoing, now_ns: int) -> None:
        data = self._codec(vehicle, item.source).encode(item.msg)
        for index, address in self._destinations(item.to, now_ns):
            self.endpoints[index].send_to(data, address)

    def _destinations(self, to: Hashable | None, now_ns: int) -> list[ClientRef]:
        if to is not None:
            return [to]  # type: ignore[list-item]  # the ClientRef given to the manager
        out: list[ClientRef] = []
        oldest = now_ns - round(PEER_TIMEOUT_S * NS_PER_S)
        for index, endpoint in enumerate(self.endpoints):
            if endpoint.spec.mode == "udpout" and endpoint.peer is not None:
                out.append((index, endpoint.peer))
                continue
            peers = self._peers[index]
            for address, seen in list(peers.items()):
                if seen < oldest:
                    del peers[address]
                else:
                    out.append((index, address))
        return out
