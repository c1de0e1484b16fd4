"""The gimbal manager other ground stations talk to (sans-IO, MAVLink gimbal protocol v2).

One :class:`GimbalManager` per vehicle. To the clients on ``gcs run --out`` it is the
vehicle's gimbal manager: component ``MANAGER_COMPONENT_ID`` of the vehicle's system as the
clients see it, managing the gimbal device (component 154, whose messages the shell
forwards). It takes the clients' messages with their receive time
(:meth:`GimbalManager.on_message`) and the vehicle's (:meth:`GimbalManager.from_vehicle`),
and says when it next needs the time (:meth:`GimbalManager.next_timer_ns`,
:meth:`GimbalManager.handle_timer`); :meth:`GimbalManager.drain` gives what to send to the
clients and the one thing it asks of the vehicle (its GIMBAL_DEVICE_INFORMATION).

Pointing goes to the station's :class:`gcs.station.reference.CameraReference`, which shapes
it and refuses what lies outside the certified range. Who may point (the spec's primary and
secondary control): anyone while the scenario's script drives, else the component in
control, or the secondary; MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE hands control over, except
from the station's own operator (the keys), who keeps it until handing it back to the
script. A client's vehicle-side messages (commands for the device, torques, its own
setpoints) are never passed on: only the station commands the device.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import Any, Literal

from pymavlink.dialects.v20 import common as mavlink2

from gcs.station.reference import CameraReference, PointingDecision, ReferenceSource
from gcs.units import NS_PER_S
from gcs.wire import gimbal, protocol

#: The manager's component in the vehicle's system: the autopilot's id, because ground
#: stations look for a vehicle there (this gimbal has no autopilot; the station manages it).
MANAGER_COMPONENT_ID = mavlink2.MAV_COMP_ID_AUTOPILOT1
#: A roll or yaw within this of 0 asks nothing this gimbal cannot do (ground stations send
#: 0 for the axes they do not move).
LEVEL_TOLERANCE_RAD = math.radians(0.5)
#: Fastest stream a client may ask for with SET_MESSAGE_INTERVAL.
MIN_INTERVAL_S = 0.02

Result = int  #: MAV_RESULT
Source = Literal["manager", "device"]
NO_ONE = (0, 0)


@dataclass(frozen=True)
class ManagerConfig:
    system_id: int  #: the vehicle's system, as the clients see it
    component_id: int = MANAGER_COMPONENT_ID
    device_id: int = protocol.VEHICLE_COMPONENT_ID  #: the gimbal device's component
    heartbeat_interval_s: float = 1.0
    status_interval_s: float = 0.2  #: GIMBAL_MANAGER_STATUS ("a low regular rate, e.g. 5 Hz")
    attitude_interval_s: float = 0.1  #: the device's attitude, forwarded at 10 Hz
    info_retry_s: float = 1.0  #: ask the vehicle for its GIMBAL_DEVICE_INFORMATION again
    #: A rate request lasts this long without being repeated (clients repeat them: MAVProxy
    #: once a second), so that a client that went away does not keep the camera turning.
    rate_timeout_s: float = 2.5


@dataclass(frozen=True)
class Outgoing:
    """A message for the clients: from the manager or (forwarded) from the device, to one
    client (its reference as given to :meth:`GimbalManager.on_message`) or to all."""

    msg: Any
    source: Source
    to: Hashable | None = None


@dataclass
class ManagerCounters:
    received: int = 0
    pointing: int = 0  #: pointing requests taken (any outcome)
    refused: int = 0  #: requests refused (DENIED, or a stream's setpoint ignored)
    vehicle_side: int = 0  #: vehicle-side messages from clients, dropped
    unsupported: int = 0
    forwarded: int = 0


@dataclass
class _Client:
    ids: tuple[int, int]
    seen_ns: int
    warned: set[str] = field(default_factory=set)  #: stream warnings already sent


class GimbalManager:
    """One vehicle's gimbal manager for the ``--out`` clients (module docstring)."""

    def __init__(self, config: ManagerConfig, reference: CameraReference, now_ns: int = 0) -> None:
        self.config = config
        self.reference = reference
        self.counters = ManagerCounters()
        self._start_ns = now_ns
        self._outbox: list[Outgoing] = []
        self._to_vehicle: list[Any] = []
        self._clients: dict[Hashable, _Client] = {}
        self._claimed: tuple[int, int] | None = None  #: primary by CONFIGURE, not yet pointed
        self.secondary: tuple[int, int] = NO_ONE
        self._flags = 0  #: of the last accepted request
        self._rate_deadline_ns: int | None = None
        self._text_id = 0
        self.device_information: Any = None
        self._newest_attitude: Any = None
        self._attitude_interval_s: float | None = config.attitude_interval_s
        self._status_interval_s: float | None = config.status_interval_s
        self._next_heartbeat_ns = now_ns
        self._next_status_ns = now_ns
        self._next_attitude_ns = now_ns
        self._next_info_request_ns = now_ns
        self._announced = False

    # ------------------------------------------------------------------ who is in control

    @property
    def operator_ids(self) -> tuple[int, int]:
        """Primary control while the station's operator points with the keys: the manager
        itself (not the station's ids towards the vehicle, 255/190, which are also a common
        ground station's own: it would think it had control)."""
        return self.config.system_id, self.config.component_id

    @property
    def primary(self) -> tuple[int, int]:
        """Who has primary control: the client pointing, the station while its keys point,
        a client that claimed it, else no one (the script drives)."""
        src = self.reference.source
        if src.kind == "mavlink" and src.system is not None and src.component is not None:
            return src.system, src.component
        if src.kind == "key":
            return self.operator_ids
        return self._claimed or NO_ONE

    def _may_point(self, ids: tuple[int, int]) -> bool:
        primary = self.primary
        return primary in (NO_ONE, ids) or ids == self.secondary

    # ------------------------------------------------------------------ timer

    def next_timer_ns(self) -> int:
        due = [self._next_heartbeat_ns, self._next_status_ns]
        if self.device_information is None:
            due.append(self._next_info_request_ns)
        if self._rate_deadline_ns is not None:
            due.append(self._rate_deadline_ns)
        return min(due)

    def handle_timer(self, now_ns: int) -> None:
        cfg = self.config
        if not self._announced:
            self._announced = True
            self._send(self._information(now_ns))
        if now_ns >= self._next_heartbeat_ns:
            self._send(gimbal.build_heartbeat())
            self._next_heartbeat_ns = now_ns + _ns(cfg.heartbeat_interval_s)
        if now_ns >= self._next_status_ns:
            if self._status_interval_s is not None:
                self._send(self._status(now_ns))
            self._next_status_ns = now_ns + _ns(self._status_interval_s or cfg.status_interval_s)
        if self.device_information is None and now_ns >= self._next_info_request_ns:
            target = (protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)
            self._to_vehicle.append(
                gimbal.build_request_message(protocol.MSG_ID_GIMBAL_DEVICE_INFORMATION, target)
            )
            self._next_info_request_ns = now_ns + _ns(cfg.info_retry_s)
        if self._rate_deadline_ns is not None and now_ns >= self._rate_deadline_ns:
            self._rate_deadline_ns = None
            src = self.reference.source
            if src.kind == "mavlink" and self.reference.rate_rad_s != 0.0:
                self.reference.move(0.0, src, "rate not repeated", now_ns)

    def drain(self) -> tuple[list[Outgoing], list[Any]]:
        """What to send: to the clients, and to the vehicle."""
        out, vehicle = self._outbox, self._to_vehicle
        self._outbox, self._to_vehicle = [], []
        return out, vehicle

    # ------------------------------------------------------------------ the vehicle

    def from_vehicle(self, msg: Any, now_ns: int) -> None:
        """A message from the vehicle: its HEARTBEAT and GIMBAL_DEVICE_INFORMATION go to
        every client, its attitude at the clients' rate; nothing else."""
        mid = msg.get_msgId()
        if mid == protocol.MSG_ID_HEARTBEAT:
            self._forward(msg)
        elif mid == protocol.MSG_ID_GIMBAL_DEVICE_INFORMATION:
            self.device_information = msg
            self._forward(msg)
        elif mid == protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS:
            self._newest_attitude = msg
            interval = self._attitude_interval_s
            if interval is not None and now_ns >= self._next_attitude_ns:
                self._forward(msg)
                self._next_attitude_ns = max(self._next_attitude_ns + _ns(interval), now_ns)
                if self._next_attitude_ns <= now_ns:
                    self._next_attitude_ns = now_ns + _ns(interval)

    def _forward(self, msg: Any, to: Hashable | None = None) -> None:
        self.counters.forwarded += 1
        self._outbox.append(Outgoing(msg, "device", to))

    # ------------------------------------------------------------------ the clients

    def on_message(self, msg: Any, now_ns: int, client: Hashable) -> None:
        """One message from a client (``client``: where it came from, to answer there),
        already addressed to this vehicle's system or to all."""
        self.counters.received += 1
        ids = (msg.get_srcSystem(), msg.get_srcComponent())
        known = self._clients.get(client)
        if known is None or known.ids != ids:
            known = self._clients[client] = _Client(ids, now_ns)
            self._send(self._information(now_ns), client)
        known.seen_ns = now_ns
        target = protocol.target_of(msg)
        component = None if target is None else target[1]
        mid = msg.get_msgId()
        if mid == protocol.MSG_ID_HEARTBEAT:
            return
        if component not in (None, 0, self.config.component_id, self.config.device_id):
            return  # another component of this system: nothing of ours
        cmd = gimbal.parse_command(msg)
        if component == self.config.device_id and not (
            cmd is not None and cmd.command == gimbal.CMD_REQUEST_MESSAGE
        ):
            self._vehicle_side(msg, cmd, ids, client)
            return
        if cmd is not None:
            self._on_command(cmd, ids, client, now_ns)
            return
        request = gimbal.parse_pointing(msg)
        if request is not None:
            self._on_pointing(request, ids, client, now_ns)
        elif mid in _VEHICLE_SIDE:
            self._vehicle_side(msg, None, ids, client)

    def _vehicle_side(
        self, msg: Any, cmd: gimbal.Command | None, ids: tuple[int, int], client: Hashable
    ) -> None:
        """Dropped; a command is DENIED and a setpoint or torque said why (once per kind:
        other traffic for the device, such as a ground station's parameter requests, is
        dropped without a word)."""
        self.counters.vehicle_side += 1
        name = msg.get_type() if cmd is None else cmd.name
        if cmd is not None:
            self._ack(cmd.command, mavlink2.MAV_RESULT_DENIED, ids, client, source="device")
        elif msg.get_msgId() not in _VEHICLE_SIDE:
            return
        reason = f"{name} refused: only the station commands the gimbal device"
        self._warn(client, f"vehicle-side {name}", reason)

    def _on_command(
        self, cmd: gimbal.Command, ids: tuple[int, int], client: Hashable, now_ns: int
    ) -> None:
        request = gimbal.pointing_of_command(cmd)
        if request is not None:
            self._on_pointing(request, ids, client, now_ns)
            return
        configure = gimbal.configure_of_command(cmd)
        if configure is not None:
            self._on_configure(cmd, configure, ids, client, now_ns)
        elif cmd.command == gimbal.CMD_REQUEST_MESSAGE:
            self._on_request_message(cmd, ids, client, now_ns)
        elif cmd.command == gimbal.CMD_SET_MESSAGE_INTERVAL:
            self._on_interval(cmd, ids, client)
        else:
            self.counters.unsupported += 1
            self._ack(cmd.command, mavlink2.MAV_RESULT_UNSUPPORTED, ids, client)

    # ------------------------------------------------------------------ pointing

    def _on_pointing(
        self, req: gimbal.PointingRequest, ids: tuple[int, int], client: Hashable, now_ns: int
    ) -> None:
        self.counters.pointing += 1
        source = ReferenceSource("mavlink", *ids)
        refusal = self._refusal(req, ids)
        if refusal is not None:
            reason, param = refusal
            self._refuse(req, ids, client, reason, param, now_ns)
            return
        ignored = self._ignored_axes(req)
        if ignored and req.command is not None:
            axis, param = ignored[0]
            reason = f"{axis} is not an axis of this gimbal's remote loop (only pitch is)"
            self._refuse(req, ids, client, reason, param, now_ns)
            return
        if ignored:
            names = ", ".join(axis for axis, _ in ignored)
            self._warn(client, f"{req.via} {names}", f"{names} ignored: only pitch is tracked")
        decision = self._apply(req, source, now_ns)
        if decision is None:  # nothing asked of the pitch: nothing to do
            self._ack_request(req, mavlink2.MAV_RESULT_ACCEPTED, ids, client)
            return
        if decision.outcome == "refused":
            param = _param(req, "pitch")
            self._refuse(req, ids, client, decision.reason, param, now_ns, decided=True)
            return
        self._flags = req.flags
        self._claimed = None
        if decision.request == "rate" and decision.rate_rad_s:
            self._rate_deadline_ns = now_ns + _ns(self.config.rate_timeout_s)
        self._ack_request(req, mavlink2.MAV_RESULT_ACCEPTED, ids, client)
        if decision.outcome == "clamped":
            self._text(mavlink2.MAV_SEVERITY_WARNING, f"gimbal: {decision.describe()}", client)

    def _refusal(self, req: gimbal.PointingRequest, ids: tuple[int, int]) -> tuple[str, int] | None:
        """Why the request cannot be taken at all (and the parameter to blame), if so."""
        if req.device_id not in (0, self.config.device_id):
            return f"no gimbal device {req.device_id} here (device {self.config.device_id})", 7
        if not self._may_point(ids):
            holder = self.primary
            who = "the station's operator" if holder == self.operator_ids else "another"
            return (
                f"{who} ({holder[0]}/{holder[1]}) has control; "
                "DO_GIMBAL_MANAGER_CONFIGURE to take it",
                0,
            )
        if req.flags & mavlink2.GIMBAL_MANAGER_FLAGS_RETRACT or (
            req.mount_mode == mavlink2.MAV_MOUNT_MODE_RETRACT
        ):
            return "retract is not offered: the remote loop keeps the camera stabilised", 5
        if req.mount_mode not in (
            None,
            mavlink2.MAV_MOUNT_MODE_MAVLINK_TARGETING,
            mavlink2.MAV_MOUNT_MODE_NEUTRAL,
        ):
            return f"mount mode {req.mount_mode} is not offered (angles only)", 7
        return None

    def _ignored_axes(self, req: gimbal.PointingRequest) -> list[tuple[str, int]]:
        """Roll and yaw asked for (beyond level): not axes of the remote loop."""
        out = []
        for axis in ("roll", "yaw", "roll_rate", "yaw_rate"):
            value = getattr(req, f"{axis}_rad" if not axis.endswith("rate") else f"{axis}_rad_s")
            if value is not None and abs(value) > LEVEL_TOLERANCE_RAD:
                out.append((axis.replace("_", " "), _param(req, axis)))
        return out

    def _apply(
        self, req: gimbal.PointingRequest, source: ReferenceSource, now_ns: int
    ) -> PointingDecision | None:
        ref = self.reference
        neutral = bool(req.flags & mavlink2.GIMBAL_MANAGER_FLAGS_NEUTRAL) or (
            req.mount_mode == mavlink2.MAV_MOUNT_MODE_NEUTRAL
        )
        if neutral:
            return ref.point(0.0, source, req.via, now_ns)
        if req.pitch_rad is not None:
            return ref.point(req.pitch_rad, source, req.via, now_ns)
        if req.pitch_rate_rad_s is not None:
            if req.pitch_rate_rad_s == 0.0 and ref.source != source:
                return None  # a stop from someone not moving it
            return ref.move(req.pitch_rate_rad_s, source, req.via, now_ns)
        return None

    def _refuse(
        self,
        req: gimbal.PointingRequest,
        ids: tuple[int, int],
        client: Hashable,
        reason: str,
        param: int,
        now_ns: int,
        decided: bool = False,
    ) -> None:
        """DENIED for a command (``result_param2`` the parameter), a STATUSTEXT either way."""
        self.counters.refused += 1
        if not decided:  # the reference logged its own refusal; this one is the manager's
            source = ReferenceSource("mavlink", *ids)
            self.reference.refused(
                source, req.via, req.pitch_rad, req.pitch_rate_rad_s, reason, now_ns
            )
        self._ack_request(req, mavlink2.MAV_RESULT_DENIED, ids, client, param)
        self._text(mavlink2.MAV_SEVERITY_WARNING, f"gimbal: refused: {reason}", client)

    def _on_configure(
        self,
        cmd: gimbal.Command,
        conf: gimbal.Configure,
        ids: tuple[int, int],
        client: Hashable,
        now_ns: int,
    ) -> None:
        holder = self.primary
        if conf.device_id not in (0, self.config.device_id):
            self._ack(cmd.command, mavlink2.MAV_RESULT_DENIED, ids, client, 7)
            return
        if holder == self.operator_ids:
            self._ack(cmd.command, mavlink2.MAV_RESULT_DENIED, ids, client)
            self._text(
                mavlink2.MAV_SEVERITY_WARNING,
                "gimbal: the station's operator has control (key r hands it back)",
                client,
            )
            return
        primary = _who(conf.primary, ids, holder)
        self.secondary = _who(conf.secondary, ids, self.secondary)
        if primary != holder:
            src = self.reference.source
            if src.kind == "mavlink":  # the client pointing hands over: the script waits
                self.reference.release(ReferenceSource("mavlink", *ids), cmd.name, now_ns)
            self._claimed = None if primary == NO_ONE else primary
        self._ack(cmd.command, mavlink2.MAV_RESULT_ACCEPTED, ids, client)
        self._send(self._status(now_ns))

    # ------------------------------------------------------------------ messages on request

    def _on_request_message(
        self, cmd: gimbal.Command, ids: tuple[int, int], client: Hashable, now_ns: int
    ) -> None:
        wanted = round(cmd.params[0]) if math.isfinite(cmd.params[0]) else -1
        for_device = cmd.target[1] == self.config.device_id
        answer: Any = None
        source: Source = "manager"
        if wanted == gimbal.MSG_ID_GIMBAL_MANAGER_INFORMATION and not for_device:
            answer = self._information(now_ns)
        elif wanted == gimbal.MSG_ID_GIMBAL_MANAGER_STATUS and not for_device:
            answer = self._status(now_ns)
        elif wanted == protocol.MSG_ID_HEARTBEAT and not for_device:
            answer = gimbal.build_heartbeat()
        elif wanted == protocol.MSG_ID_GIMBAL_DEVICE_INFORMATION:
            answer, source = self.device_information, "device"
        elif wanted == protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS:
            answer, source = self._newest_attitude, "device"
        ack_from: Source = "device" if for_device else "manager"
        if answer is None:
            known = wanted in (
                protocol.MSG_ID_GIMBAL_DEVICE_INFORMATION,
                protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS,
            )
            result = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED if known else (
                mavlink2.MAV_RESULT_UNSUPPORTED
            )  # fmt: skip
            self._ack(cmd.command, result, ids, client, source=ack_from)
            return
        self._outbox.append(Outgoing(answer, source, client))
        self._ack(cmd.command, mavlink2.MAV_RESULT_ACCEPTED, ids, client, source=ack_from)

    def _on_interval(self, cmd: gimbal.Command, ids: tuple[int, int], client: Hashable) -> None:
        wanted = round(cmd.params[0]) if math.isfinite(cmd.params[0]) else -1
        interval_us = cmd.params[1]
        if wanted not in (
            gimbal.MSG_ID_GIMBAL_MANAGER_STATUS,
            protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS,
        ) or not math.isfinite(interval_us):
            self.counters.unsupported += 1
            self._ack(cmd.command, mavlink2.MAV_RESULT_UNSUPPORTED, ids, client)
            return
        default = (
            self.config.status_interval_s
            if wanted == gimbal.MSG_ID_GIMBAL_MANAGER_STATUS
            else self.config.attitude_interval_s
        )
        interval: float | None
        if interval_us < 0:
            interval = None
        elif interval_us == 0:
            interval = default
        else:
            interval = max(MIN_INTERVAL_S, interval_us / 1e6)
        if wanted == gimbal.MSG_ID_GIMBAL_MANAGER_STATUS:
            self._status_interval_s = interval
        else:
            self._attitude_interval_s = interval
        self._ack(cmd.command, mavlink2.MAV_RESULT_ACCEPTED, ids, client)

    # ------------------------------------------------------------------ building

    def _boot_ms(self, now_ns: int) -> int:
        return max(0, (now_ns - self._start_ns) // 1_000_000)

    def _information(self, now_ns: int) -> Any:
        return gimbal.build_information(
            self._boot_ms(now_ns), self.config.device_id, self.reference.limits.range_rad
        )

    def _status(self, now_ns: int) -> Any:
        return gimbal.build_status(
            self._boot_ms(now_ns), self._flags, self.config.device_id, self.primary, self.secondary
        )

    def _send(self, msg: Any, to: Hashable | None = None) -> None:
        self._outbox.append(Outgoing(msg, "manager", to))

    def _ack(
        self,
        command: int,
        result: Result,
        ids: tuple[int, int],
        client: Hashable,
        param: int = 0,
        source: Source = "manager",
    ) -> None:
        self._outbox.append(Outgoing(gimbal.build_ack(command, result, ids, param), source, client))

    def _ack_request(
        self,
        req: gimbal.PointingRequest,
        result: Result,
        ids: tuple[int, int],
        client: Hashable,
        param: int = 0,
    ) -> None:
        if req.command is not None:  # streamed messages have no acknowledgement
            self._ack(req.command, result, ids, client, param)

    def _text(self, severity: int, text: str, client: Hashable | None) -> None:
        self._text_id += 1
        for msg in gimbal.build_statustext(severity, text, self._text_id):
            self._send(msg, client)

    def _warn(self, client: Hashable, key: str, text: str) -> None:
        """A STATUSTEXT once per client and kind (streams would repeat it at their rate)."""
        known = self._clients.get(client)
        if known is not None and key in known.warned:
            return
        if known is not None:
            known.warned.add(key)
        self._text(mavlink2.MAV_SEVERITY_WARNING, f"gimbal: {text}", client)


#: Messages a client may send to a vehicle that only the station sends to the device.
_VEHICLE_SIDE = frozenset(
    {
        protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
        protocol.MSG_ID_GIMBAL_DEVICE_SET_ATTITUDE,
        protocol.MSG_ID_TIMESYNC,
    }
)


def _ns(seconds: float) -> int:
    return round(seconds * NS_PER_S)


def _param(req: gimbal.PointingRequest, axis: str) -> int:
    return dict(req.param_of).get(axis, 0)


def _who(
    value: tuple[int, int], sender: tuple[int, int], current: tuple[int, int]
) -> tuple[int, int]:
    """A CONFIGURE's (sysid, compid): -1 leave, -2 the sender, -3 release if the sender
    holds it, else those ids."""
    sys_id, comp_id = value
    if sys_id == -1:
        return current
    if sys_id == -2:
        return sender
    if sys_id == -3:
        return NO_ONE if current == sender else current
    return (sys_id, comp_id) if sys_id > 0 else NO_ONE
