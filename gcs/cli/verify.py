"""``gcs verify SCENARIO --gains G.json [--runs N] [--seed S] [--json]
[--cluster tcp://HOST:8786 | local]``: check a gain schedule without trusting the synthesis.

Runs the exact mean-square test of the full linear loop at the vertices of what was
certified (every distinct C/A link of the certified set's vertices and the scenario's
completions, every vertex of the gain box, both ends of the S/C arrival range; skipped with
``--no-mss``) and a seeded Monte Carlo of the true nonlinear, faulted plant over the
scenario's network for the designed (``ftc``), the ``conventional`` and the ``ideal``
controller, then for ``ftc`` on other links of the certified set (perfect, delays i.i.d.
over the bound, delays always at the bound; skipped with ``--no-link-cases``). The Monte
Carlo runs first (seconds), the exact test after it (over a wide link set, far longer).
Prints a table, or one JSON object with ``--json``; progress on stderr unless ``-q``. The
work runs on ``--workers`` local processes, or on a Dask cluster with ``--cluster``
(docs/cluster.md); Ctrl-C stops it and prints what had finished. Exit status 4 when the
exact test's eigenvalue iteration did not converge on a case (what finished is printed).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from gcs.cli.argtypes import positive_float, positive_int
from gcs.cli.progress import ProgressLog
from gcs.control.gains import GainSchedule
from gcs.errors import UsageError
from gcs.model.scenario import load_scenario
from gcs.verify.campaign import LINK_CASES, CampaignStopped, exact_mss, link_case, monte_carlo
from gcs.verify.executor import CLUSTER_HELP, make_executor
from gcs.verify.mss import RadiusNotConverged
from gcs.verify.outcome import Verification


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file (TOML)")
    parser.add_argument("--gains", required=True, help="gain schedule from gcs design")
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
    scenario = load_scenario(args.scenario)
    schedule = GainSchedule.load(args.gains, scenario.fingerprint)
    log = ProgressLog(args.quiet)
    executor = make_executor(args.cluster, args.workers)
    try:
        log.message(f"running on {executor.describe()}")
        log.message(f"Monte Carlo: {args.runs} runs x {args.duration:g} s x 3 controllers")
        stopped = None
        try:
            controllers = monte_carlo(
                schedule,
                scenario,
                args.runs,
                args.seed,
                args.duration,
                progress=log.count,
                executor=executor,
            )
        except CampaignStopped as stop:
            controllers, stopped = stop.partial, (stop.done, stop.total)
            log.message(f"stopped: {stop.done} of {stop.total} runs finished")
        link_cases: dict[str, Any] = {}
        for case in () if args.no_link_cases or stopped is not None else LINK_CASES:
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
        # after the Monte Carlo, which takes seconds: the exact test over a wide link set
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
    finally:
        executor.close()
    verification = Verification(mss, controllers, stopped, link_cases)
    if args.json:
        print(verification.to_json())
    else:
        for line in verification.table_lines():
            print(line)
    if unfinished is not None:
        print(f"gcs verify: the exact test did not finish: {unfinished}", file=sys.stderr)
        return 4
    return 0 if stopped is None else 130
