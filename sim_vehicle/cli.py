"""Command lines: ``sim-vehicle`` (the simulated gimbal) and ``sim-link`` (the link emulator).

Bad input exits with status 2 and one line on stderr naming the file or option; SIGINT,
SIGTERM and ``--duration`` end a run cleanly with a one-line stats summary on stdout.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import math
import os
import selectors
import sys
from collections.abc import Callable, Coroutine, Iterator, Sequence
from typing import Any, TypeVar

from gcs.cli.argtypes import positive_float
from gcs.errors import UsageError
from gcs.model.scenario import load_scenario
from gcs.shell.udp import parse_connection
from gcs.wire.signing import KEY_FILE_HELP, load_key


def _announce(line: str) -> None:
    print(line, flush=True)


def _add_realtime(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--realtime",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="run at real-time priority (SCHED_FIFO 10), which keeps sample and "
        "delay timing within a fraction of a ms on a busy machine (default: "
        "when permitted, silently; --realtime warns when refused)",
    )


#: SCHED_FIFO priority asked for by --realtime (low: below kernel threads and audio).
REALTIME_PRIORITY = 10


@contextlib.contextmanager
def realtime_priority(prog: str, requested: bool | None) -> Iterator[bool]:
    """SCHED_FIFO for this thread and the threads it starts, restored afterwards.

    Our loops sleep between samples and packets, so a real-time priority costs the rest of
    the machine little but lets a wake-up preempt other work at once. ``requested``: True
    (warn when refused), None (try quietly), False (do not try).
    """
    if requested is False:
        yield False
        return
    try:
        previous = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
    except (AttributeError, OSError) as exc:
        if requested:
            print(
                f"{prog}: --realtime: not permitted ({exc}); running at normal priority",
                file=sys.stderr,
            )
        yield False
        return
    try:
        yield True
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, previous[0], previous[1])


def vehicle_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sim-vehicle",
        description="Simulated gimbal (MAVLink 2 over UDP, system 1, component 154).",
    )
    p.add_argument("--scenario", required=True, help="scenario TOML file")
    p.add_argument(
        "--out",
        required=True,
        help="udpout:HOST:PORT (send to a ground station or link emulator) or "
        "udpin:HOST:PORT (listen; port 0 lets the OS choose)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the sensors' noise and gyro-bias drift (recorded in the log)",
    )
    p.add_argument(
        "--exact-sensors",
        action="store_true",
        help="report the faulted outputs exactly, without the scenario's [sensor_errors]",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        help="stop after this many seconds of vehicle time (default: run on)",
    )
    p.add_argument("--log", default=None, help="write the ground truth to this MCAP file")
    p.add_argument("--signing-key-file", default=None, metavar="PATH", help=KEY_FILE_HELP)
    p.add_argument(
        "--failsafe",
        choices=("zero", "hold"),
        default="hold",
        help="safe state when no usable command came within the scenario's "
        "vehicle.command_timeout_s: hold the attitude with the gimbal's "
        "own encoder loop (default), or zero torque (the open-loop "
        "unstable gimbal then falls)",
    )
    p.add_argument(
        "--clock-jump",
        type=clock_jump,
        action="append",
        default=[],
        metavar="AT_S:JUMP_MS",
        help="at true time AT_S step the vehicle's clock (time_boot_ms, stamps, "
        "TIMESYNC) by JUMP_MS (negative: back; whole samples); repeatable. "
        "For testing how a ground station copes",
    )
    _add_realtime(p)
    return p


def clock_jump(text: str) -> tuple[float, float]:
    """``AT_S:JUMP_MS`` for ``--clock-jump``."""
    at, sep, jump = text.partition(":")
    try:
        at_s, jump_ms = float(at), float(jump)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected AT_S:JUMP_MS, got {text!r}") from None
    if not sep or not (math.isfinite(at_s) and math.isfinite(jump_ms)) or at_s < 0:
        raise argparse.ArgumentTypeError(f"expected AT_S:JUMP_MS with AT_S >= 0, got {text!r}")
    return at_s, jump_ms


def link_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sim-link",
        description="Link emulator: a UDP proxy between a vehicle (side a) and a ground "
        "station (side b). a->b uses the scenario's links.sc, b->a links.ca.",
    )
    p.add_argument(
        "--a",
        "--vehicle",
        dest="a",
        required=True,
        help="vehicle side, e.g. udpin:127.0.0.1:14550 (port 0: OS chooses)",
    )
    p.add_argument(
        "--b",
        "--gcs",
        dest="b",
        required=True,
        help="ground-station side, e.g. udpout:127.0.0.1:14551",
    )
    p.add_argument("--scenario", required=True, help="scenario TOML file (links.sc, links.ca)")
    p.add_argument("--seed", type=int, default=0, help="seed of the link models")
    p.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        help="stop after this many seconds (default: run on)",
    )
    p.add_argument("--log", default=None, help="write every decision to this MCAP file")
    _add_realtime(p)
    return p


#: The log writer thread holds the GIL while it encodes; with the default 5 ms switch
#: interval the real-time loop could wait that long for it. 0.25 ms keeps delays precise.
GIL_SWITCH_INTERVAL_S = 0.00025


T = TypeVar("T")


def run_precise(coro: Coroutine[Any, Any, T]) -> T:
    """Run ``coro`` on an event loop whose timers wake with microsecond resolution.

    The default selector on Linux (epoll) rounds every timeout up to a whole millisecond,
    which would make every delayed packet up to 1 ms late; select() takes microseconds and
    is as fast as epoll for the two or three sockets used here.
    """
    previous = sys.getswitchinterval()
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    try:
        with asyncio.Runner(
            loop_factory=lambda: asyncio.SelectorEventLoop(selectors.SelectSelector())
        ) as runner:
            return runner.run(coro)
    finally:
        sys.setswitchinterval(previous)


def _main(
    prog: str,
    argv: Sequence[str] | None,
    body: Callable[[argparse.Namespace], str],
    parser: argparse.ArgumentParser,
) -> int:
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        line = body(args)
    except UsageError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. the log file cannot be created
        where = exc.filename or "file"
        print(f"{prog}: {where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print(line, flush=True)
    return 0


def _vehicle(args: argparse.Namespace) -> str:
    from sim_vehicle.vehicle import ClockJump
    from sim_vehicle.vehicle_shell import VehicleShell, VehicleShellConfig

    scenario = load_scenario(args.scenario)
    if args.exact_sensors:
        scenario = dataclasses.replace(scenario, sensor_errors=None)
    spec = parse_connection(args.out, "--out")
    key = None if args.signing_key_file is None else load_key(args.signing_key_file)
    jumps = tuple(
        ClockJump(at_s, round(jump_ms / (scenario.dt_s * 1e3))) for at_s, jump_ms in args.clock_jump
    )
    config = VehicleShellConfig(
        scenario,
        spec,
        seed=args.seed,
        duration_s=args.duration,
        log_path=args.log,
        signing_key=key,
        failsafe=args.failsafe,
        clock_jumps=jumps,
    )
    with realtime_priority("sim-vehicle", args.realtime):
        shell = run_precise(VehicleShell(config, announce=_announce).run())
    return shell.stats_line()


def _link(args: argparse.Namespace) -> str:
    from sim_vehicle.link_shell import LinkShell, LinkShellConfig

    scenario = load_scenario(args.scenario)
    config = LinkShellConfig(
        scenario,
        parse_connection(args.a, "--a"),
        parse_connection(args.b, "--b"),
        seed=args.seed,
        duration_s=args.duration,
        log_path=args.log,
    )
    with realtime_priority("sim-link", args.realtime):
        shell = run_precise(LinkShell(config, announce=_announce).run())
    return shell.stats_line()


def vehicle_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sim-vehicle``."""
    return _main("sim-vehicle", argv, _vehicle, vehicle_parser())


def link_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sim-link``."""
    return _main("sim-link", argv, _link, link_parser())
