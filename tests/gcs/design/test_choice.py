"""Which scenario the demo flies and the reasons it gives, from gains in a cache."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from gcs.control.gains import GainSchedule
from gcs.design.cache import GainsCache
from gcs.design.choice import (
    DEFAULT_CHOICES,
    SCENARIO_DIR,
    GainsSource,
    choose,
    covers,
    default_cached,
)
from gcs.design.designer import nominal_schedule
from gcs.errors import UsageError
from gcs.model.faultbox import requested_box
from gcs.model.scenario import Scenario, load_scenario

FAILED = "the design certifies no gain schedule (fault x1.000 sectors x1.000: failed at loop)"


def certifying(
    scenario: Scenario, fault_scale: float = 1.0, sector_scale: float = 1.0
) -> GainSchedule:
    """A schedule whose certified set is the scenario's requested box, scaled."""
    schedule = nominal_schedule(scenario)
    box = requested_box(scenario, fault_scale, sector_scale)
    return replace(schedule, certified=replace(schedule.certified, box=box))


def scenario(name: str) -> Scenario:
    return load_scenario(SCENARIO_DIR / f"{name}.toml")


@pytest.fixture
def cache(tmp_path: Path) -> GainsCache:
    return GainsCache(tmp_path, "e" * 64)


def from_cache(cache: GainsCache) -> GainsSource:
    """The cache's gains; designing would fail the test."""

    def gains(s: Scenario) -> tuple[Path | None, str]:
        path = cache.cached_gains(s)
        if path is not None:
            return path, f"cached {path}"
        failure = cache.recorded_failure(s)
        assert failure is not None, f"{s.name} would be designed"
        return None, failure

    return gains


def test_defaults_are_the_paper_then_the_device() -> None:
    assert DEFAULT_CHOICES == ("paper.toml", "device.toml")
    assert all((SCENARIO_DIR / name).is_file() for name in DEFAULT_CHOICES)


def test_paper_chosen_when_its_faults_are_certified(cache: GainsCache) -> None:
    paper = scenario("paper")
    path = cache.store_gains(paper, certifying(paper))
    choice = choose(None, from_cache(cache))
    assert choice.scenario.name == "paper" and choice.gains_path == path
    assert (
        choice.reason
        == f"scenario paper.toml: the design certifies its faults; gains cached {path}"
    )


def test_device_chosen_when_the_paper_design_fails(cache: GainsCache) -> None:
    paper, device = scenario("paper"), scenario("device")
    cache.store_failure(paper, FAILED)
    path = cache.store_gains(device, certifying(device))
    choice = choose(None, from_cache(cache))
    assert choice.scenario.name == "device" and choice.gains_path == path
    assert choice.reason == (
        f"scenario device.toml: the design certifies its faults (not paper.toml: {FAILED}); "
        f"gains cached {path}"
    )


def test_a_certified_set_too_small_is_said(cache: GainsCache) -> None:
    paper, device = scenario("paper"), scenario("device")
    cache.store_gains(paper, certifying(paper, fault_scale=0.5))
    cache.store_gains(device, certifying(device))
    choice = choose(None, from_cache(cache))
    assert choice.scenario.name == "device"
    assert (
        "(not paper.toml: certified set too small: actuator 2 effectiveness 0.7 outside the "
        "certified [0.750, 1.000])" in choice.reason
    )


def test_without_a_fully_certified_default_the_first_with_gains_flies(cache: GainsCache) -> None:
    paper, device = scenario("paper"), scenario("device")
    path = cache.store_gains(paper, certifying(paper, sector_scale=0.5))
    cache.store_gains(device, certifying(device, fault_scale=0.5))
    choice = choose(None, from_cache(cache))
    assert choice.scenario.name == "paper" and choice.gains_path == path
    assert choice.reason.startswith(
        "scenario paper.toml, although no default scenario is fully certified (paper.toml: "
        "certified set too small: nonlinearity sectors certified only x0.500; device.toml: "
        "certified set too small: actuator 2 effectiveness 0.7"
    )


def test_no_default_with_gains_is_a_usage_error(cache: GainsCache) -> None:
    for name in ("paper", "device"):
        cache.store_failure(scenario(name), FAILED)
    with pytest.raises(UsageError, match=r"^no default scenario has certified gains: paper\.toml"):
        choose(None, from_cache(cache))


def test_a_given_scenario_flies_with_any_certified_set(cache: GainsCache) -> None:
    device = scenario("device")
    path = cache.store_gains(device, certifying(device, fault_scale=0.25))
    given = str(SCENARIO_DIR / "device.toml")
    choice = choose(given, from_cache(cache))
    assert choice.gains_path == path and choice.reason == f"scenario {given}; gains cached {path}"


def test_a_given_scenario_without_gains_is_a_usage_error(cache: GainsCache) -> None:
    cache.store_failure(scenario("paper"), FAILED)
    with pytest.raises(UsageError, match=r"paper\.toml: the design certifies no gain schedule"):
        choose(str(SCENARIO_DIR / "paper.toml"), from_cache(cache))


def test_covers_names_the_first_fault_outside() -> None:
    device = scenario("device")
    assert covers(device, certifying(device).certified) is None
    sensor_short = replace(requested_box(device), omega_min=0.7)
    assert covers(device, replace(certifying(device).certified, box=sensor_short)) == (
        "sensor effectiveness 0.6 outside the certified [0.700, 1.000]"
    )
    assert covers(device, certifying(device, sector_scale=0.25).certified) == (
        "nonlinearity sectors certified only x0.250"
    )


def test_default_cached_makes_the_choice_without_designing(cache: GainsCache) -> None:
    paper, device = scenario("paper"), scenario("device")
    assert default_cached(cache) is None  # nothing designed yet
    cache.store_gains(paper, certifying(paper, fault_scale=0.5))
    assert default_cached(cache) is None  # the device would be designed next
    path = cache.store_gains(device, certifying(device))
    choice = default_cached(cache)
    assert choice is not None and choice.scenario.name == "device" and choice.gains_path == path
    for name in ("paper", "device"):
        cache.gains_path(scenario(name)).unlink()
        cache.store_failure(scenario(name), FAILED)
    assert default_cached(cache) is None  # nothing to fly
