"""The designed loop over a link that degrades on a script: real processes on loopback.

Each case is a scenario ``tests/data/degrade_*.toml``: ``scenarios/device.toml`` (whose
gains are certified) with other ``[links]``, whose timelines and blackouts script the
degradation. The ground station runs ``gcs run`` with ``scenarios/device.toml`` and its
designed gains (the link it was designed for); the emulator and the vehicle run the case's
links. The test takes ``[links]`` from the case file and the rest from device.toml, so a
case stays "device.toml with other links" whatever device.toml becomes.

For each case the test checks

- that nothing crashed: every process exits 0, no traceback on stderr, no errors counted in
  the closing summary lines, and ``gcs log check`` passes;
- that the logs have it all: the emulator's decisions show the injected events in their
  interval, and the ground station's statistics count them;
- what the supervisor did (states and reasons, from the ground station's log) against what
  the certified set says it should do;
- the loop, from the vehicle's truth log: bounded (both angles within the amplitude the
  gains are certified for, ``output_bound_rad`` of their certified set: the sensor's
  sectors hold only there), and the camera's tracking error back to what the same
  controller achieves on the designed link in the virtual-clock model of the loop
  (``gcs.verify.simloop``), where the design certifies the link. Where it does not (losses
  past the design, blackouts), the outcome is measured and printed, not asserted.

Times are vehicle seconds (the emulator's link time starts with the vehicle's first
packet, so the scripted times are vehicle times too).
"""

from __future__ import annotations

import statistics
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from gcs.log.check import check_log
from tests.helpers import (
    PROJECT_ROOT,
    LoopRun,
    Transition,
    crash_signs,
    designed_gains,
    records,
    run_loop,
    supervisor_transitions,
)

#: generous: the first test may design the gains (a minute or two) in its setup
pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]

ROOT = PROJECT_ROOT
DEVICE = ROOT / "scenarios" / "device.toml"
DATA = ROOT / "tests" / "data"
DT_S = 0.01
#: The loop tracks "normally" when its RMS error is within this of the model's (the same
#: allowance as the runtime e2e test of the designed loop on the designed link).
RMS_FACTOR, RMS_SLACK_RAD = 1.3, 0.01


def compose(case: str, where: Path) -> str:
    """``scenarios/device.toml`` with the ``[links]`` tables (and the name, description and
    duration) of ``tests/data/degrade_CASE.toml``."""
    device = DEVICE.read_text()
    text = (DATA / f"degrade_{case}.toml").read_text()
    links = text[text.index("[links.sc]") : text.index("[reference]")]
    top = {
        line.split(" = ")[0]: line
        for line in text.splitlines()
        if line.startswith(("name = ", "description = ", "duration_s = "))
    }
    body = device[: device.index("[links.sc]")] + links + device[device.index("[reference]") :]
    lines = [top.get(line.split(" = ")[0], line) for line in body.splitlines()]
    path = where / f"{case}.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def device_gains() -> str:
    """The demo scenario's designed gains, cached as ``gcs demo`` does (designed the first
    time on a new machine: a minute or two)."""
    return str(designed_gains(DEVICE))


@pytest.fixture(scope="module")
def bound_rad(device_gains: str) -> float:
    """Largest true angle (either axis) of a loop that is still where its gains are
    certified: the output amplitude their certified set states."""
    from gcs.control.gains import GainSchedule
    from gcs.model.scenario import load_scenario

    schedule = GainSchedule.load(device_gains, fingerprint=load_scenario(DEVICE).fingerprint)
    bound = schedule.certified.output_bound_rad
    assert bound is not None, "the device design certifies no output amplitude"
    return bound


@dataclass(frozen=True)
class Nominal:
    """Camera tracking error of the designed loop on the designed link (virtual clock)."""

    camera_rad: list[list[float]]
    reference_rad: list[list[float]]

    def rms(self, from_s: float, to_s: float) -> float:
        a, b = round(from_s / DT_S), round(to_s / DT_S)
        per_seed = []
        for cam, ref in zip(self.camera_rad, self.reference_rad, strict=True):
            e = [c - r for c, r in zip(cam[a:b], ref[a:b], strict=True)]
            per_seed.append((sum(x * x for x in e) / len(e)) ** 0.5)
        return statistics.fmean(per_seed)


@pytest.fixture(scope="module")
def nominal(device_gains: str) -> Nominal:

    from gcs.control.gains import GainSchedule
    from gcs.control.remote import RemoteController
    from gcs.model.scenario import load_scenario
    from gcs.verify.campaign import loop_setup
    from gcs.verify.simloop import run_loop as model_loop

    sc = load_scenario(DEVICE)
    schedule = GainSchedule.load(device_gains, fingerprint=sc.fingerprint)
    setup = loop_setup(sc)
    cams, refs = [], []
    for seed in range(3):
        r = model_loop(setup, RemoteController(schedule), 20.0, seed, keep_trace=True)
        assert not r.diverged and r.camera_rad is not None and r.reference_rad is not None
        cams.append(r.camera_rad.tolist())
        refs.append(r.reference_rad.tolist())
    return Nominal(cams, refs)


# --------------------------------------------------------------------------- one run


@dataclass
class Outcome:
    """What one run did, from its three logs."""

    run: LoopRun
    transitions: list[Transition]
    sc_stats: list[dict[str, Any]]
    ca_stats: list[dict[str, Any]]
    truth: list[dict[str, Any]]
    applied: list[dict[str, Any]]
    decisions: dict[str, list[dict[str, Any]]]
    last_tick_s: float

    def states(self) -> list[tuple[float, str, str]]:
        return [(round(t.at_s, 2), t.target, t.reason) for t in self.transitions]

    def first(self, target: str, after_s: float = 0.0, reason: str = "") -> Transition | None:
        return next(
            (
                t
                for t in self.transitions
                if t.target == target and t.at_s >= after_s and reason in t.reason
            ),
            None,
        )

    def leaves_active(self, after_s: float, before_s: float) -> list[Transition]:
        """Transitions out of ACTIVE in ``[after_s, before_s)``."""
        return [
            t for t in self.transitions if t.source == "ACTIVE" and after_s <= t.at_s < before_s
        ]

    def final_state(self) -> str:
        return self.transitions[-1].target if self.transitions else "WAITING"

    def biggest_angle(self, to_s: float | None = None) -> float:
        return max(
            max(abs(s["angle1_rad"]), abs(s["angle2_rad"]))
            for s in self.truth
            if to_s is None or s["time_s"] < to_s
        )

    def tracking_rms(self, from_s: float, to_s: float) -> float:
        from gcs.model.scenario import load_scenario

        reference = load_scenario(DEVICE).reference
        e = [
            s["angle2_rad"] - reference.at(s["time_s"])
            for s in self.truth
            if from_s <= s["time_s"] < to_s
        ]
        assert len(e) > 0.9 * (to_s - from_s) / DT_S, (from_s, to_s, len(e))
        return (sum(x * x for x in e) / len(e)) ** 0.5

    def dropped(self, direction: str, reason: str, from_s: float, to_s: float) -> int:
        return sum(
            1
            for d in self.decisions[direction]
            if d["reason"] == reason and from_s <= d["link_time_s"] < to_s
        )

    def offered(self, direction: str, from_s: float, to_s: float) -> int:
        return sum(1 for d in self.decisions[direction] if from_s <= d["link_time_s"] < to_s)

    def outside_at(self, link: str) -> list[tuple[float, tuple[str, ...]]]:
        stats = self.sc_stats if link == "sc" else self.ca_stats
        return [
            (r["tick_sample"] * DT_S, tuple(r["violations"]))
            for r in stats
            if r["inside_certified_set"] is False
        ]

    def summary(self) -> str:
        return (
            f"states {self.states()}; max angle {self.biggest_angle():.3g} rad; "
            f"S/C loss {self.sc_stats[-1]['loss_rate']:.3f}, C/A loss "
            f"{self.ca_stats[-1]['loss_rate']:.3f}"
        )


def run_case(case: str, tmp_path: Path, gains: str, closed_by_s: float) -> Outcome:
    """Run a case for its scenario's ``duration_s`` of vehicle time.

    The case says something only if the loop was closed (ACTIVE) before its event, at
    ``closed_by_s``. On a loaded machine the clock sync now and then takes longer than that
    (``no clock sync within 2 s``): the case is then run once more, and says so.
    """
    out = _run_case_once(case, tmp_path / "run", gains)
    active = out.first("ACTIVE")
    if active is None or active.at_s >= closed_by_s:
        print(
            f"{case}: loop closed only at {None if active is None else round(active.at_s, 2)}"
            f" s, after {closed_by_s:g} s ({out.states()[:3]}): running the case again"
        )
        out = _run_case_once(case, tmp_path / "again", gains)
    return out


def _run_case_once(case: str, work: Path, gains: str) -> Outcome:
    from gcs.model.scenario import load_scenario

    work.mkdir(parents=True)
    links = compose(case, work)
    duration_s = load_scenario(links).duration_s
    run = run_loop(work, str(DEVICE), links, duration_s, gains=gains)
    signs = [s for r in run.results for s in crash_signs(r)]
    assert not signs, signs
    result = check_log(run.gcs_log)
    assert result.ok and result.contents.finished, result.problems[:5]
    assert check_log(run.link_log).ok and check_log(run.vehicle_log).ok
    transitions, last_tick_s = supervisor_transitions(run.gcs_log, duration_s, DT_S)
    # the vehicle's record up to the last sample the ground station ticked for
    truth = [s for s in records(run.vehicle_log, "/truth/state") if s["time_s"] <= last_tick_s]
    applied = [
        a for a in records(run.vehicle_log, "/truth/applied") if a["sample"] * DT_S <= last_tick_s
    ]
    decisions = {d: records(run.link_log, f"/link/{d}/decision") for d in ("sc", "ca")}
    return Outcome(
        run,
        transitions,
        records(run.gcs_log, "/v1/link/sc"),
        records(run.gcs_log, "/v1/link/ca"),
        truth,
        applied,
        decisions,
        last_tick_s,
    )


def assert_closes_loop(out: Outcome, before_s: float) -> None:
    """The loop was closed (ACTIVE) before the scripted event (at ``before_s``)."""
    active = out.first("ACTIVE")
    assert active is not None and active.at_s < before_s, out.states()


def assert_tracks(out: Outcome, nominal: Nominal, from_s: float, to_s: float) -> None:
    rms, model = out.tracking_rms(from_s, to_s), nominal.rms(from_s, to_s)
    print(f"tracking [{from_s:g}, {to_s:g}) s: rms {rms:.4f} rad, model {model:.4f} rad")
    assert rms < RMS_FACTOR * model + RMS_SLACK_RAD, (from_s, to_s, rms, model)


@pytest.fixture
def report(request: pytest.FixtureRequest) -> Iterator[list[str]]:
    """Lines printed at the end of a test (``pytest -s`` shows the measured numbers)."""
    lines: list[str] = []
    yield lines
    for line in lines:
        print(f"{request.node.name}: {line}")


# --------------------------------------------------------------------------- cases


def test_case_links_keep_the_device_fingerprint(tmp_path: Path) -> None:
    """Timelines, blackouts, bursts and duplicates are not part of the design: a case whose
    base links are device.toml's has its fingerprint, so the gains are accepted for it."""
    from gcs.model.scenario import load_scenario

    device = load_scenario(DEVICE).fingerprint
    for path in sorted(DATA.glob("degrade_*.toml")):
        case = path.stem.removeprefix("degrade_")
        composed = load_scenario(compose(case, tmp_path))
        assert (composed.fingerprint == device) == (case != "delay"), case
        assert composed.sc.timeline or composed.sc.blackouts or composed.ca.blackouts, case


def test_delay_to_the_bound_stays_active_and_past_it_degrades(
    tmp_path: Path, device_gains: str, nominal: Nominal, bound_rad: float, report: list[str]
) -> None:
    """Delays grow to the bound (3 samples, the worst completion) from 2.5 s: a vertex of
    the certified set, so ACTIVE, bounded and tracking as designed. From 5 s to 6.5 s 30 %
    of packets take 4 or 5 samples: DEGRADED ("later than tau_max"), ACTIVE again once the
    window has cleared. (Past the bound the loop is not certified: measured only.)"""
    out = run_case("delay", tmp_path, device_gains, closed_by_s=2.0)
    report.append(out.summary())
    # the emulator delayed packets past the bound in [5, 6.5) only
    late = [d for d in out.decisions["sc"] if d["mode"] > 3]
    times = [d["link_time_s"] for d in late]
    assert len(late) > 50 and min(times) >= 4.95 and max(times) < 6.55, times[:3]
    # ... and the ground station counted those of the sensor packets that came
    truth = sum(1 for d in late if d["msg_id"] == 285 and not d["dropped"])
    beyond = out.sc_stats[-1]["delay_histogram"][-1]
    assert truth > 20 and abs(beyond - truth) <= max(5, 0.1 * truth), (beyond, truth)
    assert_closes_loop(out, 2.0)
    assert not out.leaves_active(0.0, 5.0), out.states()
    degraded = out.first("DEGRADED", 5.0, "later than tau_max")
    assert degraded is not None and degraded.at_s < 7.0, out.states()
    recovered = out.first("ACTIVE", degraded.at_s)
    assert recovered is not None and out.final_state() == "ACTIVE", out.states()
    report.append(
        f"DEGRADED at {degraded.at_s:.2f} s, ACTIVE again at {recovered.at_s:.2f} s; "
        f"{beyond} S/C packets counted past tau_max (emulator: {truth})"
    )
    assert out.biggest_angle(5.0) < bound_rad, out.biggest_angle(5.0)
    assert_tracks(out, nominal, 2.0, 5.0)
    report.append(
        f"past the bound and after: max angle {out.biggest_angle():.3g} rad, "
        f"tracking rms [8, {out.last_tick_s - 0.5:g}) s "
        f"{out.tracking_rms(8.0, out.last_tick_s - 0.5):.4f} rad "
        f"(model on the designed link {nominal.rms(8.0, out.last_tick_s - 0.5):.4f})"
    )


def test_arrival_falling_to_0_3_degrades_and_recovers(
    tmp_path: Path, device_gains: str, nominal: Nominal, bound_rad: float, report: list[str]
) -> None:
    """Arrival on both links 0.7 (designed), 0.5 from 2.5 s, 0.3 from 4 s, 0.7 again from
    5.5 s: DEGRADED for loss while the window holds the losses, ACTIVE again after. Past
    the design the loop is not certified: its outcome is measured, not asserted."""
    out = run_case("arrival", tmp_path, device_gains, closed_by_s=1.5)
    report.append(out.summary())
    for d in ("sc", "ca"):
        lost = out.dropped(d, "loss", 4.0, 5.5) / out.offered(d, 4.0, 5.5)
        assert 0.6 < lost < 0.8, (d, lost)
    assert_closes_loop(out, 1.5)
    assert not out.leaves_active(0.0, 2.5), out.states()
    degraded = out.first("DEGRADED", 2.5, "loss")
    assert degraded is not None and degraded.at_s < 6.5, out.states()
    recovered = out.first("ACTIVE", degraded.at_s)
    assert recovered is not None and out.final_state() == "ACTIVE", out.states()
    report.append(
        f"DEGRADED at {degraded.at_s:.2f} s ({degraded.reason}), ACTIVE again at "
        f"{recovered.at_s:.2f} s"
    )
    assert out.biggest_angle(2.5) < bound_rad
    # from 0.5 s after the loop must have closed: a loop closed late on a busy machine
    # starts further from the step at 1 s than the model, which is closed from the start
    assert_tracks(out, nominal, 2.0, 2.5)
    report.append(f"past the design and after: max angle {out.biggest_angle():.3g} rad")


def test_bursts_inside_the_mean_loss_stay_active(
    tmp_path: Path, device_gains: str, nominal: Nominal, report: list[str]
) -> None:
    """Gilbert-Elliott bursts on both links from 2.5 s to 6.5 s (mean 4 packets), mean loss
    0.24: inside the designed loss, so the certified-set test keeps the link inside,
    although the losses come in runs (the test does not look at runs, and the design
    assumes independent losses: the loop's outcome is measured, not asserted)."""
    out = run_case("bursts", tmp_path, device_gains, closed_by_s=2.5)
    report.append(out.summary())
    for d in ("sc", "ca"):
        bursts = out.dropped(d, "burst", 2.5, 6.5)
        assert bursts > 0.1 * out.offered(d, 2.5, 6.5), (d, bursts)
        assert out.dropped(d, "burst", 0.0, 2.49) == out.dropped(d, "burst", 6.51, 99.0) == 0
    assert_closes_loop(out, 2.5)
    report.append(
        f"outside verdicts: S/C {len(out.outside_at('sc'))}, C/A {len(out.outside_at('ca'))}"
    )
    assert not out.leaves_active(0.0, 99.0), out.states()
    end = out.last_tick_s - 0.5
    report.append(
        f"max angle {out.biggest_angle():.3g} rad; tracking rms [7.5, {end:g}) s "
        f"{out.tracking_rms(7.5, end):.4f} rad (model on the designed link "
        f"{nominal.rms(7.5, end):.4f})"
    )


BLACKOUT_S = (3.0, 5.0)


@pytest.mark.parametrize("which", ["sc", "ca", "both"])
def test_blackout_is_seen_and_left(
    which: str, tmp_path: Path, device_gains: str, report: list[str]
) -> None:
    """A 2 s blackout of one link or both, from 3 s. The ground station must see it: no
    telemetry (S/C) is LINK_LOST, commands not used (C/A) take the link out of the set;
    after it, the window holds the blackout's losses (DEGRADED) until it has cleared."""
    out = run_case(f"blackout_{which}", tmp_path, device_gains, closed_by_s=BLACKOUT_S[0])
    report.append(out.summary())
    start, end = BLACKOUT_S
    for d in ("sc", "ca"):
        blacked = out.dropped(d, "blackout", 0.0, 99.0)
        expected = out.offered(d, start, end) if which in (d, "both") else 0
        assert blacked == expected and (expected == 0 or expected > 50), (d, blacked, expected)
        assert out.dropped(d, "blackout", start, end) == blacked
    assert_closes_loop(out, BLACKOUT_S[0])
    assert not out.leaves_active(0.0, start), out.states()
    if which in ("sc", "both"):
        lost = out.first("LINK_LOST", start, "no telemetry")
        assert lost is not None and lost.at_s < end, out.states()
        back = next(
            (t for t in out.transitions if t.source == "LINK_LOST" and t.at_s >= lost.at_s), None
        )
        assert back is not None and back.at_s >= end - 0.05, out.states()
        degraded = out.first("DEGRADED", end - 0.05, "SC: loss")
        assert degraded is not None, out.states()
    else:
        degraded = out.first("DEGRADED", start, "CA:")
        assert degraded is not None and degraded.at_s < end + 1.0, out.states()
    recovered = out.first("ACTIVE", degraded.at_s)
    assert recovered is not None and out.final_state() == "ACTIVE", out.states()
    report.append(
        f"DEGRADED at {degraded.at_s:.2f} s ({degraded.reason}), ACTIVE again at "
        f"{recovered.at_s:.2f} s"
    )
    safe = sum(1 for a in out.applied if a["mode"] == "safe" and start <= a["sample"] * DT_S)
    report.append(
        f"vehicle safe samples from {start:g} s: {safe}; max angle before "
        f"{start:g} s {out.biggest_angle(start):.3g} rad, overall "
        f"{out.biggest_angle():.3g} rad"
    )


def test_reordering_and_duplication_only_stay_active(
    tmp_path: Path, device_gains: str, nominal: Nominal, bound_rad: float, report: list[str]
) -> None:
    """From 2 s no losses and 20 % duplicates; the random delay modes reorder packets.
    Nothing is lost, nothing leaves the certified set: ACTIVE throughout, tracking as on
    the designed link."""
    out = run_case("reorder", tmp_path, device_gains, closed_by_s=2.0)
    report.append(out.summary())
    for d in ("sc", "ca"):
        assert out.dropped(d, "loss", 2.01, 99.0) == 0
        dups = sum(1 for x in out.decisions[d] if x["duplicate"] and x["link_time_s"] >= 2.0)
        assert dups > 0.1 * out.offered(d, 2.0, 99.0), (d, dups)
    sc = out.sc_stats[-1]
    assert sc["duplicates"] > 100 and sc["reordered"] > 50, sc
    # nothing lost; a packet that left the emulator at the bound (30 ms) and was held a few
    # ms more by a busy machine counts as later than the bound, which the window counts as
    # lost: a handful in its 500, against 0.3 for the designed link's losses
    assert sc["window_loss_rate"] <= 0.01, sc
    assert_closes_loop(out, 2.0)
    assert not out.leaves_active(0.0, 99.0), out.states()
    assert out.biggest_angle() < bound_rad
    assert_tracks(out, nominal, 3.0, out.last_tick_s - 0.5)
    report.append(
        f"S/C duplicates {sc['duplicates']}, reordered {sc['reordered']}; C/A "
        f"window loss {out.ca_stats[-1]['window_loss_rate']:.3f}"
    )
