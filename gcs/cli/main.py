"""``gcs``: the ground station's command line.

=============  ==========================================================================
command        what it does
=============  ==========================================================================
``design``     synthesises a scenario's gain schedule with LMIs and says what it certifies
``verify``     checks a gain schedule: exact mean-square test and Monte Carlo
``sweep``      the margins of a gain schedule over a grid of scenario values
``run``        the ground station: closes each vehicle's loop over MAVLink/UDP
``demo``       vehicle, link emulator and ground station on this machine, one command
``log``        checks a run's MCAP log (``check``), or repairs a killed run's (``recover``)
``report``     figures and a summary of a run, from its MCAP log
``keygen``     makes a MAVLink 2 signing key file (for ``--signing-key-file``)
=============  ==========================================================================

Each command parses its arguments and calls the library; its module is imported only when
it is used, so ``gcs --help`` stays fast. Bad input exits with status 2 and one line naming
the file and field.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from gcs.errors import UsageError

#: command -> (module providing ``add_arguments(parser)`` and ``run(args) -> int``, help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "design": ("gcs.cli.design", "synthesise the gain schedule and its certificate (LMIs)"),
    "verify": ("gcs.cli.verify", "check a gain schedule: exact mean-square test and Monte Carlo"),
    "sweep": ("gcs.cli.sweep", "margins of a gain schedule over a grid of scenario values"),
    "run": ("gcs.cli.run", "close the loop over MAVLink/UDP with one or more vehicles"),
    "demo": ("gcs.cli.demo", "vehicle + link emulator + ground station on loopback, one command"),
    "log": ("gcs.cli.log", "inspect MCAP logs (gcs log check RUN.mcap)"),
    "report": ("gcs.cli.report", "plots and a summary from a run's MCAP log"),
    "keygen": ("gcs.cli.keygen", "make a MAVLink 2 signing key file (--signing-key-file)"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gcs", description="the ground station's command line")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only == name:
            module = importlib.import_module(module_name)
            module.add_arguments(p)
            p.set_defaults(_module=module)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in args_list if not a.startswith("-")), None)
    parser = build_parser(first if first in SUBCOMMANDS else None)
    args = parser.parse_args(args_list)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(args._module.run(args))
    except UsageError as exc:
        print(f"gcs {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
