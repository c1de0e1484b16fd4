"""The two approaches tried on paper.toml (one sensor, the paper's exact faults).

1. Robust: the nominal schedule's loop radius at the healthy plant and at 5 % gain losses
   (the LMI design itself: `gcs design scenarios/paper.toml` -> exit 3, see its output).
2. Active, upper bound: the model set to the effective small-signal loop gains at the
   paper's faults (what a perfect online estimate would give): exact loop radius, and
   seeded Monte Carlo of the nonlinear faulted plant at three reference amplitudes.

Run: python benchmarks/paper_approaches.py [--runs 10]   (prints two tables; ~2 min)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from gcs.control.remote import RemoteController
from gcs.design.designer import nominal_schedule
from gcs.model.agechain import build_age_chain
from gcs.model.scenario import load_scenario
from gcs.verify.loopcheck import closed_loop_at, loop_radius
from gcs.verify.simloop import LoopSetup, run_loop

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=10)
    args = parser.parse_args()
    s = load_scenario(ROOT / "scenarios" / "paper.toml")
    chain = build_age_chain(
        s.ca.settings.delay_modes.uniform_completion(), s.ca.settings.arrival, 4
    )
    healthy = nominal_schedule(s)
    faults = s.faults.at(0.0)
    g_hi = s.faults.actuator_nonlinearity.sector(0.0)[1]
    f_hi = s.faults.sensor_nonlinearity.sector(0.0)[1]
    effective = tuple(t + g_hi for t in faults.theta)
    sensor = faults.omega[0] + f_hi
    known = nominal_schedule(s, effective, sensor)
    print("| model | plant net gains (inputs; sensor) | loop radius |")
    print("|---|---|---|")
    for name, sched, act, sen in (
        ("healthy", healthy, (1.0, 1.0), 1.0),
        ("healthy", healthy, (0.95, 0.95), 1.0),
        ("healthy", healthy, (1.0, 1.0), 0.95),
        ("healthy", healthy, effective, sensor),
        ("known faults", known, effective, sensor),
    ):
        r = loop_radius(
            closed_loop_at(sched, s, act, sen),
            chain,
            s.sc.settings.arrival,
            aggregated=True,
        ).value
        print(f"| {name} | {', '.join(f'{a:.2f}' for a in act)}; {sen:.2f} | {r:.4f} |")
    print()
    print(f"| model | reference scale | diverged of {args.runs} | rms (rad) |")
    print("|---|---|---|---|")
    timeout = round(s.vehicle.command_timeout_s / s.dt_s)
    for scale in (1.0, 0.1, 0.02):
        setup = LoopSetup(
            s.plant,
            s.faults,
            s.sc,
            s.ca,
            lambda t, k=scale: k * s.reference.at(t),
            np.array(s.vehicle.input_full_scale),
            4,
            timeout,
        )
        results = [
            run_loop(setup, RemoteController(known), 20.0, seed) for seed in range(args.runs)
        ]
        ok = [r.rms_error_rad for r in results if not r.diverged and r.rms_error_rad]
        rms = f"{np.sqrt(np.mean(np.square(ok))):.4f}" if ok else "-"
        print(f"| known faults | {scale} | {sum(r.diverged for r in results)} | {rms} |")


if __name__ == "__main__":
    main()
