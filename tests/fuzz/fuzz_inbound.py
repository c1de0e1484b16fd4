"""Fuzz every inbound path at the datagram level: bytes in -> codec -> handler.

Paths: the vehicle (``VehicleCore.on_message`` behind its codec), the link emulator's core
(``EmulatorCore.offer``/``pop_due``), and the ground station (``Station.on_message`` behind
its codec, with a real vehicle stream and the remote controller on a virtual clock), each
with signing off (every valid frame reaches the handler) and, for the vehicle and the
station, with signing on (the fuzzer holds the key, so its absurd frames still get in).

Datagrams are drawn, seeded, from four kinds:

- ``random``: random bytes, sometimes starting with a MAVLink magic byte; half of them
  framed: a random message id of the dialect over random payload bytes, from the path's
  sender, under a valid CRC (and signature), so that random bytes reach the handler;
- ``mutated``: genuine frames of the path's traffic with bit flips, truncation, junk
  appended, the length byte or flags changed, two frames glued, or a replay; half of them
  get their CRC (and signature) made valid again, so the change reaches the handler;
- ``any_id``: every message id of the dialect, packed with random (often absurd) values;
- ``ours``: the messages our handlers use (STATUS, echo, command, TIMESYNC, HEARTBEAT,
  COMMAND_LONG/INT, SET_ATTITUDE, the command receipts) with absurd values: NaN, inf,
  float32 max, stamps far in the future and the past, wrong target ids, wrong groups,
  negative ages.

Every datagram is accounted for: it reached the handler (``parsed``: at least one message
of it did) or the codec counted why not (``tests.harness.CODEC_REJECTIONS``; an empty
datagram is garbage); the handlers' own refusals are counted after that.

Run ``python tests/fuzz/fuzz_inbound.py --frames 100000 --seed 1``: a table per path of
frames, what became of them by kind, rejections by reason, and exceptions (the target is
0; any is a bug), then the ground station loop check: commands every tick and a finite
estimate under the fuzz.
"""

from __future__ import annotations

import argparse
import itertools
import math
import random
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from pymavlink.dialects.v20 import common as mavlink2

from gcs.control.remote import RemoteController
from gcs.model.scenario import Scenario, load_scenario
from gcs.wire import protocol, signing
from gcs.wire.signing import SigningConfig
from tests.harness import (
    CODEC_REJECTIONS,
    WALL0_NS,
    Setup,
    VirtualLoop,
    VirtualRun,
    codec_counts,
    datagram_outcome,
)

ROOT = Path(__file__).resolve().parents[2]
DEVICE = ROOT / "scenarios" / "device.toml"
KEY = bytes(range(7, 39))
#: Share of the ``random`` datagrams framed under a valid CRC (see the module docstring).
RANDOM_FRAMED = 0.5
#: The link id the ground station's fuzzer signs with: a stream of its own, judged apart
#: from the genuine vehicle's (whose newer timestamps would make its frames look replayed).
FUZZ_LINK_ID = 200
MSG_IDS = tuple(sorted(mavlink2.mavlink_map))

FLOAT32_MAX = 3.4028234663852886e38
ABSURD_FLOATS = (
    math.nan,
    math.inf,
    -math.inf,
    FLOAT32_MAX,
    -FLOAT32_MAX,
    1e-45,
    -0.0,
    0.0,
    1e30,
    -1e30,
    1e9,
    -1.0,
    1.0,
    0.5,
    3.0,
    4.0,
    255.0,
    283.0,
    1e-3,
)
INT_RANGES: dict[str, tuple[int, int]] = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
KINDS = ("random", "mutated", "any_id", "ours")


# --------------------------------------------------------------------------- values


def absurd_float(rnd: random.Random) -> float:
    if rnd.random() < 0.6:
        return rnd.choice(ABSURD_FLOATS)
    return rnd.uniform(-1e6, 1e6) if rnd.random() < 0.5 else rnd.gauss(0.0, 1.0)


def absurd_int(rnd: random.Random, kind: str) -> int:
    lo, hi = INT_RANGES[kind]
    r = rnd.random()
    if r < 0.3:
        return rnd.choice((lo, hi, 0, 1, max(lo, -1)))
    if r < 0.5:
        return rnd.randint(max(lo, -300), min(hi, 300))
    return rnd.randint(lo, hi)


def random_value(rnd: random.Random, kind: str, length: int) -> Any:
    """A value of a MAVLink field type (``length`` > 0: an array or a string)."""
    if kind == "char":
        n = max(1, length)
        return bytes(rnd.randrange(256) for _ in range(rnd.randint(0, n)))
    if kind in ("float", "double"):
        one: Callable[[], Any] = lambda: absurd_float(rnd)  # noqa: E731
    else:
        one = lambda: absurd_int(rnd, kind)  # noqa: E731
    if length:
        return [one() for _ in range(length)]
    return one()


def random_message(rnd: random.Random, msg_id: int | None = None) -> Any:
    """Any message of the dialect with random field values (valid for packing)."""
    if msg_id is None:
        msg_id = rnd.choice(MSG_IDS)
    cls = mavlink2.mavlink_map[msg_id]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args = [
        random_value(rnd, t, lengths[name])
        for name, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)
    ]
    return cls(*args)


# --------------------------------------------------------------------------- frames


def fix_frame(frame: bytes, key: bytes | None, state: signing.SigningState | None) -> bytes:
    """Make a (mutated) frame valid again: length byte, CRC, and (with a key) signature,
    under the link id and the next timestamp of ``state``."""
    if len(frame) < 12 or frame[0] != signing.MAGIC_V2:
        return frame
    signed = bool(frame[2] & signing.IFLAG_SIGNED)
    tail = signing.SIGNATURE_BLOCK_BYTES if signed else 0
    payload_len = len(frame) - 12 - tail
    if payload_len < 0 or payload_len > 255:
        return frame
    msg_id = int.from_bytes(frame[7:10], "little")
    cls = mavlink2.mavlink_map.get(msg_id)
    if cls is None:
        return frame
    body = bytearray(frame[: 10 + payload_len])
    body[1] = payload_len
    crc = mavlink2.x25crc(body[1:])
    crc.accumulate(bytes([cls.crc_extra]))
    out = bytes(body) + int(crc.crc).to_bytes(2, "little")
    if not signed:
        return out
    if key is None or state is None:
        return out + bytes(frame[-tail:])
    ts = state.next_timestamp(WALL0_NS)
    block = bytes([state.config.link_id]) + ts.to_bytes(6, "little")
    return out + block + signing.signature(key, out + block)


def random_frame(
    msg_id: int,
    payload: bytes,
    sender: tuple[int, int],
    key: bytes | None = None,
    state: signing.SigningState | None = None,
    seq: int = 0,
) -> bytes:
    """``payload`` as the message ``msg_id`` from ``sender`` (system, component) in a frame
    with a valid CRC, signed when ``key`` is given: random bytes that reach the handler."""
    flags = 0 if key is None else signing.IFLAG_SIGNED
    header = bytes([signing.MAGIC_V2, len(payload), flags, 0, seq, *sender])
    tail = b"" if key is None else bytes(signing.SIGNATURE_BLOCK_BYTES)
    return fix_frame(header + msg_id.to_bytes(3, "little") + payload + b"\0\0" + tail, key, state)


@dataclass
class FrameSource:
    """Seeded datagrams for one path (see the module docstring for the kinds).

    ``genuine`` holds recent frames of the path's real traffic (for mutations and
    replays); ``senders`` pack absurd messages (with the path's key when it signs);
    ``ours`` makes the targeted absurd messages.
    """

    rnd: random.Random
    senders: Sequence[protocol.MavlinkCodec]
    ours: Callable[[random.Random], Any]
    key: bytes | None = None
    genuine: list[bytes] = field(default_factory=list)
    weights: tuple[float, ...] = (0.2, 0.35, 0.2, 0.25)

    def __post_init__(self) -> None:
        # the sender's own signing state: one stream, one timestamp that never goes back
        self._fixer = None if self.key is None else self.senders[0].signing_state

    def remember(self, datagram: bytes) -> None:
        self.genuine.append(datagram)
        if len(self.genuine) > 400:
            del self.genuine[:200]

    def _encode(self, msg: Any) -> bytes:
        sender = self.senders[0] if self.rnd.random() < 0.8 else self.rnd.choice(self.senders)
        return sender.encode(msg, WALL0_NS)

    def next(self) -> tuple[str, bytes]:
        rnd = self.rnd
        kind = rnd.choices(KINDS, self.weights)[0]
        if kind == "mutated" and not self.genuine:
            kind = "any_id"
        if kind == "random" and rnd.random() < RANDOM_FRAMED:
            payload = rnd.randbytes(rnd.randint(1, 255))
            sender = (self.senders[0].system_id, self.senders[0].component_id)
            seq = rnd.randrange(256)
            return kind, random_frame(
                rnd.choice(MSG_IDS), payload, sender, self.key, self._fixer, seq
            )
        if kind == "random":
            n = rnd.choice((0, 1, 2, 5, 11, 12, 20, 40, 100, 280, rnd.randint(0, 600)))
            data = bytearray(rnd.randbytes(n))
            if data and rnd.random() < 0.6:
                data[0] = rnd.choice((0xFD, 0xFE))
            return kind, bytes(data)
        if kind == "any_id":
            msg = random_message(rnd)
            return kind, self._encode(msg)
        if kind == "ours":
            return kind, self._encode(self.ours(rnd))
        return kind, self.mutate(rnd.choice(self.genuine))

    def mutate(self, frame: bytes) -> bytes:
        rnd = self.rnd
        data = bytearray(frame)
        op = rnd.randrange(9)
        if op == 0 and data:  # bit flips
            for _ in range(rnd.randint(1, 4)):
                i = rnd.randrange(len(data))
                data[i] ^= 1 << rnd.randrange(8)
        elif op == 1 and data:  # truncation
            del data[rnd.randrange(len(data)) :]
        elif op == 2:  # junk appended
            data += rnd.randbytes(rnd.randint(1, 40))
        elif op == 3 and len(data) > 1:  # length byte
            data[1] = rnd.choice((0, 1, 255, rnd.randrange(256), max(0, data[1] - 1)))
        elif op == 4 and len(data) > 2:  # incompat / compat flags
            data[rnd.choice((2, 3))] = rnd.randrange(256)
        elif op == 5:  # two frames in one datagram
            data += rnd.choice(self.genuine)
        elif op == 6 and len(data) > 9:  # another message id, same payload
            data[7:10] = rnd.choice(MSG_IDS).to_bytes(3, "little")
        elif op == 7 and len(data) > 12:  # payload bytes set to absurd patterns
            i = rnd.randrange(10, len(data) - 2)
            pattern = rnd.choice(
                (
                    b"\xff\xff\x7f\x7f",
                    b"\x00\x00\xc0\x7f",
                    b"\xff" * 8,
                    b"\x00\x00\x80\x7f",
                    b"\x00" * 8,
                )
            )
            data[i : i + len(pattern)] = pattern
        else:  # a replay of the frame as it was
            return bytes(data)
        if rnd.random() < 0.5:
            # truncated/extended payloads keep a valid CRC: pymavlink zero-pads them
            return fix_frame(bytes(data), self.key, self._fixer)
        return bytes(data)


# --------------------------------------------------------------------------- absurd "ours"


def stamp_choice(rnd: random.Random, now_sample: int, unit: int, top: int) -> int:
    """A stamp in ``unit`` per sample: near now, far ahead/behind, or an extreme."""
    r = rnd.random()
    if r < 0.4:
        s = now_sample + rnd.randint(-20, 20)
    elif r < 0.6:
        s = now_sample + rnd.randint(50, 10**7)
    elif r < 0.75:
        s = now_sample - rnd.randint(50, 10**7)
    else:
        return rnd.choice((0, 1, top, top - 1, rnd.randint(0, top)))
    return min(top, max(0, s * unit))


def absurd_ours(rnd: random.Random, now_sample: Callable[[], int]) -> Any:
    """One of the messages our handlers use, with absurd values."""
    k = now_sample()
    pick = rnd.randrange(9)
    f = lambda: absurd_float(rnd)  # noqa: E731
    target = rnd.choice(
        ((1, 154), (0, 0), (255, 190), (1, 0), (2, 154), (rnd.randrange(256), rnd.randrange(256)))
    )
    if pick == 0:  # STATUS
        q = (
            [f() for _ in range(4)]
            if rnd.random() < 0.7
            else list(protocol.euler_to_quaternion(rnd.uniform(-3, 3), rnd.uniform(-3, 3), 0.0))
        )
        return mavlink2.MAVLink_gimbal_device_attitude_status_message(
            target[0],
            target[1],
            stamp_choice(rnd, k, 10, 2**32 - 1),
            absurd_int(rnd, "uint16_t"),
            q,
            f(),
            f(),
            f(),
            absurd_int(rnd, "uint32_t"),
            f(),
            f(),
            absurd_int(rnd, "uint8_t"),
        )
    if pick == 1:  # echo
        controls = [f() for _ in range(8)]
        if rnd.random() < 0.5:
            controls[:4] = [
                rnd.uniform(-1, 1),
                rnd.uniform(-1, 1),
                rnd.choice((-5.0, -1.0, 0.0, 3.0, 1e9, math.nan, 2.5, -1e30)),
                rnd.choice((0.0, 1.0, 2.0, 3.0, 7.0, -1.0, 1e30, math.nan)),
            ]
        return mavlink2.MAVLink_actuator_control_target_message(
            stamp_choice(rnd, k, 10_000, 2**64 - 1), rnd.choice((2, 2, 2, 0, 1, 255)), controls
        )
    if pick == 2:  # command
        return mavlink2.MAVLink_set_actuator_control_target_message(
            stamp_choice(rnd, k, 10_000, 2**64 - 1),
            rnd.choice((2, 2, 2, 0, 3, 255)),
            target[0],
            target[1],
            [f() for _ in range(8)],
        )
    if pick == 3:  # TIMESYNC: requests (tc1 = 0) and replies with absurd clocks
        tc1 = 0 if rnd.random() < 0.4 else absurd_int(rnd, "int64_t")
        return mavlink2.MAVLink_timesync_message(tc1, absurd_int(rnd, "int64_t"))
    if pick == 4:
        return mavlink2.MAVLink_heartbeat_message(
            absurd_int(rnd, "uint8_t"),
            absurd_int(rnd, "uint8_t"),
            absurd_int(rnd, "uint8_t"),
            absurd_int(rnd, "uint32_t"),
            absurd_int(rnd, "uint8_t"),
            absurd_int(rnd, "uint8_t"),
        )
    if pick == 5:  # COMMAND_LONG: request message with absurd ids
        command = rnd.choice((mavlink2.MAV_CMD_REQUEST_MESSAGE, absurd_int(rnd, "uint16_t")))
        p1 = rnd.choice((283.0, 0.0, -1.0, math.nan, math.inf, FLOAT32_MAX, f()))
        return mavlink2.MAVLink_command_long_message(
            target[0], target[1], command, absurd_int(rnd, "uint8_t"), p1, *[f() for _ in range(6)]
        )
    if pick == 6:  # COMMAND_INT
        return mavlink2.MAVLink_command_int_message(
            target[0],
            target[1],
            absurd_int(rnd, "uint8_t"),
            rnd.choice((mavlink2.MAV_CMD_REQUEST_MESSAGE, absurd_int(rnd, "uint16_t"))),
            absurd_int(rnd, "uint8_t"),
            absurd_int(rnd, "uint8_t"),
            rnd.choice((283.0, math.nan, f())),
            f(),
            f(),
            f(),
            absurd_int(rnd, "int32_t"),
            absurd_int(rnd, "int32_t"),
            f(),
        )
    if pick == 7:  # NAMED_VALUE_INT: the vehicle's command receipts, absurd counts
        name = getattr(protocol, "RECEIPTS_NAME", "CMD_RX").encode()
        return mavlink2.MAVLink_named_value_int_message(
            stamp_choice(rnd, k, 10, 2**32 - 1),
            name if rnd.random() < 0.8 else rnd.randbytes(rnd.randint(0, 10)),
            absurd_int(rnd, "int32_t"),
        )
    q = [f() for _ in range(4)]  # SET_ATTITUDE
    return mavlink2.MAVLink_gimbal_device_set_attitude_message(
        target[0], target[1], absurd_int(rnd, "uint16_t"), q, f(), f(), f()
    )


# --------------------------------------------------------------------------- results


@dataclass
class PathResult:
    """What one path did with the fuzz."""

    name: str
    frames: int = 0
    by_kind: Counter[str] = field(default_factory=Counter)
    #: (kind, outcome) of every fuzz datagram: ``parsed`` (a message of it reached the
    #: handler), the codec's reason (``tests.harness.datagram_outcome``)
    outcomes: Counter[tuple[str, str]] = field(default_factory=Counter)
    rejected: Counter[str] = field(default_factory=Counter)  #: codec and handler reasons
    exceptions: Counter[str] = field(default_factory=Counter)  #: "where: type at file:line"
    examples: dict[str, str] = field(default_factory=dict)
    elapsed_s: float = 0.0
    checks: dict[str, Any] = field(default_factory=dict)

    def caught(self, where: str, exc: BaseException, datagram: bytes) -> None:
        tb = traceback.extract_tb(exc.__traceback__)
        last = tb[-1] if tb else None
        sig = (
            f"{where}: {type(exc).__name__} at {Path(last.filename).name}:{last.lineno}"
            if last
            else where
        )
        self.exceptions[sig] += 1
        self.examples.setdefault(sig, f"{exc!r} datagram={datagram.hex()}")

    @property
    def exception_count(self) -> int:
        return sum(self.exceptions.values())

    @property
    def parsed(self) -> int:
        """Fuzz datagrams of which a message reached the handler."""
        return sum(n for (_, outcome), n in self.outcomes.items() if outcome == "parsed")

    def reached(self, kind: str) -> float:
        """Share of the fuzz datagrams of ``kind`` that reached the handler."""
        return self.outcomes[(kind, "parsed")] / max(1, self.by_kind[kind])

    def unaccounted(self) -> int:
        """Fuzz datagrams of which nothing says what became of them (the target is 0)."""
        told = sum(n for (_, outcome), n in self.outcomes.items() if outcome != "uncounted")
        return self.frames - told


def codec_rejections(c: protocol.CodecCounters) -> dict[str, int]:
    return {name: getattr(c, name) for name in CODEC_REJECTIONS}


# --------------------------------------------------------------------------- vehicle path


def fuzz_vehicle(
    scenario: Scenario, frames: int, seed: int, key: bytes | None = None
) -> PathResult:
    """``VehicleCore`` behind its codec: fuzz interleaved with a genuine command stream
    and a tick every few datagrams."""
    from sim_vehicle.vehicle import VehicleCore

    res = PathResult("vehicle" + (" (signed)" if key else ""))
    rnd = random.Random(seed)
    core = VehicleCore(scenario)
    gcs_cfg = None if key is None else SigningConfig(key, signing.GCS_FIRST_LINK_ID)
    codec = protocol.MavlinkCodec(
        protocol.VEHICLE_SYSTEM_ID,
        protocol.VEHICLE_COMPONENT_ID,
        signing=None if key is None else SigningConfig(key, signing.VEHICLE_LINK_ID),
    )
    gcs = protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID, signing=gcs_cfg)
    other = protocol.MavlinkCodec(rnd.randrange(256), rnd.randrange(256), signing=gcs_cfg)
    dt = scenario.dt_s
    source = FrameSource(rnd, [gcs, other], lambda r: absurd_ours(r, lambda: core.next_sample), key)
    full_scale = scenario.vehicle.input_full_scale
    bounded = True  # remote commands applied stay finite and within full scale
    started = time.perf_counter()
    quiet = np.errstate(over="ignore", invalid="ignore")  # the plant is not stabilised here
    quiet.__enter__()
    for i in range(frames):
        if i % 4 == 0:
            k = core.next_sample
            try:
                out = core.tick(k)
                for m in out.messages:
                    codec.encode(m, WALL0_NS + k * 10_000_000)
                if out.truth.mode in ("fresh", "hold"):
                    u = np.asarray(out.truth.u, dtype=float)
                    bounded &= bool(
                        np.all(np.isfinite(u))
                        and np.all(np.abs(u) <= np.asarray(full_scale) + 1e-9)
                    )
            except Exception as exc:
                res.caught("tick", exc, b"")
                core = VehicleCore(scenario)  # carry on from a fresh device
            u = np.full((protocol.N_AGES, 2), 0.1)
            genuine = gcs.encode(
                protocol.build_command(k + 1, u, full_scale, dt), WALL0_NS + k * 10_000_000
            )
            source.remember(genuine)
            handle_vehicle(core, codec, genuine, res, k)
        kind, data = source.next()
        res.frames += 1
        res.by_kind[kind] += 1
        res.outcomes[(kind, handle_vehicle(core, codec, data, res, core.next_sample))] += 1
    quiet.__exit__(None, None, None)
    res.elapsed_s = time.perf_counter() - started
    res.rejected.update(codec_rejections(codec.counters))
    c = core.counters
    res.rejected.update(
        {
            "commands_stale": c.commands_stale,
            "commands_invalid": c.commands_invalid,
            "commands_future": c.commands_future,
            "command_unsupported": c.command_unsupported,
            "ignored": c.ignored,
        }
    )
    # (the plant itself may diverge: the fuzz does not stabilise it)
    res.checks["commands_applied_within_full_scale"] = bounded
    return res


def handle_vehicle(
    core: Any, codec: protocol.MavlinkCodec, data: bytes, res: PathResult, k: int
) -> str:
    """One datagram into the vehicle; returns what the codec made of it."""
    now_s = k * core.dt_s
    before = codec_counts(codec.counters)
    try:
        messages = codec.decode(data, WALL0_NS + k * 10_000_000)
    except Exception as exc:
        res.caught("decode", exc, data)
        return "exception"
    for msg in messages:
        try:
            for reply in core.on_message(msg, now_s):
                codec.encode(reply, WALL0_NS + k * 10_000_000)
        except Exception as exc:
            res.caught(f"on_message {msg.get_type()}", exc, data)
    return datagram_outcome(before, codec_counts(codec.counters))


# --------------------------------------------------------------------------- emulator path


def fuzz_emulator(scenario: Scenario, frames: int, seed: int) -> PathResult:
    """The link emulator's core: every datagram offered on either direction is forwarded
    unchanged or dropped, whatever it holds."""
    from sim_vehicle.emulator import EmulatorCore

    res = PathResult("link emulator")
    rnd = random.Random(seed)
    core = EmulatorCore(scenario.sc, scenario.ca, seed)
    vehicle = protocol.MavlinkCodec(protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID)
    gcs = protocol.MavlinkCodec(protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID)
    signed = protocol.MavlinkCodec(
        protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID, signing=SigningConfig(KEY, 1)
    )
    now = [0.0]
    source = FrameSource(
        rnd, [vehicle, gcs, signed], lambda r: absurd_ours(r, lambda: round(now[0] / scenario.dt_s))
    )
    offered: dict[tuple[str, int], bytes] = {}
    altered = 0
    started = time.perf_counter()
    for i in range(frames):
        now[0] += rnd.choice((0.0, 0.0001, 0.001, 0.003, 0.01))
        if i % 3 == 0:
            k = round(now[0] / scenario.dt_s)
            y = np.array([0.01, 0.0, 0.02, 0.0])
            source.remember(vehicle.encode(protocol.build_status(k, scenario.dt_s, y, "full", 0)))
        kind, data = source.next()
        res.frames += 1
        res.by_kind[kind] += 1
        direction = rnd.choice(("sc", "ca"))
        before = codec_counts(core._codec.counters)
        try:
            fate = core.offer(direction, data, now[0], has_peer=rnd.random() < 0.95)
            # the emulator only reads the frames: parsed, they are not "messages" it takes
            outcome = datagram_outcome(before, codec_counts(core._codec.counters))
            res.outcomes[(kind, "parsed" if fate.info.msg_ids else outcome)] += 1
            if not fate.dropped:
                offered[(direction, fate.index)] = data
            for d in core.pop_due(now[0]):
                if offered.get((d.direction, d.fate_index)) != d.datagram:
                    altered += 1
        except Exception as exc:
            res.caught("offer", exc, data)
    res.elapsed_s = time.perf_counter() - started
    c = core._codec.counters
    res.rejected.update({"garbage": c.garbage, "bad_crc": c.bad_crc, "unknown": c.unknown})
    for st in core.stats.values():
        for reason, n in st.dropped.items():
            res.rejected[f"dropped_{reason}"] += n
    res.checks["forwarded_unchanged"] = altered == 0
    return res


# --------------------------------------------------------------------------- station path


_SCHEDULES: dict[str, Any] = {}


def remote_controller(scenario: Scenario) -> RemoteController:
    """The remote controller with the nominal (LQR) schedule: no LMIs, fast to make (and
    made once per scenario)."""
    from gcs.design.designer import nominal_schedule

    schedule = _SCHEDULES.get(scenario.fingerprint)
    if schedule is None:
        schedule = nominal_schedule(scenario, lag=scenario.sc.settings.tau_max)
        _SCHEDULES[scenario.fingerprint] = schedule
    return RemoteController(schedule)


def fresh_share(run: VirtualRun, settle_samples: int = 100) -> float:
    """Share of the vehicle's samples that used a fresh command, once the loop has had
    ``settle_samples`` to close."""
    modes = [truth.mode for _, truth in run.truth[settle_samples:]]
    return sum(mode == "fresh" for mode in modes) / max(1, len(modes))


def fuzz_station(
    scenario: Scenario, frames: int, seed: int, key: bytes | None = None, per_sample: int = 10
) -> PathResult:
    """The ground station behind its codec, ``per_sample`` fuzz datagrams per vehicle sample
    between the genuine stream; checks the loop's output against a run without fuzz."""
    res = PathResult("ground station" + (" (signed)" if key else ""))
    rnd = random.Random(seed)
    duration_s = max(3.0, frames / per_sample * scenario.dt_s + 1.0)
    setup = Setup(seed=seed, key=key, keep_all=False)
    clean = VirtualLoop(scenario, remote_controller(scenario), setup).run(duration_s)
    loop = VirtualLoop(scenario, remote_controller(scenario), setup, on_exception=res.caught)
    cfg = None if key is None else SigningConfig(key, FUZZ_LINK_ID)
    vehicle = protocol.MavlinkCodec(
        protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID, signing=cfg
    )
    other = protocol.MavlinkCodec(rnd.randrange(256), rnd.randrange(256), signing=cfg)
    now_sample = [0]
    source = FrameSource(
        rnd, [vehicle, other], lambda r: absurd_ours(r, lambda: now_sample[0]), key
    )
    nonfinite = [0]

    def each_sample(lp: VirtualLoop, k: int, at: int) -> None:
        now_sample[0] = k
        if not np.all(np.isfinite(lp.station.controller.state.estimate)):
            nonfinite[0] += 1
        for _, data in itertools.islice(reversed(lp.result.delivered), 3):
            source.remember(data)
        for _ in range(per_sample):
            if res.frames >= frames:
                return
            kind, data = source.next()
            res.frames += 1
            res.by_kind[kind] += 1
            lp.inject(at + rnd.randrange(lp.dt_ns), data, label=kind)

    started = time.perf_counter()
    run = loop.run(duration_s, each_sample)
    res.elapsed_s = time.perf_counter() - started
    res.outcomes.update(run.injected)
    st = loop.station
    res.rejected.update(codec_rejections(loop.station_codec.counters))
    res.rejected.update({f"station_{k}": v for k, v in st.rejected.items()})
    res.rejected["station_ignored"] += st.ignored
    stamped = all(t.command is not None and t.command.stamp == t.sample + 1 for t in run.ticks)
    res.checks.update(
        {
            "ticks": len(run.ticks),
            "ticks_clean": len(clean.ticks),
            "commands_every_tick": bool(run.ticks) and stamped and run.timer_errors == 0,
            "skipped": sum(t.skipped for t in run.ticks),
            "nonfinite_estimates": nonfinite[0],
            "fresh": fresh_share(run),
            "fresh_clean": fresh_share(clean),
            "slowest_timer_ms": run.slowest_timer_ms,
            "slowest_timer_ms_clean": clean.slowest_timer_ms,
        }
    )
    return res


def flood_compare(
    scenario: Scenario, duration_s: float, seed: int, factor: int = 10, key: bytes | None = None
) -> tuple[VirtualRun, VirtualRun, int]:
    """The loop without and with a flood of ``factor`` times the genuine sensor rate of
    duplicates and stale copies of genuine sensor packets and echoes (as an unsigned
    replayer would send them; with ``key`` the codec refuses them first). Returns both
    runs and the number of datagrams injected."""
    setup = Setup(seed=seed, key=key)
    baseline = VirtualLoop(scenario, remote_controller(scenario), setup).run(duration_s)
    rnd = random.Random(seed)
    injected = [0]
    flooded_ids = (
        protocol.MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS,
        protocol.MSG_ID_ACTUATOR_CONTROL_TARGET,
    )

    past: list[bytes] = []  # the newest genuine sensor packets and echoes
    taken = [0]  # of the datagrams delivered

    def flood(lp: VirtualLoop, k: int, at: int) -> None:
        delivered = lp.result.delivered
        for _, d in itertools.islice(delivered, taken[0], None):
            if int.from_bytes(d[7:10], "little") in flooded_ids:
                past.append(d)
        taken[0] = len(delivered)
        del past[:-2000]
        if not past:
            return
        for _ in range(factor * 2):  # a sample brings about two genuine datagrams
            if rnd.random() < 0.5:
                data = past[-1 - rnd.randrange(min(len(past), 8))]  # duplicates
            else:
                data = past[rnd.randrange(len(past))]  # stale: any earlier one
            lp.inject(at + rnd.randrange(lp.dt_ns), data, label="flood")
            injected[0] += 1

    flooded = VirtualLoop(scenario, remote_controller(scenario), setup).run(duration_s, flood)
    return baseline, flooded, injected[0]


# --------------------------------------------------------------------------- table

OUTCOMES = ("parsed", *CODEC_REJECTIONS, "exception", "uncounted")


def table(results: Sequence[PathResult]) -> str:
    lines = []
    for r in results:
        lines.append(f"== {r.name}: {r.frames} frames in {r.elapsed_s:.1f} s")
        lines.append(f"   reached the handler: {r.parsed}; unaccounted: {r.unaccounted()}")
        for k in KINDS:
            became = ", ".join(f"{o} {r.outcomes[(k, o)]}" for o in OUTCOMES if r.outcomes[(k, o)])
            lines.append(
                f"     {k:8} {r.by_kind[k]:6d} frames, {100 * r.reached(k):5.1f} % reached: "
                f"{became or '-'}"
            )
        rejected = ", ".join(f"{k} {v}" for k, v in sorted(r.rejected.items()) if v)
        lines.append(f"   rejected: {rejected or 'none'}")
        lines.append(f"   exceptions: {r.exception_count}")
        for sig, n in r.exceptions.most_common():
            lines.append(f"     {n:6d}  {sig}")
            lines.append(f"             e.g. {r.examples[sig][:300]}")
        for k, v in r.checks.items():
            lines.append(f"   check {k}: {v:.4g}" if isinstance(v, float) else f"   check {k}: {v}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=10_000, help="fuzz datagrams per path")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--scenario", default=str(DEVICE))
    p.add_argument(
        "--paths",
        default="vehicle,vehicle-signed,emulator,station,station-signed",
        help="comma-separated paths to fuzz ('' for none: the flood only)",
    )
    p.add_argument(
        "--flood",
        type=float,
        default=10.0,
        help="seconds of the duplicate/stale flood comparison (0: skip)",
    )
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario)
    runs: dict[str, Callable[[], PathResult]] = {
        "vehicle": lambda: fuzz_vehicle(scenario, args.frames, args.seed),
        "vehicle-signed": lambda: fuzz_vehicle(scenario, args.frames, args.seed + 1, KEY),
        "emulator": lambda: fuzz_emulator(scenario, args.frames, args.seed + 2),
        "station": lambda: fuzz_station(scenario, args.frames, args.seed + 3),
        "station-signed": lambda: fuzz_station(scenario, args.frames, args.seed + 4, KEY),
    }
    results = []
    for name in [p for p in args.paths.split(",") if p]:
        result = runs[name]()
        print(table([result]), flush=True)
        results.append(result)
    failed = sum(r.exception_count + r.unaccounted() for r in results)
    if args.flood > 0:
        base, flooded, injected = flood_compare(scenario, args.flood, args.seed)
        same = base.commands() == flooded.commands()
        print(
            f"== flood: {injected} duplicate/stale sensor packets and echoes "
            f"({injected / max(1, len(base.ticks)):.0f} per tick) over {len(base.ticks)} "
            f"ticks: commands {'identical' if same else 'DIFFERENT'} sample by sample "
            f"({len(base.ticks)} vs {len(flooded.ticks)})"
        )
        failed += 0 if same else 1
    loop_ok = all(
        r.checks.get("commands_every_tick", True) and not r.checks.get("nonfinite_estimates", 0)
        for r in results
    )
    print(
        f"exceptions total: {sum(r.exception_count for r in results)}; unaccounted datagrams "
        f"{sum(r.unaccounted() for r in results)}; loop checks {'OK' if loop_ok else 'FAILED'}"
    )
    return 0 if failed == 0 and loop_ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
