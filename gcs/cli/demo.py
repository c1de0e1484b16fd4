"""``gcs demo``: vehicle, link emulator and ground station on this machine, one command.

``gcs demo [--scenario F] [--duration S] [--headless] [--log PATH] [--seed N] [--report DIR]
[--controller ftc|active] [--exact-sensors] [--signing-key-file KEY] [--out ENDPOINT ...]
[--foxglove [HOST:]PORT]``

1. Chooses the scenario: the one given, else ``paper.toml`` if the design certifies its
   faults, else ``device.toml`` (the paper's faults with the device's full sensor report),
   and says which and why (:mod:`gcs.design.choice`).
2. Gets its gains: designed the first time (about two minutes, progress on stderr) and cached
   (with ``--controller active`` also the bank of schedules, a few more minutes,
   :mod:`gcs.design.bankcache`)
   (:mod:`gcs.design.cache`: ``$GCS_CACHE_DIR``, else ``$XDG_CACHE_HOME/gimbal-ftc``, else
   ``~/.cache/gimbal-ftc``); a scenario the design cannot certify is remembered as such.
3. Starts ``sim-link``, ``sim-vehicle`` and ``gcs run`` on loopback, as separate processes
   (:mod:`gcs.shell.processes`); ``gcs run`` shows its live screen unless ``--headless``
   (then its lines are printed here). With ``--signing-key-file`` the vehicle and the
   ground station sign their frames with that key.
4. Stops everything cleanly after ``--duration`` (default: the scenario's ``duration_s``)
   or on Ctrl-C and prints each process's summary line. With ``--log X.mcap`` the ground
   station's log is ready for ``gcs log check``, beside ``X.vehicle.mcap`` (the
   simulation's true state) and ``X.link.mcap`` (every decision of the link emulator);
   with ``--report DIR`` too, ``gcs report``'s figures and summary are written to DIR.
   ``--out`` and ``--foxglove`` are handed to ``gcs run`` (other ground stations point the
   camera there; Foxglove shows the run live), and so are the keys of its screen.

Exit status: 0 when the ground station ran to the end, 1 when it failed, 2 on bad input,
130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from gcs.cli.argtypes import positive_float
from gcs.cli.progress import ProgressLog
from gcs.design.bankcache import bank_for
from gcs.design.cache import gains_for
from gcs.design.choice import choose
from gcs.errors import UsageError
from gcs.model.scenario import Scenario
from gcs.report.figures import pyplot
from gcs.report.make import make_report
from gcs.shell.live import LiveAddress
from gcs.shell.processes import LoopbackPlan, run_loopback
from gcs.shell.udp import parse_connection
from gcs.wire.signing import KEY_FILE_HELP, load_key

#: Exit status after Ctrl-C.
INTERRUPTED = 130


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        default=None,
        help="scenario TOML (default: paper.toml if its design is certified, else device.toml)",
    )
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        help="seconds to run (default: the scenario's duration_s)",
    )
    parser.add_argument("--headless", action="store_true", help="no live display")
    parser.add_argument("--log", default=None, help="ground-station MCAP log to write")
    parser.add_argument("--seed", type=int, default=0, help="seed of the link emulator")
    parser.add_argument(
        "--report",
        default=None,
        metavar="DIR",
        help="after the run, write gcs report's figures and summary here (needs --log)",
    )
    parser.add_argument(
        "--controller",
        choices=("ftc", "active"),
        default="ftc",
        help="ftc: the designed gains (passive); active: with fault estimation, "
        "accommodation and the bank of schedules",
    )
    parser.add_argument(
        "--exact-sensors",
        action="store_true",
        help="the vehicle reports its outputs without the scenario's sensor noise and bias",
    )
    parser.add_argument("--signing-key-file", default=None, metavar="PATH", help=KEY_FILE_HELP)
    parser.add_argument(
        "--out",
        action="append",
        default=[],
        help="endpoint for other ground stations, as for gcs run; repeat for several",
    )
    parser.add_argument(
        "--foxglove", default=None, metavar="[HOST:]PORT", help="live view, as for gcs run"
    )


def _say(line: str) -> None:
    print(f"gcs demo: {line}", flush=True)


def _forward(line: str) -> None:
    print(line, flush=True)


def run(args: argparse.Namespace) -> int:
    # bad arguments stop the demo before minutes of design
    if args.report:
        if not args.log:
            raise UsageError("--report: needs --log (the report is made from the log)")
        pyplot()  # matplotlib is an optional extra: say so now, not after the run
    key_path = None
    if args.signing_key_file is not None:
        load_key(args.signing_key_file)
        key_path = str(Path(args.signing_key_file).resolve())
    station_args: list[str] = []
    for out in args.out:
        parse_connection(out, "--out")  # refused now, not after minutes of design
        station_args += ["--out", out]
    if args.foxglove is not None:
        LiveAddress.parse(args.foxglove)
        station_args += ["--foxglove", args.foxglove]
    progress = ProgressLog()

    def designed_gains(scenario: Scenario) -> tuple[Path | None, str]:
        return gains_for(scenario, progress=progress.message)

    choice = choose(args.scenario, designed_gains)
    _say(choice.reason)
    bank_path = None
    if args.controller == "active":
        bank, why = bank_for(choice.scenario, Path(choice.gains_path), progress=progress.message)
        _say(f"bank of schedules: {why}")
        bank_path = None if bank is None else str(bank)
    plan = LoopbackPlan(
        scenario_path=choice.scenario.path,
        gains_path=str(choice.gains_path),
        duration_s=args.duration if args.duration is not None else choice.scenario.duration_s,
        seed=args.seed,
        headless=args.headless,
        log_path=args.log,
        signing_key_path=key_path,
        controller=args.controller,
        bank_path=bank_path,
        exact_sensors=args.exact_sensors,
        station_args=tuple(station_args),
    )
    result = run_loopback(plan, say=_say, forward=_forward)
    for line in result.closing_lines:
        _forward(line)
    if args.log:
        _say(
            f"log {args.log} (vehicle truth and link decisions: {plan.vehicle_log} "
            f"{plan.link_log}); check it with: gcs log check {args.log}"
        )
    if result.interrupted:
        return INTERRUPTED
    if result.station_returncode != 0:
        return 1
    if args.report:
        summary, figures = make_report(args.log, args.report)
        _say(f"report {summary} ({len(figures)} figures)")
    return 0
