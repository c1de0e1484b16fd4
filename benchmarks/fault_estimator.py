"""Cost of active fault tolerance on the 100 Hz path: the fault estimator's time per sample,
and the active controller's whole step against the passive one's.

Runs the active controller (``gcs.control.active``) on the virtual-clock loop of the
scenario (its network, faults and sensor errors) and times, per tick, the fault estimator's
step (``FaultEstimator.step``: the EKF's prediction and update for the stamp it advances
to), the whole controller step (estimator, selection, accommodation, the remote law,
pre-distortion) and, on the same seeds, the passive controller's step
(``RemoteController.step``). Prints median, 99th percentile and maximum in microseconds.

Usage: ``python benchmarks/fault_estimator.py [--scenario F] [--gains G.json]
[--bank B.json] [--seconds S] [--seeds N]`` (without ``--gains``: the LQR schedule, no
LMIs; the estimator's cost does not depend on the gains).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import machine, median, percentile, table  # noqa: E402
from gcs.control.active import ActiveController, design_box  # noqa: E402
from gcs.control.bank import ScheduleBank  # noqa: E402
from gcs.control.gains import GainSchedule  # noqa: E402
from gcs.control.remote import RemoteController  # noqa: E402
from gcs.design.designer import nominal_schedule  # noqa: E402
from gcs.model.scenario import load_scenario  # noqa: E402
from gcs.verify.campaign import loop_setup  # noqa: E402
from gcs.verify.simloop import run_loop  # noqa: E402


def _timed(obj: object, name: str, out: list[float]) -> None:
    """Wrap ``obj.name`` so that each call's time (µs) goes to ``out``."""
    inner = getattr(obj, name)

    def timed(*args: object) -> object:
        start = time.perf_counter_ns()
        result = inner(*args)
        out.append((time.perf_counter_ns() - start) / 1e3)
        return result

    setattr(obj, name, timed)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "device.toml"))
    parser.add_argument("--gains", default=None)
    parser.add_argument("--bank", default=None)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    if args.gains:
        schedule = GainSchedule.load(args.gains, scenario.fingerprint)
    else:
        schedule = nominal_schedule(scenario, lag=scenario.sc.settings.tau_max)
    bank = (
        ScheduleBank.load(args.bank, schedule, scenario.bank)
        if args.bank
        else ScheduleBank.single(schedule, design_box(scenario))
    )
    setup = loop_setup(scenario)
    estimator: list[float] = []
    active: list[float] = []
    passive: list[float] = []
    for seed in range(args.seeds):
        c = ActiveController(scenario, bank)
        _timed(c.estimator, "step", estimator)
        _timed(c, "step", active)
        run_loop(setup, c, args.seconds, seed)
        p = RemoteController(schedule)
        _timed(p, "step", passive)
        run_loop(setup, p, args.seconds, seed)
    rows = [
        (name, len(v), f"{median(v):.0f}", f"{percentile(v, 0.99):.0f}", f"{max(v):.0f}")
        for name, v in (
            ("fault estimator step", estimator),
            ("active controller step (all of it)", active),
            ("passive controller step", passive),
        )
    ]
    print(f"{scenario.name}, {args.seeds} seeds x {args.seconds:g} s; {machine()}")
    print(table(("per sample", "samples", "median (µs)", "p99 (µs)", "max (µs)"), rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
