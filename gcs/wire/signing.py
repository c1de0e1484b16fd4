"""MAVLink 2 message signing: the key, the signature and the receiver's replay window.

Sans-IO: nothing here reads a clock or a socket (times are passed in); :func:`load_key`
reads the key file once at start-up, like :func:`gcs.model.scenario.load_scenario`. The codec
(:class:`gcs.wire.protocol.MavlinkCodec`) signs what it sends and checks what it receives with a
:class:`SigningState`. See docs/signing.md.

A signed frame is a MAVLink 2 frame with incompat flag 0x01 and a 13-byte block appended:
``link_id`` (1 byte), ``timestamp`` (6 bytes, little-endian, 10 us units since
2015-01-01 00:00 GMT) and ``signature`` = the first 6 bytes of
``SHA-256(secret_key + header + payload + CRC + link_id + timestamp)``.

Replays. The specification keeps one timestamp per stream ``(link_id, system, component)``
and rejects anything not newer. Our links reorder packets (the link emulator does so on
purpose), and that rule would reject every packet overtaken by a newer one. The receiver
here keeps a sliding window per stream instead, as IPsec and DTLS do: the ``window`` most
recent accepted timestamps are remembered, and a frame is accepted when its timestamp is
newer than every timestamp that left the window and is not among those in it. So every
(stream, timestamp) is accepted at most once (a duplicate or a replay is refused), and a
packet overtaken by fewer than ``window`` newer packets of its stream is still accepted.
A frame of a stream not seen before is refused when its timestamp is more than a minute
older than ours, as the specification says.
"""

from __future__ import annotations

import bisect
import hashlib
import hmac
import secrets
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from gcs.errors import UsageError

#: 2015-01-01 00:00:00 GMT, the origin of signing timestamps, in Unix seconds.
MAVLINK_EPOCH_UNIX_S = 1_420_070_400
#: One signing timestamp unit (10 us) in ns.
TIMESTAMP_UNIT_NS = 10_000
KEY_BYTES = 32
SIGNATURE_BYTES = 6
#: link_id (1) + timestamp (6) + signature (6).
SIGNATURE_BLOCK_BYTES = 13
#: Incompat flag of a signed frame.
IFLAG_SIGNED = 0x01
MAGIC_V2 = 0xFD
#: Largest timestamp the 48 bits hold; a peer's timestamp beyond half of it (the year 2059)
#: is not adopted as ours, so that a peer with a broken clock cannot exhaust our timestamps.
MAX_TIMESTAMP = 2**48 - 1
#: A new stream's first timestamp may be at most this much older than ours (1 minute).
NEW_STREAM_MAX_AGE = 60 * 1_000_000_000 // TIMESTAMP_UNIT_NS
#: Accepted timestamps remembered per stream (see the module docstring).
DEFAULT_REPLAY_WINDOW = 128
#: Link ids: each side signs with its own; streams are told apart by (link, system,
#: component), so the ground station's link ids (one per vehicle, from 0) may repeat the
#: vehicle's without confusion.
VEHICLE_LINK_ID = 1
GCS_FIRST_LINK_ID = 0

KEY_FILE_HELP = (
    "file holding the 32-byte MAVLink 2 signing key (64 hex characters, as "
    "written by gcs keygen, or 32 raw bytes); sign everything sent and refuse "
    "unsigned, badly signed and replayed frames (default: no signing)"
)


# --------------------------------------------------------------------------- keys


def parse_key(data: bytes, where: str) -> bytes:
    """The secret key held by a key file's contents.

    Accepted: 64 hex characters (surrounding whitespace ignored), or exactly 32 raw bytes.
    ``where`` names the file in the error (a :class:`UsageError`).
    """
    text = data.strip()
    if text and all(c in b"0123456789abcdefABCDEF" for c in text):
        if len(text) != 2 * KEY_BYTES:
            raise UsageError(
                f"{where}: signing key: expected {2 * KEY_BYTES} hex characters, found {len(text)}"
            )
        key = bytes.fromhex(text.decode("ascii"))
    elif len(data) == KEY_BYTES:
        key = bytes(data)
    elif not text:
        raise UsageError(f"{where}: signing key: file is empty")
    else:
        raise UsageError(
            f"{where}: signing key: expected {2 * KEY_BYTES} hex characters "
            f"(gcs keygen) or {KEY_BYTES} raw bytes, found {len(data)} bytes "
            "that are neither"
        )
    if not any(key):
        # SETUP_SIGNING uses an all-zero key to mean "signing off"
        raise UsageError(f"{where}: signing key: all zeros (not a key)")
    return key


def load_key(path: str | Path) -> bytes:
    """Read and check a key file; a missing, unreadable or malformed file is a UsageError
    naming it."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise UsageError(f"{p}: signing key: no such file") from None
    except IsADirectoryError:
        raise UsageError(f"{p}: signing key: is a directory") from None
    except OSError as exc:
        raise UsageError(f"{p}: signing key: cannot read ({exc.strerror or exc})") from None
    return parse_key(data, str(p))


def new_key() -> bytes:
    """A fresh random key (from :mod:`secrets`)."""
    while True:
        key = secrets.token_bytes(KEY_BYTES)
        if any(key):
            return key


def format_key(key: bytes) -> str:
    """The key file's text: 64 lowercase hex characters and a newline."""
    return key.hex() + "\n"


def key_id(key: bytes) -> str:
    """A short public name of a key (8 hex characters of a hash of it): two ends can check
    that they hold the same key without showing it."""
    return hashlib.sha256(b"gimbal-ftc signing key id\x00" + key).hexdigest()[:8]


# --------------------------------------------------------------------------- frames


def timestamp_of(unix_ns: int) -> int:
    """Signing timestamp (10 us units since 2015-01-01 GMT) of a Unix time in ns."""
    return max(0, (int(unix_ns) - MAVLINK_EPOCH_UNIX_S * 1_000_000_000) // TIMESTAMP_UNIT_NS)


def signature(key: bytes, signed_part: bytes) -> bytes:
    """The 6-byte signature of ``signed_part`` (the frame up to and including the
    timestamp)."""
    return hashlib.sha256(key + signed_part).digest()[:SIGNATURE_BYTES]


@dataclass(frozen=True)
class SignatureBlock:
    """The 13 bytes at the end of a signed frame."""

    link_id: int
    timestamp: int
    signature: bytes


def is_signed(frame: bytes) -> bool:
    """A MAVLink 2 frame with the signed flag (MAVLink 1 frames cannot be signed)."""
    return len(frame) >= 3 and frame[0] == MAGIC_V2 and bool(frame[2] & IFLAG_SIGNED)


def signature_block(frame: bytes) -> SignatureBlock | None:
    """The signature block of a signed frame (None when the frame is not signed)."""
    if not is_signed(frame) or len(frame) < 10 + 2 + SIGNATURE_BLOCK_BYTES:
        return None
    return SignatureBlock(
        link_id=frame[-13],
        timestamp=int.from_bytes(frame[-12:-6], "little"),
        signature=bytes(frame[-6:]),
    )


# --------------------------------------------------------------------------- replay window


class ReplayWindow:
    """Accepted timestamps of one stream: the ``size`` most recent, and the floor below
    which everything counts as seen (the newest timestamp that left the window)."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError("replay window must hold at least one timestamp")
        self.size = size
        self._recent: list[int] = []  # sorted
        self._floor = -1

    def seen(self, timestamp: int) -> bool:
        """True when ``timestamp`` was accepted before or is older than the window."""
        if timestamp <= self._floor:
            return True
        i = bisect.bisect_left(self._recent, timestamp)
        return i < len(self._recent) and self._recent[i] == timestamp

    def add(self, timestamp: int) -> None:
        """Remember an accepted timestamp (one :meth:`seen` said was new)."""
        bisect.insort(self._recent, timestamp)
        if len(self._recent) > self.size:
            self._floor = self._recent.pop(0)

    @property
    def newest(self) -> int | None:
        return self._recent[-1] if self._recent else None

    @property
    def floor(self) -> int:
        return self._floor


# --------------------------------------------------------------------------- endpoint state


@dataclass(frozen=True)
class SigningConfig:
    """Signing of one endpoint: the shared key, our link id, the replay window size."""

    key: bytes
    link_id: int = 0
    replay_window: int = DEFAULT_REPLAY_WINDOW

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes, got {len(self.key)}")
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"link id must be 0..255, got {self.link_id}")
        if self.replay_window < 1:
            raise ValueError("replay window must be at least 1")


class Verdict(Enum):
    """What the receiver decided about one frame."""

    ACCEPTED = "accepted"
    UNSIGNED = "unsigned"  # no signature (MAVLink 1, or the signed flag clear)
    BAD_SIGNATURE = "bad_signature"  # signed with another key, or altered on the way
    REPLAYED = "replayed"  # good signature, timestamp seen before (a duplicate or a replay)


class SigningState:
    """Our signing timestamp and every stream's replay window.

    The timestamp we sign with never goes back: each frame takes the largest of our last
    one plus 1, the wall clock given, and the newest timestamp accepted from a peer.
    """

    def __init__(self, config: SigningConfig) -> None:
        self.config = config
        self._timestamp = 0  # the last we used, or the newest accepted (if larger)
        self._streams: dict[tuple[int, int, int], ReplayWindow] = {}

    @property
    def timestamp(self) -> int:
        return self._timestamp

    @property
    def streams(self) -> int:
        return len(self._streams)

    def next_timestamp(self, now_unix_ns: int) -> int:
        """The timestamp to sign the next frame with, sent at ``now_unix_ns``."""
        ts = max(self._timestamp + 1, timestamp_of(now_unix_ns))
        self._timestamp = ts
        return ts

    def check(
        self, frame: bytes, system: int, component: int, now_unix_ns: int | None = None
    ) -> Verdict:
        """Verify one received frame (whole, as parsed) from ``system``/``component``.

        The signature is checked first, and only a frame with a good one changes any state:
        a forged frame cannot move a stream's window (it would block the real sender).
        """
        block = signature_block(frame)
        if block is None:
            return Verdict.UNSIGNED
        expected = signature(self.config.key, bytes(frame[:-SIGNATURE_BYTES]))
        if not hmac.compare_digest(expected, block.signature):
            return Verdict.BAD_SIGNATURE
        stream = (block.link_id, system, component)
        window = self._streams.get(stream)
        if window is None:
            ours = self._timestamp
            if now_unix_ns is not None:
                ours = max(ours, timestamp_of(now_unix_ns))
            if block.timestamp + NEW_STREAM_MAX_AGE < ours:
                return Verdict.REPLAYED
            window = self._streams[stream] = ReplayWindow(self.config.replay_window)
        elif window.seen(block.timestamp):
            return Verdict.REPLAYED
        window.add(block.timestamp)
        if block.timestamp <= MAX_TIMESTAMP // 2:
            self._timestamp = max(self._timestamp, block.timestamp)
        return Verdict.ACCEPTED
