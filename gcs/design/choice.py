"""Which scenario ``gcs demo`` flies, with which gains, and the reasons it gives.

The scenario given, else the first default whose design certifies the scenario's own
faults: ``paper.toml`` (the paper's example), then ``device.toml`` (the paper's faults with
the device's full sensor report). When a default's design certifies only part of its
faults, the next is tried; when none is fully certified, the first that has gains is
flown and the demo says so.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from gcs.control.gains import CertifiedSet, GainSchedule
from gcs.design.cache import GainsCache, gains_for
from gcs.errors import UsageError
from gcs.model.scenario import Scenario, load_scenario

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"
DEFAULT_CHOICES = ("paper.toml", "device.toml")
#: Slack at the certified box's bounds: they are computed (``hi - scale * (hi - lo)``), so a
#: fault that sits on a bound may differ from it in the last digits.
BOUND_SLACK = 1e-9

#: Gains of a scenario: the schedule's file, or None, and where it came from or why not.
GainsSource = Callable[[Scenario], tuple[Path | None, str]]


@dataclass(frozen=True)
class Choice:
    """The scenario to fly, its gains, and the line that says why."""

    scenario: Scenario
    gains_path: Path
    reason: str


def covers(scenario: Scenario, certified: CertifiedSet) -> str | None:
    """Why ``certified`` misses a fault of the scenario's timeline (None: it covers them)."""
    box = certified.box
    camera = scenario.plant.camera_output_index
    states = [scenario.faults.initial, *(e.state for e in scenario.faults.timeline)]
    for st in states:
        for i, theta in enumerate(st.theta):
            if not box.theta_min[i] - BOUND_SLACK <= theta <= box.theta_max[i] + BOUND_SLACK:
                return (
                    f"actuator {i + 1} effectiveness {theta:g} outside the certified "
                    f"[{box.theta_min[i]:.3f}, {box.theta_max[i]:.3f}]"
                )
        omega = st.omega[camera]
        if not box.omega_min - BOUND_SLACK <= omega <= box.omega_max + BOUND_SLACK:
            return (
                f"sensor effectiveness {omega:g} outside the certified "
                f"[{box.omega_min:.3f}, {box.omega_max:.3f}]"
            )
    nonlinear = (
        scenario.faults.actuator_nonlinearity.gain != 0.0
        or scenario.faults.sensor_nonlinearity.gain != 0.0
    )
    if nonlinear and box.sector_scale < 1.0:
        return f"nonlinearity sectors certified only x{box.sector_scale:.3f}"
    return None


def choose(scenario_path: str | None, gains: GainsSource = gains_for) -> Choice:
    """The scenario to fly (``scenario_path``, else a default) and its gains.

    A given scenario without gains, or no default with any, is a :class:`UsageError`
    saying why.
    """
    if scenario_path is not None:
        scenario = load_scenario(scenario_path)
        path, why = gains(scenario)
        if path is None:
            raise UsageError(f"{scenario_path}: {why}")
        return Choice(scenario, path, f"scenario {scenario_path}; gains {why}")
    reasons: list[str] = []
    fallback: tuple[Scenario, Path, str] | None = None
    for name in DEFAULT_CHOICES:
        scenario = load_scenario(SCENARIO_DIR / name)
        path, why = gains(scenario)
        if path is None:
            reasons.append(f"{name}: {why}")
            continue
        certified = GainSchedule.load(path, fingerprint=scenario.fingerprint).certified
        missing = covers(scenario, certified)
        if missing is None:
            note = f" (not {'; '.join(reasons)})" if reasons else ""
            return Choice(
                scenario,
                path,
                f"scenario {name}: the design certifies its faults{note}; gains {why}",
            )
        reasons.append(f"{name}: certified set too small: {missing}")
        fallback = fallback or (scenario, path, why)
    if fallback is None:
        raise UsageError("no default scenario has certified gains: " + "; ".join(reasons))
    scenario, path, why = fallback
    return Choice(
        scenario,
        path,
        f"scenario {Path(scenario.path).name}, although no default scenario is fully "
        f"certified ({'; '.join(reasons)}); gains {why}",
    )


class _NotCached(Exception):
    """A default scenario would have to be designed first."""


def default_cached(cache: GainsCache | None = None) -> Choice | None:
    """The default choice if it can be made from the cache alone (None: a design is due,
    or no default scenario has gains)."""
    cache = cache or GainsCache.default()

    def from_cache(scenario: Scenario) -> tuple[Path | None, str]:
        path = cache.cached_gains(scenario)
        if path is not None:
            return path, f"cached {path}"
        failure = cache.recorded_failure(scenario)
        if failure is None:
            raise _NotCached
        return None, failure

    try:
        return choose(None, from_cache)
    except (_NotCached, UsageError):
        return None
