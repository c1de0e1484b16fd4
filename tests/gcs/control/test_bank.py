"""The bank file: what is written loads back; a bank is refused beside other gains, for
another scenario, with other [bank] settings, and a bad field is one line naming it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs.control.bank import BankMember, ScheduleBank, bank_path_for, schedule_digest
from gcs.control.faultstate import FaultBox
from gcs.errors import UsageError
from gcs.model.scenario import BankSettings
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")
WHOLE = FaultBox((0.5, 0.5), (1.0, 1.0), 0.5, 1.0)
LOW = FaultBox((0.7, 0.5), (1.0, 0.8), 0.5, 0.8)


def _bank() -> tuple[ScheduleBank, object]:
    scenario, schedule = lqr_schedule(DEVICE)
    bank = ScheduleBank(
        scenario.name,
        scenario.fingerprint,
        (BankMember(WHOLE, schedule), BankMember(LOW, schedule)),
        123,
        {"dwell_samples": 123},
        BankSettings((1.0,) * 7, None),
    )
    return bank, schedule


def test_a_bank_loads_back(tmp_path: Path) -> None:
    bank, schedule = _bank()
    path = tmp_path / "g.bank.json"
    bank.save(path)
    back = ScheduleBank.load(path, schedule, bank.settings)  # type: ignore[arg-type]
    assert back.members[1].box == LOW and back.fallback.box == WHOLE
    assert back.dwell_samples == 123 and back.settings == bank.settings
    assert bank_path_for("x/gains.json") == Path("x/gains.bank.json")


def test_it_is_refused_beside_other_gains_or_settings(tmp_path: Path) -> None:
    import dataclasses

    bank, schedule = _bank()
    path = tmp_path / "g.bank.json"
    bank.save(path)
    other = dataclasses.replace(
        schedule, gains=tuple(tuple(tuple(2 * v for v in r) for r in k) for k in schedule.gains)
    )  # type: ignore[attr-defined]
    assert schedule_digest(other) != schedule_digest(schedule)  # type: ignore[arg-type]
    with pytest.raises(UsageError, match=r"fallback.digest: made with other gains"):
        ScheduleBank.load(path, other)
    with pytest.raises(UsageError, match=r"settings: designed with other \[bank\] settings"):
        ScheduleBank.load(path, schedule, BankSettings())  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d: d.update(version=9), "version"),
        (lambda d: d.update(dwell_samples=0), "dwell_samples"),
        (lambda d: d["members"][0]["box"].pop("omega_min"), "members[0].box.omega_min"),
        (
            lambda d: d["members"][0]["box"].update(theta_min=[0.9, 0.9], theta_max=[0.8, 0.8]),
            "members[0].box",
        ),
        (lambda d: d.update(scenario_fingerprint="x"), "scenario_fingerprint"),
    ],
)
def test_a_bad_field_is_one_line_naming_it(tmp_path: Path, change: object, field: str) -> None:
    bank, schedule = _bank()
    data = json.loads(bank.to_json())
    change(data)  # type: ignore[operator]
    path = tmp_path / "bad.bank.json"
    path.write_text(json.dumps(data))
    with pytest.raises(UsageError) as err:
        ScheduleBank.load(path, schedule)  # type: ignore[arg-type]
    assert str(err.value).startswith(f"{path}: {field}:"), str(err.value)
    assert "\n" not in str(err.value)
