"""Synthesis scaling: LMI size and solve time per formulation and solver.

Formulations (:mod:`gcs.design.synthesis`): the synthesis LMI (mode-dependent gains, guaranteed
cost), the analysis certificate (gains fixed, over every vertex completion's age rows) and
the estimator LMI (Bernoulli arrivals). Solvers: Clarabel (what ``gcs design`` uses, with
its settings) and SCS when installed (``--scs-time-limit`` seconds each).

Sweeps, one solve per point:

- the delay bound ``tau_max`` = 1..5 on the C/A link, with one command row per possible
  age (``n_ages = tau_max + 1``) and a delay matrix of that size with two unknown entries
  per row (so ``2^(tau_max+1)`` vertex completions), on the scenario's plant and fault box;
- the number of vertices of the net actuator gain box (1, 2, 4) at the scenario's delays.

The size is read from the cvxpy problem each solve builds: the number of LMI blocks and the
largest, the matrix variables, and the scalar variables (``problem.size_metrics``; a
symmetric n x n variable counts n^2 there, n(n+1)/2 free). Last, the wall time of ``gcs
design`` on paper.toml (exit 3: nothing certifies; the time is still the design's) and on
device.toml, as processes.

Usage: ``python benchmarks/synthesis_scaling.py [--scenario F] [--tau 1 2 3 4 5]
[--no-scs] [--no-design] [--quick]``
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import cvxpy as cp
import numpy as np
from common import SCENARIOS, machine, table

import gcs.design.synthesis as synthesis
from gcs.design.jumpmodel import DesignModel
from gcs.model.agechain import build_age_chain
from gcs.model.faultbox import requested_box
from gcs.model.markov import PartialTransitionMatrix
from gcs.model.scenario import Scenario, load_scenario

ARRIVAL = 0.7


@contextmanager
def solver_hook(solver: str, scs_time_limit_s: float, seen: list[cp.Problem]) -> Iterator[None]:
    """Route :mod:`gcs.design.synthesis`'s solves through ``solver`` and keep each problem built.

    Clarabel keeps the module's own settings and retries; SCS gets a time limit.
    """
    original: Callable[[cp.Problem], str] = synthesis.solve

    def solve(problem: cp.Problem) -> str:
        seen.append(problem)
        if solver == "CLARABEL":
            return original(problem)
        try:
            problem.solve(
                solver=cp.SCS, time_limit_secs=scs_time_limit_s, eps_abs=1e-7, eps_rel=1e-7
            )
        except cp.error.SolverError:
            return "solver_error"
        return str(problem.status)

    synthesis.solve = solve
    try:
        yield
    finally:
        synthesis.solve = original  # type: ignore[assignment]


def size_of(problem: cp.Problem) -> dict[str, Any]:
    """LMI blocks, matrix variables and scalar variables of a cvxpy problem."""
    psd = [c for c in problem.constraints if isinstance(c, cp.constraints.PSD)]
    shapes: Counter[str] = Counter()
    free = 0
    for v in problem.variables():
        dims = (*v.shape, 1, 1)[:2]
        rows, cols = int(dims[0]), int(dims[1])
        sym = bool(v.attributes.get("symmetric")) and rows == cols
        shapes["scalar" if v.shape == () else f"{rows}x{cols}{' sym' if sym else ''}"] += 1
        free += rows * (rows + 1) // 2 if sym else rows * cols
    return {
        "lmis": len(psd),
        "largest": max((c.shape[0] for c in psd), default=0),
        "variables": ", ".join(f"{n} x {s}" for s, n in sorted(shapes.items())),
        "scalars": problem.size_metrics.num_scalar_variables,
        "free": free,
    }


def delay_matrix(tau_max: int) -> PartialTransitionMatrix:
    """A (tau_max + 1)-square delay matrix with two unknown entries per row, so
    ``2^(tau_max + 1)`` vertex completions: row i stays with probability 0.5 and leaves the
    rest to the next two modes in an unknown split (tau_max = 1: both entries unknown)."""
    n = tau_max + 1
    rows = []
    for i in range(n):
        unknown = {(i + 1) % n, (i + 2) % n}
        rows.append(tuple(None if j in unknown else (0.5 if j == i else 0.0) for j in range(n)))
    return PartialTransitionMatrix(tuple(rows))


def age_rows(chains: list[Any], n_ages: int) -> list[list[np.ndarray]]:
    aggregated = [c.aggregated() for c in chains]
    return [synthesis.unique_rows([agg[i] for agg in aggregated]) for i in range(n_ages + 1)]


def weights_for(scenario: Scenario) -> synthesis.Weights:
    import gcs.design.designer as design

    make = getattr(design, "design_weights", None)
    return make(scenario) if make is not None else synthesis.Weights()


def one_point(
    scenario: Scenario,
    tau_max: int,
    n_vertices: int,
    solvers: list[str],
    scs_limit: float,
    say: Callable[[str], None],
) -> list[list[str]]:
    """Synthesis and certificate at one (tau_max, vertex count), per solver."""
    ad, bd = scenario.plant.discrete()
    n_ages = tau_max + 1
    model = DesignModel(ad, bd, scenario.dt_s, n_ages)
    modes = (
        delay_matrix(tau_max)
        if tau_max != scenario.ca.settings.tau_max
        else scenario.ca.settings.delay_modes
    )
    completions = list(modes.vertices())
    chains = [build_age_chain(p, ARRIVAL, n_ages) for p in completions]
    centre = build_age_chain(modes.uniform_completion(), ARRIVAL, n_ages)
    box = requested_box(scenario)
    lo, hi = list(box.actuator_min), list(box.actuator_max)
    if n_vertices == 1:
        lo = hi = [float(np.sqrt(a * b)) for a, b in zip(lo, hi, strict=True)]
    elif n_vertices == 2:
        lo[0] = hi[0] = float(np.sqrt(lo[0] * hi[0]))
    vertices = synthesis.box_vertices(lo, hi)
    weights = weights_for(scenario)
    rows_centre, rows_all = age_rows([centre], n_ages), age_rows(chains, n_ages)
    out = []
    gains = None
    for solver in solvers:
        seen: list[cp.Problem] = []
        with solver_hook(solver, scs_limit, seen):
            t0 = time.perf_counter()
            syn = synthesis.synthesize(model, rows_centre, vertices, weights)
            t_syn = time.perf_counter() - t0
        size = size_of(seen[-1])
        say(
            f"tau_max {tau_max}, {len(vertices)} vertices, {solver}: synthesis {syn.status} "
            f"in {t_syn:.1f} s (solve {syn.solve_time_s:.1f} s)"
        )
        out.append(
            [
                str(tau_max),
                str(len(vertices)),
                str(len(completions)),
                "synthesis",
                solver,
                f"{size['lmis']} (largest {size['largest']})",
                size["variables"],
                f"{size['free']} ({size['scalars']})",
                syn.status,
                f"{syn.solve_time_s:.1f}",
                f"{t_syn:.1f}",
            ]
        )
        if solver == "CLARABEL" and syn.gains is not None:
            gains = syn.gains
    if gains is None:
        return out
    for solver in solvers:
        seen = []
        with solver_hook(solver, scs_limit, seen):
            t0 = time.perf_counter()
            cert = synthesis.certify(model, gains, rows_all, vertices, weights)
            t_cert = time.perf_counter() - t0
        size = size_of(seen[-1])
        say(
            f"tau_max {tau_max}, {len(vertices)} vertices, {solver}: certificate "
            f"{cert.status} in {t_cert:.1f} s"
        )
        out.append(
            [
                str(tau_max),
                str(len(vertices)),
                str(len(completions)),
                "certificate",
                solver,
                f"{size['lmis']} (largest {size['largest']})",
                size["variables"],
                f"{size['free']} ({size['scalars']})",
                cert.status + ("" if cert.feasible else " (not certified)"),
                f"{cert.solve_time_s:.1f}",
                f"{t_cert:.1f}",
            ]
        )
    return out


def estimator_rows(scenario: Scenario, solvers: list[str], scs_limit: float) -> list[list[str]]:
    ad, _ = scenario.plant.discrete()
    c = scenario.plant.c
    gain = synthesis.kalman_gain(ad, c, [1e-6, 1e-4, 1e-6, 1e-4], [1e-4] * c.shape[0])
    out = []
    for solver in solvers:
        seen: list[cp.Problem] = []
        with solver_hook(solver, scs_limit, seen):
            t0 = time.perf_counter()
            res = synthesis.certify_estimator(ad, c, gain, ARRIVAL)
            took = time.perf_counter() - t0
        size = size_of(seen[-1])
        out.append(
            [
                "-",
                "-",
                "-",
                "estimator",
                solver,
                f"{size['lmis']} (largest {size['largest']})",
                size["variables"],
                f"{size['free']} ({size['scalars']})",
                res.status,
                f"{res.solve_time_s:.2f}",
                f"{took:.2f}",
            ]
        )
    return out


def design_time(name: str) -> tuple[float, int, str]:
    """Wall time and exit status of ``gcs design scenarios/NAME`` (run from the project
    root, so that what it prints names the file as the command did)."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs.cli.main",
            "design",
            f"scenarios/{name}",
            "-o",
            os.devnull,
            "--quiet",
        ],
        capture_output=True,
        text=True,
        cwd=SCENARIOS.parent,
    )
    took = time.perf_counter() - t0
    lines = (proc.stdout + proc.stderr).strip().splitlines()
    return took, proc.returncode, (lines[0] if lines else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(SCENARIOS / "device.toml"))
    parser.add_argument("--tau", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--vertices", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--no-scs", action="store_true", help="Clarabel only")
    parser.add_argument("--scs-time-limit", type=float, default=60.0)
    parser.add_argument("--no-design", action="store_true", help="skip the gcs design timings")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="tau_max 1 only, no vertex sweep, no SCS, no gcs design",
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.tau, args.vertices, args.no_scs, args.no_design = [1], [], True, True
    scenario = load_scenario(args.scenario)
    solvers = ["CLARABEL"]
    if not args.no_scs and "SCS" in cp.installed_solvers():
        solvers.append("SCS")
    started = time.perf_counter()

    def say(line: str) -> None:
        print(f"[{time.perf_counter() - started:6.0f} s] {line}", flush=True)

    print(
        f"synthesis scaling: {scenario.name}, solvers {', '.join(solvers)} "
        f"(installed: {', '.join(cp.installed_solvers())}), cvxpy {cp.__version__}"
    )
    print(f"machine: {machine()}")
    rows: list[list[str]] = []
    for tau in args.tau:
        rows += one_point(scenario, tau, 4, solvers, args.scs_time_limit, say)
    tau0 = scenario.ca.settings.tau_max
    for nv in args.vertices:
        if nv == 4 and tau0 in args.tau:
            continue  # already in the tau sweep
        rows += one_point(scenario, tau0, nv, solvers, args.scs_time_limit, say)
    rows += estimator_rows(scenario, solvers, args.scs_time_limit)
    print()
    print(
        table(
            [
                "tau_max",
                "fault vertices",
                "completions",
                "formulation",
                "solver",
                "LMI blocks",
                "matrix variables",
                "free scalars (cvxpy count)",
                "status",
                "solve s",
                "build + solve s",
            ],
            rows,
        )
    )
    if not args.no_design:
        print()
        drows = []
        for name in ("paper.toml", "device.toml"):
            took, code, first = design_time(name)
            say(f"gcs design {name}: {took:.0f} s, exit {code}")
            drows.append([f"gcs design scenarios/{name}", f"{took:.1f}", str(code), first])
        print(table(["command", "wall s", "exit", "first line of output"], drows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
