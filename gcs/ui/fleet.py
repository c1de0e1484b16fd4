"""The fleet screen: one line per vehicle, and the detail view of the selected one.

With more vehicles than the station screen lists (:data:`FLEET_MIN`), :func:`gcs.ui.tui.render`
draws this instead: a table of every vehicle (state, S/C and C/A loss, the newest delay of
each link, tracking error, the loop's p99 processing time, skipped ticks), scrolled so the
selected one is in view, above the usual detail view of the selected vehicle alone. Pure:
the same snapshots give the same screen.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from rich import box
from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from gcs.station.snapshot import StationSnapshot, VehicleSnapshot
from gcs.units import number

#: From this many vehicles on, the screen is the fleet screen.
FLEET_MIN = 5
#: Rows of the screen the fleet table takes at most (the rest is the detail view).
TABLE_SHARE = 0.4

_STATE_STYLE = {
    "ACTIVE": "bold green",
    "DEGRADED": "bold yellow",
    "LINK_LOST": "bold red",
    "WAITING": "dim",
}


def _pct(rate: float | None) -> str:
    return number(None if rate is None else 100 * rate, ".1f", "%")


def _delay(v: VehicleSnapshot, link: str) -> str:
    snap = v.sc if link == "sc" else v.ca
    return number(snap.delay_now_samples, "d")


def _inside(v: VehicleSnapshot) -> str:
    return ",".join(
        "?" if x is None else ("in" if x else "OUT")
        for x in (v.sc.inside_certified_set, v.ca.inside_certified_set)
    )


def fleet_table(vehicles: Sequence[VehicleSnapshot], selected: int, rows: int) -> Table:
    """One line per vehicle, at most ``rows`` of them, the ``selected`` one in view."""
    rows = max(1, rows)
    start = min(max(0, selected - rows // 2), max(0, len(vehicles) - rows))
    shown = vehicles[start : start + rows]
    table = Table(box=box.SIMPLE_HEAD, padding=(0, 1), pad_edge=False)
    table.add_column(" ", no_wrap=True, min_width=1)
    for col in ("vehicle", "state", "S/C loss", "C/A loss", "delay", "in set", "error", "RMS"):
        table.add_column(col, no_wrap=True)
    for col in ("p99 ms", "skipped"):
        table.add_column(col, no_wrap=True, justify="right")
    for i, v in enumerate(shown, start=start):
        table.add_row(
            ">" if i == selected else "",
            v.name,
            Text(v.supervisor.state, style=_STATE_STYLE.get(v.supervisor.state, "")),
            _pct(v.sc.loss_rate),
            _pct(v.ca.loss_rate),
            f"{_delay(v, 'sc')},{_delay(v, 'ca')}",
            _inside(v),
            number(v.gimbal.tracking_error_rad, ".3f"),
            number(v.gimbal.rms_error_rad, ".3f"),
            number(v.timing.processing_ms_p99, ".2f"),
            str(v.timing.skipped_ticks),
        )
    return table


def fleet_summary(snapshot: StationSnapshot) -> Text:
    """One line: how many vehicles are in which state, and the worst loop timing."""
    counts: dict[str, int] = {}
    for v in snapshot.vehicles:
        counts[v.supervisor.state] = counts.get(v.supervisor.state, 0) + 1
    p99 = [v.timing.processing_ms_p99 for v in snapshot.vehicles]
    worst = max((x for x in p99 if x is not None), default=None)
    parts: list[Text | str] = [f"{len(snapshot.vehicles)} vehicles: "]
    for state in sorted(counts):
        parts += [Text(f"{counts[state]} {state}", style=_STATE_STYLE.get(state, "")), "  "]
    parts.append(f"worst p99 {number(worst, '.2f', 'ms')}")
    skipped = sum(v.timing.skipped_ticks for v in snapshot.vehicles)
    parts.append(f"  skipped ticks {skipped}")
    return Text.assemble(*parts, no_wrap=True, overflow="ellipsis")


def fleet_screen(
    history: list[StationSnapshot], width: int, height: int, selected: int
) -> RenderableType:
    """The fleet table over the detail view of vehicle ``selected`` (clamped)."""
    from gcs.ui.tui import render

    last = history[-1]
    selected = min(max(0, selected), len(last.vehicles) - 1)
    table_rows = max(3, int(height * TABLE_SHARE) - 4)
    panel = Panel(
        fleet_table(last.vehicles, selected, table_rows),
        title=fleet_summary(last),
        title_align="left",
        box=box.ROUNDED,
    )
    used = min(table_rows, len(last.vehicles)) + 5
    name = last.vehicles[selected].name
    # the detail view is the station screen of that vehicle alone, with its own history
    detail = [
        replace(s, vehicles=tuple(v for v in s.vehicles if v.name == name))
        for s in history
        if any(v.name == name for v in s.vehicles)
    ]
    return Group(panel, render(detail, width, max(10, height - used)))
