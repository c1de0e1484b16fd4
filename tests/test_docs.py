"""The documentation names what exists: every file path and every ``gcs.…`` / ``sim_vehicle.…``
name in README.md and docs/ resolves, so a move or a rename cannot leave the docs behind."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

from tests.helpers import PROJECT_ROOT

DOCS = sorted([PROJECT_ROOT / "README.md", *(PROJECT_ROOT / "docs").glob("*.md")])
PATH = re.compile(r"(?<![\w/.])((?:gcs|sim_vehicle|tests|benchmarks|scenarios|docs)/[\w/.-]+\.\w+)")
NAME = re.compile(r"(?<![\w/.])((?:gcs|sim_vehicle)(?:\.\w+)+)")


def _names(text: str) -> set[str]:
    # a name ends where the prose does: "gcs.station.core." at the end of a sentence
    names = {m.rstrip(".") for m in NAME.findall(text)}
    return {n for n in names if not _other_namespace(n)}


def _other_namespace(name: str) -> bool:
    """Names that are not Python: log schemas (``gcs.Codec``) and keys of the scenario's
    ``[gcs]`` table (``gcs.telemetry_timeout_s``)."""
    from gcs.model.scenario import load_scenario

    parts = name.split(".")
    if len(parts) != 2 or parts[0] != "gcs":
        return False
    settings = load_scenario(PROJECT_ROOT / "scenarios" / "device.toml").gcs
    return parts[1][:1].isupper() or hasattr(settings, parts[1])


def resolves(dotted: str) -> bool:
    """A module, or an attribute (a class, a function, a constant, a method) of one."""
    parts = dotted.split(".")
    for split in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        for attr in parts[split:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_paths_named_in_the_docs_exist(doc: Path) -> None:
    text = doc.read_text()
    missing = [p for p in set(PATH.findall(text)) if not (PROJECT_ROOT / p).exists()]
    assert not missing, f"{doc.name} names files that do not exist: {sorted(missing)}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_modules_and_names_in_the_docs_exist(doc: Path) -> None:
    text = doc.read_text()
    missing = sorted(n for n in _names(text) if not resolves(n))
    assert not missing, f"{doc.name} names what does not exist: {missing}"


def test_the_check_fails_on_a_stale_name() -> None:
    assert resolves("gcs.station.core.Station.handle_timer")
    assert not resolves("gcs.station.core.Station.no_such_method")
    assert not resolves("gcs.mcaplog")
