"""False alarms of the station's in-set test: transitions to DEGRADED on links inside the
certified set, on the virtual clock (``tests.harness.VirtualLoop``: the station core and the
vehicle core with the scenario's link models, no sockets), with the designed gains.

Links (each for ``--minutes`` of virtual time, ``--seeds`` seeds, after the loop is closed):

- ``clean``: arrival 1, no delay (loopback, a router on a LAN);
- ``designed``: the scenario's own links, at the arrival the design certifies as its minimum;
- ``iid``: every delay mode within the bound equally likely, independently, at that arrival;
- ``at_bound``: every packet at the delay bound, at that arrival.

For each: transitions to DEGRADED (and per hour), assessments that said "outside" per
link, the share of time not ACTIVE, and the wall time the run took.

Usage: ``python benchmarks/false_alarms.py [--scenario F] [--gains G.json] [--minutes M]
[--seeds N]``
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the virtual harness lives with the tests

from benchmarks.common import load_gains, machine, table  # noqa: E402
from gcs.control.remote import RemoteController  # noqa: E402
from gcs.model.scenario import load_scenario  # noqa: E402
from gcs.verify.campaign import link_case  # noqa: E402
from tests.harness import Setup, VirtualLoop  # noqa: E402
from tests.helpers import without_script  # noqa: E402

CASES = ("clean", "designed", "iid", "at_bound")


class Tally:
    """Takes the station's log records as a log would, and keeps what this table needs."""

    def __init__(self) -> None:
        self.transitions: list[tuple[float, str, str]] = []
        self.outside = {"sc": 0, "ca": 0}
        self.assessed = {"sc": 0, "ca": 0}

    def write(self, topic: str, t_ns: int, record: dict[str, Any]) -> None:
        if topic.endswith("/supervisor/events") and record["kind"] == "transition":
            self.transitions.append((record["at_s"], record["target"], record["reason"]))
        for link in ("sc", "ca"):
            if topic.endswith(f"/link/{link}") and record["inside_certified_set"] is not None:
                self.assessed[link] += 1
                self.outside[link] += record["inside_certified_set"] is False


def run_case(scenario: Any, schedule: Any, case: str, seconds: float, seed: int) -> Tally:
    base = without_script(scenario)
    links = (
        base
        if case == "designed"
        else link_case(base, "perfect" if case == "clean" else case, schedule)
    )
    tally = Tally()
    setup = Setup(seed=seed, keep_all=False, certified_links=schedule.certified.link_sets(scenario))
    VirtualLoop(links, RemoteController(schedule), setup, log=tally).run(seconds)  # type: ignore[arg-type]
    return tally


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default=str(ROOT / "scenarios" / "device.toml"))
    p.add_argument("--gains")
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--seeds", type=int, default=1)
    args = p.parse_args()
    scenario = load_scenario(args.scenario)
    schedule, where = load_gains(scenario, args.gains)
    if schedule is None:
        print(f"false_alarms: no gains for {args.scenario}: {where}", file=sys.stderr)
        return 2
    sc_set, ca_set = schedule.certified.link_sets(scenario)
    print(f"# {machine()}")
    print(f"# gains: {where}; certified S/C {sc_set.describe()}; C/A {ca_set.describe()}")
    seconds = args.minutes * 60.0
    rows = []
    for case in CASES:
        degraded = outside_sc = outside_ca = assessed = 0
        not_active_s = 0.0
        started = time.perf_counter()
        for seed in range(args.seeds):
            tally = run_case(scenario, schedule, case, seconds, seed)
            active_at = next((t for t, target, _ in tally.transitions if target == "ACTIVE"), None)
            after = [
                (t, target) for t, target, _ in tally.transitions if active_at and t > active_at
            ]
            degraded += sum(1 for _, target in after if target == "DEGRADED")
            # time out of ACTIVE after the loop first closed
            state, since = "ACTIVE", active_at or 0.0
            for t, target in after:
                if state != "ACTIVE":
                    not_active_s += t - since
                state, since = target, t
            if state != "ACTIVE":
                not_active_s += seconds - since
            outside_sc += tally.outside["sc"]
            outside_ca += tally.outside["ca"]
            assessed += tally.assessed["sc"] + tally.assessed["ca"]
            print(f"{case} seed {seed}: {tally.transitions[:6]}", file=sys.stderr, flush=True)
        hours = args.seeds * seconds / 3600.0
        rows.append(
            (
                case,
                f"{args.seeds} x {args.minutes:g}",
                degraded,
                f"{degraded / hours:.1f}",
                f"{outside_sc} / {outside_ca} of {assessed}",
                f"{100.0 * not_active_s / (args.seeds * seconds):.2f} %",
                f"{time.perf_counter() - started:.0f}",
            )
        )
    print(
        table(
            (
                "link",
                "virtual min",
                "to DEGRADED",
                "per hour",
                "outside S/C / C/A",
                "not ACTIVE",
                "wall s",
            ),
            rows,
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
