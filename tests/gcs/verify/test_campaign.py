"""A short seeded Monte Carlo of the three controllers (the 200-run one is a script)."""

from __future__ import annotations

from gcs.verify.campaign import monte_carlo
from tests.helpers import PROJECT_ROOT, lqr_schedule

ROOT = PROJECT_ROOT


def test_short_monte_carlo_on_device_scenario_is_deterministic() -> None:
    scenario, schedule = lqr_schedule(str(ROOT / "scenarios" / "device.toml"))
    a = monte_carlo(schedule, scenario, runs=2, seed=5, duration_s=4.0, workers=1)
    b = monte_carlo(schedule, scenario, runs=2, seed=5, duration_s=4.0, workers=1)
    assert a == b
    assert a["ftc"]["diverged"] == 0
    assert a["ideal"]["diverged"] == 0
    assert a["ideal"]["rms"] > 0
    # with faults and the network the tracking is no better than the ideal loop
    assert a["ftc"]["rms"] >= 0.9 * a["ideal"]["rms"]
