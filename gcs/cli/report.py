"""``gcs report RUN.mcap -o DIR``: figures and a summary of a run, from its MCAP log.

``gcs report RUN.mcap -o DIR [--compare OTHER.mcap ...] [--window-s S]``

Reads the ground station's log (JSON messages, see :mod:`gcs.station.records`; an unfinished log is
read to its last whole chunk) and, when they lie beside it as ``gcs demo`` writes them,
``RUN.vehicle.mcap`` (the simulation's true state) and ``RUN.link.mcap``. Writes PNG figures
in the spirit of the paper's Figures 3-9 and ``summary.md`` with the numbers:

==================  ======================================================================
file                what it shows
==================  ======================================================================
``network.png``     per link, the delay of every packet (samples) over time and the
                    packets lost, with the loss rate over a sliding window (Figs. 3, 4)
``delay_modes.png`` the delay-mode (Markov chain) evolution of each link over a window of
                    the run, S/C delay and C/A command age (Fig. 5)
``tracking.png``    reference, measured camera angle (faults included), estimated and (with
                    the vehicle log) true camera angle, and the tracking error (Figs. 6-8)
``states.png``      the four plant states: estimate, and truth from the vehicle log (Fig. 9)
``supervisor.png``  the supervisor's state over time
``compare.png``     with ``--compare``: the tracking of each run on one plot (e.g. ours
                    against ``--controller conventional``, with and without faults)
==================  ======================================================================

With several vehicles in one log the figures of vehicle ``vN`` (N > 1) are prefixed ``vN-``.
Times are the vehicle's clock (sample x dt) in seconds. Needs matplotlib
(``pip install 'gimbal-ftc[report]'``).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import statistics
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs.errors import UsageError
from gcs.log.reader import LogContents, read_log

STATES = ("WAITING", "SYNCING", "ACTIVE", "DEGRADED", "LINK_LOST")
STATE_NAMES = ("angle 1 (rad)", "rate 1 (rad/s)", "angle 2 = camera (rad)", "rate 2 (rad/s)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="ground-station MCAP log (gcs run --log / gcs demo --log)")
    parser.add_argument(
        "-o", "--output", required=True, help="directory for figures and summary.md (created)"
    )
    parser.add_argument(
        "--compare",
        action="append",
        default=[],
        metavar="OTHER.mcap",
        help="another run's log to overlay in compare.png (repeatable)",
    )
    parser.add_argument(
        "--window-s",
        type=float,
        default=2.0,
        help="seconds of the run shown in delay_modes.png (default 2)",
    )
    parser.add_argument("--dpi", type=int, default=100, help="resolution of the figures")


# --------------------------------------------------------------------------- reading


@dataclass
class LinkSeries:
    """One link's packets: (time_s, delay_samples) of received ones, times of lost ones."""

    name: str
    received: list[tuple[float, int]] = field(default_factory=list)
    lost_s: list[float] = field(default_factory=list)
    modes: list[tuple[float, int | None]] = field(default_factory=list)  #: mode per tick
    #: (time_s, loss rate) of the statistics' recent window, as the ground station saw it
    window_loss: list[tuple[float, float]] = field(default_factory=list)
    final: dict[str, Any] | None = None  #: the last logged statistics record


@dataclass
class VehicleRun:
    """What the report uses of one vehicle's topics."""

    name: str
    dt_s: float = 0.01
    sc: LinkSeries = field(default_factory=lambda: LinkSeries("sc"))
    ca: LinkSeries = field(default_factory=lambda: LinkSeries("ca"))
    #: per tick: time, reference, measured camera angle, estimated state vector
    ticks: list[tuple[float, float, float | None, tuple[float | None, ...]]] = field(
        default_factory=list
    )
    errors: list[float] = field(default_factory=list)
    states: list[tuple[float, str]] = field(default_factory=list)  #: (log time s, state)
    transitions: list[dict[str, Any]] = field(default_factory=list)
    processing_ms: list[float] = field(default_factory=list)
    skipped: int = 0
    truth: list[tuple[float, tuple[float | None, ...]]] = field(default_factory=list)


@dataclass
class Run:
    path: str
    contents: LogContents
    vehicles: dict[str, VehicleRun]
    metadata: dict[str, str]
    span_s: float
    start_ns: int
    end_ns: int
    truth_path: str | None = None
    writer: dict[str, Any] | None = None

    @property
    def label(self) -> str:
        m = self.metadata
        return f"{Path(self.path).stem} ({m.get('controller', '?')}, {m.get('scenario', '?')})"


def _read(path: str) -> LogContents:
    p = Path(path)
    if not p.exists():
        raise UsageError(f"{path}: file: no such file")
    if not p.is_file():
        raise UsageError(f"{path}: file: not a regular file")
    try:
        contents = read_log(p)
    except OSError as exc:
        raise UsageError(f"{path}: file: {exc.strerror or exc}") from None
    if not contents.messages:
        why = contents.error or "no messages"
        raise UsageError(f"{path}: file: not a readable MCAP run log ({why})")
    return contents


def _decode(data: bytes) -> dict[str, Any] | None:
    try:
        value = json.loads(data)
    except ValueError:
        return None
    return value if isinstance(value, dict) else None


def load_run(path: str) -> Run:
    """Read a run's log (and the vehicle's truth log beside it, when there)."""
    contents = _read(path)
    vehicles: dict[str, VehicleRun] = {}
    raw: dict[str, dict[str, list[tuple[int, dict[str, Any]]]]] = defaultdict(
        lambda: defaultdict(list)
    )
    writer = None
    for m in contents.messages:
        data = _decode(m.data)
        if data is None:
            continue
        if m.topic == "/log/stats":
            writer = data
            continue
        parts = m.topic.strip("/").split("/", 1)
        if len(parts) == 2 and re.fullmatch(r"v\d+", parts[0]):
            raw[parts[0]][parts[1]].append((m.log_time_ns, data))
    if not raw:
        raise UsageError(f"{path}: file: no ground-station topics (/v1/...) in this log")
    start_ns = min(m.log_time_ns for m in contents.messages)
    end_ns = max(m.log_time_ns for m in contents.messages)
    for name, topics in sorted(raw.items()):
        vehicles[name] = _vehicle(name, topics, start_ns)
    run = Run(
        path=path,
        contents=contents,
        vehicles=vehicles,
        metadata=dict(contents.metadata.get("run", {})),
        span_s=(end_ns - start_ns) / 1e9,
        start_ns=start_ns,
        end_ns=end_ns,
        writer=writer,
    )
    truth = Path(path).with_suffix(".vehicle.mcap")
    if truth.exists() and len(vehicles) == 1:
        try:
            _add_truth(next(iter(vehicles.values())), read_log(truth))
            run.truth_path = str(truth)
        except OSError:
            pass
    return run


def _vehicle(
    name: str, topics: dict[str, list[tuple[int, dict[str, Any]]]], start_ns: int
) -> VehicleRun:
    v = VehicleRun(name)
    sensor = [d for _, d in topics.get("sensor", [])]
    for d in sensor:
        if d.get("stamp", 0) > 0 and d.get("time_boot_ms") is not None:
            v.dt_s = d["time_boot_ms"] / d["stamp"] / 1e3
            break
    dt = v.dt_s
    received: dict[int, int] = {}
    for d in sensor:
        # packets kept from before the clock was synchronised have no meaningful delay
        if d.get("kind") in ("new", "reordered", "reset"):
            received.setdefault(int(d["stamp"]), int(d["delay_samples"]))
    if received:
        v.sc.received = sorted((s * dt, d) for s, d in received.items())
        lo, hi = min(received), max(received)
        v.sc.lost_s = [s * dt for s in range(lo, hi + 1) if s not in received]
    sent = sorted({int(d["stamp"]) for _, d in topics.get("command", [])})
    first_use: dict[int, int] = {}
    for _, d in topics.get("delay_modes", []):
        t = d["tick_sample"] * dt
        v.sc.modes.append((t, d.get("sc_mode")))
        v.ca.modes.append((t, d.get("ca_age")))
        for stamp, delay in d.get("ca_first_use", []):
            first_use.setdefault(int(stamp), int(delay))
    if first_use:
        v.ca.received = sorted((s * dt, d) for s, d in first_use.items())
        newest = max(first_use)
        # commands after the newest first use may still be in flight: not counted lost
        v.ca.lost_s = [s * dt for s in sent if s not in first_use and s < newest]
    for link in (v.sc, v.ca):
        records = topics.get(f"link/{link.name}", [])
        if records:
            link.final = records[-1][1]
        link.window_loss = [
            (d["tick_sample"] * dt, d["window_loss_rate"])
            for _, d in records
            if d.get("window_loss_rate") is not None
        ]
    estimates = {
        d["tick_sample"]: tuple(d.get("estimate") or ()) for _, d in topics.get("estimator", [])
    }
    for _, d in topics.get("reference", []):
        s = d["tick_sample"]
        v.ticks.append((s * dt, d["reference_rad"], d.get("output_rad"), estimates.get(s, ())))
        if d.get("error_rad") is not None:
            v.errors.append(float(d["error_rad"]))
    for t_ns, d in topics.get("supervisor/state", []):
        v.states.append(((t_ns - start_ns) / 1e9, d["state"]))
    for t_ns, d in topics.get("supervisor/events", []):
        if d.get("kind") == "transition":
            v.transitions.append({"t_s": (t_ns - start_ns) / 1e9, **d})
    for _, d in topics.get("timing", []):
        v.processing_ms.append(float(d["processing_ms"]))
        v.skipped += int(d.get("skipped", 0))
    return v


def _add_truth(v: VehicleRun, contents: LogContents) -> None:
    for m in contents.messages:
        if m.topic != "/truth/state":
            continue
        d = _decode(m.data)
        if d is None:
            continue
        x = (d.get("angle1_rad"), d.get("rate1_rad_s"), d.get("angle2_rad"), d.get("rate2_rad_s"))
        v.truth.append((d["sample"] * v.dt_s, x))


# --------------------------------------------------------------------------- numbers


def _rms(values: Sequence[float]) -> float | None:
    finite = [x for x in values if math.isfinite(x)]
    return math.sqrt(statistics.fmean(x * x for x in finite)) if finite else None


def true_errors(v: VehicleRun) -> list[float]:
    """Reference minus the true camera angle at the same vehicle sample."""
    truth = {round(t / v.dt_s): x[2] for t, x in v.truth}
    out = []
    for t, ref, _, _ in v.ticks:
        angle = truth.get(round(t / v.dt_s))
        if angle is not None:
            out.append(ref - angle)
    return out


def time_in_states(v: VehicleRun, end_s: float) -> dict[str, float]:
    """Seconds spent in each supervisor state (from the state records' log times)."""
    out: dict[str, float] = dict.fromkeys(STATES, 0.0)
    changes: list[tuple[float, str]] = []
    for t, state in v.states:
        if not changes or changes[-1][1] != state:
            changes.append((t, state))
    for (t, state), nxt in zip(changes, [*changes[1:], (end_s, "")], strict=False):
        out[state] = out.get(state, 0.0) + max(0.0, nxt[0] - t)
    return out


def delay_stats(link: LinkSeries) -> dict[str, Any]:
    delays = [d for _, d in link.received]
    n = len(delays)
    lost = len(link.lost_s)
    counts = Counter(delays)
    return {
        "received": n,
        "lost": lost,
        "loss": lost / (n + lost) if n + lost else None,
        "mean": statistics.fmean(delays) if delays else None,
        "median": statistics.median(delays) if delays else None,
        "max": max(delays) if delays else None,
        "histogram": {d: counts[d] for d in sorted(counts)},
    }


def _f(value: float | int | None, spec: str = ".3f") -> str:
    return "–" if value is None else format(value, spec)


def summary_markdown(run: Run, figures: Sequence[str], compare: Sequence[Run]) -> str:
    m = run.metadata
    lines = [
        f"# Run report: {Path(run.path).name}",
        "",
        f"- scenario: {m.get('scenario', '?')} (fingerprint {m.get('fingerprint', '?')})",
        f"- controller: {m.get('controller', '?')}",
        f"- log: {len(run.contents.messages)} messages over {run.span_s:.1f} s, "
        f"{'finished' if run.contents.finished else 'UNFINISHED (read to its last chunk)'}"
        + ("" if run.writer is None else f", writer dropped {run.writer.get('dropped')}"),
        f"- true state: {Path(run.truth_path).name if run.truth_path else 'not available'}",
        "",
    ]
    for v in run.vehicles.values():
        dt_ms = v.dt_s * 1e3
        lines += [
            f"## Vehicle {v.name}",
            "",
            "### Tracking (camera channel, rad)",
            "",
            "| quantity | value |",
            "|---|---|",
        ]
        lines.append(f"| RMS error, reference − measured output | {_f(_rms(v.errors), '.4f')} |")
        if v.errors:
            lines.append(f"| max abs error, measured | {max(abs(e) for e in v.errors):.4f} |")
        te = true_errors(v)
        if te:
            lines.append(f"| RMS error, reference − true angle | {_f(_rms(te), '.4f')} |")
            lines.append(f"| max abs error, true | {max(abs(e) for e in te):.4f} |")
        lines += [
            "",
            "### Links",
            "",
            "| link | received | not received | share not received | "
            "loss (GCS statistics) | 95 % CI | delay mean | median | max | "
            "reordered | duplicates | certified set |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for link in (v.sc, v.ca):
            s = delay_stats(link)
            fin = link.final or {}
            ci = (
                "–"
                if fin.get("loss_ci_low") is None
                else f"{100 * fin['loss_ci_low']:.1f}–{100 * fin['loss_ci_high']:.1f} %"
            )
            inside = fin.get("inside_certified_set")
            verdict = (
                "–"
                if inside is None
                else ("inside" if inside else "OUTSIDE: " + "; ".join(fin["violations"]))
            )
            mean = s["mean"]
            lines.append(
                f"| {link.name.upper()} | {s['received']} | {s['lost']} | "
                f"{_f(None if s['loss'] is None else 100 * s['loss'], '.1f')} % | "
                f"{_f(None if fin.get('loss_rate') is None else 100 * fin['loss_rate'], '.1f')}"
                f" % | {ci} | "
                f"{_f(mean, '.2f')} smp ({_f(None if mean is None else mean * dt_ms, '.1f')} ms)"
                f" | {_f(s['median'], 'g')} smp | {_f(s['max'], 'd')} smp | "
                f"{fin.get('reordered', '–')} | {fin.get('duplicates', '–')} | {verdict} |"
            )
        lines += ["", "Delay histogram (packets per delay in samples):", ""]
        for link in (v.sc, v.ca):
            hist = delay_stats(link)["histogram"]
            total = sum(hist.values()) or 1
            lines.append(
                f"- {link.name.upper()}: "
                + ", ".join(
                    f"{d} smp ({d * dt_ms:.0f} ms): {n} ({100 * n / total:.1f} %)"
                    for d, n in hist.items()
                )
            )
        lines += [
            "",
            "C/A counts a command as received when the vehicle first applied it; "
            "a command overtaken by a newer one before use counts as lost in the "
            "packet count (the final statistics correct for that).",
            "",
            "### Supervisor",
            "",
            "| state | time (s) |",
            "|---|---|",
        ]
        for state, secs in time_in_states(v, run.span_s).items():
            lines.append(f"| {state} | {secs:.2f} |")
        if v.transitions:
            lines.append("")
        for t in v.transitions:
            lines.append(
                f"- {t['t_s']:.3f} s: {t.get('source')} → {t.get('target')}: {t.get('reason')}"
            )
        proc = sorted(v.processing_ms)
        if proc:
            p99 = proc[min(len(proc) - 1, int(0.99 * len(proc)))]
            lines += [
                "",
                "### Loop timing",
                "",
                f"- ticks {len(proc)}, processing median {statistics.median(proc):.3f} "
                f"ms, p99 {p99:.3f} ms, skipped ticks {v.skipped}",
            ]
        lines.append("")
    if compare:
        lines += [
            "## Compared runs",
            "",
            "| run | RMS error measured (rad) | "
            "RMS error true (rad) | S/C loss (GCS) | C/A loss (GCS) |",
            "|---|---|---|---|---|",
        ]
        for r in [run, *compare]:
            v = next(iter(r.vehicles.values()))
            losses = [(link.final or {}).get("loss_rate") for link in (v.sc, v.ca)]
            lines.append(
                f"| {r.label} | {_f(_rms(v.errors), '.4f')} | "
                f"{_f(_rms(true_errors(v)), '.4f')} | "
                + " | ".join(f"{_f(None if x is None else 100 * x, '.1f')} %" for x in losses)
                + " |"
            )
        lines.append("")
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figures] + [""]
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures


def _pyplot() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise UsageError(
            "matplotlib is not installed; install the report extra: "
            "pip install 'gimbal-ftc[report]'"
        ) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, out: Path, name: str, dpi: int) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=dpi)
    plt.close(fig)
    return name


def fig_network(plt: Any, v: VehicleRun, out: Path, name: str, dpi: int) -> str:
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    titles = {
        "sc": "S/C link (sensor → ground station)",
        "ca": "C/A link (ground station → actuator)",
    }
    for ax, link in zip(axes, (v.sc, v.ca), strict=True):
        if link.received:
            ts, ds = zip(*link.received, strict=True)
            ax.plot(ts, ds, ".", ms=2, color="tab:blue", label="delay of a packet")
        if link.lost_s:
            what = "lost" if link.name == "sc" else "never applied (lost or overtaken)"
            ax.plot(
                link.lost_s,
                [-1] * len(link.lost_s),
                "|",
                ms=6,
                color="tab:red",
                label=f"{what} ({len(link.lost_s)})",
            )
        ax.set_ylabel("delay (samples)")
        ax.set_yticks([-1, *range(0, 1 + max([d for _, d in link.received] or [3]))])
        ax.set_yticklabels(["lost", *(str(t) for t in ax.get_yticks()[1:])])
        ax.set_title(titles[link.name])
        ax2 = ax.twinx()
        if link.window_loss:
            xs, ys = zip(*link.window_loss, strict=True)
            window = (link.final or {}).get("window_samples", "")
            ax2.plot(
                xs,
                [100 * y for y in ys],
                "-",
                color="tab:orange",
                lw=1.2,
                label=f"loss rate, last {window} samples",
            )
        designed = (link.final or {}).get("designed_arrival")
        if designed is not None:
            ax2.axhline(
                100 * (1 - designed), color="tab:orange", lw=0.8, ls=":", label="designed loss"
            )
        ax2.set_ylabel("loss (%)")
        ax2.set_ylim(0, 100)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, loc="upper right", fontsize=8, framealpha=0.9)
    axes[-1].set_xlabel("vehicle time (s)")
    return _save(plt, fig, out, name, dpi)


def fig_delay_modes(
    plt: Any, v: VehicleRun, out: Path, name: str, dpi: int, window_s: float
) -> str:
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    labels = {
        "sc": ("S/C delay mode of the newest sensor packet", "S/C mode (samples)"),
        "ca": ("C/A age of the command the actuator applied", "C/A age (samples)"),
    }
    known = [t for t, m in v.sc.modes if m is not None]
    start = known[0] + 0.5 * max(0.0, (known[-1] - known[0]) - window_s) if known else 0.0
    for ax, link in zip(axes, (v.sc, v.ca), strict=True):
        pts = [(t, m) for t, m in link.modes if start <= t <= start + window_s]
        ts = [t for t, _ in pts]
        ms = [math.nan if m is None else m for _, m in pts]
        ax.step(ts, ms, where="post", color="tab:blue", lw=1.2, label=labels[link.name][0])
        none = [t for t, m in pts if m is None]
        if none:
            ax.plot(
                none,
                [-0.5] * len(none),
                "x",
                ms=3,
                color="tab:red",
                label="none (no packet / safe state)",
            )
        ax.set_ylabel(labels[link.name][1])
        top = max([m for _, m in pts if m is not None] or [3])
        ax.set_ylim(-1 if none else -0.3, top + 0.5)
        ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    axes[0].set_title(f"Delay-mode evolution, {window_s:g} s from the middle of the run")
    axes[-1].set_xlabel("vehicle time (s)")
    return _save(plt, fig, out, name, dpi)


def fig_tracking(plt: Any, v: VehicleRun, out: Path, name: str, dpi: int) -> str:
    fig, (ax, ax_e) = plt.subplots(
        2, 1, figsize=(9, 6), sharex=True, gridspec_kw={"height_ratios": [2, 1]}
    )
    ts = [t for t, _, _, _ in v.ticks]
    ax.plot(ts, [r for _, r, _, _ in v.ticks], "k-", lw=1.5, label="reference")
    ax.plot(
        ts,
        [math.nan if y is None else y for _, _, y, _ in v.ticks],
        "-",
        color="tab:orange",
        lw=0.8,
        label="measured output (faults included)",
    )
    ax.plot(
        ts,
        [x[2] if len(x) > 2 and x[2] is not None else math.nan for _, _, _, x in v.ticks],
        "--",
        color="tab:blue",
        lw=1,
        label="estimated camera angle",
    )
    if v.truth:
        ax.plot(
            [t for t, _ in v.truth],
            [math.nan if x[2] is None else x[2] for _, x in v.truth],
            "-",
            color="tab:green",
            lw=1,
            label="true camera angle",
        )
    ax.set_ylabel("camera angle (rad)")
    ax.set_title("Tracking of the camera channel")
    ax.legend(loc="best", fontsize=8, framealpha=0.9)
    err_t = [t for t, _, y, _ in v.ticks if y is not None]
    err = [r - y for _, r, y, _ in v.ticks if y is not None]
    ax_e.plot(err_t, err, "-", color="tab:orange", lw=0.8, label="reference − measured")
    te = true_errors(v)
    if te:
        truth = {round(t / v.dt_s): x[2] for t, x in v.truth}
        tt = [t for t, _, _, _ in v.ticks if truth.get(round(t / v.dt_s)) is not None]
        ax_e.plot(tt, te, "-", color="tab:green", lw=0.8, label="reference − true")
    ax_e.axhline(0, color="k", lw=0.5)
    ax_e.set_ylabel("error (rad)")
    ax_e.set_xlabel("vehicle time (s)")
    ax_e.legend(loc="best", fontsize=8, framealpha=0.9)
    return _save(plt, fig, out, name, dpi)


def fig_states(plt: Any, v: VehicleRun, out: Path, name: str, dpi: int) -> str:
    fig, axes = plt.subplots(4, 1, figsize=(9, 7), sharex=True)
    ts = [t for t, _, _, _ in v.ticks]
    for i, ax in enumerate(axes):
        ax.plot(
            ts,
            [x[i] if len(x) > i and x[i] is not None else math.nan for _, _, _, x in v.ticks],
            "--",
            color="tab:blue",
            lw=1,
            label="estimate",
        )
        if v.truth:
            ax.plot(
                [t for t, _ in v.truth],
                [math.nan if x[i] is None else x[i] for _, x in v.truth],
                "-",
                color="tab:green",
                lw=1,
                label="true",
            )
        ax.set_ylabel(STATE_NAMES[i].replace(" (", "\n("), fontsize=8)
        ax.legend(loc="upper right", fontsize=7, framealpha=0.9)
    axes[0].set_title("Plant states")
    axes[-1].set_xlabel("vehicle time (s)")
    return _save(plt, fig, out, name, dpi)


def fig_supervisor(plt: Any, v: VehicleRun, out: Path, name: str, dpi: int, end_s: float) -> str:
    fig, ax = plt.subplots(figsize=(9, 2.6))
    ts = [t for t, _ in v.states] + [end_s]
    ys = [STATES.index(s) if s in STATES else math.nan for _, s in v.states]
    ax.step(
        ts,
        [*ys, ys[-1] if ys else math.nan],
        where="post",
        color="tab:purple",
        lw=1.5,
        label="supervisor state",
    )
    ax.set_yticks(range(len(STATES)))
    ax.set_yticklabels(STATES, fontsize=8)
    ax.set_ylim(-0.5, len(STATES) - 0.5)
    ax.set_xlabel("ground-station time since log start (s)")
    ax.set_title("Supervisor state")
    ax.legend(loc="upper right", fontsize=8)
    return _save(plt, fig, out, name, dpi)


def fig_compare(plt: Any, runs: Sequence[Run], out: Path, dpi: int) -> str:
    fig, ax = plt.subplots(figsize=(9, 4))
    first = next(iter(runs[0].vehicles.values()))
    ax.plot(
        [t for t, _, _, _ in first.ticks],
        [r for _, r, _, _ in first.ticks],
        "k-",
        lw=1.5,
        label="reference",
    )
    for r in runs:
        v = next(iter(r.vehicles.values()))
        if v.truth:
            ax.plot(
                [t for t, _ in v.truth],
                [math.nan if x[2] is None else x[2] for _, x in v.truth],
                lw=1,
                label=f"{r.label}: true angle",
            )
        else:
            ax.plot(
                [t for t, _, _, _ in v.ticks],
                [math.nan if y is None else y for _, _, y, _ in v.ticks],
                lw=1,
                label=f"{r.label}: measured",
            )
    ax.set_xlabel("vehicle time (s)")
    ax.set_ylabel("camera angle (rad)")
    ax.set_title("Tracking, runs compared")
    ax.legend(loc="best", fontsize=8, framealpha=0.9)
    return _save(plt, fig, out, "compare.png", dpi)


def make_report(
    path: str, output: str, compare: Sequence[str] = (), window_s: float = 2.0, dpi: int = 100
) -> tuple[Path, list[str]]:
    """Write the figures and ``summary.md``; returns the summary's path and the figures."""
    plt = _pyplot()
    run = load_run(path)
    others = [load_run(p) for p in compare]
    out = Path(output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{output}: -o: cannot create directory ({exc.strerror})") from None
    figures: list[str] = []
    for i, v in enumerate(run.vehicles.values()):
        prefix = "" if i == 0 else f"{v.name}-"
        figures.append(fig_network(plt, v, out, f"{prefix}network.png", dpi))
        figures.append(fig_delay_modes(plt, v, out, f"{prefix}delay_modes.png", dpi, window_s))
        figures.append(fig_tracking(plt, v, out, f"{prefix}tracking.png", dpi))
        figures.append(fig_states(plt, v, out, f"{prefix}states.png", dpi))
        figures.append(fig_supervisor(plt, v, out, f"{prefix}supervisor.png", dpi, run.span_s))
    if others:
        figures.append(fig_compare(plt, [run, *others], out, dpi))
    summary = out / "summary.md"
    summary.write_text(summary_markdown(run, figures, others))
    return summary, figures


def run(args: argparse.Namespace) -> int:
    if args.window_s <= 0:
        raise UsageError("--window-s: must be > 0")
    summary, figures = make_report(args.path, args.output, args.compare, args.window_s, args.dpi)
    print(f"gcs report: {len(figures)} figures and {summary} in {Path(args.output)}")
    return 0
