"""Scenario values set from the command line by key path: ``links.sc.arrival=0.5``,
``faults.theta[1]=0.8``, or a grid of them, ``links.sc.arrival=0.2:0.9:0.05``.

An override changes the scenario's TOML document before it is validated, so an overridden
scenario is checked exactly as a file is: a value out of range, or a key the scenario file
does not have, is one line naming the key (``--over links.sc.arrival: must be <= 1, got
1.2``). Several keys separated by commas take the same value together
(``links.sc.arrival,links.ca.arrival=0.2:0.9:0.1``: both links at once).
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from gcs.errors import UsageError
from gcs.model.scenario import Scenario, ScenarioError, parse_scenario

#: One part of a key path: a name and optional list indices, ``theta[1]``.
_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")
#: More grid points than this is a typo, not a sweep.
MAX_POINTS = 10_000


@dataclass(frozen=True)
class Axis:
    """One swept dimension: the keys it sets (together) and its values."""

    keys: tuple[str, ...]
    values: tuple[float, ...]

    @property
    def label(self) -> str:
        return ",".join(self.keys)


def parse_axis(text: str, option: str = "--over") -> Axis:
    """``KEY[,KEY...]=START:STOP:STEP`` (STOP included) or ``KEY=VALUE[,VALUE...]``."""
    keys_text, sep, grid = text.partition("=")
    if not sep or not keys_text or not grid:
        raise UsageError(f"{option}: expected KEY=START:STOP:STEP, got {text!r}")
    keys = tuple(k.strip() for k in keys_text.split(","))
    for key in keys:
        _path(key, option)
    where = f"{option} {keys_text}"
    try:
        if ":" in grid:
            parts = [float(v) for v in grid.split(":")]
            if len(parts) != 3:
                raise ValueError
            values = _grid(parts[0], parts[1], parts[2], where)
        else:
            values = tuple(float(v) for v in grid.split(","))
    except ValueError:
        raise UsageError(f"{where}: expected numbers START:STOP:STEP, got {grid!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise UsageError(f"{where}: values must be finite, got {grid!r}")
    return Axis(keys, values)


def _grid(start: float, stop: float, step: float, where: str) -> tuple[float, ...]:
    if not step > 0:
        raise UsageError(f"{where}: STEP must be > 0, got {step:g}")
    if stop < start:
        raise UsageError(f"{where}: STOP {stop:g} is below START {start:g}")
    count = math.floor((stop - start) / step + 1e-9) + 1
    if count > MAX_POINTS:
        raise UsageError(f"{where}: {count} values (at most {MAX_POINTS})")
    # rounded so that 0.2 + 3 * 0.05 prints and compares as 0.35
    return tuple(round(start + i * step, 12) for i in range(count))


def _path(key: str, option: str) -> list[str | int]:
    """``faults.theta[1]`` as ``["faults", "theta", 1]``."""
    out: list[str | int] = []
    for part in key.split("."):
        m = _PART.match(part)
        if m is None:
            raise UsageError(
                f"{option} {key}: not a key path (e.g. links.sc.arrival, faults.theta[1])"
            )
        out.append(m.group(1))
        out += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return out


def apply_overrides(
    data: Mapping[str, Any], values: Mapping[str, float], option: str = "--over"
) -> dict[str, Any]:
    """A copy of the TOML document ``data`` with each key path set to its value."""
    out = copy.deepcopy(dict(data))
    for key, value in values.items():
        path = _path(key, option)
        node: Any = out
        for i, part in enumerate(path[:-1]):
            nxt = path[i + 1]
            if isinstance(part, int):
                if not isinstance(node, list) or part >= len(node):
                    raise UsageError(f"{option} {key}: no element [{part}] in the scenario")
                node = node[part]
                continue
            if not isinstance(node, dict):
                raise UsageError(f"{option} {key}: {part!r} is not inside a table")
            if part not in node:  # a table the file leaves to its defaults
                if isinstance(nxt, int):
                    raise UsageError(f"{option} {key}: the scenario has no {part}")
                node[part] = {}
            node = node[part]
        last = path[-1]
        if isinstance(last, int):
            if not isinstance(node, list) or last >= len(node):
                raise UsageError(f"{option} {key}: no element [{last}] in the scenario")
            node[last] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise UsageError(f"{option} {key}: {last!r} is not inside a table")
    return out


def overridden(
    data: Mapping[str, Any], path: str, values: Mapping[str, float], option: str = "--over"
) -> Scenario:
    """The scenario of ``data`` (read from ``path``) with ``values`` set and validated."""
    try:
        return parse_scenario(apply_overrides(data, values, option), path)
    except ScenarioError as exc:
        keys = ",".join(values)
        raise UsageError(f"{option} {keys}: {exc.field}: {exc.message}") from None


def grid_points(axes: Sequence[Axis]) -> list[dict[str, float]]:
    """Every combination of the axes' values, the first axis slowest, as key -> value."""
    points: list[dict[str, float]] = [{}]
    for axis in axes:
        points = [{**p, **dict.fromkeys(axis.keys, v)} for p in points for v in axis.values]
    if len(points) > MAX_POINTS:
        raise UsageError(f"--over: {len(points)} grid points (at most {MAX_POINTS})")
    return points
