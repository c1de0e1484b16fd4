"""``gcs verify SCENARIO --gains G.json [--bank B.json] [--runs N] [--seed S] [--json]``:
check a gain schedule without trusting the synthesis.

Runs the exact mean-square test of the full linear loop (every vertex of the certified
gain box on every completion of the C/A delay matrix; skipped with ``--no-mss``) and a
seeded Monte Carlo of the true nonlinear, faulted plant over the random network for the
designed passive (``ftc``) and active (``active``: fault estimation, accommodation and the
bank ``G.bank.json`` beside the gains when there is one) controllers, the ``conventional``
and the ``ideal`` one, each with the pointing of the true camera angle per step. With a
bank it also re-checks the bank's dwell time on every vertex completion. ``--exact-sensors``
leaves out the scenario's sensor noise and gyro bias. Prints a table, or one JSON object
with ``--json``; progress on stderr unless ``-q``.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from gcs.cli.argtypes import positive_float, positive_int
from gcs.cli.progress import ProgressLog
from gcs.control.bank import ScheduleBank, bank_path_for
from gcs.control.gains import GainSchedule
from gcs.errors import UsageError
from gcs.model.scenario import load_scenario
from gcs.verify.campaign import CONTROLLERS, bank_dwell, exact_mss, monte_carlo
from gcs.verify.outcome import Verification


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file (TOML)")
    parser.add_argument("--gains", required=True, help="gain schedule from gcs design")
    parser.add_argument(
        "--bank",
        default=None,
        help="schedule bank from gcs design --bank (default: GAINS.bank.json when it exists)",
    )
    parser.add_argument(
        "--controllers",
        default=",".join(CONTROLLERS),
        help=f"comma-separated, of {', '.join(CONTROLLERS)} (default: all)",
    )
    parser.add_argument(
        "--exact-sensors",
        action="store_true",
        help="measurements without the scenario's sensor noise and gyro bias",
    )
    parser.add_argument("--runs", type=int, default=200, help="Monte Carlo runs per controller")
    parser.add_argument("--seed", type=int, default=1, help="seed of the first run")
    parser.add_argument("--duration", type=positive_float, default=20.0, help="seconds per run")
    parser.add_argument("--workers", type=positive_int, default=None, help="processes (default 2)")
    parser.add_argument("--no-mss", action="store_true", help="skip the exact test")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def run(args: argparse.Namespace) -> int:
    if args.runs < 0:
        raise UsageError("--runs: must be >= 0")
    controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown or not controllers:
        raise UsageError(f"--controllers: unknown {', '.join(unknown) or '(none given)'}")
    scenario = load_scenario(args.scenario)
    if args.exact_sensors:
        scenario = dataclasses.replace(scenario, sensor_errors=None)
    schedule = GainSchedule.load(args.gains, scenario.fingerprint)
    bank_path = args.bank or (
        str(bank_path_for(args.gains)) if bank_path_for(args.gains).exists() else None
    )
    bank = None
    if bank_path is not None and "active" in controllers:
        bank = ScheduleBank.load(bank_path, schedule, scenario.bank)
    log = ProgressLog(args.quiet)
    mss = None
    if not args.no_mss:
        log.message("exact mean-square test: every gain-box vertex x every completion")
        mss = exact_mss(schedule, scenario, progress=log.count, workers=args.workers)
        if bank is not None and len(bank.members) > 1:
            log.message(f"bank {Path(bank_path or '').name}: dwell time on every completion")
            mss["bank"] = bank_dwell(bank, scenario, progress=log.count)
    log.message(
        f"Monte Carlo: {args.runs} runs x {args.duration:g} s x {len(controllers)} controllers"
        + ("" if bank is None else f" (active: {len(bank.members)} schedules)")
    )
    results = monte_carlo(
        schedule,
        scenario,
        args.runs,
        args.seed,
        args.duration,
        args.workers,
        progress=log.count,
        controllers=controllers,
        bank=bank,
    )
    verification = Verification(mss, results)
    if args.json:
        print(verification.to_json())
    else:
        for line in verification.table_lines():
            print(line)
    return 0
