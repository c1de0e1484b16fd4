"""``gcs verify SCENARIO --gains G.json [--runs N] [--seed S] [--json]
[--cluster tcp://HOST:8786 | local]``: check a gain schedule without trusting the synthesis.

Runs the exact mean-square test of the full linear loop (every vertex of the certified
gain box on every completion of the C/A delay matrix; skipped with ``--no-mss``) and a
seeded Monte Carlo of the true nonlinear, faulted plant over the random network for the
designed (``ftc``), the ``conventional`` and the ``ideal`` controller. Prints a table, or
one JSON object with ``--json``; progress on stderr unless ``-q``. The work runs on
``--workers`` local processes, or on a Dask cluster with ``--cluster`` (docs/cluster.md);
Ctrl-C stops it and prints what had finished.
"""

from __future__ import annotations

import argparse

from gcs.cli.argtypes import positive_float, positive_int
from gcs.cli.progress import ProgressLog
from gcs.control.gains import GainSchedule
from gcs.errors import UsageError
from gcs.model.scenario import load_scenario
from gcs.verify.campaign import CampaignStopped, exact_mss, monte_carlo
from gcs.verify.executor import CLUSTER_HELP, make_executor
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
        mss = None
        if not args.no_mss:
            log.message("exact mean-square test: every gain-box vertex x every completion")
            mss = exact_mss(
                schedule,
                scenario,
                progress=log.count,
                workers=args.workers,
                executor=None if args.cluster is None else executor,
            )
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
    finally:
        executor.close()
    verification = Verification(mss, controllers, stopped)
    if args.json:
        print(verification.to_json())
    else:
        for line in verification.table_lines():
            print(line)
    return 0 if stopped is None else 130
