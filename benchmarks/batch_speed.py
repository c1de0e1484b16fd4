"""Batched Monte Carlo against the one-run loop: runs per second, same machine, same run.

For each controller of ``gcs verify`` (ftc, conventional, ideal) the same seeds run once
through ``gcs.verify.simloop.run_loop`` (one run at a time, the reference) and once
through ``gcs.verify.batchloop.run_many`` (all runs as arrays), one process, one after the
other; the decisions must agree exactly and the RMS to 1e-9.

Usage: ``python benchmarks/batch_speed.py [--gains G.json] [--runs 50] [--duration 20]``
"""

from __future__ import annotations

import argparse
import time

from common import SCENARIOS, machine, required_gains, table

from gcs.model.scenario import load_scenario
from gcs.verify.batchloop import run_many
from gcs.verify.campaign import PASSIVE_CONTROLLERS, loop_setup, make_controller
from gcs.verify.simloop import run_loop


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(SCENARIOS / "device.toml"))
    parser.add_argument("--gains", default=None)
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--quick", action="store_true", help="8 runs of 5 s")
    args = parser.parse_args(argv)
    if args.quick:
        args.runs, args.duration = 8, 5.0
    scenario = load_scenario(args.scenario)
    schedule, _ = required_gains(scenario, args.scenario, args.gains)
    print(f"batched Monte Carlo: {scenario.name}, {args.runs} runs of {args.duration:g} s")
    print(f"machine: {machine()}")
    seeds = list(range(1, args.runs + 1))
    rows = []
    for kind in PASSIVE_CONTROLLERS:
        setup = loop_setup(scenario, schedule.n_ages, kind == "ideal")

        def make(kind: str = kind) -> object:
            return make_controller(kind, scenario, schedule)

        t0 = time.perf_counter()
        one = [run_loop(setup, make(), args.duration, s) for s in seeds]  # type: ignore[arg-type]
        t_one = time.perf_counter() - t0
        t0 = time.perf_counter()
        many = run_many(setup, make, args.duration, seeds)  # type: ignore[arg-type]
        t_many = time.perf_counter() - t0
        worst = 0.0
        for a, b in zip(one, many, strict=True):
            assert (a.diverged, a.samples, a.safe_samples) == (
                b.diverged,
                b.samples,
                b.safe_samples,
            )
            if a.rms_error_rad is not None and b.rms_error_rad is not None:
                worst = max(worst, abs(a.rms_error_rad - b.rms_error_rad) / a.rms_error_rad)
        rows.append(
            [
                kind,
                f"{args.runs / t_one:.1f}",
                f"{args.runs / t_many:.1f}",
                f"{t_one / t_many:.1f}x",
                f"{args.runs * args.duration / t_many:.0f}x",
                f"{worst:.1e}",
            ]
        )
        print(f"  {kind}: {t_one:.1f} s one at a time, {t_many:.1f} s batched", flush=True)
    print(
        table(
            [
                "controller",
                "runs/s one at a time",
                "runs/s batched",
                "speed-up",
                "batched simulated s per wall s",
                "largest RMS difference (relative)",
            ],
            rows,
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
