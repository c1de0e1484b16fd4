"""A run as its logs tell it: the ground station's MCAP log and, beside it as ``gcs demo``
writes them, the vehicle's log of its true state.

Reads the JSON messages of the ground station's topics (see :mod:`gcs.station.records`; an
unfinished log is read to its last whole chunk) into one :class:`VehicleRun` per vehicle.
Times are the vehicle's clock (sample x dt) in seconds, but for the supervisor's states
(the ground station's log time since the log's start).
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs.errors import UsageError
from gcs.log.reader import LogContents, read_log


@dataclass
class LinkSeries:
    """One link's packets: (time_s, delay_samples) of received ones, times of lost ones."""

    name: str
    received: list[tuple[float, int]] = field(default_factory=list)
    lost_s: list[float] = field(default_factory=list)
    modes: list[tuple[float, int | None]] = field(default_factory=list)  #: mode per tick
    #: (time_s, loss rate) of the statistics' recent window, as the ground station saw it
    window_loss: list[tuple[float, float]] = field(default_factory=list)
    final: dict[str, Any] | None = None  #: the last logged statistics record


@dataclass
class VehicleRun:
    """What the report uses of one vehicle's topics."""

    name: str
    dt_s: float = 0.01
    sc: LinkSeries = field(default_factory=lambda: LinkSeries("sc"))
    ca: LinkSeries = field(default_factory=lambda: LinkSeries("ca"))
    #: per tick: time, reference, measured camera angle, estimated state vector
    ticks: list[tuple[float, float, float | None, tuple[float | None, ...]]] = field(
        default_factory=list
    )
    errors: list[float] = field(default_factory=list)
    states: list[tuple[float, str]] = field(default_factory=list)  #: (log time s, state)
    transitions: list[dict[str, Any]] = field(default_factory=list)
    processing_ms: list[float] = field(default_factory=list)
    skipped: int = 0
    truth: list[tuple[float, tuple[float | None, ...]]] = field(default_factory=list)
    #: The active controller's fault estimate per tick (``/V/faults``): time of its stamp,
    #: (omega, theta_1 ..), their standard deviations, the schedule flown.
    faults: list[tuple[float, tuple[float, ...], tuple[float, ...], int]] = field(
        default_factory=list
    )
    #: (time, schedule, reason) of each change of the schedule flown (``/V/schedule``).
    schedules: list[tuple[float, int, str]] = field(default_factory=list)
    #: (time, omega of the camera channel, theta ...) of the true faults, from the vehicle log.
    true_faults: list[tuple[float, tuple[float, ...]]] = field(default_factory=list)


@dataclass
class Run:
    """A run read from its logs: each vehicle's series, the log's metadata and time span,
    the vehicle's truth log when there was one, the writer's own counts."""

    path: str
    contents: LogContents
    vehicles: dict[str, VehicleRun]
    metadata: dict[str, str]
    span_s: float
    start_ns: int
    end_ns: int
    truth_path: str | None = None
    writer: dict[str, Any] | None = None

    @property
    def label(self) -> str:
        """The run's name in comparisons: ``stem (controller, scenario)``."""
        m = self.metadata
        return f"{Path(self.path).stem} ({m.get('controller', '?')}, {m.get('scenario', '?')})"


def _read(path: str) -> LogContents:
    p = Path(path)
    if not p.exists():
        raise UsageError(f"{path}: file: no such file")
    if not p.is_file():
        raise UsageError(f"{path}: file: not a regular file")
    try:
        contents = read_log(p)
    except OSError as exc:
        raise UsageError(f"{path}: file: {exc.strerror or exc}") from None
    if not contents.messages:
        why = contents.error or "no messages"
        raise UsageError(f"{path}: file: not a readable MCAP run log ({why})")
    return contents


def _decode(data: bytes) -> dict[str, Any] | None:
    try:
        value = json.loads(data)
    except ValueError:
        return None
    return value if isinstance(value, dict) else None


def load_run(path: str) -> Run:
    """Read a run's log (and the vehicle's truth log beside it, when there)."""
    contents = _read(path)
    vehicles: dict[str, VehicleRun] = {}
    raw: dict[str, dict[str, list[tuple[int, dict[str, Any]]]]] = defaultdict(
        lambda: defaultdict(list)
    )
    writer = None
    for m in contents.messages:
        data = _decode(m.data)
        if data is None:
            continue
        if m.topic == "/log/stats":
            writer = data
            continue
        parts = m.topic.strip("/").split("/", 1)
        if len(parts) == 2 and re.fullmatch(r"v\d+", parts[0]):
            raw[parts[0]][parts[1]].append((m.log_time_ns, data))
    if not raw:
        raise UsageError(f"{path}: file: no ground-station topics (/v1/...) in this log")
    start_ns = min(m.log_time_ns for m in contents.messages)
    end_ns = max(m.log_time_ns for m in contents.messages)
    for name, topics in sorted(raw.items()):
        vehicles[name] = _vehicle(name, topics, start_ns)
    run = Run(
        path=path,
        contents=contents,
        vehicles=vehicles,
        metadata=dict(contents.metadata.get("run", {})),
        span_s=(end_ns - start_ns) / 1e9,
        start_ns=start_ns,
        end_ns=end_ns,
        writer=writer,
    )
    truth = Path(path).with_suffix(".vehicle.mcap")
    if truth.exists() and len(vehicles) == 1:
        try:
            _add_truth(next(iter(vehicles.values())), read_log(truth))
            run.truth_path = str(truth)
        except OSError:
            pass
    return run


def _vehicle(
    name: str, topics: dict[str, list[tuple[int, dict[str, Any]]]], start_ns: int
) -> VehicleRun:
    v = VehicleRun(name)
    sensor = [d for _, d in topics.get("sensor", [])]
    for d in sensor:
        if d.get("stamp", 0) > 0 and d.get("time_boot_ms") is not None:
            v.dt_s = d["time_boot_ms"] / d["stamp"] / 1e3
            break
    dt = v.dt_s
    received: dict[int, int] = {}
    for d in sensor:
        # packets kept from before the clock was synchronised have no meaningful delay
        if d.get("kind") in ("new", "reordered", "reset"):
            received.setdefault(int(d["stamp"]), int(d["delay_samples"]))
    if received:
        v.sc.received = sorted((s * dt, d) for s, d in received.items())
        lo, hi = min(received), max(received)
        v.sc.lost_s = [s * dt for s in range(lo, hi + 1) if s not in received]
    sent = sorted({int(d["stamp"]) for _, d in topics.get("command", [])})
    first_use: dict[int, int] = {}
    for _, d in topics.get("delay_modes", []):
        t = d["tick_sample"] * dt
        v.sc.modes.append((t, d.get("sc_mode")))
        v.ca.modes.append((t, d.get("ca_age")))
        for stamp, delay in d.get("ca_first_use", []):
            first_use.setdefault(int(stamp), int(delay))
    if first_use:
        v.ca.received = sorted((s * dt, d) for s, d in first_use.items())
        newest = max(first_use)
        # commands after the newest first use may still be in flight: not counted lost
        v.ca.lost_s = [s * dt for s in sent if s not in first_use and s < newest]
    for link in (v.sc, v.ca):
        records = topics.get(f"link/{link.name}", [])
        if records:
            link.final = records[-1][1]
        link.window_loss = [
            (d["tick_sample"] * dt, d["window_loss_rate"])
            for _, d in records
            if d.get("window_loss_rate") is not None
        ]
    estimates = {
        d["tick_sample"]: tuple(d.get("estimate") or ()) for _, d in topics.get("estimator", [])
    }
    for _, d in topics.get("reference", []):
        s = d["tick_sample"]
        v.ticks.append((s * dt, d["reference_rad"], d.get("output_rad"), estimates.get(s, ())))
        if d.get("error_rad") is not None:
            v.errors.append(float(d["error_rad"]))
    for t_ns, d in topics.get("supervisor/state", []):
        v.states.append(((t_ns - start_ns) / 1e9, d["state"]))
    for t_ns, d in topics.get("supervisor/events", []):
        if d.get("kind") == "transition":
            v.transitions.append({"t_s": (t_ns - start_ns) / 1e9, **d})
    for _, d in topics.get("timing", []):
        v.processing_ms.append(float(d["processing_ms"]))
        v.skipped += int(d.get("skipped", 0))
    for _, d in topics.get("faults", []):
        if d.get("stamp") is None or d.get("omega") is None:
            continue
        values = (float(d["omega"]), *(float(t) for t in d["theta"]))
        stds = (float(d["omega_std"] or 0.0), *(float(t) for t in d["theta_std"]))
        v.faults.append((d["stamp"] * dt, values, stds, int(d["schedule"])))
    for _, d in topics.get("schedule", []):
        v.schedules.append((d["tick_sample"] * dt, int(d["schedule"]), str(d["reason"])))
    return v


#: The camera channel's place in the full sensor report (angle 1, rate 1, angle 2, rate 2).
CAMERA_OUTPUT = 2


def _add_truth(v: VehicleRun, contents: LogContents) -> None:
    for m in contents.messages:
        if m.topic == "/truth/faults":
            d = _decode(m.data)
            if d is not None:
                omega = d["omega"]
                camera = omega[CAMERA_OUTPUT] if len(omega) > CAMERA_OUTPUT else omega[0]
                v.true_faults.append((float(d["time_s"]), (camera, *d["theta"])))
            continue
        if m.topic != "/truth/state":
            continue
        d = _decode(m.data)
        if d is None:
            continue
        x = (d.get("angle1_rad"), d.get("rate1_rad_s"), d.get("angle2_rad"), d.get("rate2_rad_s"))
        v.truth.append((d["sample"] * v.dt_s, x))
