"""``gcs verify SCENARIO --gains G.json [--bank B.json] [--runs N] [--seed S] [--json]
[--cluster tcp://HOST:8786 | local]``: check a gain schedule without trusting the synthesis.

Runs the exact mean-square test of the full linear loop at the vertices of what was
certified (every distinct C/A link of the certified set's vertices and the scenario's
completions, every vertex of the gain box, both ends of the S/C arrival range; skipped with
``--no-mss``) and a seeded Monte Carlo of the true nonlinear, faulted plant over the
scenario's network for the designed passive (``ftc``) and active (``active``: fault
estimation, accommodation and the bank ``G.bank.json`` beside the gains when there is one)
controllers, the ``conventional`` and the ``ideal`` one, each with the pointing of the true
camera angle per step, then for ``ftc`` on other links of the certified set (perfect,
delays i.i.d. over the bound, delays always at the bound; skipped with
``--no-link-cases``). With a bank it also re-checks the bank's dwell time on the
scenario's vertex completions (unless ``--no-mss``). ``--exact-sensors`` leaves out the
scenario's sensor noise and gyro bias. The Monte Carlo runs first (about a minute), the
exact tests after it (over a wide link set, far longer). Prints a table, or one JSON object
with ``--json``; progress on stderr unless ``-q``. The work runs on ``--workers`` local
processes, or on a Dask cluster with ``--cluster`` (docs/cluster.md); Ctrl-C stops it and
prints what had finished. Exit status 4 when the exact test's eigenvalue iteration did not
converge on a case (what finished is printed).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from gcs.cli.argtypes import positive_float, positive_int
from gcs.cli.progress import ProgressLog
from gcs.control.bank import ScheduleBank, bank_path_for
from gcs.control.gains import GainSchedule
from gcs.errors import UsageError
from gcs.model.scenario import load_scenario
from gcs.verify.campaign import (
    CONTROLLERS,
    LINK_CASES,
    CampaignStopped,
    bank_dwell,
    exact_mss,
    link_case,
    monte_carlo,
)
from gcs.verify.executor import CLUSTER_HELP, make_executor
from gcs.verify.mss import RadiusNotConverged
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
    parser.add_argument(
        "--workers", type=positive_int, default=None, help="local processes (default 2)"
    )
    parser.add_argument("--cluster", default=None, metavar="ADDRESS", help=CLUSTER_HELP)
    parser.add_argument("--no-mss", action="store_true", help="skip the exact test")
    parser.add_argument(
        "--no-link-cases",
        action="store_true",
        help="Monte Carlo on the scenario's links only (not on the certified set's others)",
    )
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
    executor = make_executor(args.cluster, args.workers)
    try:
        log.message(f"running on {executor.describe()}")
        log.message(
            f"Monte Carlo: {args.runs} runs x {args.duration:g} s x {len(controllers)} controllers"
            + ("" if bank is None else f" (active: {len(bank.members)} schedules)")
        )
        stopped = None
        try:
            results = monte_carlo(
                schedule,
                scenario,
                args.runs,
                args.seed,
                args.duration,
                progress=log.count,
                controllers=controllers,
                bank=bank,
                executor=executor,
            )
        except CampaignStopped as stop:
            results, stopped = stop.partial, (stop.done, stop.total)
            log.message(f"stopped: {stop.done} of {stop.total} runs finished")
        link_cases: dict[str, Any] = {}
        skip = args.no_link_cases or stopped is not None or "ftc" not in controllers
        for case in () if skip else LINK_CASES:
            member = link_case(scenario, case, schedule)
            log.message(f"Monte Carlo, ftc, link case {case}")
            try:
                rows = monte_carlo(
                    schedule,
                    member,
                    args.runs,
                    args.seed,
                    args.duration,
                    progress=log.count,
                    controllers=("ftc",),
                    executor=executor,
                )
            except CampaignStopped as stop:
                stopped = (stop.done, stop.total)
                log.message(f"stopped: {stop.done} of {stop.total} runs finished")
                break
            link_cases[case] = {"ftc": rows["ftc"]}
        # after the Monte Carlo, which takes a minute: the exact test over a wide link set
        # can take far longer, and its numbers should not wait for it
        mss, unfinished = None, None
        if not args.no_mss and stopped is None:
            log.message("exact mean-square test at the vertices of the certified links and box")
            try:
                mss = exact_mss(
                    schedule,
                    scenario,
                    progress=log.count,
                    workers=args.workers,
                    executor=None if args.cluster is None else executor,
                )
            except RadiusNotConverged as exc:
                unfinished = str(exc)
                log.message(f"exact test not finished: {unfinished}")
            if mss is not None and mss.get("stopped"):
                log.message(f"stopped: {mss['cases']} of {mss['cases_total']} exact cases finished")
            elif mss is not None and bank is not None and len(bank.members) > 1:
                name = Path(bank_path or "").name
                log.message(f"bank {name}: dwell time on the scenario's completions")
                mss["bank"] = bank_dwell(bank, scenario, progress=log.count, executor=executor)
    finally:
        executor.close()
    verification = Verification(mss, results, stopped, link_cases)
    if args.json:
        print(verification.to_json())
    else:
        for line in verification.table_lines():
            print(line)
    if unfinished is not None:
        print(f"gcs verify: the exact test did not finish: {unfinished}", file=sys.stderr)
        return 4
    interrupted = stopped is not None or (mss is not None and bool(mss.get("stopped")))
    return 130 if interrupted else 0
