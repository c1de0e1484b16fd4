"""paper.toml (the paper's one sensor) with active fault tolerance: the largest reference
amplitude held with no run diverged, for what one sensor can identify and for more.

With one sensor ``y = omega x_3 + f(x_3)`` only the loop-gain products are identifiable at
small signals: the estimator holds ``omega`` at its prior (the box's centre, 0.75) and
``theta`` stands for the products. The controller is the nominal LQR schedule (the design
certifies nothing for paper.toml) with the accommodation of ``gcs.control.active``: the
camera reading turned back with the held omega and ``f`` inverted, the commands
pre-distorted with the estimated theta and ``g`` inverted. Three cases:

- ``learned``: the products learnt online by the EKF from the scenario's prior;
- ``products known``: the products at their true values from the start (as an
  identification before the run would give them), omega still held at 0.75: the true angle
  is then off by the sensor gain the one sensor cannot tell;
- ``faults known``: theta and omega exactly (what no one sensor can know): the upper bound.

For each the reference (steps and sine) is scaled to each amplitude (the step to 0.1 rad
becomes the amplitude) and ``--runs`` seeded runs of 20 s are flown; the table gives the
runs diverged and the pointing error of the first step (mean over the runs that did not).

Usage: ``python benchmarks/paper_active.py [--runs N] [--amplitudes A,B,...]``
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import machine, table  # noqa: E402
from gcs.control.active import ActiveController, design_box, estimator_config  # noqa: E402
from gcs.control.bank import ScheduleBank  # noqa: E402
from gcs.design.designer import nominal_schedule  # noqa: E402
from gcs.model.scenario import Reference, Scenario, Step, load_scenario  # noqa: E402
from gcs.verify.campaign import loop_setup  # noqa: E402
from gcs.verify.pointing import step_pointing, step_windows  # noqa: E402
from gcs.verify.simloop import run_loop  # noqa: E402

PAPER = ROOT / "scenarios" / "paper.toml"
HELD_OMEGA = 0.75


def scaled(scenario: Scenario, amplitude: float) -> Scenario:
    ref = scenario.reference
    k = amplitude / max(abs(s.value_rad) for s in ref.steps)
    sine = (
        None
        if ref.sine is None
        else dataclasses.replace(ref.sine, amplitude_rad=k * ref.sine.amplitude_rad)
    )
    steps = tuple(Step(s.at_s, k * s.value_rad) for s in ref.steps)
    return dataclasses.replace(scenario, reference=Reference(steps, sine, ref.smoothing_s))


def products(scenario: Scenario) -> tuple[float, ...]:
    """theta that, with omega held at 0.75, gives the true small-signal loop gains."""
    faults = scenario.faults
    g = faults.actuator_nonlinearity.gain
    f = faults.sensor_nonlinearity.gain
    omega = faults.initial.omega[scenario.plant.camera_output_index]
    return tuple((t + g) * (omega + f) / (HELD_OMEGA + f) - g for t in faults.initial.theta)


def config(case: str, scenario: Scenario) -> Any:
    if case == "learned":
        return estimator_config(scenario)
    exact = 1e-4
    if case == "products known":
        theta = products(scenario)
        return estimator_config(
            scenario, theta_prior=tuple((t, exact) for t in theta), parameter_walk=0.0
        )
    faults = scenario.faults.initial
    return estimator_config(
        scenario,
        omega_prior=(faults.omega[scenario.plant.camera_output_index], 0.0),
        theta_prior=tuple((t, exact) for t in faults.theta),
        parameter_walk=0.0,
    )


def one(job: tuple[str, float, int]) -> tuple[str, float, bool, float | None]:
    case, amplitude, seed = job
    scenario = scaled(load_scenario(PAPER), amplitude)
    schedule = nominal_schedule(scenario)
    controller = ActiveController(
        scenario, ScheduleBank.single(schedule, design_box(scenario)), config=config(case, scenario)
    )
    result = run_loop(loop_setup(scenario), controller, scenario.duration_s, seed, keep_trace=True)
    if result.diverged or result.camera_rad is None:
        return case, amplitude, True, None
    windows = step_windows(scenario.reference, scenario.duration_s)
    first = step_pointing(result.camera_rad, scenario.dt_s, windows)[0]
    return case, amplitude, False, first.error_share


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--amplitudes", default="0.005,0.01,0.02,0.05,0.1")
    parser.add_argument("--cases", default="learned,products known,faults known")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    amplitudes = [float(a) for a in args.amplitudes.split(",")]
    cases = args.cases.split(",")
    jobs = [(c, a, s) for c in cases for a in amplitudes for s in range(args.runs)]
    with multiprocessing.get_context("fork").Pool(args.workers) as pool:
        out = pool.map(one, jobs, chunksize=8)
    rows = []
    for c in cases:
        held = [a for a in amplitudes if not any(d for cc, aa, d, _ in out if cc == c and aa == a)]
        for a in amplitudes:
            mine = [r for r in out if r[0] == c and r[1] == a]
            errors = [abs(e) for _, _, d, e in mine if not d and e is not None]
            err = f"{100 * np.mean(errors):.1f} %" if errors else "-"
            rows.append((c, f"{a:g}", f"{sum(r[2] for r in mine)} / {len(mine)}", err))
        rows.append((c, "largest held", f"{max(held):g} rad" if held else "none", ""))
    print(f"paper.toml, {args.runs} seeded runs of 20 s per cell; {machine()}")
    print(table(("case", "amplitude (rad)", "diverged", "first step error (mean)"), rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
