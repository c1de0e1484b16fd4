"""The gains cache: designed gain schedules and the records of failed designs, on disk.

A design takes minutes, so ``gcs demo`` (and the tests and benchmarks that fly the demo's
gains) design a scenario once and keep the result. An entry is keyed by the scenario's
fingerprint (the parts of the scenario a schedule depends on, not its name: scenarios that
differ only in the faults they fly, such as ``device.toml`` and ``device-fault-outside.toml``,
share one design) and by a digest of the source
of every module the design runs: that set is read from the import graph of
:mod:`gcs.design.designer` (transitively, within :mod:`gcs`), not kept by hand, so a change
to any module the design uses is designed anew rather than served stale gains.

The directory is ``$GCS_CACHE_DIR``, else ``$XDG_CACHE_HOME/gimbal-ftc``, else
``~/.cache/gimbal-ftc``. Files are written whole or not at all (a temporary file renamed
into place), so a design killed half-way or two demos designing at once leave no torn entry.
"""

from __future__ import annotations

import ast
import hashlib
import os
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from gcs.control.gains import GainSchedule
from gcs.design.designer import design
from gcs.design.outcome import failure_reason
from gcs.errors import UsageError
from gcs.model.scenario import Scenario

#: Root of the :mod:`gcs` package's sources.
PACKAGE_ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "gcs"
#: The module whose import graph decides what the design depends on.
DESIGN_ENTRY = "gcs.design.designer"
#: Hex digits of the design digest in a cache file's name.
DIGEST_CHARS = 12

Progress = Callable[[str], None]


def cache_dir(environ: Mapping[str, str] | None = None) -> Path:
    """The cache directory: ``$GCS_CACHE_DIR``, else ``$XDG_CACHE_HOME/gimbal-ftc``, else
    ``~/.cache/gimbal-ftc`` (``environ`` defaults to the process environment)."""
    env = os.environ if environ is None else environ
    if env.get("GCS_CACHE_DIR"):
        return Path(env["GCS_CACHE_DIR"])
    xdg = env.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "gimbal-ftc"


# --------------------------------------------------------------------------- the key


def module_file(name: str, root: Path = PACKAGE_ROOT) -> Path | None:
    """Source file of module ``name`` of the package at ``root`` (None: no such module)."""
    parts = name.split(".")[1:]
    base = root.joinpath(*parts)
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _imported(tree: ast.Module, name: str, is_package: bool, root: Path) -> set[str]:
    """The package's modules that one module's code imports (anywhere in it, so imports
    inside functions count), with the packages around them (importing runs them too)."""
    found: set[str] = set()
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                here = name.split(".") if is_package else name.split(".")[:-1]
                anchor = here[: len(here) - node.level + 1]
                base = ".".join([*anchor, *([node.module] if node.module else [])])
            else:
                base = node.module or ""
            # ``from gcs.model import faults`` imports the module gcs.model.faults
            targets = [base, *(f"{base}.{alias.name}" for alias in node.names)]
        for target in targets:
            parts = target.split(".")
            if parts[0] != PACKAGE:
                continue
            for i in range(1, len(parts) + 1):
                module = ".".join(parts[:i])
                if module_file(module, root) is not None:
                    found.add(module)
    return found


def design_modules(root: Path = PACKAGE_ROOT, entry: str = DESIGN_ENTRY) -> dict[str, Path]:
    """Every module of the package the design imports, directly or not, with its file."""
    todo = [entry]
    seen: dict[str, Path] = {}
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = module_file(name, root)
        if path is None:
            raise ValueError(f"{name}: no such module under {root}")
        seen[name] = path
        tree = ast.parse(path.read_bytes(), filename=str(path))
        todo.extend(_imported(tree, name, path.name == "__init__.py", root) - seen.keys())
        parent = name.rpartition(".")[0]
        if parent:
            todo.append(parent)
    return dict(sorted(seen.items()))


def design_digest(root: Path = PACKAGE_ROOT) -> str:
    """SHA-256 of the names and contents of :func:`design_modules` (hex)."""
    digest = hashlib.sha256(b"gimbal-ftc design sources\x00")
    for name, path in design_modules(root).items():
        data = path.read_bytes()
        digest.update(f"{name}\x00{len(data)}\x00".encode())
        digest.update(data)
    return digest.hexdigest()


# --------------------------------------------------------------------------- the files


def _write_whole(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed into place."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@dataclass(frozen=True)
class GainsCache:
    """The entries of one cache directory for one version of the design's code."""

    directory: Path
    design_digest: str

    @classmethod
    def default(cls) -> GainsCache:
        """The cache of :func:`cache_dir` for the design's code as it is now."""
        return cls(cache_dir(), design_digest())

    def _stem(self, scenario: Scenario) -> str:
        digest = self.design_digest[:DIGEST_CHARS]
        return f"gains-{scenario.fingerprint}-{digest}"

    def gains_path(self, scenario: Scenario) -> Path:
        """Where the scenario's designed schedule is kept."""
        return self.directory / f"{self._stem(scenario)}.json"

    def failed_path(self, scenario: Scenario) -> Path:
        """Where the record that the scenario's design certified nothing is kept."""
        return self.directory / f"{self._stem(scenario)}.failed"

    def cached_gains(self, scenario: Scenario) -> Path | None:
        """The cached schedule's file, if there is one and it loads for this scenario."""
        path = self.gains_path(scenario)
        if not path.exists():
            return None
        try:
            GainSchedule.load(path, fingerprint=scenario.fingerprint)
        except UsageError:
            return None
        return path

    def recorded_failure(self, scenario: Scenario) -> str | None:
        """Why the scenario's design certified nothing, if that is on record."""
        path = self.failed_path(scenario)
        return path.read_text().strip() if path.exists() else None

    def _directory(self) -> Path:
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(
                f"{self.directory}: gains cache: cannot create ({exc.strerror or exc}); "
                "set GCS_CACHE_DIR to a writable directory"
            ) from None
        return self.directory

    def store_gains(self, scenario: Scenario, schedule: GainSchedule) -> Path:
        """Keep ``schedule`` as the scenario's designed gains; returns its file."""
        self._directory()
        path = self.gains_path(scenario)
        _write_whole(path, schedule.to_json() + "\n")
        return path

    def store_failure(self, scenario: Scenario, reason: str) -> Path:
        """Record that the scenario's design certified nothing, and why."""
        self._directory()
        path = self.failed_path(scenario)
        _write_whole(path, reason + "\n")
        return path


def gains_for(
    scenario: Scenario, progress: Progress | None = None, cache: GainsCache | None = None
) -> tuple[Path | None, str]:
    """The scenario's designed gains, designed once and then served from the cache.

    Returns the schedule's file and where it came from, or None and why the design
    certifies no schedule (a failed design is recorded too, and not tried again). The
    design's progress lines go to ``progress``.
    """
    say = progress or (lambda _line: None)
    cache = cache or GainsCache.default()
    path = cache.gains_path(scenario)
    if path.exists():
        if cache.cached_gains(scenario) is not None:
            return path, f"cached {path}"
        say(f"cached gains {path} no longer load; designing again")
        path.unlink(missing_ok=True)
    failure = cache.recorded_failure(scenario)
    if failure is not None:
        return None, failure
    say(f"designing gains for {scenario.name} once (cached in {cache.directory})")
    report = design(scenario, progress=say)
    if report.schedule is None:
        reason = failure_reason(report)
        cache.store_failure(scenario, reason)
        return None, reason
    path = cache.store_gains(scenario, report.schedule)
    seconds = report.schedule.timings_s.get("total", 0.0)
    return path, f"designed in {seconds:.0f} s, cached {path}"
