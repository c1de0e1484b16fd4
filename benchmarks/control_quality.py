"""Control quality: ftc, conventional and ideal side by side on paper.toml and device.toml.

For each scenario, ``--runs`` seeded Monte Carlo runs of ``--duration`` seconds per
controller (``gcs.verify.campaign.monte_carlo``, the same loop as ``gcs verify``: the true
nonlinear, faulted plant over both random links, common random numbers across the three):

- ``ftc``: the ground station's controller with the scenario's gain schedule;
- ``conventional``: LQR plus observer designed as if there were no network;
- ``ideal``: the ftc controller with no network and no faults.

Prints the divergence rate, the RMS camera-angle tracking error over the runs that did not
diverge, and the ratios ftc / ideal and conventional / ideal.

Gains: device.toml needs a designed schedule (``--gains``, from ``gcs design
scenarios/device.toml -o FILE``; without it the design is run once and cached, as ``gcs demo``
does). paper.toml's design certifies nothing (``gcs design`` exits 3, see docs/paper-notes.md),
so its ftc row uses the nominal LQR schedule (``gcs.design.designer.nominal_schedule``) unless
``--paper-gains`` is given; the table says which.

Usage: ``python benchmarks/control_quality.py [--runs 200] [--gains device.json]
[--paper-gains F] [--scenario F ...] [--quick]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from common import SCENARIOS, load_gains, machine, table

from gcs.control.gains import GainSchedule
from gcs.design.designer import nominal_schedule
from gcs.model.scenario import load_scenario
from gcs.verify.campaign import CONTROLLERS, monte_carlo


def schedule_for(scenario: Any, path: str | None, allow_design: bool) -> tuple[Any, str]:
    """The ftc schedule of a scenario and a short note on where it came from."""
    if path is not None:
        return GainSchedule.load(path, scenario.fingerprint), f"designed ({Path(path).name})"
    if allow_design:
        schedule, where = load_gains(scenario, None)
        if schedule is not None:
            return schedule, where
    return nominal_schedule(scenario), "nominal LQR (not certified)"


def _fmt(value: float | None, digits: int = 4) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def quality_rows(name: str, note: str, summary: dict[str, Any]) -> list[list[str]]:
    ideal = summary.get("ideal", {}).get("rms")
    rows = []
    for c in CONTROLLERS:
        s = summary[c]
        ratio = (s["rms"] / ideal) if (s["rms"] is not None and ideal) else None
        rows.append(
            [
                name,
                note if c != "conventional" else "LQR + observer",
                c,
                f"{s['diverged']} / {s['runs']}",
                f"{100 * s['diverged'] / s['runs']:.1f} %",
                _fmt(s["rms"]),
                "-" if c == "ideal" else _fmt(ratio, 2),
                _fmt(s["max_abs_input"], 3),
            ]
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario",
        action="append",
        default=None,
        help="scenario file (repeatable; default paper.toml and device.toml)",
    )
    parser.add_argument("--gains", default=None, help="device.toml gain schedule")
    parser.add_argument("--paper-gains", default=None, help="paper.toml gain schedule")
    parser.add_argument("--runs", type=int, default=200, help="seeded runs per controller")
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per run")
    parser.add_argument("--seed", type=int, default=1, help="seed of the first run")
    parser.add_argument("--workers", type=int, default=None, help="processes (default 2)")
    parser.add_argument(
        "--quick", action="store_true", help="5 runs of 5 s, nominal gains unless --gains is given"
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.runs, args.duration = 5, 5.0
    paths = args.scenario or [str(SCENARIOS / "paper.toml"), str(SCENARIOS / "device.toml")]
    print(
        f"control quality: {args.runs} runs x {args.duration:g} s per controller, seeds "
        f"from {args.seed}"
    )
    print(f"machine: {machine()}")
    rows: list[list[str]] = []
    for path in paths:
        scenario = load_scenario(path)
        given = args.paper_gains if scenario.name == "paper" else args.gains
        allow_design = scenario.name != "paper" and not args.quick
        schedule, note = schedule_for(scenario, given, allow_design)
        t0 = time.perf_counter()
        summary = monte_carlo(
            schedule, scenario, args.runs, args.seed, args.duration, workers=args.workers
        )
        print(f"{scenario.name}: ftc gains {note}; {time.perf_counter() - t0:.0f} s")
        rows += quality_rows(scenario.name, note, summary)
    print(
        table(
            [
                "scenario",
                "gains",
                "controller",
                "diverged",
                "divergence rate",
                "RMS error (rad)",
                "RMS / ideal",
                "max abs torque",
            ],
            rows,
        )
    )
    print(
        "RMS over the runs that did not diverge; ideal = the ftc gains with no network "
        "and no faults."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
