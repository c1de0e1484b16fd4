"""``gcs sweep``: the margins of a gain schedule over a grid of scenario values.

At every grid point (:mod:`gcs.model.overrides`: the scenario with some keys set, validated
as a file is) the gains are kept as designed, and the point gets

- a seeded Monte Carlo of the ftc, conventional and ideal loops (:func:`gcs.verify.campaign.
  run_chunk`: the batched loop, the same seeds at every point, so points differ only by what
  was swept), reported as the share of runs that diverged and the RMS error of the others;
- where the sweep moves the network (a ``links.*`` key), the exact mean-square test of the
  ftc loop: the largest second-moment radius over every vertex of the certified gain box and
  every vertex completion of the C/A delay matrix. It runs on the lumped age chain of each
  completion (``exact_chain=False``, seconds per case; the exact chain takes 10-30 s per
  case and agrees to about 1e-4 on device.toml), and says nothing about ``faults.*``
  overrides: it covers the certified box, whatever the scenario's faults are.

All pieces of all points go to one executor (local processes or Dask), so a sweep of 15
points keeps every worker busy; results are filed by point and summed in seed order.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from gcs.control.gains import GainSchedule
from gcs.model.agechain import build_age_chain
from gcs.model.overrides import Axis, grid_points, overridden
from gcs.model.scenario import Scenario
from gcs.verify.campaign import PASSIVE_CONTROLLERS, RunRow, chunks, run_chunk, summarise
from gcs.verify.executor import Executor
from gcs.verify.loopcheck import ChainJob, chain_radii, gain_vertices

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class PointResult:
    """One grid point: its values, the Monte Carlo rows per controller, the radius."""

    values: Mapping[str, float]
    controllers: Mapping[str, Any]
    radius: float | None  #: None: the exact test does not apply (or was not asked for)


@dataclass(frozen=True)
class SweepResult:
    axes: tuple[Axis, ...]
    points: tuple[PointResult, ...]
    runs: int
    seed: int
    duration_s: float
    exact_chain: bool
    #: (pieces finished, pieces in all) when stopped before the end; None: complete.
    stopped: tuple[int, int] | None = None

    def lowest_held(self, controller: str) -> float | None:
        """The lowest value of the first axis from which every point at and above it had
        no run of ``controller`` diverge (one axis only; None: none such, or 2+ axes)."""
        if len(self.axes) != 1:
            return None
        key = self.axes[0].keys[0]
        held = None
        for point in sorted(self.points, key=lambda p: -p.values[key]):
            row = point.controllers.get(controller)
            if row is None or row["runs"] == 0 or row["diverged"] > 0:
                break
            held = point.values[key]
        return held

    def as_dict(self) -> dict[str, Any]:
        return {
            "axes": [{"keys": list(a.keys), "values": list(a.values)} for a in self.axes],
            "runs": self.runs,
            "seed": self.seed,
            "duration_s": self.duration_s,
            "exact_chain": self.exact_chain,
            "points": [
                {"values": dict(p.values), "controllers": dict(p.controllers), "radius": p.radius}
                for p in self.points
            ],
            "lowest_held": {c: self.lowest_held(c) for c in PASSIVE_CONTROLLERS},
            "stopped": None
            if self.stopped is None
            else {"pieces_done": self.stopped[0], "pieces_total": self.stopped[1]},
        }


@dataclass(frozen=True)
class _Shared:
    scenarios: tuple[Scenario, ...]
    schedule: GainSchedule
    exact_chain: bool


def _work(shared: _Shared, item: tuple[Any, ...]) -> Any:
    """One piece: ``("mc", point, chunk)`` -> rows, ``("mss", point, completion)`` -> the
    radius at every gain vertex on that completion's chain."""
    kind, point = item[0], item[1]
    scenario = shared.scenarios[point]
    if kind == "mc":
        return run_chunk((scenario, shared.schedule, None), item[2])
    completion = item[2]
    p = list(scenario.ca.settings.delay_modes.vertices())[completion]
    chain = build_age_chain(p, scenario.ca.settings.arrival, shared.schedule.n_ages)
    vertices = tuple(gain_vertices(shared.schedule.certified.box))
    job = ChainJob(
        shared.schedule,
        scenario,
        vertices,
        chain,
        completion,
        not shared.exact_chain,
        (scenario.sc.settings.arrival,),
    )
    return [r.radius for r in chain_radii(job)]


def sweep(
    schedule: GainSchedule,
    data: Mapping[str, Any],
    path: str,
    axes: Sequence[Axis],
    runs: int,
    seed: int,
    duration_s: float,
    executor: Executor,
    *,
    exact: bool = True,
    exact_chain: bool = False,
    progress: Progress | None = None,
    controllers: tuple[str, ...] = PASSIVE_CONTROLLERS,
) -> SweepResult:
    """Every grid point of ``axes`` over the scenario document ``data`` (read from
    ``path``); see the module docstring. Ctrl-C ends it early with what had finished
    (:attr:`SweepResult.stopped`)."""
    points = grid_points(axes)
    scenarios = tuple(overridden(data, path, values) for values in points)
    moves_links = any(key.startswith("links.") for axis in axes for key in axis.keys)
    items: list[tuple[Any, ...]] = []
    for i in range(len(points)):
        items += [("mc", i, c) for c in chunks(controllers, runs, seed, duration_s)]
    cases: list[Any] = []
    if exact and moves_links and "ftc" in controllers:
        completions = len(list(scenarios[0].ca.settings.delay_modes.vertices()))
        cases = [(v, j) for v in gain_vertices(schedule.certified.box) for j in range(completions)]
        for i in range(len(points)):
            items += [("mss", i, j) for j in range(completions)]
    shared = _Shared(scenarios, schedule, exact_chain)
    rows: list[list[RunRow]] = [[] for _ in points]
    radii: list[list[float]] = [[] for _ in points]
    done = 0
    stopped = None
    try:
        for item, result in executor.run(_work, shared, items):
            if item[0] == "mc":
                rows[item[1]] += result
            else:
                radii[item[1]] += result
            done += 1
            if progress is not None:
                progress("sweep", done, len(items))
    except KeyboardInterrupt:
        stopped = (done, len(items))
    results = tuple(
        PointResult(
            values,
            summarise(rows[i], controllers, scenarios[i], duration_s),
            max(radii[i]) if cases and len(radii[i]) == len(cases) else None,
        )
        for i, values in enumerate(points)
    )
    return SweepResult(tuple(axes), results, runs, seed, duration_s, exact_chain, stopped)


def table_lines(result: SweepResult) -> list[str]:
    """A Markdown table: one row per point, diverged share and RMS per controller, radius."""
    keys = [axis.label for axis in result.axes]
    first_keys = [axis.keys[0] for axis in result.axes]
    controllers = list(result.points[0].controllers) if result.points else []
    head = [*keys]
    for c in controllers:
        head += [f"{c} diverged", f"{c} RMS (rad)"]
    head.append("radius (ftc, exact test)")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in result.points:
        cells = [f"{p.values[k]:g}" for k in first_keys]
        for c in controllers:
            row = p.controllers[c]
            share = f"{row['diverged']} / {row['runs']}" if row["runs"] else "-"
            rms = "-" if row["rms"] is None else f"{row['rms']:.4f}"
            cells += [share, rms]
        cells.append("-" if p.radius is None else f"{p.radius:.4f}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def summary_lines(result: SweepResult) -> list[str]:
    out = []
    if len(result.axes) == 1:
        label = result.axes[0].label
        for c in result.points[0].controllers if result.points else ():
            held = result.lowest_held(c)
            where = "at no point" if held is None else f"from {label} = {held:g} up"
            out.append(f"{c}: 0 diverged of {result.runs} {where}")
        stable = [p for p in result.points if p.radius is not None and p.radius < 1.0]
        if stable:
            key = result.axes[0].keys[0]
            lowest = min(p.values[key] for p in stable)
            out.append(f"exact test: radius < 1 from {label} = {lowest:g} (lowest such point)")
    if result.stopped is not None:
        done, total = result.stopped
        out.append(f"stopped: {done} of {total} pieces finished; rows count those only")
    return out


def write_figure(result: SweepResult, path: str) -> None:
    """The stability margin as a plot: diverged share per controller (and the exact test's
    radius, right axis) along the first swept key; needs matplotlib (``.[report]``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axis = result.axes[0]
    key = axis.keys[0]
    others = [a for a in result.axes[1:]]
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    groups: dict[tuple[float, ...], list[PointResult]] = {}
    for p in result.points:
        groups.setdefault(tuple(p.values[a.keys[0]] for a in others), []).append(p)
    controllers = list(result.points[0].controllers) if result.points else []
    styles = {"ftc": "C0", "conventional": "C1", "ideal": "C2"}
    for rest, pts in groups.items():
        suffix = (
            ""
            if not rest
            else " ("
            + ", ".join(f"{a.label}={v:g}" for a, v in zip(others, rest, strict=True))
            + ")"
        )
        xs = [p.values[key] for p in pts]
        for c in controllers:
            share = [
                p.controllers[c]["diverged"] / p.controllers[c]["runs"]
                if p.controllers[c]["runs"]
                else math.nan
                for p in pts
            ]
            ax.plot(xs, share, marker="o", color=styles.get(c), label=f"{c}{suffix}")
    ax.set_xlabel(axis.label)
    ax.set_ylabel(f"diverged share ({result.runs} runs of {result.duration_s:g} s)")
    ax.set_ylim(-0.03, 1.03)
    radius = [(p.values[key], p.radius) for p in result.points if p.radius is not None]
    if radius:
        right = ax.twinx()
        right.plot(*zip(*radius, strict=True), color="k", ls="--", marker=".", label="radius")
        right.axhline(1.0, color="k", lw=0.6, ls=":")
        right.set_ylabel("second-moment radius (ftc, exact test)")
        right.legend(loc="upper center")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Stability margin of the gains as designed")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
