"""Units and numbers for people, shared by every layer."""

from __future__ import annotations

import math

#: Nanoseconds in a second (clocks here count integer nanoseconds).
NS_PER_S = 1_000_000_000
#: What the screen and reports show for a number that is not known (or not finite).
DASH = "–"


def number(
    value: float | int | None, spec: str = ".3f", unit: str = "", missing: str = DASH
) -> str:
    """``value`` formatted with ``spec`` and its unit; ``missing`` when unknown or not
    finite (command-line output uses ``-``, which scripts read)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return missing
    text = format(value, spec)
    return f"{text} {unit}" if unit else text
