"""The layers of the ground station, held by a test: each package imports only the layers
below it (docs/architecture.md draws them). A new import across the rules fails here and
says which module broke which rule."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.helpers import PROJECT_ROOT

#: top-level modules every layer may use: user errors, units and number formatting
FOUNDATION = {"errors", "units"}
#: package -> the gcs packages it may import besides itself and the foundation
ALLOWED: dict[str, set[str]] = {
    "errors": set(),
    "units": set(),
    "model": {"errors"},
    "wire": {"model", "errors"},
    "log": {"errors"},
    "control": {"model", "errors"},
    "verify": {"control", "model", "errors"},  # never the design it checks
    "design": {"verify", "control", "model", "errors"},
    "station": {"control", "model", "wire", "log", "errors"},
    "ui": {"station", "errors"},
    "report": {"station", "log", "errors"},
    "shell": {"station", "ui", "control", "model", "wire", "log", "errors"},
    "cli": {
        "shell",
        "report",
        "design",
        "verify",
        "station",
        "control",
        "model",
        "wire",
        "log",
        "errors",
    },
}
#: what the simulated vehicle may use of the ground station: the pure models, the wire,
#: the shared UDP endpoint and log writer (a real drone replaces it without gcs changing)
SIM_VEHICLE_ALLOWED = {
    "model",
    "wire",
    "log",
    "errors",
    "units",
    "shell.udp",
    "shell.signals",
    "cli.argtypes",
}


def _imports(path: Path) -> Iterator[tuple[int, str]]:
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module
        elif isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "gcs" and len(parts) > 1 else None


def _gcs_modules() -> list[Path]:
    return sorted((PROJECT_ROOT / "gcs").rglob("*.py"))


@pytest.mark.parametrize("path", _gcs_modules(), ids=lambda p: str(p.relative_to(PROJECT_ROOT)))
def test_gcs_imports_only_the_layers_below(path: Path) -> None:
    parts = path.relative_to(PROJECT_ROOT / "gcs").parts
    own = parts[0] if len(parts) > 1 else path.stem
    broken = []
    for line, module in _imports(path):
        assert not module.startswith("sim_vehicle"), f"{path.name}:{line}: gcs imports {module}"
        layer = _layer(module)
        if layer is None or layer == own or own == "__init__" or layer in FOUNDATION:
            continue
        if layer not in ALLOWED.get(own, set()):
            broken.append(f"line {line}: {own} may not import {module}")
    assert not broken, broken


def test_every_layer_has_its_rule() -> None:
    layers = {p.relative_to(PROJECT_ROOT / "gcs").parts[0] for p in _gcs_modules()}
    layers = {layer.removesuffix(".py") for layer in layers} - {"__init__"}
    assert layers == set(ALLOWED)


def test_the_vehicle_uses_only_the_pure_parts() -> None:
    broken = []
    for path in sorted((PROJECT_ROOT / "sim_vehicle").rglob("*.py")):
        for line, module in _imports(path):
            parts = module.split(".")
            if parts[0] != "gcs":
                continue
            if parts[1] not in SIM_VEHICLE_ALLOWED and ".".join(parts[1:3]) not in (
                SIM_VEHICLE_ALLOWED
            ):
                broken.append(f"{path.name}:{line}: {module}")
    assert not broken, broken
