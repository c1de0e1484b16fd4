"""The gains cache: its directory, its key (the design's sources, found from its imports),
its files, and designing once."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from gcs.design.cache import (
    DESIGN_ENTRY,
    PACKAGE_ROOT,
    GainsCache,
    cache_dir,
    design_digest,
    design_modules,
    gains_for,
)
from gcs.errors import UsageError
from gcs.model.scenario import load_scenario
from tests.helpers import PROJECT_ROOT, lqr_schedule

DEVICE = PROJECT_ROOT / "scenarios" / "device.toml"
TOY = PROJECT_ROOT / "tests" / "data" / "toy.toml"


def test_cache_dir_from_environment(tmp_path: Path) -> None:
    both = {"GCS_CACHE_DIR": str(tmp_path / "c"), "XDG_CACHE_HOME": str(tmp_path / "x")}
    assert cache_dir(both) == tmp_path / "c"
    assert cache_dir({"XDG_CACHE_HOME": str(tmp_path / "x")}) == tmp_path / "x" / "gimbal-ftc"
    assert cache_dir({"GCS_CACHE_DIR": ""}) == Path.home() / ".cache" / "gimbal-ftc"


# --------------------------------------------------------------------------- the key


def test_the_design_depends_on_its_whole_import_graph() -> None:
    modules = design_modules()
    # the modules a hand-kept list once left out
    for name in (
        "gcs.model.markov",
        "gcs.model.plant",
        "gcs.model.scenario",
        "gcs.model.faults",
        "gcs.model.linkmodel",
    ):
        assert name in modules, name
    for name in (DESIGN_ENTRY, "gcs", "gcs.design", "gcs.control.gains", "gcs.verify.loopcheck"):
        assert name in modules, name
    # nothing the design does not run (the cache itself, the online parts)
    for name in ("gcs.design.cache", "gcs.station.core", "gcs.shell.runtime", "gcs.ui.tui"):
        assert name not in modules, name
    assert all(path.is_file() for path in modules.values())


def test_every_module_the_design_runs_is_hashed() -> None:
    """A design (imports done at run time included) loads no module of the package that
    the key leaves out: the next dependency of the design cannot be forgotten."""
    script = (
        "import sys\n"
        "from gcs.design.designer import design\n"
        "from gcs.model.scenario import load_scenario\n"
        f"assert design(load_scenario({str(TOY)!r})).schedule is not None\n"
        "print('\\n'.join(m for m in sys.modules if m == 'gcs' or m.startswith('gcs.')))\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr
    loaded = set(res.stdout.split())
    assert DESIGN_ENTRY in loaded
    assert loaded <= set(design_modules()), sorted(loaded - set(design_modules()))


def test_every_form_of_import_is_followed(tmp_path: Path) -> None:
    pkg = tmp_path / "gcs"
    (pkg / "design").mkdir(parents=True)
    (pkg / "model").mkdir()
    files = {
        "__init__.py": "",
        "design/__init__.py": "",
        "design/designer.py": (
            "from gcs.model import plant\n"
            "from . import helper\n"
            "def later() -> None:\n"
            "    import gcs.model.faults\n"
        ),
        "design/helper.py": "from ..model.markov import Chain\n",
        "model/__init__.py": "",
        "model/plant.py": "import numpy\n",
        "model/faults.py": "",
        "model/markov.py": "Chain = object\n",
        "model/unused.py": "",
    }
    for name, text in files.items():
        (pkg / name).write_text(text)
    assert set(design_modules(pkg)) == {
        "gcs",
        "gcs.design",
        "gcs.design.designer",
        "gcs.design.helper",
        "gcs.model",
        "gcs.model.plant",
        "gcs.model.faults",
        "gcs.model.markov",
    }


def test_changing_any_design_module_changes_the_key(tmp_path: Path) -> None:
    copy = tmp_path / "gcs"
    shutil.copytree(PACKAGE_ROOT, copy, ignore=shutil.ignore_patterns("__pycache__"))
    base = design_digest(copy)
    assert base == design_digest()
    modules = design_modules(copy)
    assert len(modules) >= 15
    for name, path in modules.items():
        original = path.read_bytes()
        path.write_bytes(original + b"\n# changed\n")
        assert design_digest(copy) != base, name
        path.write_bytes(original)
    assert design_digest(copy) == base
    # a module the design does not run is not part of the key
    tui = copy / "ui" / "tui.py"
    tui.write_bytes(tui.read_bytes() + b"\n# changed\n")
    assert design_digest(copy) == base
    # a new dependency of the design is: the designer's text changes, and the set grows
    designer = copy / "design" / "designer.py"
    designer.write_text(designer.read_text() + "\nfrom gcs.ui import tui\n")
    assert "gcs.ui.tui" in design_modules(copy)
    assert design_digest(copy) != base


# --------------------------------------------------------------------------- the files


def test_entries_are_keyed_by_scenario_and_design(tmp_path: Path) -> None:
    scenario, schedule = lqr_schedule(str(DEVICE))
    cache = GainsCache(tmp_path / "cache", "a" * 64)
    assert cache.cached_gains(scenario) is None and cache.recorded_failure(scenario) is None
    path = cache.store_gains(scenario, schedule)
    assert path == cache.gains_path(scenario) and cache.cached_gains(scenario) == path
    assert json.loads(path.read_text())["scenario_fingerprint"] == scenario.fingerprint
    assert scenario.fingerprint in path.name and "a" * 12 in path.name
    # written whole: nothing but the entry is left in the directory
    assert [p.name for p in cache.directory.iterdir()] == [path.name]
    # another version of the design's code, another scenario: not served
    assert GainsCache(cache.directory, "b" * 64).cached_gains(scenario) is None
    toy = load_scenario(TOY)
    assert cache.cached_gains(toy) is None
    cache.store_failure(toy, "the design certifies no gain schedule (x)")
    assert cache.recorded_failure(toy) == "the design certifies no gain schedule (x)"
    assert cache.recorded_failure(scenario) is None


def test_scenarios_that_differ_only_in_the_faults_they_fly_share_one_entry(
    tmp_path: Path,
) -> None:
    scenario, schedule = lqr_schedule(str(DEVICE))
    outside = load_scenario(PROJECT_ROOT / "scenarios" / "device-fault-outside.toml")
    assert outside.name != scenario.name and outside.fingerprint == scenario.fingerprint
    cache = GainsCache(tmp_path / "cache", "a" * 64)
    path = cache.store_gains(scenario, schedule)
    assert cache.cached_gains(outside) == path
    # a scenario with another design section is another entry
    assert cache.cached_gains(load_scenario(TOY)) is None


def test_an_entry_that_does_not_load_is_not_served(tmp_path: Path) -> None:
    scenario, _ = lqr_schedule(str(DEVICE))
    cache = GainsCache(tmp_path, "c" * 64)
    cache.gains_path(scenario).write_text('{"version": 1')
    assert cache.cached_gains(scenario) is None


def test_cache_directory_that_cannot_be_made_is_one_line(tmp_path: Path) -> None:
    scenario, schedule = lqr_schedule(str(DEVICE))
    blocker = tmp_path / "file"
    blocker.write_text("")
    cache = GainsCache(blocker / "cache", "d" * 64)
    with pytest.raises(UsageError, match=r"file/cache: gains cache: cannot create .*GCS_CACHE_DIR"):
        cache.store_gains(scenario, schedule)


def test_gains_for_serves_what_is_cached_without_designing(tmp_path: Path) -> None:
    scenario, schedule = lqr_schedule(str(DEVICE))
    cache = GainsCache(tmp_path, design_digest())
    said: list[str] = []
    path = cache.store_gains(scenario, schedule)
    assert gains_for(scenario, said.append, cache) == (path, f"cached {path}")
    toy = load_scenario(TOY)
    cache.store_failure(toy, "the design certifies no gain schedule (y)")
    assert gains_for(toy, said.append, cache) == (None, "the design certifies no gain schedule (y)")
    assert said == []


def test_gains_for_designs_once_then_serves_the_cache(tmp_path: Path) -> None:
    toy = load_scenario(TOY)
    cache = GainsCache(tmp_path, design_digest())
    cache.gains_path(toy).write_text("not json")  # a broken entry is designed again
    said: list[str] = []
    path, why = gains_for(toy, said.append, cache)
    assert path == cache.gains_path(toy)
    assert why.startswith("designed in ") and why.endswith(f"cached {path}")
    assert said[0] == f"cached gains {path} no longer load; designing again"
    assert said[1] == f"designing gains for toy once (cached in {tmp_path})"
    assert any(line.startswith("age chains: ") for line in said)  # the design's progress
    assert gains_for(toy, said.append, cache) == (path, f"cached {path}")
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]
