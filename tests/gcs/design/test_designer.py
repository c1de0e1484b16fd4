"""A fast design on a toy case, its certificate, and the command line around it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs.control.gains import GainSchedule
from gcs.design.designer import design
from gcs.design.jumpmodel import DesignModel
from gcs.design.robust import certify_links
from gcs.design.synthesis import Weights, box_vertices, synthesize, unique_rows
from gcs.model.agechain import build_age_chain, build_polytope_chain
from gcs.model.markov import any_chain
from gcs.model.scenario import load_scenario
from tests.helpers import PROJECT_ROOT

ROOT = PROJECT_ROOT
TOY = ROOT / "tests" / "data" / "toy.toml"


@pytest.fixture(scope="module")
def toy_design() -> GainSchedule:
    report = design(load_scenario(TOY))
    assert report.schedule is not None, report.attempts
    return report.schedule


def test_toy_design_certifies_the_whole_requested_set(toy_design: GainSchedule) -> None:
    c = toy_design.certified.box
    assert (c.fault_scale, c.sector_scale) == (1.0, 1.0)
    assert toy_design.certificate["analysis"]["status"] == "optimal"
    assert toy_design.certificate["loop"]["radius_max"] < 1.0
    # gains differ by age mode: they switch with the delay
    gains = toy_design.gain_matrices()
    assert len(gains) == 4
    assert not np.allclose(gains[0], gains[3])


def test_gains_file_round_trip_and_fingerprint(toy_design: GainSchedule, tmp_path: Path) -> None:
    path = tmp_path / "g.json"
    toy_design.save(path)
    again = GainSchedule.load(path, toy_design.scenario_fingerprint)
    assert again == toy_design
    with pytest.raises(Exception, match="scenario_fingerprint"):
        GainSchedule.load(path, "0" * 16)


def test_certificate_rejects_gains_that_do_not_stabilise() -> None:
    s = load_scenario(TOY)
    ad, bd = s.plant.discrete()
    model = DesignModel(ad, bd, s.dt_s, 4)
    chain = build_age_chain(s.ca.settings.delay_modes.uniform_completion(), 0.9, 4)
    agg = chain.aggregated()
    rows = [unique_rows([agg[i]]) for i in range(5)]
    vertices = box_vertices((0.85, 0.85), (1.0, 1.0))
    links = build_polytope_chain(any_chain(s.ca.settings.tau_max + 1), 0.9, 4)
    zero = [np.zeros((2, model.n_z))] * 4
    assert not certify_links(model, zero, links, vertices, Weights()).feasible
    syn = synthesize(model, rows, vertices, Weights())
    assert syn.gains is not None
    assert certify_links(model, syn.gains, links, vertices, Weights()).feasible


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )


def test_cli_refuses_the_printed_paper_matrices_in_one_line(tmp_path: Path) -> None:
    res = run_cli("design", "scenarios/paper-as-printed.toml", "-o", str(tmp_path / "g.json"))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "paper-as-printed.toml" in lines[0] and "links.sc.delay_modes" in lines[0]
    assert "row 2" in lines[0] and "1.6" in lines[0]
    assert "Traceback" not in res.stderr


def test_cli_design_then_verify_json(tmp_path: Path) -> None:
    gains = tmp_path / "toy.json"
    res = run_cli("design", str(TOY), "-o", str(gains))
    assert res.returncode == 0, res.stderr
    assert "certified: the whole requested set" in res.stdout
    res = run_cli(
        "verify",
        str(TOY),
        "--gains",
        str(gains),
        "--runs",
        "2",
        "--seed",
        "3",
        "--duration",
        "3",
        "--json",
        "--workers",
        "1",
    )
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["mss"]["radius_max"] < 1.0
    # the certified C/A set is every chain on delays 0..1 at arrival 0.9..1: its 4 vertex
    # laws at both arrivals, 6 distinct once reduced, and the scenario's one completion;
    # each at 2 x 2 actuator x 2 sensor vertices and both ends of the S/C arrival range
    assert out["mss"]["ca_links_tested"] == 7
    assert out["mss"]["cases"] == 7 * 8 * 2
    assert out["mss"]["links"]["ca"] == "delays 0..1 samples in any Markov pattern, arrival 0.9..1"
    for name in ("ftc", "conventional", "ideal"):
        assert out["controllers"][name]["runs"] == 2
    assert out["controllers"]["ftc"]["diverged"] == 0
    assert out["controllers"]["ftc"]["rms"] > 0


def test_cli_verify_refuses_gains_of_another_scenario(
    tmp_path: Path, toy_design: GainSchedule
) -> None:
    path = tmp_path / "g.json"
    toy_design.save(path)
    res = run_cli("verify", "scenarios/device.toml", "--gains", str(path), "--runs", "1")
    assert res.returncode == 2
    assert "scenario_fingerprint" in res.stderr and "Traceback" not in res.stderr


def test_demo_scenario_certifies_its_whole_set_with_its_weights() -> None:
    """device.toml's weights certify the whole fault box with the full sectors (the
    design ``gcs demo`` flies; cached, as the demo caches it)."""
    from gcs.design.cache import gains_for
    from gcs.design.choice import SCENARIO_DIR

    scenario = load_scenario(SCENARIO_DIR / "device.toml")
    assert scenario.design.state_weights is not None
    path, reason = gains_for(scenario)
    assert path is not None, reason
    schedule = GainSchedule.load(path, fingerprint=scenario.fingerprint)
    box = schedule.certified.box
    assert (box.fault_scale, box.sector_scale) == (1.0, 1.0)
    assert schedule.certificate["loop"]["radius_max"] < 0.998


class _StopsAfterOne:
    """An executor that finishes one item, then is interrupted (Ctrl-C)."""

    def run(self, work, shared, items):  # type: ignore[no-untyped-def]
        first, *_ = items
        yield first, work(shared, first)
        raise KeyboardInterrupt

    def close(self) -> None:
        pass


def test_an_exact_test_stopped_half_way_says_what_it_has(toy_design: GainSchedule) -> None:
    from gcs.verify.campaign import exact_mss

    out = exact_mss(toy_design, load_scenario(TOY), executor=_StopsAfterOne())  # type: ignore[arg-type]
    assert out["stopped"] is True
    assert out["cases"] == 8 * 2  # one chain's gain vertices at both S/C arrivals
    assert out["cases_total"] == 7 * 8 * 2
    assert out["ca_links_tested"] == 1
    assert out["radius_max"] < 1.0
    assert out["stable"] is None  # the cases not run may still fail


def test_an_exact_test_that_fails_names_every_case_that_failed(
    toy_design: GainSchedule,
) -> None:
    """Gains asked to hold for ten times the actuator gain they were designed for: the
    cases past 1 are listed, worst first, and the table names them."""
    from dataclasses import replace

    from gcs.verify.campaign import exact_mss
    from gcs.verify.outcome import Verification

    box = toy_design.certified.box
    far = replace(box, theta_max=tuple(10 * t for t in box.theta_max))
    schedule = replace(toy_design, certified=replace(toy_design.certified, box=far))
    out = exact_mss(schedule, load_scenario(TOY), executor=_StopsAfterOne())  # type: ignore[arg-type]
    failing = out["not_stable"]
    assert out["stable"] is False and failing
    assert len(failing) < out["cases"]  # the designed end of the box still holds
    radii = [case["radius"] for case in failing]
    assert min(radii) >= 1.0 and radii == sorted(radii, reverse=True)
    assert failing[0] == out["worst"] and radii[0] == out["radius_max"]
    designed_top = max(box.actuator_max)
    assert all(max(case["actuator_gain"]) > designed_top for case in failing)
    lines = Verification(out, {}).table_lines()
    assert f"radius {radii[0]:.4f} on C/A {failing[0]['ca_link']}" in "\n".join(lines)
