"""What a design came to, in words: the set a schedule certifies against the set the
scenario asks for, or, when nothing could be certified, what each attempt failed at."""

from __future__ import annotations

from gcs.control.gains import GainSchedule
from gcs.design.designer import MIN_SCALE, DesignReport
from gcs.model.faultbox import requested_box
from gcs.model.linkset import LinkSet
from gcs.model.scenario import Scenario

#: What is said when no attempt passed.
NOTHING_CERTIFIED = (
    f"nothing could be certified, not even the fault box scaled to 1/{round(1 / MIN_SCALE)} "
    "without nonlinearities"
)


def attempt_lines(report: DesignReport) -> list[str]:
    """One line per attempt of the design: its scales and the stage it failed at."""
    return [
        f"fault x{a.scale[0]:.3f} sectors x{a.scale[1]:.3f}: failed at {a.stage} ({a.detail})"
        for a in report.attempts
        if not a.passed
    ]


def failure_reason(report: DesignReport) -> str:
    """Why the design certifies no schedule, in one line (the last attempt's failure)."""
    failed = attempt_lines(report)
    detail = f" ({failed[-1]})" if failed else ""
    return f"the design certifies no gain schedule{detail}"


def _box(lo: tuple[float, ...], hi: tuple[float, ...]) -> str:
    return " x ".join(f"[{a:.3f}, {b:.3f}]" for a, b in zip(lo, hi, strict=True))


def _amplitude(value: float) -> str:
    return "any" if value == float("inf") else f"{value:.3f}"


def certified_lines(schedule: GainSchedule, scenario: Scenario) -> list[str]:
    """What ``schedule`` certifies, against what ``scenario`` asks for: the fault box, the
    nonlinearities' sectors and the amplitudes they hold for, the net gains, the links."""
    bounds = schedule.certified
    c = bounds.box
    req = requested_box(scenario)
    links = bounds.link_sets(scenario)
    asked = (
        LinkSet.requested(scenario.sc, scenario.design.links),
        LinkSet.requested(scenario.ca, scenario.design.links),
    )
    whole = c == req and links == asked
    part = (
        "the whole requested set" if whole else "NOT the whole requested set, only this part of it"
    )
    lines = [
        f"certified: {part}",
        f"  theta in {_box(c.theta_min, c.theta_max)}, omega in [{c.omega_min:.3f}, "
        f"{c.omega_max:.3f}]  (fault box x{c.fault_scale:.3f})",
        f"  g(u)/u in [{c.g_sector[0]:.3f}, {c.g_sector[1]:.3f}] of requested "
        f"[{req.g_sector[0]:.3f}, {req.g_sector[1]:.3f}] for |u| <= {bounds.input_bound}; "
        f"f(y)/y in [{c.f_sector[0]:.3f}, {c.f_sector[1]:.3f}] of requested "
        f"[{req.f_sector[0]:.3f}, {req.f_sector[1]:.3f}] for |y| <= {bounds.output_bound_rad} rad"
        f"  (sectors x{c.sector_scale:.3f})",
    ]
    g_amp = scenario.faults.actuator_nonlinearity.sector_amplitude(*c.g_sector)
    f_amp = scenario.faults.sensor_nonlinearity.sector_amplitude(*c.f_sector)
    if g_amp is not None and f_amp is not None:
        # the sectors are widened to contain 0, so they hold well beyond the amplitude
        # they were taken at: this is the amplitude the certificate really covers
        lines.append(
            f"  the certified sectors hold for |u| <= {_amplitude(g_amp)} and "
            f"|y| <= {_amplitude(f_amp)} rad"
        )
    else:
        lines.append(
            "  the certified sectors are narrower than the nonlinearities' own: the "
            "certificate covers a weaker nonlinearity than the scenario's"
        )
    loop = schedule.certificate.get("loop", {})
    lines += [
        f"  net actuator gain {_box(c.actuator_min, c.actuator_max)}, net camera "
        f"sensor gain [{c.sensor_min:.3f}, {c.sensor_max:.3f}]",
    ]
    for name, got, want in zip(("S/C", "C/A"), links, asked, strict=True):
        note = "" if got == want else f" (requested: {want.describe()})"
        lines.append(f"  {name}: {got.describe()}{note}")
    lines.append(
        f"  loop radius at the box vertices: {loop.get('radius_max', float('nan')):.4f} "
        "on the scenario's centre chain"
    )
    patterns = loop.get("patterns")
    if patterns:
        lines.append(
            f"  loop radius on {len(patterns['links'])} delay patterns without loss (cycles "
            f"through every delay, held at the bound): {patterns['radius_max']:.4f}"
        )
        lines += [f"  fault box narrowed to hold them: {line}" for line in patterns["narrowed"]]
    lines.append(
        "  (run gcs verify for the exact test at every vertex of the links and the Monte Carlo)"
    )
    return lines
