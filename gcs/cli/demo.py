"""``gcs demo``: vehicle, link emulator and ground station on loopback, one command.

``gcs demo [--scenario F] [--duration S] [--headless] [--log PATH] [--seed N] [--report DIR]
[--signing-key-file KEY]``

1. Chooses the scenario: the one given, else ``paper.toml`` if the design certifies a gain
   schedule for it, else ``device.toml`` (the paper's faults with the device's full sensor
   report), and says which and why.
2. Gets its gains: designed once with ``gcs design`` and cached under the scenario's
   fingerprint (``$GCS_CACHE_DIR``, else ``$XDG_CACHE_HOME/gimbal-ftc``, else
   ``~/.cache/gimbal-ftc``); a scenario the design cannot certify is cached as such too.
3. Starts ``sim-link`` (both sides listening on OS-chosen ports), ``sim-vehicle`` sending to
   the link's vehicle side and ``gcs run`` sending to its ground-station side, as separate
   processes; ``gcs run`` shows the live display unless ``--headless``. With
   ``--signing-key-file`` the vehicle and the ground station sign their frames with that key
   (the link emulator forwards bytes and needs none).
4. Stops everything cleanly after ``--duration`` (or on Ctrl-C) and prints each process's
   summary line; with ``--log X.mcap``, the ground station's MCAP log is ready for
   ``gcs log check``, beside ``X.vehicle.mcap`` (the simulation's true state) and
   ``X.link.mcap`` (every decision of the link emulator).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib
import importlib.util
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from gcs.errors import UsageError
from gcs.model.scenario import Scenario, load_scenario
from gcs.wire.signing import KEY_FILE_HELP, load_key

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"
DEFAULT_CHOICES = ("paper.toml", "device.toml")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        default=None,
        help="scenario TOML (default: paper.toml if its design is certified, else device.toml)",
    )
    parser.add_argument(
        "--duration",
        type=float,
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
    parser.add_argument("--signing-key-file", default=None, metavar="PATH", help=KEY_FILE_HELP)


def cache_dir() -> Path:
    env = os.environ.get("GCS_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "gimbal-ftc"


def _say(line: str) -> None:
    print(f"gcs demo: {line}", flush=True)


def _gcs_command() -> list[str]:
    return [sys.executable, "-m", "gcs.cli.main"]


def _script(name: str) -> list[str]:
    path = Path(sys.executable).with_name(name)
    if path.exists():
        return [str(path)]
    module = {"sim-vehicle": "vehicle_main", "sim-link": "link_main"}[name]
    return [
        sys.executable,
        "-c",
        f"import sys; from sim_vehicle.cli import {module}; sys.exit({module}())",
    ]


def _design_arguments(scenario_path: str, output: str) -> list[str]:
    """``gcs design`` arguments for one scenario and output file (read from its parser)."""
    module = importlib.import_module("gcs.cli.design")
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    options = parser._option_string_actions
    out = next((o for o in ("--output", "--out", "--gains", "-o") if o in options), None)
    if out is None:
        raise UsageError("gcs design: no option for the output file (--output)")
    where = ["--scenario", scenario_path] if "--scenario" in options else [scenario_path]
    quiet = ["--quiet"] if "--quiet" in options else []
    return [*where, out, output, *quiet]


#: Modules whose code decides what ``gcs design`` produces (part of the cache key).
DESIGN_MODULES = (
    "design",
    "synthesis",
    "designmodel",
    "faultbox",
    "agechain",
    "loopcheck",
    "gains",
    "controller",
    "closedloop",
    "mss",
)


def design_version() -> str:
    """A digest of the design code, so a changed design is not served stale gains."""
    digest = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in DESIGN_MODULES:
        path = here / f"{name}.py"
        if path.exists():
            digest.update(path.read_bytes())
    return digest.hexdigest()[:8]


def cached(scenario: Scenario) -> tuple[Path, Path]:
    """Cache files of a scenario's gains: the schedule, and the record of a failed design."""
    base = cache_dir() / f"gains-{scenario.name}-{scenario.fingerprint}-{design_version()}"
    return base.with_suffix(".json"), base.with_suffix(".failed")


def default_cached() -> tuple[Scenario, Path] | None:
    """The default demo scenario and its gains if they are cached already (no design)."""
    for name in DEFAULT_CHOICES:
        scenario = load_scenario(SCENARIO_DIR / name)
        gains, failed = cached(scenario)
        if gains.exists() and _loads(gains, scenario):
            return scenario, gains
        if not failed.exists():
            return None
    return None


def gains_for(scenario: Scenario) -> tuple[Path | None, str]:
    """Cached gains of ``scenario`` (designing them if needed), or None with the reason."""
    gains, failed = cached(scenario)
    if gains.exists():
        if _loads(gains, scenario):
            return gains, f"cached {gains}"
        _say(f"cached gains {gains} no longer load; designing again")
        gains.unlink()
    if failed.exists():
        return None, failed.read_text().strip()
    gains.parent.mkdir(parents=True, exist_ok=True)
    if importlib.util.find_spec("gcs.cli.design") is None:
        return _design_in_process(scenario, gains, failed)
    _say(f"designing gains for {scenario.name} once (gcs design; cached in {gains.parent})")
    tmp = gains.with_suffix(".json.tmp")
    cmd = [*_gcs_command(), "design", *_design_arguments(scenario.path, str(tmp))]
    started = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    last = (proc.stderr.strip() or proc.stdout.strip() or "no output").splitlines()
    if proc.returncode == 0 and tmp.exists():
        tmp.replace(gains)
        return gains, f"designed in {time.monotonic() - started:.0f} s, cached {gains}"
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    if proc.returncode != 3:  # bad input or a crash: nothing to remember
        raise UsageError(f"gcs design {scenario.path} failed: {last[-1] if last else ''}")
    reason = "the design certifies no gain schedule"
    detail = next((line.strip() for line in reversed(last) if "failed at" in line), "")
    if detail:
        reason += f" ({detail})"
    failed.write_text(reason + "\n")
    return None, reason


def covers(scenario: Scenario, gains: Path) -> str | None:
    """Why the certified set misses the scenario's faults (None when it covers them)."""
    from gcs.control.gains import GainSchedule

    box = GainSchedule.load(gains, fingerprint=scenario.fingerprint).certified.box
    camera = scenario.plant.camera_output_index
    states = [scenario.faults.initial, *(e.state for e in scenario.faults.timeline)]
    for st in states:
        for i, theta in enumerate(st.theta):
            if not box.theta_min[i] - 1e-9 <= theta <= box.theta_max[i] + 1e-9:
                return (
                    f"actuator {i + 1} effectiveness {theta:g} outside the certified "
                    f"[{box.theta_min[i]:.3f}, {box.theta_max[i]:.3f}]"
                )
        omega = st.omega[camera]
        if not box.omega_min - 1e-9 <= omega <= box.omega_max + 1e-9:
            return (
                f"sensor effectiveness {omega:g} outside the certified "
                f"[{box.omega_min:.3f}, {box.omega_max:.3f}]"
            )
    nonlinear = (
        scenario.faults.actuator_nonlinearity.gain != 0.0
        or scenario.faults.sensor_nonlinearity.gain != 0.0
    )
    if nonlinear and box.sector_scale < 1.0:
        return f"nonlinearity sectors certified only x{box.sector_scale:.3f}"
    return None


def _loads(path: Path, scenario: Scenario) -> bool:
    try:
        from gcs.control.gains import GainSchedule

        GainSchedule.load(path, fingerprint=scenario.fingerprint)
    except (UsageError, ImportError):
        return False
    return True


def _design_in_process(scenario: Scenario, gains: Path, failed: Path) -> tuple[Path | None, str]:
    """The same design without the command line (when ``gcs design`` is not installed)."""
    try:
        design_module = importlib.import_module("gcs.design.designer")
    except ImportError:
        raise UsageError("gcs design is not available to make the gains") from None
    _say(f"designing gains for {scenario.name} once (cached in {gains.parent})")
    started = time.monotonic()
    report = design_module.design(scenario)
    if report.schedule is None:
        detail = "; ".join(f"{a.stage}: {a.detail}" for a in report.attempts[-1:])
        reason = f"the design certifies no gain schedule ({detail or 'no attempt passed'})"
        failed.write_text(reason + "\n")
        return None, reason
    tmp = gains.with_suffix(".json.tmp")
    report.schedule.save(tmp)
    tmp.replace(gains)
    return gains, f"designed in {time.monotonic() - started:.0f} s, cached {gains}"


def choose(args: argparse.Namespace) -> tuple[Scenario, Path]:
    if args.scenario is not None:
        scenario = load_scenario(args.scenario)
        gains, why = gains_for(scenario)
        if gains is None:
            raise UsageError(f"{args.scenario}: {why}")
        _say(f"scenario {args.scenario}; gains {why}")
        return scenario, gains
    reasons: list[str] = []
    fallback: tuple[Scenario, Path, str] | None = None
    for name in DEFAULT_CHOICES:
        scenario = load_scenario(SCENARIO_DIR / name)
        gains, why = gains_for(scenario)
        if gains is None:
            reasons.append(f"{name}: {why}")
            continue
        missing = covers(scenario, gains)
        if missing is None:
            note = "" if not reasons else f" (not {'; '.join(reasons)})"
            _say(f"scenario {name}: the design certifies its faults{note}; gains {why}")
            return scenario, gains
        reasons.append(f"{name}: certified set too small: {missing}")
        fallback = fallback or (scenario, gains, why)
    if fallback is not None:
        scenario, gains, why = fallback
        _say(
            f"scenario {Path(scenario.path).name}, although no default scenario is fully "
            f"certified ({'; '.join(reasons)}); gains {why}"
        )
        return scenario, gains
    raise UsageError("no default scenario has certified gains: " + "; ".join(reasons))


@dataclass
class _Child:
    name: str
    proc: subprocess.Popen[str]
    lines: queue.Queue[str] = field(default_factory=queue.Queue)
    seen: list[str] = field(default_factory=list)

    def wait_for(self, pattern: str, timeout_s: float = 20.0) -> re.Match[str]:
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.05)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            self.seen.append(line)
            m = regex.search(line)
            if m:
                return m
        raise UsageError(f"{self.name} did not start: {self.tail()}")

    def tail(self) -> str:
        err = ""
        if self.proc.poll() is not None and self.proc.stderr is not None:
            err = self.proc.stderr.read().strip()
        return (err or " | ".join(self.seen[-3:]) or "no output").splitlines()[-1]

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        while True:
            try:
                self.seen.append(self.lines.get_nowait())
            except queue.Empty:
                break


def _start(name: str, cmd: list[str], capture: bool = True) -> _Child:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE if capture else None,
        stderr=subprocess.PIPE if capture else None,
        text=True,
        env=env,
    )
    child = _Child(name, proc)
    if capture:

        def read() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                child.lines.put(line.rstrip("\n"))

        threading.Thread(target=read, daemon=True).start()
    return child


def run(args: argparse.Namespace) -> int:
    signing: list[str] = []
    if args.signing_key_file is not None:
        load_key(args.signing_key_file)  # a bad key file stops the demo before it starts
        signing = ["--signing-key-file", str(Path(args.signing_key_file).resolve())]
    scenario, gains = choose(args)
    duration = args.duration if args.duration is not None else scenario.duration_s
    if duration <= 0:
        raise UsageError("--duration: must be > 0")
    if args.report and not args.log:
        raise UsageError("--report: needs --log (the report is made from the log)")
    children: list[_Child] = []
    interrupted = False
    side_logs: dict[str, list[str]] = {"sim-link": [], "sim-vehicle": []}
    if args.log:
        # beside the ground station's log: the emulator's decisions and the true state
        stem = str(Path(args.log).with_suffix(""))
        side_logs = {
            "sim-link": ["--log", f"{stem}.link.mcap"],
            "sim-vehicle": ["--log", f"{stem}.vehicle.mcap"],
        }
    try:
        link = _start(
            "sim-link",
            [
                *_script("sim-link"),
                "--scenario",
                scenario.path,
                "--a",
                "udpin:127.0.0.1:0",
                "--b",
                "udpin:127.0.0.1:0",
                "--seed",
                str(args.seed),
                *side_logs["sim-link"],
            ],
        )
        children.append(link)
        m = link.wait_for(r"^sim-link: a=udpin:([\d.]+):(\d+) b=udpin:([\d.]+):(\d+)")
        a_port, b_port = m.group(2), m.group(4)
        vehicle = _start(
            "sim-vehicle",
            [
                *_script("sim-vehicle"),
                "--scenario",
                scenario.path,
                "--out",
                f"udpout:127.0.0.1:{a_port}",
                "--seed",
                str(args.seed),
                *side_logs["sim-vehicle"],
                *signing,
            ],
        )
        children.append(vehicle)
        vehicle.wait_for(r"^sim-vehicle: out=")
        cmd = [
            *_gcs_command(),
            "run",
            "--scenario",
            scenario.path,
            "--gains",
            str(gains),
            "--master",
            f"udpout:127.0.0.1:{b_port}",
            "--duration",
            str(duration),
            *signing,
        ]
        if args.log:
            cmd += ["--log", args.log]
        if args.headless:
            cmd.append("--headless")
        _say(
            f"running {scenario.name} for {duration:g} s: sim-vehicle -> sim-link "
            f"(a={a_port}, b={b_port}) -> gcs run"
        )
        # headless: collect its lines; with the display it owns the terminal
        station = _start("gcs run", cmd, capture=args.headless)
        children.append(station)
        deadline = time.monotonic() + duration + 30
        while station.proc.poll() is None and time.monotonic() < deadline:
            try:
                line = station.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            station.seen.append(line)
            print(line, flush=True)
        if station.proc.poll() is None:
            _say("ground station did not stop in time; stopping it")
        elif station.proc.returncode != 0 and args.headless:
            _say(f"ground station failed: {station.tail()}")
    except KeyboardInterrupt:
        interrupted = True
    finally:
        for child in reversed(children):
            with contextlib.suppress(KeyboardInterrupt):
                child.stop()
    for child in children[:2]:  # the vehicle's and the link's closing stats lines
        if child.seen and len(child.seen) > 1:
            print(child.seen[-1], flush=True)
    station_rc = children[-1].proc.returncode if len(children) == 3 else None
    if args.log:
        extra = " ".join(side_logs["sim-vehicle"][1:] + side_logs["sim-link"][1:])
        _say(
            f"log {args.log} (vehicle truth and link decisions: {extra}); check it with: "
            f"gcs log check {args.log}"
        )
    if interrupted:
        return 130
    if args.report and station_rc == 0:
        from gcs.cli.report import make_report

        summary, figures = make_report(args.log, args.report)
        _say(f"report {summary} ({len(figures)} figures)")
    return 0 if station_rc == 0 else 1
