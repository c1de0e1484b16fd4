"""``gcs sweep SCENARIO --gains G.json --over KEY=START:STOP:STEP [--over ...] --runs N``:
the margins of a gain schedule over a grid of scenario values.

Each ``--over`` is one axis of the grid (several make their product; ``KEY1,KEY2=...`` moves
keys together, e.g. both links' arrival), keys as the scenario file names them:
``links.sc.arrival``, ``links.ca.arrival``, ``faults.omega``, ``faults.theta[1]``. At every
point the gains are kept as designed; the table gives the diverged share and the RMS error
of the ftc, conventional and ideal loops over ``--runs`` seeded runs, and, where the sweep
moves the network, the exact test's radius (:mod:`gcs.verify.sweep`). ``--figure`` draws
the stability margin (needs ``.[report]``), ``--json`` prints one object. The work runs on
``--workers`` local processes or on Dask (``--cluster``); progress on stderr unless ``-q``;
Ctrl-C prints what had finished.
"""

from __future__ import annotations

import argparse
import json

from gcs.cli.argtypes import positive_float, positive_int
from gcs.cli.progress import ProgressLog
from gcs.control.gains import GainSchedule
from gcs.errors import UsageError
from gcs.model.overrides import parse_axis
from gcs.model.scenario import parse_scenario, read_scenario_data
from gcs.verify.executor import CLUSTER_HELP, make_executor
from gcs.verify.sweep import summary_lines, sweep, table_lines, write_figure


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file (TOML)")
    parser.add_argument("--gains", required=True, help="gain schedule from gcs design")
    parser.add_argument(
        "--over",
        action="append",
        required=True,
        metavar="KEY=START:STOP:STEP",
        help="a swept scenario key and its grid (STOP included); repeat for a product grid",
    )
    parser.add_argument(
        "--runs", type=positive_int, default=200, help="runs per point and controller"
    )
    parser.add_argument("--seed", type=int, default=1, help="seed of the first run")
    parser.add_argument("--duration", type=positive_float, default=20.0, help="seconds per run")
    parser.add_argument("--no-exact", action="store_true", help="skip the exact test")
    parser.add_argument(
        "--exact-chain",
        action="store_true",
        help="exact test on the exact age chains (slow) instead of the lumped ones",
    )
    parser.add_argument("--figure", default=None, metavar="PNG", help="draw the margin here")
    parser.add_argument(
        "--workers", type=positive_int, default=None, help="local processes (default 2)"
    )
    parser.add_argument("--cluster", default=None, metavar="ADDRESS", help=CLUSTER_HELP)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def run(args: argparse.Namespace) -> int:
    data = read_scenario_data(args.scenario)
    base = parse_scenario(data, args.scenario)
    axes = [parse_axis(text) for text in args.over]
    # the gains are those of the scenario as designed, kept at every point
    schedule = GainSchedule.load(args.gains, base.fingerprint)
    if args.figure is not None:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise UsageError(
                "--figure: needs matplotlib (pip install 'gimbal-ftc[report]')"
            ) from None
    log = ProgressLog(args.quiet)
    executor = make_executor(args.cluster, args.workers)
    try:
        points = 1
        for axis in axes:
            points *= len(axis.values)
        log.message(
            f"sweep: {points} points x {args.runs} runs x 3 controllers on {executor.describe()}"
        )
        result = sweep(
            schedule,
            data,
            args.scenario,
            axes,
            args.runs,
            args.seed,
            args.duration,
            executor,
            exact=not args.no_exact,
            exact_chain=args.exact_chain,
            progress=log.count,
        )
    finally:
        executor.close()
    if args.figure is not None and result.points:
        write_figure(result, args.figure)
        log.message(f"figure: {args.figure}")
    if args.json:
        print(json.dumps(result.as_dict()))
    else:
        for line in [*table_lines(result), "", *summary_lines(result)]:
            print(line)
    return 0 if result.stopped is None else 130
