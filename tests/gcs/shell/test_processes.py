"""Child processes and the demo's loopback chain, with small stand-in programs."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

from gcs.errors import UsageError
from gcs.shell.processes import ChildProcess, LoopbackPlan, Programs, run_loopback

#: Stands in for sim-link, sim-vehicle and gcs run: writes its arguments to ROLE.json,
#: prints the start-up line the real program prints, and closes on SIGINT as they do.
STAND_IN = r"""
import json, signal, sys, time
# a runner that starts the suite in the background hands SIGINT on ignored; the real
# programs take it with their own handlers, and so does this stand-in
signal.signal(signal.SIGINT, signal.default_int_handler)
role, where, args = sys.argv[1], sys.argv[2], sys.argv[3:]
with open(f"{where}/{role}.json", "w") as f:
    json.dump(args, f)
if role == "broken-link":
    print("sim-link: bad.toml: plant: missing", file=sys.stderr, flush=True)
    sys.exit(2)
if role in ("link", "vehicle"):
    try:  # from the start-up line on, SIGINT is a clean stop
        if role == "link":
            print("sim-link: a=udpin:127.0.0.1:40001 b=udpin:127.0.0.1:40002", flush=True)
        else:
            print("sim-vehicle: out=" + args[args.index("--out") + 1], flush=True)
        time.sleep(60)
    except KeyboardInterrupt:
        print(f"{role}: closing", flush=True)
        sys.exit(0)
print("gcs run: v1 master=" + args[args.index("--master") + 1], flush=True)
if role == "failing-station":
    print("gcs run: gains: not finite", file=sys.stderr, flush=True)
    sys.exit(1)
print("gcs run: summary", flush=True)
"""


def python(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def test_wait_for_a_line_then_stop_cleanly() -> None:
    child = ChildProcess(
        "p",
        python(
            # the line inside the try: a stop may come as soon as it is printed
            "import signal, time\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "try:\n    print('ready port=4242', flush=True)\n    time.sleep(60)\n"
            "except KeyboardInterrupt:\n    print('stopped')"
        ),
    )
    assert child.wait_for(r"port=(\d+)", timeout_s=20).group(1) == "4242"
    assert child.running
    assert child.stop() == 0
    assert child.seen == ["ready port=4242", "stopped"]
    assert child.returncode == 0


def test_a_program_that_ignores_sigint_is_killed() -> None:
    child = ChildProcess(
        "stubborn",
        python(
            "import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            "print('up', flush=True)\ntime.sleep(60)"
        ),
    )
    child.wait_for("up", timeout_s=20)
    assert child.stop(timeout_s=0.5) == -9


def test_a_program_that_ends_before_its_line_is_said_with_what_it_said() -> None:
    child = ChildProcess(
        "sim-link", python("import sys\nprint('sim-link: x.toml: plant: missing', file=sys.stderr)")
    )
    with pytest.raises(UsageError, match=r"^sim-link did not start: sim-link: x\.toml: plant"):
        child.wait_for("never", timeout_s=20)
    assert child.returncode == 0


def test_a_silent_program_times_out() -> None:
    child = ChildProcess("quiet", python("import time\ntime.sleep(60)"))
    try:
        with pytest.raises(UsageError, match=r"^quiet did not start: no output$"):
            child.wait_for("never", timeout_s=0.3)
    finally:
        child.stop()


def test_much_on_stderr_does_not_block_the_program() -> None:
    child = ChildProcess(
        "chatty",
        python("import sys\nsys.stderr.write('x' * 1_000_000 + '\\nlast\\n')\nprint('done')"),
    )
    child.wait_for("^done$", timeout_s=30)
    # it ends by itself once stderr is read (a signal now could interrupt its exit and add
    # its own lines to the tail)
    child.proc.wait(30)
    child.stop()
    assert child.tail() == "last"


def test_every_line_comes_before_the_end() -> None:
    child = ChildProcess("counter", python("for i in range(500):\n    print(i)"))
    lines = list(child.lines_until(time.monotonic() + 30))
    assert lines == [str(i) for i in range(500)]
    assert not child.running


# --------------------------------------------------------------------------- the chain


def stand_ins(tmp_path: Path, station: str = "station", link: str = "link") -> Programs:
    script = tmp_path / "stand_in.py"
    script.write_text(STAND_IN)

    def program(role: str) -> tuple[str, ...]:
        return (sys.executable, str(script), role, str(tmp_path))

    return Programs(link=program(link), vehicle=program("vehicle"), station=program(station))


def args_of(tmp_path: Path, role: str) -> list[str]:
    args: list[str] = json.loads((tmp_path / f"{role}.json").read_text())
    return args


def test_the_chain_is_wired_and_stopped_cleanly(tmp_path: Path) -> None:
    plan = LoopbackPlan(
        scenario_path="s.toml",
        gains_path="g.json",
        duration_s=1.5,
        seed=7,
        headless=True,
        log_path="out/run.mcap",
        signing_key_path="k.key",
    )
    said: list[str] = []
    printed: list[str] = []
    result = run_loopback(plan, said.append, printed.append, stand_ins(tmp_path))
    assert result.station_returncode == 0 and not result.interrupted
    assert result.closing_lines == ("link: closing", "vehicle: closing")  # SIGINT, not a kill
    assert said == [
        "running s.toml for 1.5 s: sim-vehicle -> sim-link (a=40001, b=40002) -> gcs run"
    ]
    assert printed == ["gcs run: v1 master=udpout:127.0.0.1:40002", "gcs run: summary"]
    assert args_of(tmp_path, "link") == [
        "--scenario",
        "s.toml",
        "--a",
        "udpin:127.0.0.1:0",
        "--b",
        "udpin:127.0.0.1:0",
        "--seed",
        "7",
        "--log",
        "out/run.link.mcap",
    ]
    assert args_of(tmp_path, "vehicle") == [
        "--scenario",
        "s.toml",
        "--out",
        "udpout:127.0.0.1:40001",
        "--seed",
        "7",
        "--log",
        "out/run.vehicle.mcap",
        "--signing-key-file",
        "k.key",
    ]
    assert args_of(tmp_path, "station") == [
        "--scenario",
        "s.toml",
        "--gains",
        "g.json",
        "--master",
        "udpout:127.0.0.1:40002",
        "--duration",
        "1.5",
        "--log",
        "out/run.mcap",
        "--headless",
        "--signing-key-file",
        "k.key",
    ]


def test_a_failing_ground_station_is_said(tmp_path: Path) -> None:
    plan = LoopbackPlan("s.toml", "g.json", duration_s=1.0)
    said: list[str] = []
    result = run_loopback(plan, said.append, lambda _: None, stand_ins(tmp_path, "failing-station"))
    assert result.station_returncode == 1
    assert said[-1] == "ground station failed: gcs run: gains: not finite"
    assert result.closing_lines == ("link: closing", "vehicle: closing")
    assert "--log" not in args_of(tmp_path, "link") + args_of(tmp_path, "vehicle")


def test_a_link_that_does_not_start_stops_the_chain(tmp_path: Path) -> None:
    plan = LoopbackPlan("bad.toml", "g.json", duration_s=1.0)
    with pytest.raises(UsageError, match=r"^sim-link did not start: sim-link: bad\.toml: plant"):
        run_loopback(plan, lambda _: None, lambda _: None, stand_ins(tmp_path, link="broken-link"))
    assert not (tmp_path / "vehicle.json").exists()


def test_side_logs_lie_beside_the_ground_stations() -> None:
    plan = LoopbackPlan("s.toml", "g.json", 1.0, log_path="/logs/run.mcap")
    assert (plan.vehicle_log, plan.link_log) == ("/logs/run.vehicle.mcap", "/logs/run.link.mcap")
    assert LoopbackPlan("s.toml", "g.json", 1.0).vehicle_log is None
