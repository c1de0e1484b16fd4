from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from gcs.cli import demo
from gcs.errors import UsageError
from gcs.model.scenario import load_scenario
from tests.helpers import PROJECT_ROOT

SCENARIOS = PROJECT_ROOT / "scenarios"


def seed(cache: Path, name: str, suffix: str, text: str) -> Path:
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    path = demo.cached(scenario)[0] if suffix == ".json" else demo.cached(scenario)[1]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_cache_dir_from_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("GCS_CACHE_DIR", str(tmp_path / "c"))
    assert demo.cache_dir() == tmp_path / "c"
    monkeypatch.delenv("GCS_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert demo.cache_dir() == tmp_path / "x" / "gimbal-ftc"


@pytest.fixture(autouse=True)
def _any_gains_load(monkeypatch: pytest.MonkeyPatch) -> None:
    # the seeded files are placeholders: loading and the certified-set check are not tested
    monkeypatch.setattr(demo, "_loads", lambda path, scenario: True)
    monkeypatch.setattr(demo, "covers", lambda scenario, path: None)


def test_default_scenario_falls_back_to_device(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("GCS_CACHE_DIR", str(tmp_path))
    seed(tmp_path, "paper", ".failed", "the design certifies no gain schedule (radius 1.03)")
    gains = seed(tmp_path, "device", ".json", "{}")
    scenario, path = demo.choose(argparse.Namespace(scenario=None))
    assert scenario.name == "device" and path == gains
    out = capsys.readouterr().out
    assert "scenario device.toml" in out and "paper.toml: the design certifies no" in out


def test_certified_set_too_small_is_said(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("GCS_CACHE_DIR", str(tmp_path))
    seed(tmp_path, "paper", ".json", "{}")
    seed(tmp_path, "device", ".json", "{}")
    monkeypatch.setattr(
        demo,
        "covers",
        lambda scenario, path: (
            None
            if scenario.name == "device"
            else "sensor effectiveness 0.6 outside the certified [0.9, 1.0]"
        ),
    )
    scenario, _ = demo.choose(argparse.Namespace(scenario=None))
    assert scenario.name == "device"
    assert "paper.toml: certified set too small: sensor" in capsys.readouterr().out


def test_paper_chosen_when_certified(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("GCS_CACHE_DIR", str(tmp_path))
    seed(tmp_path, "paper", ".json", "{}")
    scenario, _ = demo.choose(argparse.Namespace(scenario=None))
    assert scenario.name == "paper"


def test_given_scenario_without_gains_is_a_usage_error(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("GCS_CACHE_DIR", str(tmp_path))
    seed(tmp_path, "paper", ".failed", "the design certifies no gain schedule")
    with pytest.raises(UsageError, match=r"paper\.toml: the design certifies no"):
        demo.choose(argparse.Namespace(scenario=str(SCENARIOS / "paper.toml")))
