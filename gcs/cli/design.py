"""``gcs design SCENARIO -o GAINS.json``: synthesise and certify the gain schedule.

Exit status: 0 with a schedule (the whole requested set or, said plainly, the largest
scaled set that could be certified), 3 when nothing could be certified, 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys

from gcs.cli.progress import ProgressLog
from gcs.design.designer import design
from gcs.errors import UsageError
from gcs.model.faultbox import requested_box
from gcs.model.scenario import load_scenario


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario file (TOML)")
    parser.add_argument("-o", "--output", required=True, help="gain schedule file to write (JSON)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    log = ProgressLog(args.quiet)
    log.message(f"designing for {scenario.name} ({args.scenario})")
    report = design(scenario, progress=log.message)
    schedule = report.schedule
    if schedule is None:
        print(
            f"gcs design: {args.scenario}: nothing could be certified, not even the fault "
            f"box scaled to 1/64 without nonlinearities; no gains written",
            file=sys.stderr,
        )
        for a in report.attempts:
            print(
                f"  fault x{a.scale[0]:.3f} sectors x{a.scale[1]:.3f}: failed at {a.stage} "
                f"({a.detail})",
                file=sys.stderr,
            )
        return 3
    try:
        schedule.save(args.output)
    except OSError as exc:
        raise UsageError(f"{args.output}: cannot write: {exc.strerror}") from None
    c = schedule.certified.box
    bounds = schedule.certified
    req = requested_box(scenario)
    whole = c.fault_scale == 1.0 and c.sector_scale == 1.0
    print(
        f"wrote {args.output} ({schedule.timings_s.get('total', 0.0):.1f} s, "
        f"solver {schedule.solver})"
    )
    print(
        "certified: "
        + (
            "the whole requested set"
            if whole
            else "NOT the whole requested set, only this part of it"
        )
    )
    print(
        f"  theta in {_box(c.theta_min, c.theta_max)}, omega in [{c.omega_min:.3f}, "
        f"{c.omega_max:.3f}]  (fault box x{c.fault_scale:.3f})"
    )
    print(
        f"  g(u)/u in [{c.g_sector[0]:.3f}, {c.g_sector[1]:.3f}] of requested "
        f"[{req.g_sector[0]:.3f}, {req.g_sector[1]:.3f}] for |u| <= {bounds.input_bound}; "
        f"f(y)/y in [{c.f_sector[0]:.3f}, {c.f_sector[1]:.3f}] of requested "
        f"[{req.f_sector[0]:.3f}, {req.f_sector[1]:.3f}] for |y| <= {bounds.output_bound_rad} rad"
        f"  (sectors x{c.sector_scale:.3f})"
    )
    g_amp = scenario.faults.actuator_nonlinearity.sector_amplitude(*c.g_sector)
    f_amp = scenario.faults.sensor_nonlinearity.sector_amplitude(*c.f_sector)
    if g_amp is not None and f_amp is not None:
        # the sectors are widened to contain 0, so they hold well beyond the amplitude
        # they were taken at: this is the amplitude the certificate really covers
        print(
            f"  the certified sectors hold for |u| <= {_amplitude(g_amp)} and "
            f"|y| <= {_amplitude(f_amp)} rad"
        )
    else:
        print(
            "  the certified sectors are narrower than the nonlinearities' own: the "
            "certificate covers a weaker nonlinearity than the scenario's"
        )
    print(
        f"  net actuator gain {_box(c.actuator_min, c.actuator_max)}, net camera "
        f"sensor gain [{c.sensor_min:.3f}, {c.sensor_max:.3f}]"
    )
    print(
        f"  every completion of the C/A delay matrix ({bounds.ca_completions} vertices), "
        f"arrival {bounds.ca_arrival} (C/A) and {bounds.sc_arrival} (S/C)"
    )
    loop = schedule.certificate.get("loop", {})
    print(
        f"  loop radius at the box vertices: {loop.get('radius_max', float('nan')):.4f} "
        f"(run gcs verify for the exact test on every completion and the Monte Carlo)"
    )
    return 0


def _amplitude(value: float) -> str:
    return "any" if value == float("inf") else f"{value:.3f}"


def _box(lo: tuple[float, ...], hi: tuple[float, ...]) -> str:
    return " x ".join(f"[{a:.3f}, {b:.3f}]" for a, b in zip(lo, hi, strict=True))
