"""summary.md of a run (no figures drawn: the summary only names them)."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

from gcs.report.run import load_run
from gcs.report.summary import summary_markdown

FIGURES = ("network.png", "delay_modes.png", "tracking.png", "states.png", "supervisor.png")


def test_summary_has_the_numbers(run_log: Path) -> None:
    summary = summary_markdown(load_run(str(run_log)), FIGURES, [])
    assert summary.startswith("# Run report: run.mcap\n")
    assert "- controller: ftc" in summary and "finished" in summary
    assert re.search(r"RMS error, reference − measured output \| 0\.\d{4} \|", summary)
    assert "true state: not available" in summary  # no vehicle log beside it
    for link in ("SC", "CA"):
        row = next(line for line in summary.splitlines() if line.startswith(f"| {link} |"))
        assert re.search(r"\d+\.\d %", row) and " smp (" in row and " ms)" in row
    assert "| ACTIVE |" in summary and "| SYNCING |" in summary
    assert "processing median" in summary
    assert "## Compared runs" not in summary
    for name in FIGURES:
        assert f"![{name}]({name})" in summary


def test_compared_runs_get_a_row_each(
    run_log: Path, make_log: Callable[[Path, float, int], Path], tmp_path: Path
) -> None:
    other = load_run(str(make_log(tmp_path / "other.mcap", 1.5, 5)))
    summary = summary_markdown(load_run(str(run_log)), [], [other])
    rows = summary.split("## Compared runs", 1)[1].splitlines()
    assert any(r.startswith("| run (ftc, device) |") for r in rows)
    assert any(r.startswith("| other (ftc, device) |") for r in rows)
