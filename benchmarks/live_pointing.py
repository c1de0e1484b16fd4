"""Where the camera pointed in a live run: the true camera angle from the vehicle's log,
per reference step of the scenario, and the alarms and schedule switches of the ground
station's log.

    python benchmarks/live_pointing.py scenarios/device.toml run.mcap

reads ``run.mcap`` and ``run.vehicle.mcap`` (as ``gcs demo --log run.mcap`` writes them) and
prints, per step, the mean error of the true angle over the last second before the next
change (as a share of the step), the overshoot and the settling time
(:mod:`gcs.verify.pointing`), then the supervisor's fault alarms and the schedule switches
with their vehicle times.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import machine, table
from gcs.log.reader import read_log
from gcs.model.scenario import load_scenario
from gcs.verify.pointing import step_pointing, step_windows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario")
    parser.add_argument("log", help="the ground station's MCAP log (run.vehicle.mcap beside it)")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    truth_path = Path(args.log).with_suffix(".vehicle.mcap")
    for path in (Path(args.log), truth_path):
        if not path.is_file():
            raise SystemExit(f"live_pointing: {path}: no such log (gcs demo --log writes both)")
    samples: dict[int, float] = {}
    faults: list[tuple[float, str]] = []
    for m in read_log(truth_path).messages:
        if m.topic == "/truth/state":
            d = json.loads(m.data)
            if d["angle2_rad"] is not None:
                samples[int(d["sample"])] = float(d["angle2_rad"])
        elif m.topic == "/truth/faults":
            d = json.loads(m.data)
            faults.append((d["time_s"], f"theta {d['theta']} omega {d['omega']}"))
    first, last = min(samples), max(samples)
    camera = np.full(last + 1, np.nan)
    for k, v in samples.items():
        camera[k] = v
    camera[:first] = camera[first]
    duration = last * scenario.dt_s
    windows = step_windows(scenario.reference, duration)
    rows = []
    for w, p in zip(windows, step_pointing(camera, scenario.dt_s, windows), strict=True):
        settle = "not settled" if p.settling_s is None else f"{p.settling_s:.2f} s"
        rows.append(
            (
                f"{w.at_s:g} s",
                f"{w.size_rad:+.3f}",
                f"{100 * p.error_share:+.2f} %",
                f"{100 * p.overshoot_share:.1f} %",
                settle,
                f"{w.end_s - w.at_s:g} s",
            )
        )
    print(f"{args.log}: {scenario.name}, vehicle samples {first}..{last}; {machine()}")
    print(
        table(("step at", "step (rad)", "error, last 1 s", "overshoot", "settling", "held"), rows)
    )
    station = read_log(args.log)
    offset = None
    events = []
    for m in station.messages:
        d = json.loads(m.data)
        if m.topic.endswith("/sensor") and offset is None and d.get("kind") == "new":
            # the vehicle's clock at the log's clock: a packet's stamp at its receipt
            offset = d["stamp"] * scenario.dt_s - d["receive_s"]
        if m.topic.endswith("/supervisor/events") and d["kind"] in (
            "fault",
            "transition",
            "schedule",
        ):
            events.append((d["at_s"], d["kind"], d["reason"]))
    for time_s, what in faults:
        print(f"vehicle {time_s:7.2f} s  faults now {what}")
    for at_s, kind, reason in events:
        when = "" if offset is None else f"vehicle {at_s + offset:7.2f} s"
        print(f"{when}  {kind}: {reason}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
