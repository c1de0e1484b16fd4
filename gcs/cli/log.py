"""``gcs log check RUN.mcap``: validate a run log and print a summary;
``gcs log recover BROKEN.mcap -o FIXED.mcap``: make a finished file of a killed run's log.

``check`` (:func:`gcs.log.check.check_log`) validates every message against the schema
stored in its file, the order of log times and sequence numbers, and the writer's count;
for the ground station's topics it notes a schema of another version. An unfinished file
(a killed run) passes unless ``--require-finished``. Exit status 0 when the log is valid, 1
when it is not, 2 when the file cannot be read at all.

``recover`` (:func:`gcs.log.recover.recover_log`) keeps every whole record of an unfinished
file in a finished one and prints how many messages and what time span were recovered.
"""

from __future__ import annotations

import argparse

from gcs.log.check import CheckResult, check_log
from gcs.log.recover import RECOVERY_METADATA, recover_log
from gcs.station.records import record_type_of

#: At most this many problems are printed (all are counted).
MAX_PRINTED = 20


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="log_command", metavar="ACTION", required=True)
    check = sub.add_parser("check", help="validate schemas, ordering and counts; summarise")
    check.add_argument("path", help="MCAP file written by gcs run (or any JSON-encoded MCAP)")
    check.add_argument(
        "--require-finished",
        action="store_true",
        help="fail when the file has no footer (the run did not end cleanly)",
    )
    check.add_argument("--quiet", action="store_true", help="print only problems and verdict")
    recover = sub.add_parser(
        "recover",
        help="write a finished file with every whole record of an unfinished one (a killed run)",
    )
    recover.add_argument("path", help="the unfinished (or damaged) MCAP file")
    recover.add_argument("-o", "--output", required=True, help="the finished file to write")


def _summary_lines(result: CheckResult) -> list[str]:
    c = result.contents
    lines = []
    total = sum(result.counts.values())
    if result.first_ns:
        t0 = min(result.first_ns.values())
        t1 = max(result.last_ns.values())
        span = (t1 - t0) / 1e9
    else:
        span = 0.0
    lines.append(
        f"{'finished' if c.finished else 'UNFINISHED (read to the last whole chunk)'}"
        f": {total} messages, {len(result.counts)} topics, {span:.1f} s"
    )
    meta = c.metadata.get("run")
    if meta:
        lines.append("run: " + ", ".join(f"{k}={v}" for k, v in sorted(meta.items()) if v))
    recovery = c.metadata.get(RECOVERY_METADATA)
    if recovery:
        lines.append("recovered: " + ", ".join(f"{k}={v}" for k, v in sorted(recovery.items())))
    if result.writer_stats is not None:
        lines.append(
            f"writer: written={result.writer_stats.get('written')} "
            f"dropped={result.writer_stats.get('dropped')}"
        )
    width = max((len(t) for t in result.counts), default=10)
    for topic in sorted(result.counts):
        n = result.counts[topic]
        dt = (result.last_ns[topic] - result.first_ns[topic]) / 1e9
        rate = f"{(n - 1) / dt:8.1f} Hz" if n > 1 and dt > 0 else "        -"
        lines.append(f"  {topic:<{width}}  {n:7d}  {rate}")
    t_start = min(result.first_ns.values(), default=0)
    for t in result.transitions:
        vehicle = t["topic"].split("/")[1]
        lines.append(
            f"  {vehicle} {(t['log_time_ns'] - t_start) / 1e9:8.3f} s  "
            f"{t.get('source')} -> {t.get('target')}: {t.get('reason')}"
        )
    for topic, records in sorted(result.decoded.items()):
        if topic.endswith("/link/sc") or topic.endswith("/link/ca"):
            last = records[-1]
            loss = last.get("loss_rate")
            lines.append(
                f"  {topic}: received={last.get('received')} lost={last.get('lost')} "
                f"dup={last.get('duplicates')} reordered={last.get('reordered')} "
                f"loss={'-' if loss is None else f'{loss:.3f}'} "
                f"inside={last.get('inside_certified_set')}"
            )
        elif topic.endswith("/timing") and records:
            proc = sorted(r["processing_ms"] for r in records)
            late = sorted(r["lateness_ms"] for r in records)
            p99 = proc[min(len(proc) - 1, int(0.99 * len(proc)))]
            lines.append(
                f"  {topic}: ticks={len(records)} processing_ms median="
                f"{proc[len(proc) // 2]:.3f} p99={p99:.3f} lateness_ms median="
                f"{late[len(late) // 2]:.3f} skipped="
                f"{sum(r['skipped'] for r in records)}"
            )
        elif topic.endswith("/reference"):
            errors = [r["error_rad"] for r in records if r.get("error_rad") is not None]
            if errors:
                rms = (sum(e * e for e in errors) / len(errors)) ** 0.5
                lines.append(
                    f"  {topic}: tracking error rms={rms:.4f} rad "
                    f"max={max(abs(e) for e in errors):.4f} rad"
                )
    return lines


def run_recover(args: argparse.Namespace) -> int:
    r = recover_log(args.path, args.output)
    state = "finished already" if r.finished else "unfinished"
    print(
        f"gcs log recover: {args.path} ({state}) -> {args.output}: {r.messages} messages "
        f"in {r.chunks} whole chunks, {r.span_s:.3f} s of log time"
        + (f"; {r.skipped} messages of undeclared channels left out" if r.skipped else "")
    )
    if r.stopped:
        print(f"  reading stopped {r.stopped}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.log_command == "recover":
        return run_recover(args)
    result = check_log(args.path, record_type_of)
    if not args.quiet:
        print(f"{args.path}:")
        for line in _summary_lines(result):
            print(line)
        if result.contents.error and not result.contents.finished:
            print(f"  note: reading stopped at: {result.contents.error}")
        for note in result.other_version:
            print(f"note: {note}")
    if args.require_finished and not result.contents.finished:
        result.problems.append("file is not finished (no footer)")
    for problem in result.problems[:MAX_PRINTED]:
        print(f"problem: {problem}")
    if len(result.problems) > MAX_PRINTED:
        print(f"... and {len(result.problems) - MAX_PRINTED} more problems")
    verdict = "OK" if result.ok else f"FAILED ({len(result.problems)} problems)"
    print(f"gcs log check: {verdict}")
    return 0 if result.ok else 1
