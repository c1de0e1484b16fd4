"""A short seeded Monte Carlo of the controllers (the 200-run one is ``gcs verify``)."""

from __future__ import annotations

import dataclasses

from gcs.verify.campaign import monte_carlo
from tests.helpers import PROJECT_ROOT, lqr_schedule

ROOT = PROJECT_ROOT


def test_short_monte_carlo_on_device_scenario_is_deterministic() -> None:
    scenario, schedule = lqr_schedule(str(ROOT / "scenarios" / "device.toml"))
    # the exact-model case: the claim below is about the faults and the network alone
    scenario = dataclasses.replace(scenario, sensor_errors=None)
    a = monte_carlo(schedule, scenario, runs=2, seed=5, duration_s=4.0, workers=1)
    b = monte_carlo(schedule, scenario, runs=2, seed=5, duration_s=4.0, workers=1)
    assert a == b
    assert a["ftc"]["diverged"] == 0
    assert a["ideal"]["diverged"] == 0
    assert a["ideal"]["rms"] > 0
    # with faults and the network the tracking is no better than the ideal loop
    assert a["ftc"]["rms"] >= 0.9 * a["ideal"]["rms"]


def test_active_beside_passive_with_pointing_and_fault_tracking() -> None:
    """Every row has the pointing per step; the active row also the time its estimate took
    to find the faults; the passive rows are the same with or without the active one
    beside them (each run draws from its own seed)."""
    scenario, schedule = lqr_schedule(str(ROOT / "scenarios" / "device-fault-change.toml"))
    both = monte_carlo(
        schedule,
        scenario,
        runs=1,
        seed=3,
        duration_s=10.0,
        workers=1,
        controllers=("ftc", "active"),
    )
    alone = monte_carlo(
        schedule, scenario, runs=1, seed=3, duration_s=10.0, workers=1, controllers=("ftc",)
    )
    assert both["ftc"] == alone["ftc"]
    active = both["active"]
    assert active["diverged"] == 0
    steps = active["pointing"]
    assert [s["at_s"] for s in steps] == [1.0, 6.0]
    assert steps[0]["error_share"]["mean"] < 0.05
    assert both["ftc"]["pointing"][0]["error_share"]["mean"] > 0.1
    appear, change = active["faults"]["to_truth_s"]
    assert (appear["kind"], change["kind"]) == ("appear", "change")
    assert change["omega"]["median_s"] is not None and change["omega"]["median_s"] < 1.0
    assert active["faults"]["switches"] == 0  # one schedule: nothing to switch
