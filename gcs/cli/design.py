"""``gcs design SCENARIO -o GAINS.json [--bank]``: synthesise and certify the gain schedule.

Solves the LMIs for the scenario (about a minute; progress on stderr unless ``-q``), writes
the gain schedule with its certificate, and says what it certifies against what the
scenario asks for: the whole requested fault box and sectors or, said plainly, the largest
scaled part of them that could be certified.

With ``--bank`` it then designs the active controller's bank (:mod:`gcs.design.bank`):
schedules certified for sub-boxes of the fault box with the faults accommodated, and the
dwell time that makes switching among them safe, written beside the gains as
``GAINS.bank.json`` (a few minutes; progress on stderr).

Exit status: 0 with a schedule, 3 when nothing could be certified (each attempt's failure
on stderr, no file written), 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys

from gcs.cli.progress import ProgressLog
from gcs.control.bank import bank_path_for
from gcs.design.bank import design_bank
from gcs.design.designer import design
from gcs.design.outcome import NOTHING_CERTIFIED, attempt_lines, certified_lines
from gcs.errors import UsageError
from gcs.model.scenario import load_scenario

#: Exit status when the design certifies nothing.
NOTHING_CERTIFIED_STATUS = 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file (TOML)")
    parser.add_argument("-o", "--output", required=True, help="gain schedule file to write (JSON)")
    parser.add_argument(
        "--bank",
        action="store_true",
        help="also design the active controller's bank of schedules (GAINS.bank.json)",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    log = ProgressLog(args.quiet)
    log.message(f"designing for {scenario.name} ({args.scenario})")
    report = design(scenario, progress=log.message)
    schedule = report.schedule
    if schedule is None:
        print(
            f"gcs design: {args.scenario}: {NOTHING_CERTIFIED}; no gains written", file=sys.stderr
        )
        for line in attempt_lines(report):
            print(f"  {line}", file=sys.stderr)
        return NOTHING_CERTIFIED_STATUS
    try:
        schedule.save(args.output)
    except OSError as exc:
        raise UsageError(f"{args.output}: cannot write: {exc.strerror}") from None
    print(
        f"wrote {args.output} ({schedule.timings_s.get('total', 0.0):.1f} s, "
        f"solver {schedule.solver})"
    )
    for line in certified_lines(schedule, scenario):
        print(line)
    if args.bank:
        log.message("bank: schedules for sub-boxes of the fault box, faults accommodated")
        bank_report = design_bank(scenario, schedule, progress=log.message)
        if bank_report.bank is None:
            print(f"gcs design: no bank written: {bank_report.problem}", file=sys.stderr)
            return NOTHING_CERTIFIED_STATUS
        path = bank_path_for(args.output)
        try:
            bank_report.bank.save(path)
        except OSError as exc:
            raise UsageError(f"{path}: cannot write: {exc.strerror}") from None
        bank = bank_report.bank
        print(
            f"wrote {path}: {len(bank.members) - 1} of {len(bank_report.attempts)} sub-boxes "
            f"certified beside the whole box; switching every {bank.dwell_samples} samples "
            f"({bank.dwell_samples * scenario.dt_s:.2f} s dwell)"
        )
        for member in bank.members[1:]:
            radius = member.schedule.certificate.get("loop", {}).get("radius_max")
            print(f"  {member.box.label()}: loop radius {radius:.4f}")
        for attempt in bank_report.attempts:
            if not attempt.passed:
                print(f"  {attempt.box.label()}: not certified ({attempt.detail})")
    return 0
