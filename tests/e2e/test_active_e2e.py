"""The active controller in real processes on loopback: the camera points where it is
asked, and a camera sensor failing outside the certified box raises the alarm within a
second, with the reason, and DEGRADED."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs.log.check import check_log
from gcs.model.scenario import load_scenario
from tests.e2e.test_runtime_e2e import closed_loop, records, transitions
from tests.helpers import PROJECT_ROOT

pytestmark = pytest.mark.e2e
OUTSIDE = str(PROJECT_ROOT / "scenarios" / "device-fault-outside.toml")


def test_active_points_and_alarms_live(tmp_path: Path) -> None:
    from gcs.design.cache import gains_for

    scenario = load_scenario(OUTSIDE)
    gains, reason = gains_for(scenario)
    assert gains is not None, reason
    with closed_loop(
        tmp_path,
        OUTSIDE,
        [OUTSIDE],
        duration_s=11.0,
        fake=False,
        gcs_args=("--gains", str(gains), "--controller", "active"),
    ) as run:
        assert check_log(run.gcs_log).ok
        states = {
            r["sample"]: r["angle2_rad"] for r in records(run.vehicle_logs[0], "/truth/state")
        }
        # the step to 0.1 rad at 1 s, over the last second before the next at 6 s
        held = [states[k] for k in range(500, 600) if k in states]
        assert len(held) > 90
        error = (0.1 - float(np.mean(held))) / 0.1
        assert abs(error) < 0.05, error
        # the alarm, on the vehicle's clock (a sensor packet's stamp against its receipt)
        first = next(r for r in records(run.gcs_log, "/v1/sensor") if r["kind"] == "new")
        offset_s = first["stamp"] * scenario.dt_s - first["receive_s"]
        alarms = [
            e
            for e in records(run.gcs_log, "/v1/supervisor/events")
            if e["kind"] == "fault" and e["reason"].startswith("outside")
        ]
        assert alarms, records(run.gcs_log, "/v1/supervisor/events")
        at_vehicle_s = alarms[0]["at_s"] + offset_s
        assert 8.0 < at_vehicle_s < 9.0, at_vehicle_s
        assert "below the certified 0.5" in alarms[0]["reason"]
        degraded = [t for t in transitions(run.gcs_log, "v1") if t[1] == "DEGRADED"]
        assert degraded and "FAULT: omega" in degraded[-1][2]
        assert records(run.gcs_log, "/v1/faults")
        print(f"live: step 1 error {100 * error:+.2f} %, alarm at {at_vehicle_s:.2f} s")
