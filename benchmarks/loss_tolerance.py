"""Loss tolerance: the lowest arrival probability at which the loop stays stable, per link.

For ``ftc`` (the designed gains, kept as they are: "how much margin do these gains have")
the threshold is found by bisection on a grid of ``--resolution`` with the exact
mean-square test of the full linear loop (:mod:`gcs.verify.closedloop`, :mod:`gcs.verify.mss`): the
largest second-moment radius over every vertex of the certified net gain box and every
vertex completion of the C/A delay matrix, each on its lumped age chain. At the threshold
found, the worst case is redone on its exact (unlumped) age chain (the grid steps up while
that still fails), and ``--runs`` seeded Monte Carlo runs of the true nonlinear, faulted
plant (``gcs.verify.campaign.monte_carlo``) are run there and one grid step below. The
conventional controller (LQR + observer) has no jump-system model in the code, so its
threshold is bisected on the Monte Carlo alone (``--bisect-runs`` per step, then
``--runs`` to confirm, stepping up while the confirmation sees divergences); ``--controller
ftc-mc`` does the same for ftc, for a like-for-like comparison.

Three cases: the S/C arrival varied with C/A at its scenario value, the C/A arrival varied
with S/C at its scenario value, and both together. Beside them: the theoretical limit for
this plant over an i.i.d. erasure link (any controller), and the paper's operating point.

Usage: ``python benchmarks/loss_tolerance.py [--scenario F] [--gains G.json] [--runs 200]
[--bisect-runs 100] [--resolution 0.01] [--redesign A ...] [--quick]``
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from common import SCENARIOS, load_gains, machine, table

from gcs.model.agechain import build_age_chain
from gcs.model.scenario import Scenario, load_scenario
from gcs.verify.campaign import monte_carlo
from gcs.verify.loopcheck import closed_loop_at, gain_vertices, loop_radius

CASES = ("S/C", "C/A", "both")
PAPER_ARRIVAL = 0.7


def theoretical_limits(scenario: Scenario) -> dict[str, float]:
    """Critical arrival probabilities of the open-loop plant at its sample period.

    ``rho`` is the largest magnitude of the discrete open-loop poles. Over an i.i.d. erasure
    link no controller can keep the loop mean-square stable unless the arrival probability
    exceeds ``1 - 1/rho^2`` (Sinopoli et al. 2004 for the estimator; Schenato et al. 2007 for
    control over a link with acknowledgements, each link separately; tight when C, resp. B,
    is invertible). For a linear time-invariant controller over one erasure channel Elia
    (2005) gives the stricter ``1 - 1/M^2`` with ``M`` the product of the unstable pole
    magnitudes (Mahler measure).
    """
    ad, _ = scenario.plant.discrete()
    mags = np.abs(np.linalg.eigvals(ad))
    rho = float(np.max(mags))
    mahler = float(np.prod(mags[mags > 1.0]))
    return {
        "rho": rho,
        "arrival_min": 1.0 - 1.0 / rho**2,
        "drop_max": 1.0 / rho**2,
        "mahler": mahler,
        "arrival_min_lti": 1.0 - 1.0 / mahler**2,
    }


def with_arrival(scenario: Scenario, case: str, arrival: float) -> Scenario:
    """The scenario with the arrival probability of the varied link(s) set to ``arrival``."""
    sc, ca = scenario.sc, scenario.ca
    if case in ("S/C", "both"):
        sc = replace(sc, settings=replace(sc.settings, arrival=arrival))
    if case in ("C/A", "both"):
        ca = replace(ca, settings=replace(ca.settings, arrival=arrival))
    return replace(scenario, sc=sc, ca=ca)


Case = tuple[tuple[float, ...], float, int]  # (actuator gains, camera sensor gain, completion)

_JOB: dict[str, Any] = {}


def _case_radius(job: tuple[int, Case, bool]) -> tuple[int, float]:
    """Radius of one (box vertex, completion) case of the scenario in ``_JOB``."""
    index, (act, sen, completion), lumped = job
    scenario: Scenario = _JOB["scenario"]
    chain = _JOB["chains"][completion]
    loop = closed_loop_at(_JOB["schedule"], scenario, act, sen)
    return index, loop_radius(
        loop, chain, scenario.sc.settings.arrival, lumped, _JOB["warmup"], _JOB["window"]
    )


class ExactTest:
    """The exact mean-square test of the ftc loop at given arrivals, gains kept.

    Every vertex of the certified net gain box times every vertex completion of the C/A
    delay matrix, on the lumped age chain of each completion, in parallel, stopping at the
    first radius >= 1 (cases most at risk first). :meth:`exact_chain` redoes the worst case
    on its exact (unlumped) chain.
    """

    def __init__(
        self, schedule: Any, scenario: Scenario, warmup: int, window: int, workers: int
    ) -> None:
        self.schedule, self.scenario = schedule, scenario
        self.warmup, self.window, self.workers = warmup, window, workers
        completions = list(scenario.ca.settings.delay_modes.vertices())
        self.completions = completions
        self.cases: list[Case] = [
            (act, sen, i)
            for act, sen in gain_vertices(schedule.certified.box)
            for i in range(len(completions))
        ]

    def _run(
        self, scenario: Scenario, cases: list[Case], lumped: bool, stop_at: float | None
    ) -> list[float]:
        _JOB.update(
            scenario=scenario,
            schedule=self.schedule,
            warmup=self.warmup,
            window=self.window,
            chains=[
                build_age_chain(p, scenario.ca.settings.arrival, self.schedule.n_ages)
                for p in self.completions
            ],
        )
        radii = [math.nan] * len(cases)
        jobs = [(i, c, lumped) for i, c in enumerate(cases)]
        if self.workers <= 1 or len(jobs) == 1:
            for job in jobs:
                i, r = _case_radius(job)
                radii[i] = r
                if stop_at is not None and r >= stop_at:
                    break
            return radii
        ctx = multiprocessing.get_context("fork")
        with ctx.Pool(self.workers) as pool:
            for i, r in pool.imap_unordered(_case_radius, jobs):
                radii[i] = r
                if stop_at is not None and r >= stop_at:
                    pool.terminate()
                    break
        return radii

    def radius(self, scenario: Scenario) -> tuple[float, Case]:
        """Largest radius over the cases (early stop at >= 1) and the case that gave it."""
        radii = self._run(scenario, self.cases, True, 1.0)
        known = [(r, c) for r, c in zip(radii, self.cases, strict=True) if not math.isnan(r)]
        worst = max(known, key=lambda rc: rc[0])
        # next time, the riskiest first
        order = sorted(
            range(len(self.cases)), key=lambda i: -(radii[i] if not math.isnan(radii[i]) else -1.0)
        )
        self.cases = [self.cases[i] for i in order]
        return worst

    def exact_chain(self, scenario: Scenario, case: Case) -> float:
        """Radius of one case on its exact (unlumped) age chain."""
        return self._run(scenario, [case], False, None)[0]


def bisect_grid(stable: Callable[[int], bool], lo: int, hi: int) -> tuple[int, int]:
    """``(lo, hi)`` one grid step apart with ``stable(hi)`` and not ``stable(lo)``, given that
    ``lo`` is known unstable and ``hi`` stable (monotone in between)."""
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if stable(mid):
            hi = mid
        else:
            lo = mid
    return lo, hi


def _mc(
    schedule: Any, scenario: Scenario, controller: str, runs: int, args: argparse.Namespace
) -> int:
    res = monte_carlo(
        schedule,
        scenario,
        runs,
        args.seed,
        args.duration,
        workers=args.workers,
        controllers=(controller,),
    )
    return int(res[controller]["diverged"])


def ftc_case(
    schedule: Any,
    scenario: Scenario,
    case: str,
    exact: ExactTest,
    args: argparse.Namespace,
    lo_index: int,
    say: Callable[[str], None],
) -> list[str]:
    res = args.resolution
    cache: dict[int, tuple[float, Case]] = {}

    def radius(i: int) -> tuple[float, Case]:
        if i not in cache:
            t0 = time.perf_counter()
            cache[i] = exact.radius(with_arrival(scenario, case, i * res))
            r, (act, sen, comp) = cache[i]
            say(
                f"  ftc {case} arrival {i * res:.3f}: radius {r:.5f}"
                f"{' (stopped at the first >= 1)' if r >= 1 else ''} at gains {act}, {sen:.3f}, "
                f"completion {comp} ({time.perf_counter() - t0:.0f} s)"
            )
        return cache[i]

    def stable(i: int) -> bool:
        return radius(i)[0] < 1.0

    # The lumped chain leaves an age that never occurs as a self-loop: with a lossless C/A
    # link the hold mode (the open loop) would count although it is never visited. So the
    # C/A arrival starts one grid step below 1.
    top = round(1.0 / res) - (0 if case == "S/C" else 1)
    if not stable(top):
        return [case, "ftc (exact test)", f"not stable at {top * res:.2f}", "-", "-", "-", "-", "-"]
    lo, hi = bisect_grid(stable, lo_index, top)
    # confirm the worst case on its exact chain; step up while that still says unstable
    while True:
        worst = radius(hi)
        t0 = time.perf_counter()
        exact_radius = exact.exact_chain(with_arrival(scenario, case, hi * res), worst[1])
        say(
            f"  ftc {case} arrival {hi * res:.3f}: exact chain of the worst case "
            f"{exact_radius:.5f} ({time.perf_counter() - t0:.0f} s)"
        )
        if exact_radius < 1.0 or hi >= top or not stable(hi + 1):
            break
        lo, hi = hi, hi + 1
    at = with_arrival(scenario, case, hi * res)
    mc_at = _mc(schedule, at, "ftc", args.runs, args)
    below = f"{lo * res:.2f}"
    if lo in cache:
        below += f": radius {cache[lo][0]:.4f}" + (" or more" if cache[lo][0] >= 1 else "")
    mc_below = _mc(schedule, with_arrival(scenario, case, lo * res), "ftc", args.runs, args)
    say(
        f"  ftc {case}: MC {mc_at}/{args.runs} at {hi * res:.2f}, {mc_below}/{args.runs} "
        f"at {lo * res:.2f}"
    )
    return [
        case,
        "ftc (exact test)",
        f"{hi * res:.2f}",
        f"{worst[0]:.4f} (exact chain {exact_radius:.4f})",
        f"{mc_at} / {args.runs}",
        below,
        f"{mc_below} / {args.runs}",
        f"{PAPER_ARRIVAL - hi * res:+.2f}",
    ]


def mc_case(
    schedule: Any,
    scenario: Scenario,
    case: str,
    controller: str,
    args: argparse.Namespace,
    lo_index: int,
    say: Callable[[str], None],
) -> list[str]:
    """Threshold of ``controller`` on the Monte Carlo alone (no divergence in the runs)."""
    res = args.resolution

    def stable(i: int) -> bool:
        t0 = time.perf_counter()
        n = _mc(schedule, with_arrival(scenario, case, i * res), controller, args.bisect_runs, args)
        say(
            f"  {controller} {case} arrival {i * res:.3f}: {n}/{args.bisect_runs} diverged "
            f"({time.perf_counter() - t0:.0f} s)"
        )
        return n == 0

    top = round(1.0 / res)
    if not stable(top):
        return [case, f"{controller} (Monte Carlo)", "diverges at 1.0", "-", "-", "-", "-", "-"]
    lo, hi = bisect_grid(stable, lo_index, top)
    # confirm with more runs; step up while the confirmation still sees divergences
    mc_at = _mc(schedule, with_arrival(scenario, case, hi * res), controller, args.runs, args)
    while mc_at > 0 and hi < top:
        lo, hi = hi, hi + 1
        mc_at = _mc(schedule, with_arrival(scenario, case, hi * res), controller, args.runs, args)
    mc_below = _mc(schedule, with_arrival(scenario, case, lo * res), controller, args.runs, args)
    say(
        f"  {controller} {case}: MC {mc_at}/{args.runs} at {hi * res:.2f}, "
        f"{mc_below}/{args.runs} at {lo * res:.2f}"
    )
    return [
        case,
        f"{controller} (Monte Carlo)",
        f"{hi * res:.2f}",
        "no model" if controller == "conventional" else "-",
        f"{mc_at} / {args.runs}",
        f"{lo * res:.2f}",
        f"{mc_below} / {args.runs}",
        f"{PAPER_ARRIVAL - hi * res:+.2f}",
    ]


def redesign_rows(
    scenario: Scenario,
    arrivals: list[float],
    exact: ExactTest,
    args: argparse.Namespace,
    say: Callable[[str], None],
) -> list[list[str]]:
    """Both links at each arrival, gains designed for it: does the design certify, and how
    do the exact test and the Monte Carlo look there."""
    from gcs.design.designer import design

    rows = []
    for a in arrivals:
        at = with_arrival(scenario, "both", a)
        t0 = time.perf_counter()
        report = design(at)
        took = time.perf_counter() - t0
        sched = report.schedule
        if sched is None:
            rows.append([f"{a:.2f}", f"nothing certified ({took:.0f} s)", "-", "-"])
            continue
        box = sched.certified.box
        ex = ExactTest(sched, at, exact.warmup, exact.window, exact.workers)
        radius = ex.radius(at)[0]
        mc = _mc(sched, at, "ftc", args.runs, args)
        say(
            f"  redesign at {a:.2f}: fault x{box.fault_scale:.3f} sectors "
            f"x{box.sector_scale:.3f}, radius {radius:.4f}, MC {mc}/{args.runs}"
        )
        rows.append(
            [
                f"{a:.2f}",
                f"fault box x{box.fault_scale:.3f}, sectors x{box.sector_scale:.3f} ({took:.0f} s)",
                f"{radius:.4f}",
                f"{mc} / {args.runs}",
            ]
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(SCENARIOS / "device.toml"))
    parser.add_argument("--gains", default=None, help="gain schedule (default: designed, cached)")
    parser.add_argument("--runs", type=int, default=200, help="Monte Carlo runs to confirm")
    parser.add_argument(
        "--bisect-runs",
        type=int,
        default=100,
        help="Monte Carlo runs per bisection step of the conventional loop",
    )
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per run")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--resolution", type=float, default=0.01, help="arrival grid step")
    parser.add_argument(
        "--warmup",
        type=int,
        default=200,
        help="exact test: power iterations before the growth rate is averaged",
    )
    parser.add_argument(
        "--window", type=int, default=600, help="exact test: power iterations averaged"
    )
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--case", action="append", choices=CASES, default=None)
    parser.add_argument(
        "--controller",
        action="append",
        choices=("ftc", "ftc-mc", "conventional"),
        default=None,
        help="ftc: exact test (default), ftc-mc: ftc on the Monte Carlo "
        "alone, conventional: Monte Carlo (default); repeatable",
    )
    parser.add_argument(
        "--redesign",
        type=float,
        nargs="*",
        default=[],
        help="also design the gains for both links at these arrivals",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="S/C only (unless --case), resolution 0.25, 2 runs of 3 s, short power iterations",
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.resolution, args.runs, args.bisect_runs, args.duration = 0.25, 2, 2, 3.0
        args.warmup, args.window = 40, 80
        args.case = args.case or ["S/C"]
    scenario = load_scenario(args.scenario)
    schedule, where = load_gains(scenario, args.gains)
    if schedule is None:
        raise SystemExit(f"{args.scenario}: no gains ({where}); pass --gains")
    started = time.perf_counter()

    def say(line: str) -> None:
        print(f"[{time.perf_counter() - started:6.0f} s] {line}", flush=True)

    limits = theoretical_limits(scenario)
    print(
        f"loss tolerance: {scenario.name}, gains {where} (kept at every point; designed for "
        f"arrival S/C {schedule.certified.sc_arrival}, C/A {schedule.certified.ca_arrival})"
    )
    print(f"machine: {machine()}")
    print(
        f"plant at dt = {scenario.dt_s} s: rho = {limits['rho']:.5f}; any controller needs "
        f"arrival > 1 - 1/rho^2 = {limits['arrival_min']:.4f} (drop < {limits['drop_max']:.4f});"
        f" LTI controller, one erasure channel: arrival > 1 - 1/M^2 = "
        f"{limits['arrival_min_lti']:.4f} (M = {limits['mahler']:.5f})"
    )
    # the grid index below which no controller can be stable
    lo_index = math.floor(limits["arrival_min"] / args.resolution)
    exact = ExactTest(schedule, scenario, args.warmup, args.window, args.workers)
    rows = []
    for case in args.case or CASES:
        for controller in args.controller or ("ftc", "conventional"):
            if controller == "ftc":
                rows.append(ftc_case(schedule, scenario, case, exact, args, lo_index, say))
            else:
                rows.append(
                    mc_case(
                        schedule,
                        scenario,
                        case,
                        controller.removesuffix("-mc"),
                        args,
                        lo_index,
                        say,
                    )
                )
    print()
    print(
        table(
            [
                "link varied",
                "controller",
                "lowest stable arrival",
                "radius there",
                "MC diverged there",
                "one step below",
                "MC diverged below",
                f"margin to {PAPER_ARRIVAL}",
            ],
            rows,
        )
    )
    print(
        f"theoretical limit (any controller): arrival {limits['arrival_min']:.4f} per link; "
        f"paper's operating point: {PAPER_ARRIVAL}"
    )
    if args.redesign:
        print()
        print(
            table(
                ["arrival (both links)", "design certifies", "radius (lumped, box)", "MC diverged"],
                redesign_rows(scenario, args.redesign, exact, args, say),
            )
        )
    say("done")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
