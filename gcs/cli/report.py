"""``gcs report RUN.mcap -o DIR``: figures and a summary of a run, from its MCAP log.

``gcs report RUN.mcap -o DIR [--compare OTHER.mcap ...] [--window-s S] [--dpi N]``

Reads the ground station's log (an unfinished one to its last whole chunk) and, when they
lie beside it as ``gcs demo`` writes them, ``RUN.vehicle.mcap`` (the simulation's true
state) and ``RUN.link.mcap``. Writes into DIR the network, delay-mode, tracking, state and
supervisor figures of each vehicle (``compare.png`` too, with ``--compare``) and
``summary.md`` with the numbers (see :mod:`gcs.report`); prints how many figures it wrote.
Needs matplotlib (``pip install 'gimbal-ftc[report]'``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from gcs.cli.argtypes import positive_float, positive_int
from gcs.report.make import make_report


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
        type=positive_float,
        default=2.0,
        help="seconds of the run shown in delay_modes.png (default 2)",
    )
    parser.add_argument("--dpi", type=positive_int, default=100, help="resolution of the figures")


def run(args: argparse.Namespace) -> int:
    summary, figures = make_report(args.path, args.output, args.compare, args.window_s, args.dpi)
    print(f"gcs report: {len(figures)} figures and {summary} in {Path(args.output)}")
    return 0
