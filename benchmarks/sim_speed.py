"""Virtual-clock simulation speed: simulated seconds per wall second of the seeded Monte Carlo.

Times ``gcs.verify.campaign.monte_carlo`` (the loop of ``gcs verify``: true plant, both link
models, the actuator's choice by age, a controller) for each controller alone in one
process, then all three on the default number of processes, and prints a table. With
``--profile`` it also runs one seed per controller under cProfile and prints the share of
the time spent in each module (the profiler's overhead inflates the small calls, so
shares are indicative).

Usage: ``python benchmarks/sim_speed.py [--scenario F] [--gains G.json] [--runs N]
[--duration S] [--profile] [--quick]``

Without ``--gains`` the scenario's designed schedule is used (designed once and cached, as
``gcs demo`` does); with ``--nominal`` the nominal LQR schedule (same controller code, same
cost per sample, no design needed).

OpenBLAS's worker threads spin on every small matrix product and take CPU from the loop
(and from the other Monte Carlo process): ``OPENBLAS_NUM_THREADS=1`` in the environment
(it must be set before numpy loads) is much faster here, with identical results.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

from common import SCENARIOS, load_gains, machine, table

from gcs.model.scenario import load_scenario
from gcs.verify.campaign import CONTROLLERS, monte_carlo


def _schedule(args: argparse.Namespace, scenario: Any) -> tuple[Any, str]:
    if args.nominal:
        from gcs.design.designer import nominal_schedule

        return nominal_schedule(scenario), "nominal LQR"
    schedule, where = load_gains(scenario, args.gains)
    if schedule is None:
        from gcs.design.designer import nominal_schedule

        return nominal_schedule(scenario), f"nominal LQR ({where})"
    return schedule, where


def _group(filename: str) -> str:
    path = Path(filename)
    if path.parent.name in ("gcs", "sim_vehicle"):
        return f"{path.parent.name}/{path.name}"
    if "numpy" in filename:
        return "numpy (Python side)"
    if filename.startswith("~") or filename == "":
        return "builtins / C calls"
    return "other"


#: The controllers' entry points, whose cumulative time (with the numpy they call) is the
#: controllers' share of a run.
CONTROLLER_CALLS = ("step", "on_echo", "on_measurement")


def profile_shares(
    schedule: Any, scenario: Any, duration_s: float, seed: int, controller: str
) -> tuple[list[tuple[str, float, float]], float]:
    """One run of ``controller`` under cProfile: (module, own seconds, share) sorted, and the
    share of the run inside the controller's methods (cumulative, numpy included)."""
    prof = cProfile.Profile()
    prof.enable()
    monte_carlo(schedule, scenario, 1, seed, duration_s, workers=1, controllers=(controller,))
    prof.disable()
    stats = pstats.Stats(prof)
    by_group: dict[str, float] = defaultdict(float)
    inside = 0.0
    for (filename, _line, name), row in stats.stats.items():  # type: ignore[attr-defined]
        by_group[_group(filename)] += row[2]  # tottime
        if Path(filename).name in ("controller.py", "conventional.py") and name in CONTROLLER_CALLS:
            inside += row[3]  # cumtime
    total = sum(by_group.values())
    shares = sorted(((g, t, t / total) for g, t in by_group.items()), key=lambda r: -r[1])
    return shares, inside / total


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(SCENARIOS / "device.toml"))
    parser.add_argument("--gains", default=None, help="gain schedule (default: designed, cached)")
    parser.add_argument("--nominal", action="store_true", help="nominal LQR schedule")
    parser.add_argument("--runs", type=int, default=10, help="seeded runs per controller")
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per run")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2, help="processes for the last row")
    parser.add_argument("--profile", action="store_true", help="module shares by cProfile")
    parser.add_argument("--quick", action="store_true", help="2 runs of 5 s, nominal gains")
    args = parser.parse_args(argv)
    if args.quick:
        args.runs, args.duration, args.nominal = 2, 5.0, True
    scenario = load_scenario(args.scenario)
    schedule, where = _schedule(args, scenario)
    print(
        f"simulation speed: {scenario.name}, gains {where}, {args.runs} runs x "
        f"{args.duration:g} s per controller, seeds from {args.seed}, OPENBLAS_NUM_THREADS="
        f"{os.environ.get('OPENBLAS_NUM_THREADS', '(unset)')}"
    )
    print(f"machine: {machine()}")
    rows = []
    for name in CONTROLLERS:
        t0, c0 = time.perf_counter(), time.process_time()
        res = monte_carlo(
            schedule, scenario, args.runs, args.seed, args.duration, workers=1, controllers=(name,)
        )
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        sim = args.runs * args.duration
        rows.append(
            [
                name,
                1,
                res[name]["diverged"],
                f"{wall:.2f}",
                f"{1e3 * wall / args.runs:.0f}",
                f"{sim / wall:.0f}x",
                f"{sim / cpu:.0f}x",
            ]
        )
    t0 = time.perf_counter()
    res = monte_carlo(schedule, scenario, args.runs, args.seed, args.duration, workers=args.workers)
    wall = time.perf_counter() - t0
    sim = len(CONTROLLERS) * args.runs * args.duration
    rows.append(
        [
            "all three",
            args.workers,
            sum(r["diverged"] for r in res.values()),
            f"{wall:.2f}",
            f"{1e3 * wall / (len(CONTROLLERS) * args.runs):.0f}",
            f"{sim / wall:.0f}x",
            "-",
        ]
    )
    print(
        table(
            [
                "controller",
                "processes",
                "diverged",
                "wall s",
                "ms per run",
                "simulated s per wall s",
                "simulated s per CPU s",
            ],
            rows,
        )
    )
    print(
        "(a diverged run stops early, so with divergences the speed is overstated; CPU s is "
        "this process's, which other work on the machine inflates less than wall time)"
    )
    if args.profile:
        for name in CONTROLLERS:
            print()
            shares, inside = profile_shares(schedule, scenario, args.duration, args.seed, name)
            print(
                f"{name}, one run under cProfile: {100 * inside:.0f} % of the time inside the "
                f"controller's step/on_echo/on_measurement (numpy they call included)"
            )
            print(
                table(
                    ["module", "own time s (profiled)", "share"],
                    [[g, f"{t:.3f}", f"{100 * s:.0f} %"] for g, t, s in shares if s >= 0.005],
                )
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
