"""``summary.md``: a run's numbers in Markdown (tracking, links, supervisor, loop timing),
the runs it is compared with, and the figures."""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from pathlib import Path

from gcs.report.run import Run
from gcs.report.stats import delay_stats, rms, time_in_states, true_errors
from gcs.units import number


def summary_markdown(run: Run, figures: Sequence[str], compare: Sequence[Run]) -> str:
    """``summary.md`` of ``run``, with a row per run of ``compare`` and the ``figures``."""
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
        lines.append(f"| RMS error, reference − measured output | {number(rms(v.errors), '.4f')} |")
        if v.errors:
            lines.append(f"| max abs error, measured | {max(abs(e) for e in v.errors):.4f} |")
        te = true_errors(v)
        if te:
            lines.append(f"| RMS error, reference − true angle | {number(rms(te), '.4f')} |")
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
                f"{number(None if s['loss'] is None else 100 * s['loss'], '.1f')} % | "
                f"{number(None if fin.get('loss_rate') is None else 100 * fin['loss_rate'], '.1f')}"
                f" % | {ci} | "
                f"{number(mean, '.2f')} smp "
                f"({number(None if mean is None else mean * dt_ms, '.1f')} ms)"
                f" | {number(s['median'], 'g')} smp | {number(s['max'], 'd')} smp | "
                f"{fin.get('reordered', '–')} | {fin.get('duplicates', '–')} | {verdict} |"
            )
        lines += ["", "Certified link sets, against which the figures above are judged:", ""]
        for link in (v.sc, v.ca):
            certified = (link.final or {}).get("certified")
            lines.append(f"- {link.name.upper()}: {certified or 'not in this log'}")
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
                f"| {r.label} | {number(rms(v.errors), '.4f')} | "
                f"{number(rms(true_errors(v)), '.4f')} | "
                + " | ".join(f"{number(None if x is None else 100 * x, '.1f')} %" for x in losses)
                + " |"
            )
        lines.append("")
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figures] + [""]
    return "\n".join(lines)
