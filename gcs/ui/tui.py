"""The operator's screen: a pure :func:`render` of snapshots, and a thin :class:`LiveView`.

:func:`render` turns a :class:`gcs.station.snapshot.StationSnapshot` (or a list of them, oldest
first: the newest is shown, the older ones feed the trend lines) into a Rich renderable of a
given size. It reads no clock and no terminal, so tests render recorded snapshots into a
``Console(record=True, width=80, height=24)`` and read the text back.

Two layouts: compact (below 150 columns or 46 lines; made for 80x24) and wide (made for
160x48). Both show the same panels:

- header: scenario, rate, vehicle, supervisor state, log file and dropped log records;
- S/C link and C/A link: delay now (samples and ms), loss with its 95 % interval, reordered
  and duplicate counts, the histogram of delay modes, the measured transition matrix beside
  the designed one (``?`` = unknown in the design), and whether the link lies inside the set
  the gains were certified for, in words;
- controller: law, S/C and C/A delay modes now, the gain the actuator used, estimator health,
  loop timing;
- gimbal: reference, measured camera angle, estimated camera angle, tracking error and RMS,
  applied torques, and a trend of the camera angle (from the older snapshots);
- faults: what the device reports (``failure_flags``) and what the ground station infers;
  with the active controller, each fault estimate with its interval beside the certified
  box, the schedule of the bank flown, and the alarm when an estimate leaves the box;
- supervisor: state, how long, recent events; and a vehicles list when there are several.

Meaning never rests on colour alone: states and verdicts are words (``INSIDE``,
``OUTSIDE``, ``DIVERGED``), colour only repeats them.

:class:`LiveView` is the shell: a thread that refreshes ``rich.live.Live`` at about 10 Hz
from a snapshot provider, and a second thread that reads the keys from a terminal in
cbreak mode (nothing when stdin is not a terminal; the terminal's mode is restored on every
way out): ``q`` quits, and the pointing keys of :mod:`gcs.station.keys` (shown in the
gimbal panel's bottom line) move the camera's reference. It never touches the control loop: the
provider hands it immutable snapshots.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from rich import box
from rich.console import Console, Group, RenderableType
from rich.layout import Layout
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from gcs.station.keys import HELP as KEYS_HELP
from gcs.station.keys import Key, keys_in
from gcs.station.snapshot import (
    FaultSnapshot,
    LinkSnapshot,
    StationSnapshot,
    VehicleSnapshot,
)
from gcs.units import DASH, number

#: Below this width or height the compact layout is used.
WIDE_MIN_WIDTH = 150
WIDE_MIN_HEIGHT = 46
#: Characters of a sparkline, lowest to highest.
SPARK = "▁▂▃▄▅▆▇█"

_STATE_STYLE = {
    "ACTIVE": "bold green",
    "DEGRADED": "bold yellow",
    "LINK_LOST": "bold red",
    "SYNCING": "cyan",
    "WAITING": "dim",
}

SnapshotInput = StationSnapshot | Sequence[StationSnapshot]


# --------------------------------------------------------------------------- formatting


def pct(rate: float | None, digits: int = 1) -> str:
    """A probability as a percentage (``0.305`` -> ``30.5 %``)."""
    return DASH if rate is None else f"{100 * rate:.{digits}f} %"


def deg(rad: float | None) -> str:
    return "" if rad is None or not math.isfinite(rad) else f"{math.degrees(rad):+.1f}°"


def prob(value: float | tuple[float, float] | None) -> str:
    """A probability in 3 characters: ``.28``, ``1.0``, ``0`` as ``.00``; None as ``?``; an
    interval as its middle marked ``~``."""
    if value is None:
        return "  ?"
    if isinstance(value, tuple):
        mid = (value[0] + value[1]) / 2
        return "~" + (f"{mid:.1f}"[1:] if mid < 0.995 else "1.")
    if value >= 0.995:
        return "1.0"
    return f"{value:.2f}"[1:] if value >= 0 else f"{value:.1f}"


def sparkline(values: Sequence[float | None], width: int) -> str:
    """The last ``width`` values as block characters scaled to their own range."""
    finite = [v for v in values if v is not None and math.isfinite(v)][-width:]
    if len(finite) < 2:
        return ""
    lo, hi = min(finite), max(finite)
    span = hi - lo
    if span <= 1e-12:
        return SPARK[len(SPARK) // 2] * len(finite)
    top = len(SPARK) - 1
    return "".join(SPARK[round((v - lo) / span * top)] for v in finite)


def bar(count: int, total: int, width: int) -> str:
    if total <= 0 or width <= 0:
        return ""
    cells = count / total * width
    full = int(cells)
    rest = "▏" if count > 0 and full == 0 else ""
    return "█" * full + rest


def _verdict(link: LinkSnapshot) -> Text:
    if link.inside_certified_set is None:
        return Text("set: not enough packets yet", style="dim")
    if link.inside_certified_set:
        return Text("INSIDE certified set", style="bold green")
    why = "; ".join(link.violations) or "outside"
    return Text(f"OUTSIDE certified set: {why}", style="bold red")


def _designed_loss(link: LinkSnapshot) -> float:
    return 1.0 - link.designed_arrival


def _any_chain(link: LinkSnapshot) -> bool:
    return all(v is None for row in link.designed_matrix for v in row)


def certified_delays(link: LinkSnapshot) -> str:
    """The certified delays in a network engineer's terms: the bound and the chains allowed
    within it (the arrival is the loss line's: a link that loses less is inside)."""
    chains = "in any pattern" if _any_chain(link) else "as the matrix below"
    return f"certified 0..{link.tau_max} smp ({link.tau_max * link.dt_ms:.0f} ms) {chains}"


# --------------------------------------------------------------------------- panels


def _link_title(link: LinkSnapshot) -> str:
    return (
        "S/C link (sensor → GCS)"
        if link.name == "sc"
        else "C/A link (GCS → actuator)"
        if link.name == "ca"
        else f"{link.name} link"
    )


def _delay_now(link: LinkSnapshot) -> str:
    if link.delay_now_samples is None:
        return f"now {DASH}"
    return f"now {link.delay_now_samples} smp = {number(link.delay_now_ms, '.0f', 'ms')}"


def _matrix_rows(link: LinkSnapshot, counts: bool) -> list[str]:
    rows = []
    n = len(link.designed_matrix)
    for i in range(n):
        measured = link.transition_matrix[i] if i < len(link.transition_matrix) else ()
        total = sum(link.transition_counts[i]) if i < len(link.transition_counts) else 0
        meas = " ".join(prob(v) if total else "  ·" for v in measured) or DASH
        design = " ".join(prob(v) for v in link.designed_matrix[i])
        n_text = f" ({total:4d})" if counts else ""
        rows.append(f"{i}│{meas}{n_text} │ {design}")
    return rows


def link_panel(link: LinkSnapshot, wide: bool) -> Panel:
    """One direction of the network (see the module docstring for what is shown)."""
    lines: list[Text | str] = []
    hist = link.delay_histogram
    total = sum(hist)
    labels = [str(d) for d in range(len(hist) - 1)] + [f">{link.tau_max}"]
    if wide:
        lines.append(f"delay now  {_delay_now(link)[4:]}   {certified_delays(link)}")
        ci = link.loss_ci
        ci_text = DASH if ci is None else f"{100 * ci[0]:.1f}–{100 * ci[1]:.1f} %"
        lines.append(
            f"loss       {pct(link.loss_rate)}  95% CI {ci_text}  "
            f"window {pct(link.window_loss_rate)} of {link.window_samples}"
        )
        lines.append(
            f"           allowed {pct(_designed_loss(link))} + margin {pct(link.loss_margin)} "
            f"(certified arrival {pct(link.designed_arrival, 0)}..100 %)"
        )
        lines.append(
            f"packets    recv {link.received}  expected {link.expected}  "
            f"lost {link.lost}  reord {link.reordered}  dup {link.duplicates}"
            + (f"  unobserved {link.unobserved}" if link.name == "ca" else f"  stale {link.stale}")
        )
        lines.append("delay histogram (samples, ms, packets):")
        for label, count in zip(labels, hist, strict=False):
            ms = "" if label.startswith(">") else f"{int(label) * link.dt_ms:3.0f} ms"
            share = pct(count / total, 0) if total else DASH
            lines.append(
                f" {label:>3} {ms:>6} {bar(count, max(hist) or 1, 30):<30} {count:6d} {share:>5}"
            )
        lines.append("transitions  measured (row count)   │ certified (? any)")
        lines.extend(_matrix_rows(link, counts=True))
    else:
        lines.append(f"{_delay_now(link)}  reord {link.reordered} dup {link.duplicates}")
        ci = link.loss_ci
        ci_text = "" if ci is None else f" CI {100 * ci[0]:.0f}–{100 * ci[1]:.0f} %"
        lines.append(f"loss {pct(link.loss_rate)}{ci_text} allowed {pct(_designed_loss(link), 0)}")
        lines.append("hist " + " ".join(f"{lab}:{c}" for lab, c in zip(labels, hist, strict=False)))
        lines.append(" P measured      │ " + ("any chain" if _any_chain(link) else "P certified"))
        lines.extend(_matrix_rows(link, counts=False))
    verdict = _verdict(link)
    if wide:
        lines.append(verdict)
    border = (
        "green"
        if link.inside_certified_set
        else "red"
        if link.inside_certified_set is False
        else "white"
    )
    # compact: the verdict is the panel's bottom line (its reasons are in the events)
    short = (
        "certified set: not known yet"
        if link.inside_certified_set is None
        else "INSIDE certified set"
        if link.inside_certified_set
        else "OUTSIDE certified set"
    )
    subtitle = None if wide else Text(short, style=verdict.style)
    return Panel(
        Group(*lines),
        title=_link_title(link),
        title_align="left",
        subtitle=subtitle,
        subtitle_align="left",
        border_style=border,
        box=box.ROUNDED,
        padding=(0, 0 if not wide else 1),
    )


def controller_panel(v: VehicleSnapshot, wide: bool) -> Panel:
    c = v.controller
    g = v.gimbal
    t = v.timing
    health = Text("OK", style="green") if c.estimate_finite else Text("DIVERGED", style="bold red")
    age = DASH if g.applied_age is None else str(g.applied_age)
    mode = g.apply_mode or DASH
    gain = DASH if c.gain_in_use is None else f"K{c.gain_in_use}"
    rows: list[Text | str] = [
        f"law {c.kind}  S/C mode {number(v.sc.delay_now_samples, 'd')}  C/A age {age} ({mode})",
        f"gain in use {gain}  rows " + (" ".join(f"K{m}" for m in c.gain_modes) or DASH),
        Text.assemble(
            "estimator ",
            health,
            f"  fused @{number(c.fused_stamp, 'd')} S/C age {number(c.sc_age, 'd')}",
        ),
        f"loop {number(t.processing_ms_median, '.2f', 'ms')} med "
        f"p99 {number(t.processing_ms_p99, '.1f', 'ms')} skip {t.skipped_ticks}",
    ]
    if not wide:
        rows.append(f"sent {c.commands_sent} cmds  rtt {number(v.timesync.rtt_ms, '.1f', 'ms')}")
    if wide:
        rows.insert(2, f"commands sent {c.commands_sent}  last stamp {number(c.last_stamp, 'd')}")
        for a, u in enumerate(c.u_by_age):
            rows.append(
                f"  age {a}: u = "
                + ", ".join(f"{x:+.3f}" for x in u)
                + " N m"
                + (f"  (K{c.gain_modes[a]})" if a < len(c.gain_modes) else "")
            )
        rows.append(f"innovation {number(c.innovation_rad, '+.4f', 'rad')}")
    return Panel(
        Group(*rows),
        title="controller",
        title_align="left",
        box=box.ROUNDED,
        padding=(0, 0 if not wide else 1),
    )


def _camera_estimate(v: VehicleSnapshot) -> float | None:
    est = v.controller.estimate
    return est[2] if len(est) > 2 else None


def _pointing_rows(v: VehicleSnapshot, wide: bool) -> list[Text | str]:
    """The operator's target and the last pointing decision (refused, clamped: why)."""
    p = v.pointing
    if p is None:
        return []
    rows: list[Text | str] = []
    if wide:
        target = (
            "script"
            if p.target_rad is None
            else f"{p.target_rad:+.3f} rad {deg(p.target_rad)}"
            + (f" moving {p.rate_rad_s:+.3f} rad/s" if p.rate_rad_s else "")
        )
        rows.append(f"target {target}  range ±{p.range_rad:.3f} rad {deg(p.range_rad)[1:]}")
    if p.last is not None:
        style = "bold red" if p.last.startswith("refused") else (
            "yellow" if p.last.startswith("clamped") else ""
        )  # fmt: skip
        rows.append(
            Text(f"{p.last_source}: {p.last}", style=style, no_wrap=True, overflow="ellipsis")
        )
    return rows


def gimbal_panel(
    v: VehicleSnapshot, history: Sequence[VehicleSnapshot], wide: bool, width: int
) -> Panel:
    g = v.gimbal
    est = _camera_estimate(v)
    pointing = _pointing_rows(v, wide)
    rows: list[Text | str] = [
        f"reference {number(g.reference_rad, '+.3f', 'rad')} {deg(g.reference_rad)}",
        f"measured  {number(g.output_rad, '+.3f', 'rad')} {deg(g.output_rad)}",
        f"estimate  {number(est, '+.3f', 'rad')} {deg(est)}",
        f"error {number(g.tracking_error_rad, '+.3f', 'rad')} "
        f"RMS {number(g.rms_error_rad, '.3f', 'rad')}",
    ]
    if wide:
        u = g.applied_u
        rows.append(
            "applied u " + (DASH if u is None else ", ".join(f"{x:+.3f}" for x in u) + " N m")
        )
        rows.append(
            f"  at sample {number(g.applied_sample, 'd')}, age {number(g.applied_age, 'd')}"
            f" ({g.apply_mode or DASH})"
        )
        rows.append(f"measured at sample {number(g.output_stamp, 'd')}")
        m = g.measured
        if m is not None and len(m) == 4:
            rows.append(f"sensors angle1 {m[0]:+.3f} rad  rate1 {m[1]:+.3f} rad/s")
            rows.append(f"        angle2 {m[2]:+.3f} rad  rate2 {m[3]:+.3f} rad/s")
        rows += pointing
    elif len(pointing) == 1:  # the last decision, where the trend was
        rows += pointing
    else:
        rows.append(
            _trend_line("trend", [h.gimbal.output_rad for h in history], max(6, width - 25))
        )
    source = "" if v.pointing is None else f" ← {v.pointing.source}"
    return Panel(
        Group(*rows),
        title=("gimbal (camera channel)" if wide else "gimbal") + source,
        title_align="left",
        subtitle=Text(KEYS_HELP, style="dim"),
        subtitle_align="left",
        box=box.ROUNDED,
        padding=(0, 0 if not wide else 1),
    )


def _trend_line(label: str, values: Sequence[float | None], width: int, unit: str = "rad") -> Text:
    finite = [x for x in values if x is not None and math.isfinite(x)][-width:]
    spark = sparkline(finite, width)
    if not spark:
        return Text(f"{label} {DASH}", no_wrap=True)
    return Text(
        f"{label} {spark} {min(finite):+.2f}..{max(finite):+.2f} {unit}",
        no_wrap=True,
        overflow="ellipsis",
    )


def trend_panel(history: Sequence[VehicleSnapshot], width: int) -> Panel:
    """Wide layout: trends of the camera angle, the reference and the tracking error."""
    spark_w = max(8, width - 36)
    rows = [
        _trend_line("measured  ", [h.gimbal.output_rad for h in history], spark_w),
        _trend_line("reference ", [h.gimbal.reference_rad for h in history], spark_w),
        _trend_line("error     ", [h.gimbal.tracking_error_rad for h in history], spark_w),
    ]
    return Panel(
        Group(*rows),
        title=f"trend (last {len(history)} screens, each scaled to its own range)",
        title_align="left",
        box=box.ROUNDED,
        padding=(0, 1),
    )


def _flag_words(reported: Sequence[str], short: bool) -> str:
    if not short:
        return ", ".join(reported)
    return (
        " ".join(r.removesuffix("_ERROR") for r in reported)
        + " error"
        + ("s" if len(reported) > 1 else "")
    )


def _range(lo: float, hi: float) -> str:
    return f"{lo:g}–{hi:g}"


def faults_panel(v: VehicleSnapshot, wide: bool) -> Panel:
    f = v.faults
    if f.failure_flags is None:
        reported = DASH
    elif f.reported:
        reported = _flag_words(f.reported, short=not wide)
    else:
        reported = "no faults"
    flags = "" if f.failure_flags is None else f" (0x{f.failure_flags:02x})"
    inferred = [f"FAULT {a}" for a in f.alarms]
    if not v.controller.estimate_finite:
        inferred.append("estimate DIVERGED")
    if v.gimbal.apply_mode == "safe":
        inferred.append("actuator SAFE (no usable command)")
    elif v.gimbal.apply_mode == "hold":
        inferred.append("actuator holding (command late/lost)")
    residual = _residual(v)
    if residual is not None and f.estimate is None:
        inferred.append(f"meas−est {residual * 1e3:+.1f} mrad")
    outside = [link.name.upper() for link in (v.sc, v.ca) if link.inside_certified_set is False]
    if outside:
        inferred.append(f"{'/'.join(outside)} outside certified set")
    theta = "×".join(_range(lo, hi) for lo, hi in f.theta_range)
    omega = _range(*f.omega_range)
    gcs_line = "GCS: " + ("; ".join(inferred) if inferred else "nothing abnormal")
    rows: list[Text | str] = [
        Text(f"device: {reported}{flags}", no_wrap=True, overflow="ellipsis"),
        Text(gcs_line, style="bold" if f.alarms else "", overflow="fold"),
    ]
    if f.bank_size:
        rows += _estimate_rows(f, wide)
    else:
        rows += [
            Text(f"certified for θ {theta}", no_wrap=True, overflow="ellipsis"),
            Text(f"  ω {omega}, {f.sensor_set} sensors", no_wrap=True, overflow="ellipsis"),
        ]
    if wide and not f.bank_size:
        rows.append("")
        rows.append("θ: motor effectiveness (per motor)")
        rows.append("ω: camera-sensor effectiveness")
        rows.append("the gains hold for every θ, ω in the box")
    return Panel(
        Group(*rows),
        title="faults",
        title_align="left",
        box=box.ROUNDED,
        padding=(0, 0 if not wide else 1),
    )


def _pm(value: float, std: float, digits: int = 2) -> str:
    """``0.60±0.02``: the estimate and its two-sigma half-width."""
    return f"{value:.{digits}f}±{2 * std:.{digits}f}"


def _estimate_rows(f: FaultSnapshot, wide: bool) -> list[Text | str]:
    """The active controller's estimate beside the certified box, and the schedule flown."""
    e = f.estimate
    sched = f.schedule
    where = "" if sched is None else f" K{sched.index}/{f.bank_size}"
    certified = (
        f"cert ω {_range(*f.omega_range)} θ "
        + "×".join(_range(lo, hi) for lo, hi in f.theta_range)
        + where
    )
    if e is None:
        return [Text("est: waiting for measurements", no_wrap=True), Text(certified, no_wrap=True)]
    omega = _pm(e.omega, e.omega_std) if e.omega_estimated else "(one sensor)"
    thetas = " ".join(_pm(t, s) for t, s in zip(e.theta, e.theta_std, strict=True))
    if not wide:
        return [
            Text(f"est ω {omega} θ {thetas}", no_wrap=True, overflow="ellipsis"),
            Text(certified, no_wrap=True, overflow="ellipsis"),
        ]
    rows: list[Text | str] = [
        Text("estimate ±2σ        certified", no_wrap=True),
        Text(f"ω  {omega:<16} {_range(*f.omega_range)}", no_wrap=True),
    ]
    for i, ((t, s), (lo, hi)) in enumerate(
        zip(zip(e.theta, e.theta_std, strict=True), f.theta_range, strict=True)
    ):
        rows.append(Text(f"θ{i + 1} {_pm(t, s):<16} {_range(lo, hi)}", no_wrap=True))
    if e.gyro_bias_rad_s:
        bias = " ".join(f"{b * 1e3:+.1f}" for b in e.gyro_bias_rad_s)
        rows.append(Text(f"gyro bias {bias} mrad/s", no_wrap=True))
    known = "identified" if e.identified else "not identified yet (the loop must move)"
    rows.append(Text(f"{known}; {e.changes} changes found", no_wrap=True, overflow="ellipsis"))
    if sched is not None:
        rows.append(
            Text(
                f"schedule {sched.index} of {f.bank_size}: {sched.box.label()}",
                no_wrap=True,
                overflow="ellipsis",
            )
        )
        rows.append(Text(f"  {sched.reason}", no_wrap=True, overflow="ellipsis"))
    return rows


def _residual(v: VehicleSnapshot) -> float | None:
    """Measured minus estimated camera angle (a rough health sign: they differ by up to a
    few samples of motion)."""
    est = _camera_estimate(v)
    meas = v.gimbal.output_rad
    if est is None or meas is None or not (math.isfinite(est) and math.isfinite(meas)):
        return None
    return meas - est


def supervisor_panel(
    v: VehicleSnapshot, now_s: float, lines: int, messages: Sequence[str] = ()
) -> Panel:
    s = v.supervisor
    state = Text(s.state, style=_STATE_STYLE.get(s.state, ""))
    rows: list[Text | str] = [
        Text.assemble("state ", state, f" for {max(0.0, now_s - s.since_s):.1f} s")
    ]
    # process-wide notices first (newest), then as many events as fit
    notes = list(messages)[-max(0, min(2, lines - 2)) :] if lines > 2 else []
    rows += [Text(f"notice: {m}", no_wrap=True, overflow="ellipsis") for m in notes]
    room = lines - 1 - len(notes)
    for e in list(s.recent_events)[-room:] if room > 0 else []:
        ago = max(0.0, now_s - e.at_s)
        label = e.kind if e.kind != "transition" else f"→{e.state}"
        rows.append(
            Text(f"{ago:5.1f} s ago {label}: {e.reason}", no_wrap=True, overflow="ellipsis")
        )
    return Panel(
        Group(*rows), title="supervisor", title_align="left", box=box.ROUNDED, padding=(0, 0)
    )


def timing_panel(v: VehicleSnapshot) -> Panel:
    t = v.timing
    ts = v.timesync
    rows = [
        f"tick sample {number(t.tick_sample, 'd')}  skipped {t.skipped_ticks}",
        f"processing last {number(t.processing_ms_last, '.2f', 'ms')}",
        f"  median {number(t.processing_ms_median, '.2f', 'ms')}  "
        f"p99 {number(t.processing_ms_p99, '.2f', 'ms')}",
        f"tick lateness {number(t.lateness_ms_last, '.2f', 'ms')}",
        f"clock {'synced' if ts.synced else 'NOT synced'}  rtt {number(ts.rtt_ms, '.2f', 'ms')}"
        f" (min {number(ts.min_rtt_ms, '.2f', 'ms')})",
        f"TIMESYNC accepted {ts.accepted} rejected {ts.rejected}",
        f"heartbeat {number(v.heartbeat_age_s, '.1f', 's')} ago  from {v.address or DASH}",
    ]
    if v.codec is not None:
        rows.append(rejected_line(v))
    return Panel(
        Group(*rows),
        title="loop timing and clock",
        title_align="left",
        box=box.ROUNDED,
        padding=(0, 1),
    )


def rejected_line(v: VehicleSnapshot) -> str:
    """What signing refused: ``rejected 12 (unsigned 10, bad sig 1, replay 1)`` (duplicates
    made by the link count as replays), or ``signing off``."""
    c = v.codec
    if c is None or not c.signing:
        return "signing off"
    return (
        f"rejected {c.rejected} (unsigned {c.unsigned}, bad sig {c.bad_signature}, "
        f"replay {c.replayed})"
    )


def vehicles_table(snapshot: StationSnapshot, selected: int) -> Table:
    table = Table(box=box.SIMPLE_HEAD, padding=(0, 1), pad_edge=False)
    for col in ("", "vehicle", "state", "S/C loss", "C/A loss", "RMS error", "in set S/C,C/A"):
        table.add_column(col, no_wrap=True)
    for i, v in enumerate(snapshot.vehicles):
        inside = ",".join(
            "?" if x is None else ("in" if x else "OUT")
            for x in (v.sc.inside_certified_set, v.ca.inside_certified_set)
        )
        table.add_row(
            ">" if i == selected else "",
            v.name,
            Text(v.supervisor.state, style=_STATE_STYLE.get(v.supervisor.state, "")),
            pct(v.sc.loss_rate),
            pct(v.ca.loss_rate),
            number(v.gimbal.rms_error_rad, ".3f", "rad"),
            inside,
        )
    return table


def header(snapshot: StationSnapshot, v: VehicleSnapshot | None, wide: bool = False) -> Text:
    """One line: key hint, vehicle and state first (they must survive truncation), then
    scenario, sample, log."""
    parts: list[Text | str] = [Text("q", style="bold"), " quits"]
    if v is not None:
        sys_id = f" sys {number(v.system_id, 'd')}" if wide else ""
        parts += [
            f" │ {v.name}{sys_id} ",
            Text(v.supervisor.state, style=_STATE_STYLE.get(v.supervisor.state, "")),
        ]
        if len(snapshot.vehicles) > 1:
            parts.append(
                " │ "
                + " ".join(
                    f"{o.name}:{o.supervisor.state}" for o in snapshot.vehicles if o is not v
                )
            )
    parts.append(f" │ {snapshot.scenario} {snapshot.rate_hz:.0f} Hz")
    if v is not None:
        parts.append(f" │ sample {number(v.vehicle_sample, 'd')}")
    parts.append(
        f" │ log {os.path.basename(snapshot.log_path)} ({snapshot.log_dropped} dropped)"
        if snapshot.log_path
        else " │ no log"
    )
    return Text.assemble(*parts, no_wrap=True, overflow="ellipsis")


# --------------------------------------------------------------------------- render


def _history(snapshots: SnapshotInput) -> list[StationSnapshot]:
    if isinstance(snapshots, StationSnapshot):
        return [snapshots]
    out = list(snapshots)
    if not out:
        raise ValueError("render: no snapshot")
    return out


def render(
    snapshots: SnapshotInput, width: int | None = None, height: int | None = None, selected: int = 0
) -> RenderableType:
    """The whole screen for the newest snapshot, sized ``width`` x ``height``.

    Parameters
    ----------
    snapshots
        One snapshot, or a list (oldest first) whose older entries feed the trend line.
    width, height
        Size of the screen in characters; below 150x46 the compact layout is used. None:
        the size the console offers when the result is printed (its width, its height).
    selected
        Index of the vehicle shown in detail (the others are listed).
    """
    history = _history(snapshots)
    last = history[-1]
    if last.log_dropped and not any("log" in m for m in last.messages):
        # the header may be cut at 80 columns: say it where it cannot be missed
        history = [
            *history[:-1],
            replace(
                last, messages=(*last.messages, f"log writer dropped {last.log_dropped} records")
            ),
        ]
    refused = tuple(
        f"{v.name} rejected {c.rejected}: unsigned {c.unsigned}, bad sig "
        f"{c.bad_signature}, replay {c.replayed}"
        for v in last.vehicles
        if (c := v.codec) is not None and c.signing and c.rejected
    )
    if refused:
        # frames refused by signing: an attack, a wrong key, or link duplicates (the total
        # comes first: a compact screen cuts the line)
        last = history[-1]
        history = [*history[:-1], replace(last, messages=(*last.messages, *refused))]
    if width is None or height is None:
        return _Deferred(history, width, height, selected)
    from gcs.ui.fleet import FLEET_MIN, fleet_screen  # (it draws its detail with render)

    if len(history[-1].vehicles) >= FLEET_MIN:
        return fleet_screen(history, width, height, selected)
    return _screen(history, width, height, selected)


class _Deferred:
    """:func:`render` without a size: laid out for the console it is printed on."""

    def __init__(
        self, history: list[StationSnapshot], width: int | None, height: int | None, selected: int
    ) -> None:
        self.history = history
        self.width = width
        self.height = height
        self.selected = selected

    def __rich_console__(self, console: Console, options: Any) -> Any:
        width = self.width or options.max_width
        height = self.height or options.height or console.height
        yield render(self.history, width, height, self.selected)


def _screen(
    history: list[StationSnapshot], width: int, height: int, selected: int
) -> RenderableType:
    snap = history[-1]
    wide = width >= WIDE_MIN_WIDTH and height >= WIDE_MIN_HEIGHT
    root = Layout(name="root", size=height)
    if not snap.vehicles:
        root.split_column(
            Layout(header(snap, None), name="header", size=1),
            Layout(
                Panel(
                    "waiting for a vehicle (no telemetry yet)"
                    + "".join(f"\n{m}" for m in snap.messages)
                ),
                name="body",
            ),
        )
        return _sized(root, width, height)
    index = min(max(selected, 0), len(snap.vehicles) - 1)
    v = snap.vehicles[index]
    name = v.name
    vhist = [vv for s in history for vv in s.vehicles if vv.name == name]
    several = len(snap.vehicles) > 1
    if wide:
        links_h = 10 + len(v.sc.delay_histogram) + len(v.sc.designed_matrix)
        middle_h = 13
        trend_h = 5
        root.split_column(
            Layout(header(snap, v, wide=True), name="header", size=1),
            Layout(name="links", size=links_h),
            Layout(name="middle", size=middle_h),
            Layout(trend_panel(vhist, width), name="trend", size=trend_h),
            Layout(name="bottom"),
        )
        root["links"].split_row(
            Layout(link_panel(v.sc, True), name="sc"), Layout(link_panel(v.ca, True), name="ca")
        )
        root["middle"].split_row(
            Layout(gimbal_panel(v, vhist, True, width // 3), name="gimbal"),
            Layout(controller_panel(v, True), name="controller"),
            Layout(faults_panel(v, True), name="faults"),
        )
        bottom_h = height - 1 - links_h - middle_h - trend_h
        sup = Layout(
            supervisor_panel(v, snap.now_s, bottom_h - 2, snap.messages),
            name="supervisor",
            ratio=1 if several else 2,
        )
        right: RenderableType = (
            Panel(vehicles_table(snap, index), title="vehicles", title_align="left")
            if several
            else timing_panel(v)
        )
        root["bottom"].split_row(sup, Layout(right, name="vehicles" if several else "timing"))
    else:
        links_h = 6 + len(v.sc.designed_matrix)
        root.split_column(
            Layout(header(snap, v), name="header", size=1),
            Layout(name="links", size=links_h),
            Layout(name="middle", size=7),
            Layout(name="bottom"),
        )
        root["links"].split_row(
            Layout(link_panel(v.sc, False), name="sc"), Layout(link_panel(v.ca, False), name="ca")
        )
        half = width // 2
        root["middle"].split_row(
            Layout(gimbal_panel(v, vhist, False, half - 2), name="gimbal"),
            Layout(controller_panel(v, False), name="controller"),
        )
        bottom_h = max(3, height - 1 - links_h - 7)
        root["bottom"].split_row(
            Layout(faults_panel(v, False), name="faults"),
            Layout(supervisor_panel(v, snap.now_s, bottom_h - 2, snap.messages), name="supervisor"),
        )
    return _sized(root, width, height)


class _Sized:
    """A renderable that always renders at its own width and height (rich's Layout fills
    whatever height the console offers otherwise)."""

    def __init__(self, inner: RenderableType, width: int, height: int) -> None:
        self.inner = inner
        self.width = width
        self.height = height

    def __rich_console__(self, console: Console, options: Any) -> Any:
        yield from console.render(self.inner, options.update(width=self.width, height=self.height))


def _sized(root: Layout, width: int, height: int) -> RenderableType:
    return _Sized(root, width, height)


# --------------------------------------------------------------------------- live shell

Provider = Callable[[], StationSnapshot | None]


class LiveView:
    """Refresh the screen at ``rate_hz`` from ``provider`` and watch for the key ``q``.

    ``provider`` must be cheap and thread-safe (return the newest snapshot the loop
    offered, or None). ``on_quit`` is called once, from the key thread, when ``q`` is
    pressed; the caller stops its loop (``loop.call_soon_threadsafe(stop.set)``).
    ``on_key`` is called from the key thread with each pointing key
    (:class:`gcs.station.keys.Key`); the caller hands it to its loop the same way.

    Rendering a frame is 4-8 ms of pure Python. With the interpreter's default 5 ms thread
    switch interval the display thread could then hold the GIL for up to 5 ms while a tick
    is due; that made the 100 Hz loop skip about 6 ticks a second in the demo (86-100
    skipped in 15 s against 9-13 headless). While it runs, the view lowers the switch
    interval to ``switch_interval_s`` (0.5 ms: 6-15 skipped, as headless) and restores it
    when it stops.
    """

    def __init__(
        self,
        provider: Provider,
        *,
        on_quit: Callable[[], None] | None = None,
        on_key: Callable[[Key], None] | None = None,
        rate_hz: float = 10.0,
        history: int = 120,
        console: Console | None = None,
        screen: bool = True,
        switch_interval_s: float | None = 0.0005,
        keep_last: bool = True,
    ) -> None:
        self.provider = provider
        self.on_quit = on_quit
        self.on_key = on_key
        self.period_s = 1.0 / rate_hz
        self.console = console or Console()
        self.screen = screen
        self.keep_last = keep_last
        self.quit_requested = threading.Event()
        self.error: BaseException | None = None
        self.frames = 0
        self._history: deque[StationSnapshot] = deque(maxlen=history)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._switch_interval_s = switch_interval_s
        self._saved_switch_s: float | None = None

    def start(self) -> None:
        if self._switch_interval_s is not None:
            self._saved_switch_s = sys.getswitchinterval()
            sys.setswitchinterval(min(self._saved_switch_s, self._switch_interval_s))
        self._threads = [threading.Thread(target=self._draw, name="gcs-tui", daemon=True)]
        if _stdin_is_tty():
            self._threads.append(threading.Thread(target=self._keys, name="gcs-keys", daemon=True))
        for t in self._threads:
            t.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout_s)
        if self._saved_switch_s is not None:
            sys.setswitchinterval(self._saved_switch_s)
            self._saved_switch_s = None

    def __enter__(self) -> LiveView:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _frame(self) -> RenderableType | None:
        snap = self.provider()
        if snap is not None and (not self._history or self._history[-1] is not snap):
            self._history.append(snap)
        if not self._history:
            return None
        size = self.console.size
        # one line less than the terminal in a scrolling (non-screen) display, so the
        # frame never scrolls the terminal
        height = size.height if self.screen else max(1, size.height - 1)
        return render(list(self._history), size.width, height)

    def _draw(self) -> None:
        try:
            from rich.live import Live

            with Live(
                console=self.console,
                auto_refresh=False,
                screen=self.screen,
                transient=False,
                redirect_stdout=False,
                redirect_stderr=False,
            ) as live:
                while not self._stop.is_set():
                    frame = self._frame()
                    if frame is not None:
                        live.update(frame, refresh=True)
                        self.frames += 1
                    self._stop.wait(self.period_s)
            if self.screen and self.keep_last and self._history:
                # the alternate screen is gone: leave the final state in the terminal
                size = self.console.size
                self.console.print(render(list(self._history), size.width, max(1, size.height - 1)))
        except BaseException as exc:  # the screen must never take the loop down
            self.error = exc

    def _keys(self) -> None:
        import select
        import termios
        import tty

        fd = sys.stdin.fileno()
        try:
            saved = termios.tcgetattr(fd)
        except termios.error:
            return
        try:
            tty.setcbreak(fd)
            while not self._stop.is_set():
                ready, _, _ = select.select([fd], [], [], 0.1)
                if not ready:
                    continue
                data = os.read(fd, 16)  # an arrow is three bytes at once
                if not data:
                    return
                if (b"q" in data or b"Q" in data) and not self.quit_requested.is_set():
                    self.quit_requested.set()
                    if self.on_quit is not None:
                        self.on_quit()
                if self.on_key is not None:
                    for key in keys_in(data):
                        self.on_key(key)
        except BaseException as exc:
            self.error = exc
        finally:
            with contextlib.suppress(termios.error):
                termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def _stdin_is_tty() -> bool:
    try:
        return sys.stdin is not None and sys.stdin.isatty()
    except (ValueError, OSError):
        return False
