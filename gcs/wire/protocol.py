"""The wire: how the gimbal's samples, commands and echoes map onto MAVLink 2 messages.

Pure functions (build and parse) shared by the vehicle and the ground station, plus a small
sans-IO :class:`MavlinkCodec` that turns messages into datagrams and back. NaN exists only
here, at the boundary: inside the product a missing value is ``None``. See docs/protocol.md.

Clocks: vehicle sample ``k`` happens at ``time_boot_ms = k * dt_ms``; command and echo
stamps are ``time_usec = sample * dt_us`` in the vehicle's clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from gcs.model.actuator import ApplyMode
from gcs.wire.signing import SigningConfig, SigningState, Verdict

MAVLinkMessage: TypeAlias = mavlink2.MAVLink_message

VEHICLE_SYSTEM_ID = 1
VEHICLE_COMPONENT_ID = mavlink2.MAV_COMP_ID_GIMBAL  # 154
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190

#: SET_ACTUATOR_CONTROL_TARGET / ACTUATOR_CONTROL_TARGET group used for the gimbal.
GIMBAL_CONTROL_GROUP = 2
#: A command packet carries one torque pair for each age 0..N_AGES-1 (8 controls).
N_AGES = 4
N_TORQUES = 2

MSG_ID_HEARTBEAT = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
MSG_ID_TIMESYNC = mavlink2.MAVLINK_MSG_ID_TIMESYNC
MSG_ID_SET_ACTUATOR_CONTROL_TARGET = mavlink2.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET
MSG_ID_ACTUATOR_CONTROL_TARGET = mavlink2.MAVLINK_MSG_ID_ACTUATOR_CONTROL_TARGET
MSG_ID_GIMBAL_DEVICE_INFORMATION = mavlink2.MAVLINK_MSG_ID_GIMBAL_DEVICE_INFORMATION
MSG_ID_GIMBAL_DEVICE_SET_ATTITUDE = mavlink2.MAVLINK_MSG_ID_GIMBAL_DEVICE_SET_ATTITUDE
MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS = mavlink2.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS
MSG_ID_NAMED_VALUE_INT = mavlink2.MAVLINK_MSG_ID_NAMED_VALUE_INT
#: NAMED_VALUE_INT name of the vehicle's count of distinct command packets received.
RECEIPTS_NAME = "CMD_RX"
#: The vehicle reports its receipts every this many samples.
RECEIPTS_EVERY = 10

#: Apply-mode codes carried in the echo's controls[3].
APPLY_MODE_CODES: dict[ApplyMode, int] = {
    ApplyMode.FRESH: 0,
    ApplyMode.HOLD: 1,
    ApplyMode.SAFE: 2,
    ApplyMode.ONBOARD: 3,
}
APPLY_MODES: dict[int, ApplyMode] = {v: k for k, v in APPLY_MODE_CODES.items()}

_FLOAT32_MAX = float(np.finfo(np.float32).max)


# --------------------------------------------------------------------------- NaN boundary


def to_wire(value: float | None) -> float:
    """A value as a MAVLink float: None -> NaN; beyond float32 range -> +/-inf."""
    if value is None:
        return math.nan
    v = float(value)
    if math.isfinite(v) and abs(v) > _FLOAT32_MAX:
        return math.copysign(math.inf, v)
    return v


def from_wire(value: float) -> float | None:
    """A MAVLink float as a value: NaN (and inf) -> None."""
    v = float(value)
    return v if math.isfinite(v) else None


# --------------------------------------------------------------------------- clocks


def sample_to_ms(sample: int, dt_s: float) -> int:
    """``time_boot_ms`` of vehicle sample ``sample``."""
    return round(sample * dt_s * 1e3)


def ms_to_sample(time_boot_ms: int, dt_s: float) -> int:
    return round(time_boot_ms / (dt_s * 1e3))


def sample_to_usec(sample: int, dt_s: float) -> int:
    """``time_usec`` stamp of vehicle sample ``sample``."""
    return round(sample * dt_s * 1e6)


def usec_to_sample(time_usec: int, dt_s: float) -> int:
    return round(time_usec / (dt_s * 1e6))


# --------------------------------------------------------------------------- attitude


def euler_to_quaternion(
    roll_rad: float, pitch_rad: float, yaw_rad: float
) -> tuple[float, float, float, float]:
    """Quaternion ``(w, x, y, z)`` of the Z-Y-X (yaw, pitch, roll) rotation, MAVLink order.

    Parameters
    ----------
    roll_rad, pitch_rad, yaw_rad
        Euler angles in radians.

    Returns
    -------
    tuple
        Unit quaternion ``(w, x, y, z)``.
    """
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(q: Sequence[float]) -> tuple[float, float, float]:
    """Z-Y-X Euler angles ``(roll, pitch, yaw)`` in radians of quaternion ``(w, x, y, z)``.

    Parameters
    ----------
    q
        Quaternion in MAVLink order; it is normalised first.

    Returns
    -------
    tuple
        ``(roll_rad, pitch_rad, yaw_rad)``; pitch in ``[-pi/2, pi/2]``.
    """
    w, x, y, z = (float(v) for v in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm == 0.0 or not math.isfinite(norm):
        raise ValueError("quaternion is zero or not finite")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _single_frame(rx: mavlink2.MAVLink, datagram: bytes) -> MAVLinkMessage | None:
    """The message of a datagram that is exactly one well-formed MAVLink 2 frame of a known
    message, decoded as pymavlink's parser would (its ``decode``), without its byte-by-byte
    framing (two thirds of a parse); None for anything else, which the full parser counts."""
    n = len(datagram)
    if n < 12 or datagram[0] != mavlink2.PROTOCOL_MARKER_V2:
        return None
    flags = datagram[2]
    if flags & ~mavlink2.MAVLINK_IFLAG_SIGNED:
        return None
    signature = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN if flags & mavlink2.MAVLINK_IFLAG_SIGNED else 0
    if n != mavlink2.HEADER_LEN_V2 + datagram[1] + 2 + signature:
        return None
    try:
        msg = rx.decode(bytearray(datagram))
    except Exception:  # a bad CRC, or a parser bug: the full parser tells which
        return None
    if isinstance(msg, mavlink2.MAVLink_unknown | mavlink2.MAVLink_bad_data):
        return None
    rx.total_packets_received += 1
    return msg


# --------------------------------------------------------------------------- normalisation


def normalise(u: NDArray[np.float64], full_scale: Sequence[float]) -> NDArray[np.float64]:
    """Torques in plant units -> normalised controls in [-1, 1] (clipped)."""
    scaled = np.asarray(u, dtype=float) / np.asarray(full_scale, dtype=float)
    return np.asarray(np.clip(scaled, -1.0, 1.0), dtype=float)


def denormalise(controls: NDArray[np.float64], full_scale: Sequence[float]) -> NDArray[np.float64]:
    """Normalised controls (clipped to [-1, 1]) -> torques in plant units."""
    clipped = np.clip(np.asarray(controls, dtype=float), -1.0, 1.0)
    return np.asarray(clipped * np.asarray(full_scale, dtype=float), dtype=float)


# --------------------------------------------------------------------------- STATUS (285)


@dataclass(frozen=True)
class StatusReport:
    """What one GIMBAL_DEVICE_ATTITUDE_STATUS says, NaN turned into None."""

    sample: int
    time_boot_ms: int
    roll_rad: float | None
    pitch_rad: float | None
    rate_x_rad_s: float | None
    rate_y_rad_s: float | None
    failure_flags: int

    def measurement(self, sensor_set: str) -> NDArray[np.float64] | None:
        """The sensor vector ``y`` (as ``plant.c``) or None when a needed field is missing.

        ``camera``: ``[angle2]``; ``full``: ``[angle1, rate1, angle2, rate2]``.
        """
        if sensor_set == "camera":
            return None if self.pitch_rad is None else np.array([self.pitch_rad])
        values = (self.roll_rad, self.rate_x_rad_s, self.pitch_rad, self.rate_y_rad_s)
        if any(v is None for v in values):
            return None
        return np.array(values, dtype=float)


_FLAG_NAMES: tuple[tuple[int, str], ...] = tuple(
    (int(value), entry.name.removeprefix("GIMBAL_DEVICE_ERROR_FLAGS_"))
    for value, entry in sorted(mavlink2.enums["GIMBAL_DEVICE_ERROR_FLAGS"].items())
    if not entry.name.endswith("ENUM_END")
)


def flag_names(flags: int) -> tuple[str, ...]:
    """Names of the GIMBAL_DEVICE_ERROR_FLAGS bits set in ``flags``."""
    return tuple(name for bit, name in _FLAG_NAMES if bit and flags & bit)


def failure_flags_for(theta: Sequence[float], omega: Sequence[float], safe: bool) -> int:
    """GIMBAL_DEVICE_ERROR_FLAGS the device reports for its faults and command state."""
    flags = 0
    if any(t < 1.0 for t in theta):
        flags |= mavlink2.GIMBAL_DEVICE_ERROR_FLAGS_MOTOR_ERROR
    if any(w < 1.0 for w in omega):
        flags |= mavlink2.GIMBAL_DEVICE_ERROR_FLAGS_ENCODER_ERROR
    if safe:
        flags |= mavlink2.GIMBAL_DEVICE_ERROR_FLAGS_COMMS_ERROR
    return flags


def build_status(
    sample: int,
    dt_s: float,
    y: NDArray[np.float64],
    sensor_set: str,
    failure_flags: int,
    target_system: int = 0,
    target_component: int = 0,
) -> mavlink2.MAVLink_gimbal_device_attitude_status_message:
    """GIMBAL_DEVICE_ATTITUDE_STATUS for the measurement ``y`` taken at ``sample``.

    ``camera``: q from (0, y, 0), all angular velocities NaN. ``full``: q from
    (angle1, angle2, 0), x-rate = rate1, y-rate = rate2, z-rate NaN. Non-finite angles
    give a NaN quaternion.
    """
    y = np.asarray(y, dtype=float)
    if sensor_set == "camera":
        roll, pitch = 0.0, float(y[0])
        rate_x: float | None = None
        rate_y: float | None = None
    else:
        roll, pitch = float(y[0]), float(y[2])
        rate_x, rate_y = from_wire(float(y[1])), from_wire(float(y[3]))
    if math.isfinite(roll) and math.isfinite(pitch):
        q: list[float] = list(euler_to_quaternion(roll, pitch, 0.0))
    else:
        q = [math.nan] * 4
    return mavlink2.MAVLink_gimbal_device_attitude_status_message(
        target_system,
        target_component,
        sample_to_ms(sample, dt_s),
        mavlink2.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
        q,
        to_wire(rate_x),
        to_wire(rate_y),
        math.nan,
        failure_flags,
        math.nan,
        math.nan,
        0,
    )


def parse_status(msg: Any, dt_s: float) -> StatusReport:
    """A GIMBAL_DEVICE_ATTITUDE_STATUS as a :class:`StatusReport`."""
    q = [float(v) for v in msg.q]
    roll: float | None
    pitch: float | None
    if all(math.isfinite(v) for v in q) and any(v != 0.0 for v in q):
        r, p, _ = quaternion_to_euler(q)
        roll, pitch = r, p
    else:
        roll = pitch = None
    return StatusReport(
        sample=ms_to_sample(int(msg.time_boot_ms), dt_s),
        time_boot_ms=int(msg.time_boot_ms),
        roll_rad=roll,
        pitch_rad=pitch,
        rate_x_rad_s=from_wire(msg.angular_velocity_x),
        rate_y_rad_s=from_wire(msg.angular_velocity_y),
        failure_flags=int(msg.failure_flags),
    )


# --------------------------------------------------------------------------- commands (139)


@dataclass(frozen=True)
class Command:
    """One command packet: stamp (vehicle sample) and torque pairs by age, plant units.

    ``u_by_age`` has one row per usable age, from 0; a NaN pair on the wire ends the table
    (the vehicle holds past it).
    """

    stamp: int
    u_by_age: NDArray[np.float64]


def build_command(
    stamp: int,
    u_by_age: NDArray[np.float64],
    full_scale: Sequence[float],
    dt_s: float,
    target_system: int = VEHICLE_SYSTEM_ID,
    target_component: int = VEHICLE_COMPONENT_ID,
) -> mavlink2.MAVLink_set_actuator_control_target_message:
    """SET_ACTUATOR_CONTROL_TARGET (group 2) carrying the pair for each age 0..3.

    Rows beyond those given, or rows containing None/NaN, are sent as NaN.
    """
    values = np.asarray(u_by_age, dtype=float).reshape(-1).tolist()
    scale = [float(v) for v in full_scale[:N_TORQUES]]
    controls = [math.nan] * (N_AGES * N_TORQUES)
    # normalise() per row, on floats: the same divisions and clipping, a tenth of the time
    for age in range(min(N_AGES, len(values) // N_TORQUES)):
        row = values[N_TORQUES * age : N_TORQUES * (age + 1)]
        if not all(math.isfinite(v) for v in row):
            continue
        for i, (v, fs) in enumerate(zip(row, scale, strict=True)):
            controls[N_TORQUES * age + i] = min(1.0, max(-1.0, v / fs))
    return mavlink2.MAVLink_set_actuator_control_target_message(
        sample_to_usec(stamp, dt_s), GIMBAL_CONTROL_GROUP, target_system, target_component, controls
    )


def parse_command(msg: Any, full_scale: Sequence[float], dt_s: float) -> Command | None:
    """The command of a SET_ACTUATOR_CONTROL_TARGET, or None when it is not a gimbal command
    (other group, or no usable pair at age 0)."""
    if int(msg.group_mlx) != GIMBAL_CONTROL_GROUP:
        return None
    controls = np.asarray([float(v) for v in msg.controls], dtype=float)
    rows: list[NDArray[np.float64]] = []
    for age in range(N_AGES):
        pair = controls[2 * age : 2 * age + 2]
        if not np.all(np.isfinite(pair)):
            break
        rows.append(denormalise(pair, full_scale))
    if not rows:
        return None
    return Command(stamp=usec_to_sample(int(msg.time_usec), dt_s), u_by_age=np.vstack(rows))


# --------------------------------------------------------------------------- echo (140)


@dataclass(frozen=True)
class Echo:
    """What the actuator applied at ``sample``: age of the packet used (None: none), mode."""

    sample: int
    age: int | None
    mode: ApplyMode
    u: NDArray[np.float64]
    #: What was applied at ``sample - 1 - i``: an age, ``HELD``, or None (not known).
    history: tuple[int | None, ...] = ()

    @property
    def stamp(self) -> int | None:
        """Stamp of the command packet used (``sample - age``)."""
        return None if self.age is None else self.sample - self.age


#: Samples before the echo's own whose use the echo repeats (controls[4..7]).
ECHO_HISTORY = 4
#: In the echo's history: the command held at that sample (no fresh packet in its table).
HELD = -1


def build_echo(
    sample: int,
    age: int | None,
    mode: ApplyMode,
    u: NDArray[np.float64],
    full_scale: Sequence[float],
    dt_s: float,
    history: Sequence[int | None] = (),
) -> mavlink2.MAVLink_actuator_control_target_message:
    """ACTUATOR_CONTROL_TARGET (group 2): the torques applied at ``sample``, normalised.

    ``history[i]`` is what was applied at ``sample - 1 - i``: the packet's age, ``HELD``, or
    None (safe, onboard, unknown), so that one lost echo loses no record of applied commands.
    """
    pair = normalise(u, full_scale)
    past = [to_wire(None if h is None else float(h)) for h in list(history)[:ECHO_HISTORY]]
    past += [math.nan] * (ECHO_HISTORY - len(past))
    controls = [
        float(pair[0]),
        float(pair[1]),
        to_wire(None if age is None else float(age)),
        float(APPLY_MODE_CODES[mode]),
        *past,
    ]
    return mavlink2.MAVLink_actuator_control_target_message(
        sample_to_usec(sample, dt_s), GIMBAL_CONTROL_GROUP, controls
    )


def parse_echo(msg: Any, full_scale: Sequence[float], dt_s: float) -> Echo | None:
    """The echo of an ACTUATOR_CONTROL_TARGET, or None when it is not a gimbal echo."""
    if int(msg.group_mlx) != GIMBAL_CONTROL_GROUP:
        return None
    controls = [float(v) for v in msg.controls]
    if not (math.isfinite(controls[0]) and math.isfinite(controls[1])):
        return None
    age_value = from_wire(controls[2])
    mode_code = from_wire(controls[3])
    # a device that does not report its mode (NaN) applied what it was sent
    mode = ApplyMode.FRESH if mode_code is None else APPLY_MODES.get(int(mode_code))
    if mode is None:
        return None
    history: list[int | None] = []
    for value in controls[4 : 4 + ECHO_HISTORY]:
        v = from_wire(value)
        history.append(None if v is None or v < HELD else round(v))
    return Echo(
        sample=usec_to_sample(int(msg.time_usec), dt_s),
        age=None if age_value is None else round(age_value),
        mode=mode,
        u=denormalise(np.array(controls[:2]), full_scale),
        history=tuple(history),
    )


# --------------------------------------------------------------------------- receipts


def build_receipts(
    sample: int, dt_s: float, received: int
) -> mavlink2.MAVLink_named_value_int_message:
    """NAMED_VALUE_INT ``CMD_RX`` sent at vehicle sample ``sample`` (``time_boot_ms``): how
    many distinct command stamps up to ``sample - N_AGES`` (those that can no longer come
    in time) were received in time to be used, since boot (see :mod:`gcs.station.receipts`)."""
    return mavlink2.MAVLink_named_value_int_message(
        sample_to_ms(sample, dt_s), RECEIPTS_NAME.encode(), received & 0x7FFFFFFF
    )


def parse_receipts(msg: Any, dt_s: float) -> tuple[int, int] | None:
    """``(sample, received)`` of a ``CMD_RX`` report; None for any other named value."""
    name = msg.name
    if isinstance(name, bytes):
        name = name.decode("ascii", "replace")
    if str(name).rstrip("\x00") != RECEIPTS_NAME or int(msg.value) < 0:
        return None
    return ms_to_sample(int(msg.time_boot_ms), dt_s), int(msg.value)


# --------------------------------------------------------------------------- others


def build_heartbeat(mav_type: int) -> mavlink2.MAVLink_heartbeat_message:
    """HEARTBEAT of a component with no autopilot (gimbal or ground station)."""
    return mavlink2.MAVLink_heartbeat_message(
        mav_type, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE, 3
    )


def build_timesync_request(now_ns: int) -> mavlink2.MAVLink_timesync_message:
    return mavlink2.MAVLink_timesync_message(0, int(now_ns))


def build_timesync_reply(request: Any, now_ns: int) -> mavlink2.MAVLink_timesync_message:
    """Reply to a TIMESYNC request: ``tc1`` = our time in ns, ``ts1`` echoed.

    ``tc1`` is at least 1: a reply with ``tc1 = 0`` would read as a request.
    """
    return mavlink2.MAVLink_timesync_message(max(1, int(now_ns)), int(request.ts1))


def target_of(msg: Any) -> tuple[int, int] | None:
    """``(target_system, target_component)`` of a message that has them, else None."""
    system = getattr(msg, "target_system", None)
    if system is None:
        return None
    return int(system), int(getattr(msg, "target_component", 0) or 0)


def stamp_of(msg: Any) -> int | None:
    """The stamp a log can match a packet by: ``time_boot_ms`` for STATUS, ``time_usec`` for
    commands and echoes, ``ts1`` for TIMESYNC; None for others."""
    mid = msg.get_msgId()
    if mid == MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS:
        return int(msg.time_boot_ms)
    if mid in (MSG_ID_SET_ACTUATOR_CONTROL_TARGET, MSG_ID_ACTUATOR_CONTROL_TARGET):
        return int(msg.time_usec)
    if mid == MSG_ID_TIMESYNC:
        return int(msg.ts1)
    return None


# --------------------------------------------------------------------------- codec


@dataclass
class CodecCounters:
    """What a codec has seen; every datagram is either parsed or counted here."""

    datagrams: int = 0
    messages: int = 0
    garbage: int = 0  # bytes that are not MAVLink (bad prefix, truncated, bad header)
    bad_crc: int = 0
    unknown: int = 0  # valid frame, message id not in the dialect
    other_system: int = 0  # addressed to another system or component
    sent: int = 0
    # with signing on (see gcs.wire.signing): frames refused before any handler sees them
    unsigned: int = 0  # no signature
    bad_signature: int = 0  # another key, or altered on the way
    replayed: int = 0  # good signature, timestamp seen before: link duplicates and replays

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)

    @property
    def rejected(self) -> int:
        """Frames refused by signing (unsigned, bad signature, replayed)."""
        return self.unsigned + self.bad_signature + self.replayed


@dataclass
class MavlinkCodec:
    """Sans-IO MAVLink 2 endpoint: owns the sender's sequence number and a robust parser.

    ``encode`` packs a message with our ids and advances ``seq`` (pymavlink's ``pack`` does
    not). ``decode`` parses one datagram on its own (no state carries over between
    datagrams), keeps what is addressed to us (or broadcast) and counts the rest.

    With ``signing`` (:class:`gcs.wire.signing.SigningConfig`) every frame sent is signed and
    only frames with a good signature and a timestamp not seen before are returned; the
    others are counted (``unsigned``, ``bad_signature``, ``replayed``). The codec reads no
    clock: ``encode`` needs the wall time (Unix ns) to sign with, ``parse`` and ``decode``
    take it to judge a new stream's first timestamp (without it, by our own last one).
    """

    system_id: int
    component_id: int
    counters: CodecCounters = field(default_factory=CodecCounters)
    signing: SigningConfig | None = None

    def __post_init__(self) -> None:
        self._tx = mavlink2.MAVLink(None, srcSystem=self.system_id, srcComponent=self.component_id)
        self._rx = mavlink2.MAVLink(None, srcSystem=self.system_id, srcComponent=self.component_id)
        self._rx.robust_parsing = True
        self.signing_state = None if self.signing is None else SigningState(self.signing)
        if self.signing is not None:
            # pymavlink signs while packing (mavgen's sign_packet); we set its timestamp
            self._tx.signing.secret_key = self.signing.key
            self._tx.signing.link_id = self.signing.link_id
            self._tx.signing.sign_outgoing = True

    @property
    def seq(self) -> int:
        return int(self._tx.seq)

    def encode(self, msg: MAVLinkMessage, now_unix_ns: int | None = None) -> bytes:
        """The datagram of ``msg``; with signing, signed at ``now_unix_ns`` (required)."""
        if self.signing_state is not None:
            if now_unix_ns is None:
                raise ValueError("a signing codec needs the time to sign with (now_unix_ns)")
            self._tx.signing.timestamp = self.signing_state.next_timestamp(now_unix_ns)
        buf = bytes(msg.pack(self._tx))
        self._tx.seq = (self._tx.seq + 1) % 256
        self.counters.sent += 1
        return buf

    def parse(self, datagram: bytes, now_unix_ns: int | None = None) -> list[MAVLinkMessage]:
        """Every well-formed (and, with signing, authentic) message in ``datagram``, whoever
        it is for; counts the rest."""
        self.counters.datagrams += 1
        out: list[MAVLinkMessage] = []
        if not datagram:  # nothing to parse, and still a datagram to account for
            self.counters.garbage += 1
            return out
        rx = self._rx
        single = _single_frame(rx, datagram)
        if single is not None:  # the usual datagram: one whole, valid frame
            if self.signing_state is not None and not self._authentic(single, now_unix_ns):
                return out
            out.append(single)
            return out
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = mavlink2.HEADER_LEN_V1 + 2
        rx.have_prefix_error = False
        try:
            found = rx.parse_buffer(datagram)
        except Exception:  # a parser bug must not take the endpoint down
            self.counters.garbage += 1
            return out
        for m in found or []:
            if isinstance(m, mavlink2.MAVLink_bad_data):
                reason = str(getattr(m, "reason", ""))
                if "CRC" in reason:
                    self.counters.bad_crc += 1
                else:
                    self.counters.garbage += 1
            elif isinstance(m, mavlink2.MAVLink_unknown):
                self.counters.unknown += 1
            elif self.signing_state is not None and not self._authentic(m, now_unix_ns):
                continue
            else:
                out.append(m)
        if rx.buf_len() > 0:  # a truncated frame at the end of the datagram
            self.counters.garbage += 1
        return out

    def _authentic(self, msg: MAVLinkMessage, now_unix_ns: int | None) -> bool:
        assert self.signing_state is not None
        verdict = self.signing_state.check(
            bytes(msg.get_msgbuf()), msg.get_srcSystem(), msg.get_srcComponent(), now_unix_ns
        )
        if verdict is Verdict.ACCEPTED:
            return True
        if verdict is Verdict.UNSIGNED:
            self.counters.unsigned += 1
        elif verdict is Verdict.BAD_SIGNATURE:
            self.counters.bad_signature += 1
        else:
            self.counters.replayed += 1
        return False

    def decode(self, datagram: bytes, now_unix_ns: int | None = None) -> list[MAVLinkMessage]:
        """Messages in ``datagram`` addressed to us or broadcast; others are counted."""
        out = []
        for m in self.parse(datagram, now_unix_ns):
            target = target_of(m)
            if target is not None and (
                target[0] not in (0, self.system_id) or target[1] not in (0, self.component_id)
            ):
                self.counters.other_system += 1
                continue
            self.counters.messages += 1
            out.append(m)
        return out
