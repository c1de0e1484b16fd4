"""``gcs run``: the ground station; closes each vehicle's loop over MAVLink/UDP.

``gcs run --scenario F --gains G.json --master udpin:HOST:PORT [--master ...]
[--out udpin:HOST:PORT ...] [--foxglove [HOST:]PORT] [--log RUN.mcap] [--headless]
[--duration S] [--controller ftc|active|conventional] [--bank BANK.json]
[--signing-key-file KEY] [--workers N]``

``active`` flies the gains with fault estimation and accommodation, and switches among the
schedules of ``--bank`` (default: ``GAINS.bank.json`` when it exists; without one, the
gains alone).

Each ``--master`` is one vehicle (``udpin`` listens, port 0 lets the OS choose; the bound
address is printed as ``gcs run: v1 master=udpin:HOST:PORT ...``). The run ends on Ctrl-C,
SIGTERM or after ``--duration`` seconds with a finished log and a one-line summary. With
several masters the vehicles are shared out to ``--workers`` processes (default: one per
core; :mod:`gcs.shell.fleet`), whose logs are merged into the ``--log`` file at the end.

Each ``--out`` is an endpoint for other ground stations (MAVProxy, QGroundControl): there
each vehicle ``vN`` is system N with its gimbal manager (component 1) and its gimbal device
(component 154); see docs/pointing.md. ``--foxglove`` serves the log's topics live over the
Foxglove WebSocket protocol (port 0: the system chooses; printed as
``gcs run: foxglove=ws://HOST:PORT``). Both are served by one process: with them the
vehicles run in one worker.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
from pathlib import Path

from gcs.cli.argtypes import positive_float, positive_int
from gcs.control.bank import ScheduleBank, bank_path_for
from gcs.control.factory import CONTROLLER_KINDS, make_controllers
from gcs.control.gains import GainSchedule
from gcs.errors import UsageError
from gcs.model.scenario import load_scenario
from gcs.shell.fleet import run_fleet
from gcs.shell.live import LiveAddress
from gcs.shell.runtime import RuntimeOptions, parse_master, run_station
from gcs.shell.udp import parse_connection
from gcs.station.reference import PointingLimits
from gcs.wire.signing import KEY_FILE_HELP, load_key


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", required=True, help="scenario TOML file")
    parser.add_argument(
        "--gains",
        default=None,
        help="gain schedule from gcs design (required for --controller ftc)",
    )
    parser.add_argument(
        "--master",
        action="append",
        required=True,
        help="vehicle connection, udpin:HOST:PORT or udpout:HOST:PORT; repeat for several vehicles",
    )
    parser.add_argument(
        "--out",
        action="append",
        default=[],
        help="endpoint for other ground stations (udpin:HOST:PORT or udpout:HOST:PORT), "
        "served by each vehicle's gimbal manager; repeat for several",
    )
    parser.add_argument(
        "--foxglove",
        default=None,
        metavar="[HOST:]PORT",
        help="serve the log's topics live to Foxglove (needs the live extra)",
    )
    parser.add_argument("--log", default=None, help="write the run to this MCAP file")
    parser.add_argument("--headless", action="store_true", help="no terminal display")
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        help="stop after this many seconds (default: until Ctrl-C)",
    )
    parser.add_argument(
        "--controller",
        choices=CONTROLLER_KINDS,
        default="ftc",
        help="ftc: the designed gain schedule; active: the same with fault estimation, "
        "accommodation and the bank of schedules; conventional: LQR + observer",
    )
    parser.add_argument(
        "--bank",
        default=None,
        help="schedule bank for --controller active (default: GAINS.bank.json when it exists)",
    )
    parser.add_argument("--signing-key-file", default=None, metavar="PATH", help=KEY_FILE_HELP)
    parser.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="processes the vehicles are shared out to (default: one per core)",
    )


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    masters = [parse_master(m) for m in args.master]
    outs = tuple(parse_connection(o, "--out") for o in args.out)
    live = None if args.foxglove is None else LiveAddress.parse(args.foxglove)
    key = None if args.signing_key_file is None else load_key(args.signing_key_file)
    schedule = None
    bank = None
    if args.controller in ("ftc", "active"):
        if args.gains is None:
            raise UsageError(
                f"--gains: required with --controller {args.controller} (run gcs design)"
            )
        schedule = GainSchedule.load(args.gains, fingerprint=scenario.fingerprint)
    if args.controller == "active" and args.gains is not None and schedule is not None:
        path = args.bank or bank_path_for(args.gains)
        if args.bank is not None or Path(path).exists():
            bank = ScheduleBank.load(path, schedule, scenario.bank)
    elif args.bank is not None:
        raise UsageError("--bank: only with --controller active")
    made = make_controllers(args.controller, scenario, schedule, len(masters), bank)

    def announce(line: str) -> None:
        print(line, flush=True)

    options = RuntimeOptions(
        log_path=args.log,
        duration_s=args.duration,
        display=not args.headless and sys.stdout.isatty(),
        kind=args.controller,
        certified_links=made.certified_links,
        metadata={
            "gains": args.gains or "",
            "bank": "" if bank is None else str(args.bank or bank_path_for(args.gains)),
            "signing": "on" if key else "off",
        },
        signing_key=key,
        outs=outs,
        pointing=PointingLimits.of(scenario, None if schedule is None else schedule.certified),
        foxglove=live,
    )
    served = bool(outs) or live is not None
    if served and args.workers is not None and args.workers > 1:
        raise UsageError("--workers: --out and --foxglove are served by one process (--workers 1)")
    workers = 1 if served else min(args.workers or os.cpu_count() or 1, len(masters))
    if workers > 1:
        summary = run_fleet(
            scenario, args.controller, schedule, masters, options, workers, bank, announce=announce
        )
    else:
        summary = asyncio.run(
            run_station(scenario, made.controllers, masters, options, announce=announce)
        )
    print(summary.line(), flush=True)
    return 0
