"""``gcs verify SCENARIO --gains G.json --runs N --seed S [--json]``.

Independent of the synthesis: the exact mean-square test of the full linear loop and a
seeded Monte Carlo of the true nonlinear, faulted plant for ftc, conventional and ideal.
"""

from __future__ import annotations

import argparse
import json

from gcs.cli.progress import ProgressLog
from gcs.control.gains import GainSchedule
from gcs.errors import UsageError
from gcs.model.scenario import load_scenario
from gcs.verify.campaign import exact_mss, monte_carlo


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file (TOML)")
    parser.add_argument("--gains", required=True, help="gain schedule from gcs design")
    parser.add_argument("--runs", type=int, default=200, help="Monte Carlo runs per controller")
    parser.add_argument("--seed", type=int, default=1, help="seed of the first run")
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per run")
    parser.add_argument("--workers", type=int, default=None, help="processes (default 2)")
    parser.add_argument("--no-mss", action="store_true", help="skip the exact test")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def run(args: argparse.Namespace) -> int:
    if args.runs < 0:
        raise UsageError("--runs: must be >= 0")
    if not args.duration > 0:
        raise UsageError("--duration: must be > 0")
    scenario = load_scenario(args.scenario)
    schedule = GainSchedule.load(args.gains, scenario.fingerprint)
    log = ProgressLog(args.quiet)
    result: dict[str, object] = {}
    if not args.no_mss:
        log.message("exact mean-square test: every gain-box vertex x every completion")
        result["mss"] = exact_mss(schedule, scenario, progress=log.count, workers=args.workers)
    log.message(f"Monte Carlo: {args.runs} runs x {args.duration:g} s x 3 controllers")
    result["controllers"] = monte_carlo(
        schedule, scenario, args.runs, args.seed, args.duration, args.workers, progress=log.count
    )
    if args.json:
        print(json.dumps(result))
    else:
        _print_table(result)
    return 0


def _print_table(result: dict[str, object]) -> None:
    mss = result.get("mss")
    if isinstance(mss, dict):
        verdict = "mean-square stable" if mss["stable"] else "NOT mean-square stable"
        print(
            f"exact test: radius max {mss['radius_max']:.4f} over {mss['cases']} cases: {verdict}"
        )
    controllers = result["controllers"]
    assert isinstance(controllers, dict)
    print(f"{'controller':<14}{'runs':>6}{'diverged':>10}{'rms (rad)':>12}{'max |u|':>10}")
    for name, row in controllers.items():
        rms = "-" if row["rms"] is None else f"{row['rms']:.4f}"
        mu = "-" if row["max_abs_input"] is None else f"{row['max_abs_input']:.3f}"
        print(f"{name:<14}{row['runs']:>6}{row['diverged']:>10}{rms:>12}{mu:>10}")
