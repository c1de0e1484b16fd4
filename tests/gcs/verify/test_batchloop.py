"""The batched Monte Carlo against the one-run loop it must reproduce, and its grouping.

Each run of :func:`gcs.verify.batchloop.run_batch` sees the network the one-run loop
(:func:`gcs.verify.simloop.run_loop`) sees for its seed, so every decision (diverged, at
which sample, safe and held samples) is equal and the floats agree to rounding; and a run
gives the same bits whichever runs share its batch.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import pytest

from gcs.control.conventional import ConventionalController
from gcs.control.remote import RemoteController
from gcs.model.faults import FaultEvent, FaultState, Nonlinearity
from gcs.model.linkmodel import Blackout, GilbertElliott, LinkChange, LinkSettings
from gcs.verify.batchloop import batch_law, run_batch, run_many
from gcs.verify.campaign import loop_setup
from gcs.verify.simloop import LoopSetup, RunResult, run_loop
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = str(PROJECT_ROOT / "scenarios" / "device.toml")
PAPER = str(PROJECT_ROOT / "scenarios" / "paper.toml")
#: See tests/gcs/verify/test_simloop.py: the one-run loop's products sum in another order.
FLOAT_REL = 1e-9


def _rough(setup: LoopSetup) -> LoopSetup:
    """Every path the scenarios do not take: bursts, duplicates, link and fault timelines,
    blackouts, a nonlinearity on one input only."""
    modes = setup.sc.settings.delay_modes
    bursty = LinkSettings(0.85, modes, GilbertElliott(0.03, 0.3, 0.01, 0.8), 0.05)
    sc = replace(setup.sc, timeline=(LinkChange(1.5, bursty),), blackouts=(Blackout(2.5, 0.15),))
    ca = replace(
        setup.ca,
        settings=replace(setup.ca.settings, duplicate_probability=0.1),
        initial_mode=2,
        blackouts=(Blackout(1.0, 0.25),),
    )
    faults = replace(
        setup.faults,
        timeline=(FaultEvent(2.0, FaultState((0.8, 0.6), (0.9, 1.0, 0.7, 1.0))),),
        actuator_nonlinearity=Nonlinearity("v_cos_v", 0.3, (1,)),
    )
    return replace(setup, sc=sc, ca=ca, faults=faults)


def _case(name: str) -> tuple[LoopSetup, Any]:
    kind, _, variant = name.partition("+")
    path = PAPER if kind.startswith("paper") else DEVICE
    scenario, schedule = lqr_schedule(path, lag=5 if kind.startswith("paper") else None)
    setup = loop_setup(scenario, schedule.n_ages, ideal=kind.endswith("ideal"))
    if variant == "rough":
        setup = _rough(setup)
    if kind.endswith("conventional"):
        return setup, lambda: ConventionalController(scenario.plant, schedule.n_ages)
    return setup, lambda: RemoteController(schedule)


def _same(a: RunResult, b: RunResult) -> None:
    assert (a.diverged, a.samples, a.safe_samples, a.hold_fraction) == (
        b.diverged,
        b.samples,
        b.safe_samples,
        b.hold_fraction,
    )
    if a.rms_error_rad is None:
        assert b.rms_error_rad is None
    else:
        assert b.rms_error_rad == pytest.approx(a.rms_error_rad, rel=FLOAT_REL)
    assert b.max_abs_input == pytest.approx(a.max_abs_input, rel=FLOAT_REL)
    assert b.max_abs_output_rad == pytest.approx(a.max_abs_output_rad, rel=FLOAT_REL)


CASES = [
    "device-ftc",
    "device-conventional",
    "device-ideal",
    "device-ftc+rough",
    "device-conventional+rough",
    "paper-ftc",  # one sensor, the paper's faults: every run diverges, each at its sample
]


@pytest.mark.parametrize("name", CASES)
def test_batched_runs_are_the_one_run_loop(name: str) -> None:
    setup, make = _case(name)
    seeds = [3, 4, 5, 6]
    law = batch_law(make())
    assert law is not None
    got = run_batch(setup, law, 4.0, seeds)
    want = [run_loop(setup, make(), 4.0, s) for s in seeds]
    for a, b in zip(want, got, strict=True):
        _same(a, b)
    if name.startswith("paper"):
        assert all(r.diverged for r in got) and len({r.samples for r in got}) > 1
    else:
        assert not any(r.diverged for r in got)
    if name.endswith("+rough"):
        assert all(r.safe_samples > 0 for r in got)  # the blackout of the command link


def test_a_run_is_the_same_in_any_batch() -> None:
    setup, make = _case("device-ftc+rough")
    law = batch_law(make())
    assert law is not None
    seeds = [11, 12, 13, 14, 15]
    whole = run_batch(setup, law, 3.0, seeds)
    parts = run_batch(setup, law, 3.0, [11]) + run_batch(setup, law, 3.0, [12, 13])
    parts += run_batch(setup, law, 3.0, [15, 14])[::-1]
    assert parts == whole  # bit for bit


def test_diverging_runs_leave_the_batch_without_changing_the_others() -> None:
    """Paper runs diverge at different samples (each leaves the batch then); device runs
    never do: a batch of both gives each what it gives alone."""
    paper, make_paper = _case("paper-ftc")
    law = batch_law(make_paper())
    assert law is not None
    together = run_batch(paper, law, 3.0, [1, 2, 3])
    alone = [run_batch(paper, law, 3.0, [s])[0] for s in (1, 2, 3)]
    assert together == alone


class _Subclassed(RemoteController):
    """Any change of the law (here none) has no batched form: the one-run loop runs it."""


def test_a_controller_without_a_batched_form_runs_one_at_a_time() -> None:
    setup, _ = _case("device-ftc")
    _, schedule = lqr_schedule(DEVICE)
    assert batch_law(_Subclassed(schedule)) is None
    got = run_many(setup, lambda: _Subclassed(schedule), 2.0, [7, 8])
    want = [run_loop(setup, _Subclassed(schedule), 2.0, s) for s in (7, 8)]
    assert got == want
    assert run_many(setup, lambda: _Subclassed(schedule), 2.0, []) == []


def test_no_seeds_no_runs() -> None:
    setup, make = _case("device-ftc")
    law = batch_law(make())
    assert law is not None
    assert run_batch(setup, law, 1.0, []) == []
