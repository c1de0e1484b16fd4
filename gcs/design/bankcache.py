"""The active controller's bank in the gains cache: designed once beside the cached gains.

A bank takes a few minutes (:mod:`gcs.design.bank`), so ``gcs demo --controller active``
keeps it beside the cached gains it was made for (``<gains>.bank.json``). It is used again
only while it loads for those gains and the scenario's ``[bank]`` settings, and while the
code that designs it is the same (its digest, over the import graph of
:mod:`gcs.design.bank`, is recorded in the bank's ``switching`` entry).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from gcs.control.bank import ScheduleBank, bank_path_for
from gcs.control.gains import GainSchedule
from gcs.design.bank import design_bank
from gcs.design.cache import PACKAGE_ROOT, design_modules
from gcs.errors import UsageError
from gcs.model.scenario import Scenario

BANK_ENTRY = "gcs.design.bank"
Progress = Callable[[str], None]


def bank_digest() -> str:
    """SHA-256 (hex, 16) of the sources the bank's design runs."""
    digest = hashlib.sha256(b"gimbal-ftc bank sources\x00")
    for name, path in design_modules(PACKAGE_ROOT, BANK_ENTRY).items():
        data = path.read_bytes()
        digest.update(f"{name}\x00{len(data)}\x00".encode())
        digest.update(data)
    return digest.hexdigest()[:16]


def bank_for(
    scenario: Scenario, gains_path: Path, progress: Progress | None = None
) -> tuple[Path | None, str]:
    """The bank for the cached gains at ``gains_path``: the cached one when it still holds,
    else designed now and cached. None and why when no bank can be made."""
    say = progress or (lambda _line: None)
    path = bank_path_for(gains_path)
    schedule = GainSchedule.load(gains_path, scenario.fingerprint)
    code = bank_digest()
    if path.exists():
        try:
            cached = ScheduleBank.load(path, schedule, scenario.bank)
        except UsageError:
            cached = None
        if cached is not None and cached.switching.get("code") == code:
            return path, f"cached {path}"
        say(f"cached bank {path} is stale; designing again")
    say(f"designing the bank of schedules for {scenario.name} once (a few minutes)")
    report = design_bank(scenario, schedule, progress=say)
    if report.bank is None:
        return None, f"no bank: {report.problem}"
    bank = replace(report.bank, switching={**report.bank.switching, "code": code})
    # whole or not at all: two demos designing at once leave no torn file
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(bank.to_json() + "\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path, f"designed, cached {path}"
