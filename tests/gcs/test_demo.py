from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from gcs import cmd_demo
from gcs.errors import UsageError
from gcs.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def seed(cache: Path, name: str, suffix: str, text: str) -> Path:
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    path = (cmd_demo.cached(scenario)[0] if suffix == ".json" else cmd_demo.cached(scenario)[1])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_cache_dir_from_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("GCS_CACHE_DIR", str(tmp_path / "c"))
    assert cmd_demo.cache_dir() == tmp_path / "c"
    monkeypatch.delenv("GCS_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert cmd_demo.cache_dir() == tmp_path / "x" / "gimbal-ftc"


@pytest.fixture(autouse=True)
def _any_gains_load(monkeypatch: pytest.MonkeyPatch) -> None:
    # the seeded files are placeholders: loading and the certified-set check are not tested
    monkeypatch.setattr(cmd_demo, "_loads", lambda path, scenario: True)
    monkeypatch.setattr(cmd_demo, "covers", lambda scenario, path: None)


def test_default_scenario_falls_back_to_device(monkeypatch: pytest.MonkeyPatch,
                                               tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("GCS_CACHE_DIR", str(tmp_path))
    seed(tmp_path, "paper", ".failed", "the design certifies no gain schedule (radius 1.03)")
    gains = seed(tmp_path, "device", ".json", "{}")
    scenario, path = cmd_demo.choose(argparse.Namespace(scenario=None))
    assert scenario.name == "device" and path == gains
    out = capsys.readouterr().out
    assert "scenario device.toml" in out and "paper.toml: the design certifies no" in out


def test_certified_set_too_small_is_said(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("GCS_CACHE_DIR", str(tmp_path))
    seed(tmp_path, "paper", ".json", "{}")
    seed(tmp_path, "device", ".json", "{}")
    monkeypatch.setattr(cmd_demo, "covers",
                        lambda scenario, path: None if scenario.name == "device"
                        else "sensor effectiveness 0.6 outside the certified [0.9, 1.0]")
    scenario, _ = cmd_demo.choose(argparse.Namespace(scenario=None))
    assert scenario.name == "device"
    assert "paper.toml: certified set too small: sensor" in capsys.readouterr().out


def test_paper_chosen_when_certified(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("GCS_CACHE_DIR", str(tmp_path))
    seed(tmp_path, "paper", ".json", "{}")
    scenario, _ = cmd_demo.choose(argparse.Namespace(scenario=None))
    assert scenario.name == "paper"


def test_given_scenario_without_gains_is_a_usage_error(monkeypatch: pytest.MonkeyPatch,
                                                       tmp_path: Path) -> None:
    monkeypatch.setenv("GCS_CACHE_DIR", str(tmp_path))
    seed(tmp_path, "paper", ".failed", "the design certifies no gain schedule")
    with pytest.raises(UsageError, match=r"paper\.toml: the design certifies no"):
        cmd_demo.choose(argparse.Namespace(scenario=str(SCENARIOS / "paper.toml")))
