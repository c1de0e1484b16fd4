"""The gimbal manager's messages (MAVLink gimbal protocol v2): what other ground stations
send to point the camera, parsed; what the manager answers, built.

Pure functions, NaN turned into None here. Angles come in the units of their message:
degrees in the commands (MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, MAV_CMD_DO_MOUNT_CONTROL),
radians in the streamed messages (GIMBAL_MANAGER_SET_PITCHYAW, GIMBAL_MANAGER_SET_ATTITUDE);
a :class:`PointingRequest` holds radians. See docs/pointing.md for the mapping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from gcs.wire.protocol import from_wire, quaternion_to_euler

MSG_ID_COMMAND_LONG = mavlink2.MAVLINK_MSG_ID_COMMAND_LONG
MSG_ID_COMMAND_INT = mavlink2.MAVLINK_MSG_ID_COMMAND_INT
MSG_ID_COMMAND_ACK = mavlink2.MAVLINK_MSG_ID_COMMAND_ACK
MSG_ID_GIMBAL_MANAGER_INFORMATION = mavlink2.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION
MSG_ID_GIMBAL_MANAGER_STATUS = mavlink2.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS
MSG_ID_GIMBAL_MANAGER_SET_ATTITUDE = mavlink2.MAVLINK_MSG_ID_GIMBAL_MANAGER_SET_ATTITUDE
MSG_ID_GIMBAL_MANAGER_SET_PITCHYAW = mavlink2.MAVLINK_MSG_ID_GIMBAL_MANAGER_SET_PITCHYAW

CMD_PITCHYAW = mavlink2.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
CMD_CONFIGURE = mavlink2.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE
CMD_MOUNT_CONTROL = mavlink2.MAV_CMD_DO_MOUNT_CONTROL
CMD_REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE
CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL

#: Bytes of one STATUSTEXT chunk, and chunks at most in one text.
STATUSTEXT_CHUNK = 50
STATUSTEXT_CHUNKS = 4

_COMMAND_NAMES = {
    CMD_PITCHYAW: "DO_GIMBAL_MANAGER_PITCHYAW",
    CMD_CONFIGURE: "DO_GIMBAL_MANAGER_CONFIGURE",
    CMD_MOUNT_CONTROL: "DO_MOUNT_CONTROL",
    CMD_REQUEST_MESSAGE: "REQUEST_MESSAGE",
    CMD_SET_MESSAGE_INTERVAL: "SET_MESSAGE_INTERVAL",
}


def command_name(command: int) -> str:
    """``DO_GIMBAL_MANAGER_PITCHYAW`` for 1000 (the MAV_CMD name without its prefix)."""
    known = _COMMAND_NAMES.get(command)
    if known is not None:
        return known
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {command}"


@dataclass(frozen=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT: its id, its seven parameters (COMMAND_INT's x, y as
    numbers), who it is for, and whether it came as COMMAND_INT."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    target: tuple[int, int]
    is_int: bool

    @property
    def name(self) -> str:
        return command_name(self.command)


@dataclass(frozen=True)
class PointingRequest:
    """Where a client asks the gimbal to point, in radians (None: not set).

    ``command`` is the MAV_CMD to acknowledge (None: a streamed message, which has no
    acknowledgement). ``param_of`` names the parameter index of each axis in the command
    (for COMMAND_ACK's ``result_param2``).
    """

    via: str  #: the message or command name
    command: int | None
    pitch_rad: float | None = None
    roll_rad: float | None = None
    yaw_rad: float | None = None
    pitch_rate_rad_s: float | None = None
    roll_rate_rad_s: float | None = None
    yaw_rate_rad_s: float | None = None
    flags: int = 0  #: GIMBAL_MANAGER_FLAGS
    device_id: int = 0  #: gimbal device addressed (0: all)
    mount_mode: int | None = None  #: MAV_MOUNT_MODE of DO_MOUNT_CONTROL
    #: Axis field -> its parameter index in the command (1-based).
    param_of: tuple[tuple[str, int], ...] = ()


@dataclass(frozen=True)
class Configure:
    """MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: who is to have primary and secondary control
    (``(sysid, compid)``; -1 leave, -2 the sender, -3 release if the sender holds it)."""

    primary: tuple[int, int]
    secondary: tuple[int, int]
    device_id: int


def _deg(value: float) -> float | None:
    v = from_wire(value)
    return None if v is None else math.radians(v)


def parse_command(msg: Any) -> Command | None:
    """A COMMAND_LONG / COMMAND_INT as a :class:`Command` (None for any other message)."""
    mid = msg.get_msgId()
    if mid == MSG_ID_COMMAND_LONG:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6)
        return Command(
            int(msg.command),
            (*(float(p) for p in params), float(msg.param7)),  # type: ignore[arg-type]
            (int(msg.target_system), int(msg.target_component)),
            False,
        )
    if mid == MSG_ID_COMMAND_INT:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y)
        return Command(
            int(msg.command),
            (*(float(p) for p in params), float(msg.z)),  # type: ignore[arg-type]
            (int(msg.target_system), int(msg.target_component)),
            True,
        )
    return None


def pointing_of_command(cmd: Command) -> PointingRequest | None:
    """The pointing a command asks for: DO_GIMBAL_MANAGER_PITCHYAW (degrees, deg/s) or
    DO_MOUNT_CONTROL (param1 pitch, param2 roll, param3 yaw in degrees, param7 the mount
    mode, as MAVProxy's ``gimbal angle`` sends it); None for other commands."""
    p = cmd.params
    if cmd.command == CMD_PITCHYAW:
        return PointingRequest(
            via=cmd.name,
            command=cmd.command,
            pitch_rad=_deg(p[0]),
            yaw_rad=_deg(p[1]),
            pitch_rate_rad_s=_deg(p[2]),
            yaw_rate_rad_s=_deg(p[3]),
            flags=_int(p[4]),
            device_id=_int(p[6]),
            param_of=(("pitch", 1), ("yaw", 2), ("pitch_rate", 3), ("yaw_rate", 4)),
        )
    if cmd.command == CMD_MOUNT_CONTROL:
        return PointingRequest(
            via=cmd.name,
            command=cmd.command,
            pitch_rad=_deg(p[0]),
            roll_rad=_deg(p[1]),
            yaw_rad=_deg(p[2]),
            mount_mode=_int(p[6]),
            param_of=(("pitch", 1), ("roll", 2), ("yaw", 3)),
        )
    return None


def configure_of_command(cmd: Command) -> Configure | None:
    if cmd.command != CMD_CONFIGURE:
        return None
    p = cmd.params
    return Configure((_int(p[0]), _int(p[1])), (_int(p[2]), _int(p[3])), _int(p[6]))


def _int(value: float) -> int:
    v = from_wire(value)
    return 0 if v is None else round(v)


def parse_pointing(msg: Any) -> PointingRequest | None:
    """GIMBAL_MANAGER_SET_PITCHYAW (radians) or GIMBAL_MANAGER_SET_ATTITUDE (a quaternion,
    NaN for none, and rates); None for any other message."""
    mid = msg.get_msgId()
    if mid == MSG_ID_GIMBAL_MANAGER_SET_PITCHYAW:
        return PointingRequest(
            via="GIMBAL_MANAGER_SET_PITCHYAW",
            command=None,
            pitch_rad=from_wire(msg.pitch),
            yaw_rad=from_wire(msg.yaw),
            pitch_rate_rad_s=from_wire(msg.pitch_rate),
            yaw_rate_rad_s=from_wire(msg.yaw_rate),
            flags=int(msg.flags),
            device_id=int(msg.gimbal_device_id),
        )
    if mid == MSG_ID_GIMBAL_MANAGER_SET_ATTITUDE:
        q = [float(v) for v in msg.q]
        roll = pitch = yaw = None
        if all(math.isfinite(v) for v in q) and any(v != 0.0 for v in q):
            roll, pitch, yaw = quaternion_to_euler(q)
        return PointingRequest(
            via="GIMBAL_MANAGER_SET_ATTITUDE",
            command=None,
            pitch_rad=pitch,
            roll_rad=roll,
            yaw_rad=yaw,
            pitch_rate_rad_s=from_wire(msg.angular_velocity_y),
            roll_rate_rad_s=from_wire(msg.angular_velocity_x),
            yaw_rate_rad_s=from_wire(msg.angular_velocity_z),
            flags=int(msg.flags),
            device_id=int(msg.gimbal_device_id),
        )
    return None


# --------------------------------------------------------------------------- answers


def build_heartbeat() -> mavlink2.MAVLink_heartbeat_message:
    """The manager's HEARTBEAT: a generic vehicle component (so that ground stations take
    its system for a vehicle and its component for a gimbal manager to ask)."""
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_GENERIC,
        mavlink2.MAV_AUTOPILOT_GENERIC,
        0,
        0,
        mavlink2.MAV_STATE_ACTIVE,
        3,
    )


def build_information(
    time_boot_ms: int, device_id: int, pitch_limit_rad: float
) -> mavlink2.MAVLink_gimbal_manager_information_message:
    """GIMBAL_MANAGER_INFORMATION: a pitch axis within the certified range (roll and yaw
    limits 0: the remote loop tracks neither), neutral, pitch lock."""
    caps = (
        mavlink2.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
        | mavlink2.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_LOCK
        | mavlink2.GIMBAL_MANAGER_CAP_FLAGS_HAS_NEUTRAL
    )
    return mavlink2.MAVLink_gimbal_manager_information_message(
        time_boot_ms & 0xFFFFFFFF,
        caps,
        device_id,
        0.0,
        0.0,
        -pitch_limit_rad,
        pitch_limit_rad,
        0.0,
        0.0,
    )


def build_status(
    time_boot_ms: int,
    flags: int,
    device_id: int,
    primary: tuple[int, int],
    secondary: tuple[int, int],
) -> mavlink2.MAVLink_gimbal_manager_status_message:
    return mavlink2.MAVLink_gimbal_manager_status_message(
        time_boot_ms & 0xFFFFFFFF, flags, device_id, *primary, *secondary
    )


def build_ack(
    command: int, result: int, target: tuple[int, int], result_param2: int = 0
) -> mavlink2.MAVLink_command_ack_message:
    """COMMAND_ACK to the requester; ``result_param2`` names the parameter refused."""
    return mavlink2.MAVLink_command_ack_message(command, result, 0, result_param2, *target)


def build_statustext(severity: int, text: str, text_id: int) -> list[Any]:
    """STATUSTEXT chunks of ``text`` (50 bytes each, MAVLink 2's ``id``/``chunk_seq`` when
    more than one; cut after :data:`STATUSTEXT_CHUNKS`), in ASCII: ground-station consoles
    show it best, and a chunk then never splits a character."""
    plain = text.replace("±", "+/-").replace("°", " deg")
    data = plain.encode("ascii", "replace")[: STATUSTEXT_CHUNK * STATUSTEXT_CHUNKS]
    chunks = [data[i : i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
    if len(chunks) <= 1:
        return [mavlink2.MAVLink_statustext_message(severity, data, 0, 0)]
    return [
        mavlink2.MAVLink_statustext_message(severity, chunk, text_id & 0xFFFF, seq)
        for seq, chunk in enumerate(chunks)
    ]


def build_request_message(
    message_id: int, target: tuple[int, int]
) -> mavlink2.MAVLink_command_long_message:
    """MAV_CMD_REQUEST_MESSAGE for ``message_id`` to ``target``."""
    return mavlink2.MAVLink_command_long_message(
        *target, CMD_REQUEST_MESSAGE, 0, float(message_id), 0, 0, 0, 0, 0, 0
    )
