"""A run's report: every figure of each vehicle and ``summary.md``, in one directory."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from gcs.errors import UsageError
from gcs.report.figures import (
    fig_compare,
    fig_delay_modes,
    fig_faults,
    fig_network,
    fig_states,
    fig_supervisor,
    fig_tracking,
    pyplot,
)
from gcs.report.run import load_run
from gcs.report.summary import summary_markdown


def make_report(
    path: str, output: str, compare: Sequence[str] = (), window_s: float = 2.0, dpi: int = 100
) -> tuple[Path, list[str]]:
    """Write the figures and ``summary.md``; returns the summary's path and the figures."""
    run = load_run(path)
    others = [load_run(p) for p in compare]
    plt = pyplot()
    out = Path(output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{output}: directory: cannot create ({exc.strerror or exc})") from None
    figures: list[str] = []
    for i, v in enumerate(run.vehicles.values()):
        prefix = "" if i == 0 else f"{v.name}-"
        figures.append(fig_network(plt, v, out, f"{prefix}network.png", dpi))
        figures.append(fig_delay_modes(plt, v, out, f"{prefix}delay_modes.png", dpi, window_s))
        figures.append(fig_tracking(plt, v, out, f"{prefix}tracking.png", dpi))
        figures.append(fig_states(plt, v, out, f"{prefix}states.png", dpi))
        figures.append(fig_supervisor(plt, v, out, f"{prefix}supervisor.png", dpi, run.span_s))
        if v.faults:  # an active controller's run
            figures.append(fig_faults(plt, v, out, f"{prefix}faults.png", dpi))
    if others:
        figures.append(fig_compare(plt, [run, *others], out, dpi))
    summary = out / "summary.md"
    try:
        summary.write_text(summary_markdown(run, figures, others))
    except OSError as exc:
        raise UsageError(f"{summary}: file: cannot write ({exc.strerror or exc})") from None
    return summary, figures
