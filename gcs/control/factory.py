"""The ground station's controllers by kind: ``ftc``, the designed gain schedule
(:class:`gcs.control.remote.RemoteController`, passive), ``active``, the same with fault
estimation, accommodation and the bank of schedules (:class:`gcs.control.active.ActiveController`),
or ``conventional``, the LQR and observer that ignores the network
(:class:`gcs.control.conventional.ConventionalController`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from gcs.control.active import ActiveController, design_box
from gcs.control.bank import ScheduleBank
from gcs.control.conventional import ConventionalController
from gcs.control.gains import GainSchedule
from gcs.control.interface import Controller
from gcs.control.remote import RemoteController
from gcs.model.linkset import LinkSet
from gcs.model.scenario import Scenario

ControllerKind = Literal["ftc", "active", "conventional"]
CONTROLLER_KINDS: tuple[ControllerKind, ...] = ("ftc", "active", "conventional")


@dataclass(frozen=True)
class ControllerSet:
    """One controller per vehicle, and the (S/C, C/A) links their gains are certified for
    (None: no certificate; the links are judged by the set the scenario asks to certify)."""

    controllers: tuple[Controller, ...]
    certified_links: tuple[LinkSet, LinkSet] | None


def make_controllers(
    kind: ControllerKind,
    scenario: Scenario,
    schedule: GainSchedule | None,
    count: int,
    bank: ScheduleBank | None = None,
) -> ControllerSet:
    """``count`` independent controllers of ``kind``; ``ftc`` and ``active`` fly
    ``schedule`` (which must be given), ``active`` with ``bank`` (None: the schedule alone),
    ``conventional`` is designed from the scenario's plant."""
    if kind == "conventional":
        return ControllerSet(
            tuple(ConventionalController(scenario.plant) for _ in range(count)), None
        )
    if schedule is None:
        raise ValueError(f"the {kind} controller needs a gain schedule")
    certified = schedule.certified.link_sets(scenario)
    if kind == "active":
        flown = bank or ScheduleBank.single(schedule, design_box(scenario))
        return ControllerSet(
            tuple(ActiveController(scenario, flown) for _ in range(count)), certified
        )
    return ControllerSet(tuple(RemoteController(schedule) for _ in range(count)), certified)
