"""Fault alarms: an estimate whose interval lies outside the certified box, held three
assessments in a row; nothing from an estimate too uncertain to tell. And in a whole
station on the virtual clock: the camera sensor falling to 0.4 at 8 s raises the alarm
within a second, DEGRADED with the reason, and the estimates and the schedule are logged."""

from __future__ import annotations

from gcs.control.active import ActiveController, design_box
from gcs.control.bank import ScheduleBank
from gcs.control.faultstate import ActiveState, FaultBox, FaultEstimate, ScheduleInUse
from gcs.log.record import json_schema
from gcs.station.faultwatch import FaultWatch, assess_faults
from gcs.station.records import record_type_of
from tests.harness import Setup, VirtualLoop
from tests.helpers import PROJECT_ROOT, lqr_schedule

BOX = FaultBox((0.5, 0.5), (1.0, 1.0), 0.5, 1.0)
OUTSIDE = str(PROJECT_ROOT / "scenarios" / "device-fault-outside.toml")


def state(omega: float, omega_std: float, theta2: float = 0.7) -> ActiveState:
    e = FaultEstimate(
        stamp=1,
        omega=omega,
        omega_std=omega_std,
        omega_estimated=True,
        theta=(1.0, theta2),
        theta_std=(0.01, 0.01),
        gyro_bias_rad_s=(),
        gyro_bias_std_rad_s=(),
        identified=omega_std < 0.03,
        changes=0,
        last_change=None,
        unknown_commands=0,
    )
    return ActiveState(e, ScheduleInUse(0, BOX, 0, "start", 0), (1.0, 0.7), 0.5, BOX)


def test_outside_only_when_the_interval_is() -> None:
    assert assess_faults(state(0.42, 0.01)).reasons == ("omega 0.42, below the certified 0.5",)
    assert assess_faults(state(0.42, 0.05)).reasons == ()  # 0.42 + 2 x 0.05 reaches 0.5
    assert assess_faults(state(0.6, 0.01, theta2=0.3)).names == ("theta2",)
    assert assess_faults(None).reasons == ()


def test_the_alarm_needs_three_in_a_row_and_so_does_its_end() -> None:
    watch = FaultWatch()
    assert watch.assess(state(0.42, 0.01)).reasons == ()
    assert watch.assess(state(0.42, 0.01)).reasons == ()
    assert watch.assess(state(0.43, 0.01)).names == ("omega",)
    assert watch.assess(state(0.41, 0.01)).reasons == ("omega 0.41, below the certified 0.5",)
    assert watch.assess(state(0.6, 0.01)).names == ("omega",)  # one sample back is not enough
    watch.assess(state(0.6, 0.01))
    assert watch.assess(state(0.6, 0.01)).names == ()


def test_a_sensor_failing_outside_the_box_raises_the_alarm_within_a_second() -> None:
    scenario, schedule = lqr_schedule(OUTSIDE)
    controller = ActiveController(scenario, ScheduleBank.single(schedule, design_box(scenario)))
    setup = Setup(seed=2)
    run = VirtualLoop(scenario, controller, setup).run(10.0)
    fault_at_local_s = 8.0 - setup.offset_ns / 1e9
    alarms = [(t, r) for t, r in run.notices("fault") if r.startswith("outside")]
    assert alarms, run.notices("fault")
    at_s, reason = alarms[0]
    assert fault_at_local_s < at_s < fault_at_local_s + 1.0, (at_s, fault_at_local_s)
    assert "omega 0.4" in reason and "below the certified 0.5" in reason
    degraded = [t for t in run.transitions() if t[2] == "DEGRADED"]
    assert degraded and "FAULT: omega" in degraded[0][3]
    faults = run.topic("faults")
    assert len(faults) > 900  # one per tick
    assert faults[-1][1]["omega"] < 0.45 and faults[-1][1]["schedule"] == 0
    assert [d["schedule"] for _, d in run.topic("schedule")] == [0]
    for topic in ("/v1/faults", "/v1/schedule"):
        cls = record_type_of(topic)
        assert cls is not None and json_schema(cls)["title"]
