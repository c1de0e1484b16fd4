"""Shared pieces of the benchmark scripts: the machine line, tables, gains, percentiles."""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def machine() -> str:
    """One line on where a number was measured: CPU model, cores, Python, numpy, load."""
    model = platform.processor() or "unknown CPU"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    import numpy

    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    return (
        f"{model}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"numpy {numpy.__version__}, load average {load}"
    )


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A Markdown table (pastes into docs/benchmarks.md as it is)."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q`` quantile (0..1) by the nearest rank (no interpolation)."""
    ordered = sorted(values)
    if not ordered:
        return float("nan")
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def median(values: Sequence[float]) -> float:
    return statistics.median(values) if values else float("nan")


def load_gains(scenario: Any, path: str | None) -> tuple[Any, str]:
    """The gain schedule for ``scenario``: from ``path``, else designed once and cached (as
    ``gcs demo`` does; about a minute the first time), else None when the design certifies
    nothing. Returns ``(schedule or None, where it came from)``."""
    from gcs.control.gains import GainSchedule

    if path is not None:
        return GainSchedule.load(path, scenario.fingerprint), path
    from gcs.design.cache import gains_for

    found, why = gains_for(scenario)
    if found is None:
        return None, why
    return GainSchedule.load(found, scenario.fingerprint), "designed (cached)"


def required_gains(scenario: Any, scenario_path: str, path: str | None) -> tuple[Any, str]:
    """:func:`load_gains`, ending the benchmark with one line when there are none."""
    schedule, where = load_gains(scenario, path)
    if schedule is None:
        raise SystemExit(f"{scenario_path}: no gains ({where}); pass --gains")
    return schedule, where
