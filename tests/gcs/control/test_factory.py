"""Controllers by kind."""

from __future__ import annotations

import pytest

from gcs.control.conventional import ConventionalController
from gcs.control.factory import CONTROLLER_KINDS, make_controllers
from gcs.control.remote import RemoteController
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")


def test_ftc_flies_the_schedule_one_controller_per_vehicle() -> None:
    scenario, schedule = lqr_schedule(DEVICE)
    made = make_controllers("ftc", scenario, schedule, 3)
    assert len(made.controllers) == 3 and len({id(c) for c in made.controllers}) == 3
    assert all(isinstance(c, RemoteController) for c in made.controllers)
    assert all(c.schedule is schedule for c in made.controllers)  # type: ignore[attr-defined]
    certified = schedule.certified
    assert made.certified_links == certified.link_sets(scenario)


def test_conventional_needs_no_schedule_and_certifies_nothing() -> None:
    scenario, _ = lqr_schedule(DEVICE)
    made = make_controllers("conventional", scenario, None, 2)
    assert [type(c) for c in made.controllers] == [ConventionalController] * 2
    assert made.certified_links is None


def test_ftc_without_a_schedule_is_a_programming_error() -> None:
    scenario, _ = lqr_schedule(DEVICE)
    with pytest.raises(ValueError, match="gain schedule"):
        make_controllers("ftc", scenario, None, 1)
    with pytest.raises(ValueError, match="gain schedule"):
        make_controllers("active", scenario, None, 1)
    assert CONTROLLER_KINDS == ("ftc", "active", "conventional")


def test_active_flies_the_schedule_alone_without_a_bank() -> None:
    from gcs.control.active import ActiveController

    scenario, schedule = lqr_schedule(DEVICE)
    made = make_controllers("active", scenario, schedule, 2)
    assert all(isinstance(c, ActiveController) for c in made.controllers)
    assert made.controllers[0] is not made.controllers[1]
    state = made.controllers[0].state.active
    assert state is not None and state.bank_size == 1
