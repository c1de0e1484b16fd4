"""The report's figures (PNG, with matplotlib), in the spirit of the paper's Figures 3-9.

matplotlib is optional (``pip install 'gimbal-ftc[report]'``): :func:`pyplot` says so in
one line when it is missing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gcs.errors import UsageError
from gcs.report.run import Run, VehicleRun
from gcs.report.stats import STATES, true_errors

STATE_NAMES = ("angle 1 (rad)", "rate 1 (rad/s)", "angle 2 = camera (rad)", "rate 2 (rad/s)")


def pyplot() -> Any:
    """``matplotlib.pyplot`` drawing to files (no display); a UsageError when matplotlib
    is not installed."""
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
    """Per link: each packet's delay over time, the lost ones, the windowed loss rate."""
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
    """The S/C delay mode and the C/A command age, ``window_s`` from the run's middle."""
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
    """Reference, measured, estimated and true camera angle, and the tracking errors."""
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
    """The four plant states: estimate, and truth when the vehicle log gives it."""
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


def fig_faults(plt: Any, v: VehicleRun, out: Path, name: str, dpi: int) -> str:
    """The active controller's fault estimates with their two-sigma bands, the true faults
    from the vehicle log when there is one, and the schedule switches."""
    count = len(v.faults[0][1])
    names = ["ω (camera sensor)", *(f"θ{i} (motor {i})" for i in range(1, count))]
    fig, axes = plt.subplots(count, 1, figsize=(9, 2 + 1.6 * count), sharex=True)
    ts = [t for t, _, _, _ in v.faults]
    end = ts[-1] if ts else 0.0
    for i, ax in enumerate(axes):
        est = [x[i] for _, x, _, _ in v.faults]
        std = [s[i] for _, _, s, _ in v.faults]
        ax.fill_between(
            ts,
            [e - 2 * s for e, s in zip(est, std, strict=True)],
            [e + 2 * s for e, s in zip(est, std, strict=True)],
            color="tab:blue",
            alpha=0.2,
            lw=0,
            label="±2σ",
        )
        ax.plot(ts, est, "-", color="tab:blue", lw=1, label="estimate")
        if v.true_faults:
            tt = [t for t, _ in v.true_faults] + [end]
            tv = [x[i] for _, x in v.true_faults]
            ax.step(tt, [*tv, tv[-1]], where="post", color="tab:green", lw=1.2, label="true")
        for t, _, _ in v.schedules[1:]:
            ax.axvline(t, color="tab:purple", lw=0.8, ls=":")
        ax.set_ylim(0.0, 1.1)
        ax.set_ylabel(names[i], fontsize=8)
        ax.legend(loc="lower right", fontsize=7, framealpha=0.9)
    switches = ", ".join(f"{t:.1f} s → {k}" for t, k, _ in v.schedules[1:]) or "none"
    axes[0].set_title(f"Fault estimates (schedule switches, dotted: {switches})", fontsize=9)
    axes[-1].set_xlabel("vehicle time (s)")
    return _save(plt, fig, out, name, dpi)


def fig_supervisor(plt: Any, v: VehicleRun, out: Path, name: str, dpi: int, end_s: float) -> str:
    """The supervisor's state over the ground station's time."""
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
    """The camera angle of each run (true when known, else measured) on one plot."""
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
