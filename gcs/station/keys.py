"""The operator's keys on the screen, as pointing requests (sans-IO).

The screen's key thread turns what the terminal sends into :class:`Key` values
(:func:`keys_in`); the runtime hands each to :func:`press` on the loop's thread, for the
vehicle shown. Steps are clamped to the certified range (the screen says so), never refused.
"""

from __future__ import annotations

import enum
import math

from gcs.station.reference import KEYS, CameraReference, PointingDecision

#: Camera step of the arrow keys, and the finer step of + and -.
STEP_RAD = math.radians(1.0)
FINE_STEP_RAD = math.radians(0.1)
#: The screen's help line for these keys.
HELP = "↑↓ ±1° +- ±0.1° c centre r script"


class Key(enum.Enum):
    UP = "↑"
    DOWN = "↓"
    FINE_UP = "+"
    FINE_DOWN = "-"
    CENTRE = "c"
    SCRIPT = "r"


_BYTES: dict[bytes, Key] = {
    b"\x1b[A": Key.UP,
    b"\x1bOA": Key.UP,
    b"\x1b[B": Key.DOWN,
    b"\x1bOB": Key.DOWN,
    b"+": Key.FINE_UP,
    b"=": Key.FINE_UP,  # + without shift
    b"-": Key.FINE_DOWN,
    b"c": Key.CENTRE,
    b"C": Key.CENTRE,
    b"r": Key.SCRIPT,
    b"R": Key.SCRIPT,
}


def keys_in(data: bytes) -> list[Key]:
    """The keys in what the terminal sent at once (arrows are escape sequences; anything
    else, q included, is not a pointing key)."""
    keys: list[Key] = []
    i = 0
    while i < len(data):
        for length in (3, 1):
            key = _BYTES.get(data[i : i + length])
            if key is not None:
                keys.append(key)
                i += length
                break
        else:
            i += 1
    return keys


def press(reference: CameraReference, key: Key, now_ns: int) -> PointingDecision:
    """What ``key`` asks of the reference."""
    via = f"key {key.value}"
    if key is Key.SCRIPT:
        return reference.release(KEYS, via, now_ns)
    if key is Key.CENTRE:
        return reference.point(0.0, KEYS, via, now_ns, clamp=True)
    delta = {
        Key.UP: STEP_RAD,
        Key.DOWN: -STEP_RAD,
        Key.FINE_UP: FINE_STEP_RAD,
        Key.FINE_DOWN: -FINE_STEP_RAD,
    }[key]
    return reference.step(delta, KEYS, via, now_ns)
